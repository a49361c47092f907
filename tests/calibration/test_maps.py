"""calibrate(): CMV choice (auto ratio, constrained mode), full load, smoothing, the table."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.calibration import MAP_COLUMNS, Bounds, RateLimits, calibrate, read_maps
from enginecal.calibration.maps import parse_axis
from enginecal.calibration.smooth import map_edges, max_violation
from enginecal.calibration.synthetic import full_load_bmep_kpa, synthetic_models
from enginecal.errors import EnginecalError

RPM = [1000.0, 2000.0, 3000.0, 4000.0]
BMEP = [50.0, 200.0, 350.0, 500.0, 800.0]
BOUNDS = Bounds(ecl_btdc=(91.0, 126.0))


@pytest.fixture(scope="module")
def result():
    return calibrate(synthetic_models(), RPM, BMEP, bounds=BOUNDS,
                     full_load=full_load_bmep_kpa, n_candidates=128, n_starts=2)


def _rows(res, obj):
    t = res.table
    m = t["objective"] == obj
    return {k: v[m] for k, v in t.items()}


def test_table_has_every_column_and_one_row_per_cell_and_objective(result):
    t = result.table
    for c in MAP_COLUMNS:
        assert c in t
    n = len(t["rpm"])
    assert n == 2 * result.stats["cells"]
    # 1000 rpm: the stand-in full load is 786 kPa, so the 800 kPa cell is left out
    assert result.stats["cells_above_full_load"] == 1
    assert not np.any((t["rpm"] == 1000) & (t["bmep_kpa"] == 800))
    assert np.all(t["in_domain"])
    assert set(t["objective"]) == {"fuel", "fuel+stability"}
    blocked = t["cmv"] == "blocked"
    assert np.all(t["rpm"][blocked] <= 3000) and np.all(t["bmep_kpa"][blocked] <= 400)
    for n_, (lo, hi) in zip(("icl_atdc", "ecl_btdc", "spark_btdc"),
                            zip(BOUNDS.lower, BOUNDS.upper, strict=True), strict=True):
        assert np.all((t[n_] >= lo - 1e-9) & (t[n_] <= hi + 1e-9))


def test_auto_ratio_is_the_smallest_that_covers_the_high_cov_cells(result):
    fuel = _rows(result, "fuel")
    stab = _rows(result, "fuel+stability")
    r = result.w_ratio
    assert result.w_ratio_mode == "auto" and r > 0
    high = (fuel["cov_imep_pct"] > 3.0) & (fuel["cmv"] == "unblocked")
    coverable = high & (fuel["rpm"] <= 3000) & (fuel["bmep_kpa"] <= 400)
    assert coverable.sum() >= 3 and result.high_cov_cells == high.sum()
    assert np.all(stab["cmv"][coverable] == "blocked")  # Fig. 5-11: high-COV region covered
    # cells that cannot be covered (blocked CMV not allowed there) are reported
    assert {tuple(c) for c in result.uncovered_cells} == {
        (float(a), float(b)) for a, b in zip(fuel["rpm"][high & ~coverable],
                                             fuel["bmep_kpa"][high & ~coverable], strict=True)}
    # just below the ratio at least one high-COV cell falls back to the unblocked CMV
    lower = calibrate(synthetic_models(), RPM, BMEP, bounds=BOUNDS, full_load=full_load_bmep_kpa,
                      objective="fuel+stability", w_ratio=r * 0.98, limits=None,
                      n_candidates=128, n_starts=2)
    low = _rows(lower, "fuel+stability")
    assert np.any(low["cmv"][coverable] == "unblocked")
    # the stability objective grows the blocked region and costs bsfc only where it switches
    assert (stab["cmv"] == "blocked").sum() > (fuel["cmv"] == "blocked").sum()
    assert np.all(stab["bsfc_unsmoothed_g_per_kwh"] >= fuel["bsfc_unsmoothed_g_per_kwh"] - 1e-9)


def test_given_ratio_and_constrained_mode():
    none = calibrate(synthetic_models(), [1000.0, 2000.0], [50.0, 200.0], bounds=BOUNDS,
                     objective="fuel+stability", w_ratio=0.0, limits=None, n_candidates=64,
                     n_starts=2)
    assert none.w_ratio == 0.0 and none.w_ratio_mode == "given"
    con = calibrate(synthetic_models(), [1000.0, 2000.0, 4000.0], [50.0, 200.0], bounds=BOUNDS,
                    objective="fuel+stability", stability="constrained", limits=None,
                    n_candidates=64, n_starts=2)
    t = con.table
    assert con.w_ratio is None and con.stability == "constrained"
    ok = t["cov_ok"]
    assert np.all(t["cov_imep_pct"][ok] <= 3.0 * (1 + 1e-6))
    assert ok[(t["rpm"] <= 2000)].all()  # low speed: the blocked CMV or the cams get there


def test_smoothed_maps_satisfy_the_limits_exactly():
    lim = RateLimits(cam_deg_per_rpm=0.001, cam_deg_per_kpa=0.004, spark_deg_per_rpm=0.001,
                     spark_deg_per_kpa=0.01)
    res = calibrate(synthetic_models(), [1000.0, 1500.0, 2000.0, 2500.0],
                    [50.0, 150.0, 250.0, 350.0], bounds=BOUNDS, objective="fuel", limits=lim,
                    n_candidates=64, n_starts=2)
    t = res.table
    X = np.column_stack([t["icl_atdc"], t["ecl_btdc"], t["spark_btdc"]])
    e = map_edges(t["rpm"], t["bmep_kpa"], t["cmv"], lim)
    assert e.a.size > 0 and max_violation(X, e) <= 0.0
    assert res.stats["smoothing"]["fuel"]["violation_before_deg"] > 0
    cost = t["smoothing_cost_pct"]
    assert np.all(cost >= -1e-3) and cost.max() > 0
    assert np.allclose(t["bsfc_g_per_kwh"], t["bsfc_unsmoothed_g_per_kwh"] * (1 + cost / 100))


def test_write_and_read_back(result, tmp_path):
    paths = result.write(tmp_path / "cal", figures=True)
    t = read_maps(paths["maps"])
    assert np.allclose(t["icl_atdc"], result.table["icl_atdc"], equal_nan=True)
    assert list(t["cmv"]) == list(result.table["cmv"])
    assert (tmp_path / "cal" / "map_cmv.png").stat().st_size > 1000
    assert (tmp_path / "cal" / "bsfc_cost_of_stability.png").exists()
    from enginecal.io import read_json

    s = read_json(paths["summary"], format="enginecal.calibration.summary")
    assert s["w_ratio_g_per_kwh_per_pct"] == pytest.approx(result.w_ratio)


def test_cells_without_any_domain_are_marked_not_extrapolated():
    # no full-load curve: above the stand-in's domain no in-domain candidate exists
    res = calibrate(synthetic_models(), [1000.0], [200.0, 900.0], bounds=BOUNDS,
                    objective="fuel", limits=None, n_candidates=64, n_starts=2)
    t = res.table
    hi = t["bmep_kpa"] == 900
    assert not t["in_domain"][hi].any() and np.isnan(t["icl_atdc"][hi]).all()
    assert (t["cmv"][hi] == "none").all()
    assert t["in_domain"][~hi].all()


def test_parse_axis_and_bad_arguments():
    assert parse_axis("1000:2000:250").tolist() == [1000, 1250, 1500, 1750, 2000]
    assert parse_axis("50, 100,75").tolist() == [50, 75, 100]
    for bad_text in ("1000:2000", "2000:1000:100", "a,b", "1:2:0", ""):
        with pytest.raises(EnginecalError, match=r"^--rpm: "):
            parse_axis(bad_text)
    with pytest.raises(EnginecalError, match=r"^objective: 'speed'"):
        calibrate(synthetic_models(), [1000.0], [100.0], objective="speed")
    with pytest.raises(EnginecalError, match=r"^w_ratio: 'x'"):
        calibrate(synthetic_models(), [1000.0], [100.0], w_ratio="x")
    with pytest.raises(EnginecalError, match=r"^cov_limit_pct: "):
        calibrate(synthetic_models(), [1000.0], [100.0], cov_limit_pct=-1.0)


def test_fixed_cam_reference_is_never_better_than_the_optimum():
    from enginecal.calibration import CalibrationModels  # noqa: F401  (API re-export check)
    from enginecal.calibration.optimize import fixed_cam_bsfc

    m = synthetic_models()
    bsfc, spark = fixed_cam_bsfc(m, 2000, 200, 115.0, 111.0, bounds=BOUNDS)
    sp = np.linspace(0, 50, 2001)
    X = np.column_stack([np.full(sp.size, 115.0), np.full(sp.size, 111.0), sp])
    dense = m.evaluate(2000, 200, X, "unblocked").bsfc_g_per_kwh
    assert bsfc <= dense.min() + 1e-6 and abs(spark - sp[np.argmin(dense)]) < 0.1
    res = calibrate(m, [1000.0, 2000.0, 3000.0], [100.0, 300.0], bounds=BOUNDS,
                    objective="fuel", limits=None, fixed_cams=(115.0, 111.0), n_candidates=64,
                    n_starts=2)
    t = res.table
    assert np.all(t["bsfc_gain_vs_fixed_cam_pct"] >= -1e-3)
    assert np.mean(t["bsfc_gain_vs_fixed_cam_pct"]) > 0.1
    assert res.summary()["objectives"]["fuel"]["gain_vs_fixed_cam_pct_mean"] > 0.1


def test_constrained_mode_with_smoothing_keeps_limits_exact_and_reports_cov():
    lim = RateLimits(cam_deg_per_rpm=0.002, cam_deg_per_kpa=0.01, spark_deg_per_rpm=0.002,
                     spark_deg_per_kpa=0.02)
    res = calibrate(synthetic_models(), [1000.0, 1500.0, 2000.0], [50.0, 150.0, 250.0],
                    bounds=BOUNDS, objective="fuel+stability", stability="constrained",
                    limits=lim, n_candidates=64, n_starts=2)
    t = res.table
    X = np.column_stack([t["icl_atdc"], t["ecl_btdc"], t["spark_btdc"]])
    assert max_violation(X, map_edges(t["rpm"], t["bmep_kpa"], t["cmv"], lim)) <= 0.0
    # COV after smoothing: the hard limit becomes a penalty; the flag says where it holds
    assert np.array_equal(t["cov_ok"], t["cov_imep_pct"] <= 3.0 * (1 + 1e-6))
    assert t["cov_ok"].mean() >= 0.75
