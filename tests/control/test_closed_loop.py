"""Closed-loop control (§7.5): FF/NMPC switching, fallback, NMPC against FF on the COM, CLI."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest
from typer.testing import CliRunner

from enginecal.cli import app
from enginecal.control.closed_loop import NmpcController, SwitchingConfig, run_control
from enginecal.control.scenario import load_scenario
from enginecal.errors import EnginecalError


class _FF:
    def reference(self, rpm, demand):
        return types.SimpleNamespace(
            throttle_deg=10.0, icl_atdc=115.0, ecl_btdc=111.0, spark_btdc=30.0, cmv=0.0,
            residual_fraction=0.15,
            commands=lambda: {"throttle_deg": 10.0, "icl_atdc": 115.0, "ecl_btdc": 111.0,
                              "spark_btdc": 30.0, "cmv": 0.0})


class _Solver:
    def __init__(self, usable=True):
        from enginecal.control.nmpc import NmpcConfig

        self.config = NmpcConfig()
        self.usable = usable
        self.calls = 0

    def reset(self):
        pass

    def solve(self, problem):
        self.calls += 1
        return types.SimpleNamespace(usable=self.usable, status="converged" if self.usable
                                     else "failed", solve_time_s=1e-4,
                                     u=np.array([20.0, 116.0, 110.0, 28.0]))


def _plant(torque):
    c = types.SimpleNamespace(throttle_deg=10.0, icl_atdc=115.0, ecl_btdc=111.0,
                              spark_btdc=30.0, cmv=0.0)
    return types.SimpleNamespace(rpm=2000.0, command=c, last_row={"torque_nm": torque},
                                 x=np.array([60e3, 10.0, 115.0, 111.0, 0.0, 2000.0]),
                                 load=types.SimpleNamespace(rpm=2000.0))


def test_nmpc_acts_after_a_demand_change_and_while_off_target_then_hands_back():
    s = _Solver()
    ctl = NmpcController(_FF(), s, SwitchingConfig(hold_cycles=2, error_band=0.02))
    out = [ctl(_plant(50.0), 50.0, None) for _ in range(3)]  # steady, on target: FF only
    assert s.calls == 0 and out[-1]["throttle_deg"] == 10.0
    cmds = [ctl(_plant(50.0), 80.0, None)]  # a step: NMPC for the hold cycles
    cmds += [ctl(_plant(80.0), 80.0, None) for _ in range(2)]
    assert s.calls == 3 and all(c["throttle_deg"] == 20.0 for c in cmds)
    ctl(_plant(80.0), 80.0, None)  # hold over, on target: FF again
    assert s.calls == 3
    ctl(_plant(70.0), 80.0, None)  # off target by 12 %: NMPC again
    assert s.calls == 4 and ctl.active_cycles == 4 and ctl.fallbacks == 0


def test_a_failed_solve_sends_the_feed_forward_and_is_counted():
    s = _Solver(usable=False)
    ctl = NmpcController(_FF(), s, SwitchingConfig())
    ctl(_plant(50.0), 50.0, None)
    cmd = ctl(_plant(50.0), 90.0, None)
    assert cmd["throttle_deg"] == 10.0 and ctl.fallbacks == 1 and s.calls == 1


def test_nmpc_reaches_the_torque_step_sooner_than_feed_forward_on_the_com():
    from enginecal.control.nmpc import NmpcConfig

    sc = load_scenario("torque_step_1500")
    ff = run_control(sc, "com", "ff").metrics
    # a generous time budget: the control, not this (shared, loaded) machine's speed, is
    # tested here; the real-time figures are benchmarks/bench_nmpc.py's
    mpc = run_control(sc, "com", "nmpc", nmpc_config=NmpcConfig(time_budget_s=0.05)).metrics
    assert mpc["fallbacks"] == 0 and mpc["unsettled_steps"] == 0
    # sooner than the feed-forward on every step, and the dissertation's <= 2 cycles on both
    # (the feed-forward 6 and 10): the step down needs the 15° spark reserve and the decel
    # weights of NmpcConfig (with 10° and inputs 0.01 it took 4 cycles: the COM's torque
    # follows the MAP of the cycle's start, and the lower cell's cams sit 15° of ICL away)
    assert all(m < f for m, f in zip(mpc["settle_cycles_5pct_per_step"],
                                     ff["settle_cycles_5pct_per_step"], strict=True))
    assert mpc["settle_cycles_5pct"] <= 2
    assert mpc["nox_peak_g_per_s"] <= ff["nox_peak_g_per_s"] * 1.01
    assert 0 < mpc["active_cycles"] < mpc["cycles"]  # FF alone in the steady parts


def test_control_cli_prints_the_metrics_per_controller(tmp_path):
    r = CliRunner().invoke(app, ["control", "--scenario", "torque_step_3000", "--plant",
                                 "com-mismatch", "--json", "--out", str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for key in ("settle_cycles_5pct", "overshoot_pct", "residual_fraction_max",
                "nox_peak_g_per_s", "nox_total_g", "fuel_total_g", "solve_time_ms_median",
                "solve_time_ms_p99", "solve_time_ms_max", "fallbacks", "cycles"):
        assert key in d["ff"] and key in d["nmpc"]
    assert d["ff"]["solve_time_ms_median"] is None and d["nmpc"]["solve_time_ms_max"] > 0
    assert {p.name for p in (tmp_path / "c").iterdir()} == {
        "ff.parquet", "ff.mf4", "nmpc.parquet", "nmpc.mf4", "control.png"}


@pytest.mark.parametrize("args, msg", [
    (["--scenario", "torque_step_1500", "--plant", "rig"], r"^--plant: rig: com \| "),
    (["--scenario", "torque_step_1500", "--controller", "pid"], r"^--controller: pid"),
    (["--scenario", "throttle_step_1500"], r"^scenario: throttle_step_1500: has no "
                                           r"torque-demand"),
    (["--scenario", "torque_step_1500", "--tc", "3", "--tp", "2"],
     r"^nmpc: .*prediction_horizon"),
])
def test_bad_input_is_one_line(args, msg):
    r = CliRunner().invoke(app, ["control", *args])
    assert r.exit_code != 0 and isinstance(r.exception, EnginecalError), r.output
    import re

    assert re.search(msg, str(r.exception)), str(r.exception)
