"""COM validation helpers, and the bundled COM's validation against the hi-fi engine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from enginecal.control.com_validate import map_response_times
from enginecal.control.scenario import load_scenario


def test_map_response_time_of_an_exact_first_order_response():
    sc = load_scenario("throttle_step_1500")  # steps at the start of segments 1 and 2
    tau, dt = 0.15, 0.08
    rows, m = [], 60.0
    t_step, target = 0.0, 60.0
    for k in range(70):
        seg = 0 if k < 10 else (1 if k < 40 else 2)
        if k in (10, 40):
            t_step, start, target = k * dt, m, (80.0 if k == 10 else 60.0)
        t = (k + 1) * dt
        if k >= 10:
            m = target + (start - target) * math.exp(-(t - t_step) / tau)
        rows.append({"time_s": t, "map_kpa": m, "segment": seg})
    rt = map_response_times(rows, sc)
    assert len(rt) == 2
    assert rt == pytest.approx([tau, tau], rel=0.03)


def _bundled():
    from enginecal.control.com import load_com

    try:
        return load_com()
    except ValueError:
        pytest.skip("no bundled COM yet")


def _report():
    from importlib import resources

    from enginecal.io import read_json

    _bundled()
    p = resources.files("enginecal.control") / "data" / "com_validation.json"
    if not p.is_file():
        pytest.skip("no validation report yet")
    return read_json(str(p), format="enginecal.control.com_validation")


def test_bundled_validation_map_dynamics_meet_the_issue_targets():
    """The report written by scripts/build_com_data.py: MAP response time within 20 % of the
    engine's after every throttle step, steady MAP within 5 %, manifold time constant
    shrinking with speed."""
    rep = _report()
    assert len(rep["map_response_time_ratio"]) == 4  # two steps at 1500, two at 3000 rpm
    assert all(0.8 <= r <= 1.2 for r in rep["map_response_time_ratio"])
    assert rep["max_steady_map_error_pct"] <= 5.0
    taus = [t["tau_map_s"] for t in rep["manifold_time_constant"]]
    assert np.all(np.diff(taus) < 0.0)


def test_bundled_validation_steady_torque_within_3_percent():
    """Issue 13: the COM's steady torque within 3 % of the engine at every validation point
    (2.4 % at worst since the fine dense plan joined the data; 3.7 % at the light-load
    point of throttle_step_3000 without it)."""
    rep = _report()
    assert rep["max_steady_torque_error_pct"] <= 3.0


def test_bundled_com_manifold_time_constant_shrinks_with_speed():
    from enginecal.control.com_validate import manifold_time_constants

    com = _bundled()
    rows = manifold_time_constants(com)
    taus = np.array([r["tau_map_s"] for r in rows])
    assert np.all(np.diff(taus) < 0.0)
    est = np.array([r["tau_estimate_s"] for r in rows])
    assert np.all(np.diff(est) < 0.0)
    # the 63 % time includes the 20 ms throttle lag: near the estimate, not far from it
    assert np.all(np.abs(taus - est) < 0.5 * est + 0.03)
