"""Scenarios as TOML data: the bundled ones, the loader's one-line errors, running on a plant."""

from __future__ import annotations

import pytest

from enginecal.control.scenario import bundled_scenarios, load_scenario, make_load, run_scenario
from enginecal.engines.spec import load_engine
from enginecal.errors import EnginecalError
from enginecal.sim.transient import Dynamometer, TorqueLoad, VehicleLoad

REQUIRED = ("throttle_step_1500", "throttle_step_3000", "cam_step_2000", "spark_step_2000",
            "torque_step_1500", "torque_step_3000", "tip_in_3300")


def test_the_issue_scenarios_are_bundled_and_valid():
    spec = load_engine()
    names = bundled_scenarios()
    for n in REQUIRED:
        assert n in names
        sc = load_scenario(n).check_against(spec)
        assert sc.name == n and sc.segments
    assert load_scenario("tip_in_3300").load.kind == "vehicle"
    assert load_scenario("torque_step_3000").needs_torque_demand
    assert not load_scenario("throttle_step_1500").needs_torque_demand
    steps = load_scenario("throttle_step_1500").segments
    assert [s.cycles for s in steps] == [10, 30, 30]
    assert steps[1].command_changes() == {"throttle_deg": 18.0}


@pytest.mark.parametrize("body, field", [
    ("name='x'\n[initial]\nrpm=2000.0\nthrottle_deg=10.0\n", "scenario.segment"),
    ("name='x'\n[initial]\nrpm=2000.0\nthrottle_deg=10.0\n[[segment]]\ncycles=3\nseconds=1.0\n",
     "scenario.segment.0"),
    ("name='x'\n[initial]\nrpm=20000.0\nthrottle_deg=10.0\n[[segment]]\ncycles=3\n",
     "scenario.initial.rpm"),
    ("name='x'\n[initial]\nrpm=2000.0\nthrottle_deg=10.0\n[[segment]]\ncycles=3\nthrotle=5.0\n",
     "scenario.segment.0.throtle"),
    ("name='x'\n[initial]\nrpm=2000.0\nthrottle_deg=10.0\n[load]\nkind='boat'\n"
     "[[segment]]\ncycles=3\n", "scenario.load.kind"),
    ("name = \n", "scenario"),
])
def test_bad_scenarios_are_one_line_errors(tmp_path, body, field):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    with pytest.raises(EnginecalError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert msg.startswith(field) and "\n" not in msg


def test_unknown_name_and_cam_limits():
    with pytest.raises(EnginecalError, match=r"^scenario: nosuch: a bundled scenario"):
        load_scenario("nosuch")
    sc = load_scenario("cam_step_2000").model_copy(deep=True)
    bad = sc.model_copy(update={"segment": [sc.segment[0].model_copy(update={"icl_atdc": 10.0})]})
    with pytest.raises(EnginecalError, match=r"^segment\[0\]\.icl_atdc: 10"):
        bad.check_against(load_engine())


def test_load_models():
    assert isinstance(make_load(load_scenario("throttle_step_1500")), Dynamometer)
    assert isinstance(make_load(load_scenario("tip_in_3300")), VehicleLoad)
    sc = load_scenario("throttle_step_1500")
    tl = make_load(sc.model_copy(update={"load": sc.load.model_copy(update={"kind": "torque"})}),
                   start_torque_nm=42.0)
    assert isinstance(tl, TorqueLoad) and tl.load_nm == 42.0


class _Recorder:
    """A stand-in plant that records the commands it receives."""

    def __init__(self):
        from enginecal.sim.transient import Commands

        self.command = Commands(12.0, 115.0, 111.0, 30.0, 0.0)
        self.time_s = 0.0
        self.seen = []

    def step_cycle(self, command=None, load_torque_nm=None, dyno_rpm=None):
        if command is not None:
            self.command = command
        self.time_s += 0.08
        self.seen.append(self.command)
        return {"time_s": self.time_s}


def test_run_scenario_applies_segments_in_order_and_holds_commands():
    plant = _Recorder()
    rows = run_scenario(load_scenario("throttle_step_1500"), plant)
    assert len(rows) == 70
    assert [c.throttle_deg for c in plant.seen[:11]] == [12.0] * 10 + [18.0]
    assert plant.seen[45].throttle_deg == 12.0
    assert [r["segment"] for r in rows[9:11]] == [0, 1]


def test_seconds_segments_and_torque_demand_needs_a_controller():
    sc = load_scenario("tip_in_3300")
    with pytest.raises(EnginecalError, match=r"^scenario: tip_in_3300: has torque-demand"):
        run_scenario(sc, _Recorder())
    plant = _Recorder()
    rows = run_scenario(sc, plant, controller=lambda pl, demand, seg: {"throttle_deg": demand / 10})
    # 10 cycles, then 2 s and 2 s of 0.08 s cycles (whole cycles until the end time)
    assert len(rows) == 10 + 25 + 25
    assert rows[12]["torque_demand_nm"] == 120.0 and plant.seen[12].throttle_deg == 12.0
