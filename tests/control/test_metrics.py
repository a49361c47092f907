"""Closed-loop metrics on hand-made trajectories."""

from __future__ import annotations

import pytest

from enginecal.control.metrics import METRIC_KEYS, closed_loop_metrics


def _rows(torques, demands, segments, dt=0.08, nox=0.01, fuel=3.6):
    return [{"torque_nm": t, "torque_demand_nm": d, "segment": s, "cycle_time_s": dt,
             "residual_fraction": 0.1 + 0.01 * i, "nox_g_per_s": nox * (1 + i),
             "fuel_flow_kg_per_h": fuel}
            for i, (t, d, s) in enumerate(zip(torques, demands, segments, strict=True))]


def test_settle_overshoot_and_integrals():
    # 40 -> 90 at cycle 3 (reaches 86.0 >= 85.5 in its 2nd cycle, overshoots to 95: 10 % of
    # the 50 N m step), then 90 -> 50 at cycle 8 (reaches 52 in its 3rd cycle, no undershoot)
    tq = [40, 40, 40, 70, 86, 95, 91, 90, 75, 60, 52, 50]
    dm = [40, 40, 40, 90, 90, 90, 90, 90, 50, 50, 50, 50]
    sg = [0, 0, 0, 1, 1, 1, 1, 1, 2, 2, 2, 2]
    m = closed_loop_metrics(_rows(tq, dm, sg), solve_times_s=[1e-4, 2e-4, 3e-4], fallbacks=1)
    assert set(METRIC_KEYS) <= set(m)
    assert m["steps"] == 2 and m["settle_cycles_5pct_per_step"] == [2, 3]
    assert m["settle_cycles_5pct"] == 3 and m["unsettled_steps"] == 0
    assert m["overshoot_pct"] == pytest.approx(10.0)
    assert m["residual_fraction_max"] == pytest.approx(0.21)
    assert m["nox_peak_g_per_s"] == pytest.approx(0.12)
    assert m["nox_total_g"] == pytest.approx(0.01 * 0.08 * sum(range(1, 13)))
    assert m["fuel_total_g"] == pytest.approx(12 * 0.08 * 1.0)  # 3.6 kg/h = 1 g/s
    assert m["solve_time_ms_median"] == pytest.approx(0.2)
    assert m["solve_time_ms_max"] == pytest.approx(0.3) and m["fallbacks"] == 1


def test_a_step_that_never_settles_is_counted_not_hidden():
    m = closed_loop_metrics(_rows([40, 40, 60, 70, 75], [40, 40, 90, 90, 90], [0, 0, 1, 1, 1]))
    assert m["settle_cycles_5pct"] is None and m["unsettled_steps"] == 1
    assert m["overshoot_pct"] == 0.0 and m["solve_time_ms_median"] is None
