"""Feed-forward (§7.5): maps interpolation with their rate limits, the COM's static inverse."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.control.com import OUTPUTS, load_com
from enginecal.control.feedforward import FeedForward, MapSchedule
from enginecal.errors import EnginecalError


def _maps(objective="fuel+stability"):
    """A 3-speed x 4-load maps table: cams and spark linear in rpm and BMEP (limits 0.004
    deg/rpm, 0.03 deg/kPa), the top load at 3000 rpm above full load, blocked CMV at the
    lowest load and speed."""
    rows = {k: [] for k in ("rpm", "bmep_kpa", "objective", "cmv", "icl_atdc", "ecl_btdc",
                            "spark_btdc", "bsfc_g_per_kwh", "cov_imep_pct", "map_kpa",
                            "in_domain")}
    for r in (1000.0, 2000.0, 3000.0):
        for b in (100.0, 200.0, 300.0, 400.0):
            ok = not (r == 3000.0 and b == 400.0)
            rows["rpm"].append(r)
            rows["bmep_kpa"].append(b)
            rows["objective"].append(objective)
            rows["cmv"].append("blocked" if (r, b) == (1000.0, 100.0) else "unblocked")
            rows["icl_atdc"].append(120.0 - 0.004 * (r - 1000.0) - 0.03 * (b - 100.0))
            rows["ecl_btdc"].append(100.0 + 0.002 * (r - 1000.0) + 0.02 * (b - 100.0))
            rows["spark_btdc"].append(35.0 - 0.001 * (r - 1000.0) - 0.03 * (b - 100.0))
            rows["bsfc_g_per_kwh"].append(300.0)
            rows["cov_imep_pct"].append(2.0)
            rows["map_kpa"].append(50.0)
            rows["in_domain"].append(ok)
    t = {k: np.asarray(v, dtype=object if k in ("objective", "cmv") else None)
         for k, v in rows.items()}
    t["in_domain"] = t["in_domain"].astype(bool)
    return t


def test_map_schedule_is_exact_at_cells_bilinear_between_and_held_beyond():
    s = MapSchedule(_maps())
    assert s(2000.0, 200.0)["icl_atdc"] == pytest.approx(120.0 - 4.0 - 3.0)
    # bilinear interpolation of a linear map is the map itself
    got = s(1500.0, 250.0)
    assert got["icl_atdc"] == pytest.approx(120.0 - 2.0 - 4.5)
    assert got["spark_btdc"] == pytest.approx(35.0 - 0.5 - 4.5)
    # the cell above full load at 3000 rpm holds the last calibrated cell (300 kPa)
    assert s(3000.0, 400.0)["icl_atdc"] == pytest.approx(s(3000.0, 300.0)["icl_atdc"])
    # beyond the axes: held at the edges, not extrapolated
    assert s(6000.0, 250.0)["icl_atdc"] == pytest.approx(s(3000.0, 250.0)["icl_atdc"])
    assert s(1000.0, 0.0)["spark_btdc"] == pytest.approx(35.0)
    # the CMV switches at the nearest cell, it is not interpolated
    assert s(1100.0, 110.0)["cmv"] == 1.0 and s(1600.0, 110.0)["cmv"] == 0.0


def test_map_schedule_keeps_the_maps_rate_limits_between_cells():
    s = MapSchedule(_maps())
    r = np.linspace(1000.0, 3000.0, 81)
    icl = np.array([s(v, 230.0)["icl_atdc"] for v in r])
    assert np.max(np.abs(np.diff(icl) / np.diff(r))) <= 0.004 + 1e-12
    b = np.linspace(100.0, 400.0, 61)
    spark = np.array([s(2500.0, v)["spark_btdc"] for v in b])
    assert np.max(np.abs(np.diff(spark) / np.diff(b))) <= 0.03 + 1e-12


def test_feed_forward_throttle_gives_the_demanded_torque_on_the_com():
    com = load_com()
    ff = FeedForward(com, _maps())
    for rpm, demand in ((1500.0, 60.0), (2500.0, 110.0), (3000.0, 30.0)):
        ref = ff.reference(rpm, demand)
        assert not ref.saturated
        assert ref.bmep_kpa == pytest.approx(4 * np.pi * demand / com.scalars["displacement_m3"]
                                             / 1e3)
        x = com.steady_state(rpm, ref.throttle_deg, ref.icl_atdc, ref.ecl_btdc,
                             ref.spark_btdc, ref.cmv)
        _x, y = com.step(x, [ref.throttle_deg, ref.icl_atdc, ref.ecl_btdc, ref.spark_btdc,
                             ref.cmv, 0.0, rpm])
        assert y[OUTPUTS.index("torque_nm")] == pytest.approx(demand, rel=1e-3)
        assert y[OUTPUTS.index("map_kpa")] == pytest.approx(ref.map_kpa, rel=1e-3)
        assert 0.0 < ref.residual_fraction < 0.5


def test_feed_forward_saturates_out_of_reach_and_rejects_bad_input():
    ff = FeedForward(load_com(), _maps())
    assert ff.reference(2000.0, 1000.0).saturated
    assert ff.reference(2000.0, 1000.0).throttle_deg == 80.0
    with pytest.raises(EnginecalError, match=r"^rpm: "):
        ff.reference(float("nan"), 50.0)
    with pytest.raises(EnginecalError, match=r"^maps: "):
        t = _maps()
        t["in_domain"][:] = False
        MapSchedule(t)
    with pytest.raises(EnginecalError, match=r"^--objective: "):
        MapSchedule(_maps(), "fuel")


def test_mismatched_com_scales_torque_exactly_and_slows_the_manifold():
    from enginecal.control.com_plant import mismatched_com

    com = load_com()
    bad_com = mismatched_com(com, volume_factor=1.1, torque_factor=0.95)
    u = [16.0, 115.0, 111.0, 30.0, 0.0, 0.0, 2000.0]
    x = com.steady_state(2000.0, 16.0, 115.0, 111.0, 30.0)
    assert bad_com.steady_state(2000.0, 16.0, 115.0, 111.0, 30.0)[0] == pytest.approx(x[0])
    t_ok = com.step(x, u)[1][OUTPUTS.index("torque_nm")]
    t_bad = bad_com.step(x, u)[1][OUTPUTS.index("torque_nm")]
    assert t_bad == pytest.approx(0.95 * t_ok, rel=1e-12)
    step = [24.0, *u[1:]]
    pm_ok = com.simulate(x, step, 2)[0][1, 0]
    pm_bad = bad_com.simulate(x, step, 2)[0][1, 0]
    assert x[0] < pm_bad < pm_ok  # the larger manifold fills more slowly
    with pytest.raises(EnginecalError, match=r"^volume_factor: "):
        mismatched_com(com, volume_factor=3.0)
