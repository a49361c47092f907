"""The per-cell problem: bsfc formula, bounds, exact gradients through networks and COV law."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.calibration import Bounds, CalibrationModels, ExpLinearCov, bsfc_g_per_kwh
from enginecal.calibration.problem import as_cov_model
from enginecal.calibration.synthetic import AnalyticModel
from enginecal.errors import EnginecalError


def test_bsfc_formula_matches_eq_5_1():
    # eq. 5-1 as printed: bsfc = m_f[g/h] * 2 * 1e3 * 60 / (BMEP[kPa] * Vd[dm3] * N[rpm])
    fuel_kg_h, rpm, bmep, vd_dm3 = 3.7, 2600.0, 310.0, 2.4
    expected = fuel_kg_h * 1000.0 * 2 * 1e3 * 60 / (bmep * vd_dm3 * rpm)
    assert bsfc_g_per_kwh(fuel_kg_h, rpm, bmep, vd_dm3 * 1e-3) == pytest.approx(expected,
                                                                                rel=1e-12)


def test_bounds_from_spec_use_the_cam_authority():
    from enginecal.engines.spec import load_engine

    spec = load_engine()
    b = Bounds.from_spec(spec)
    lo_e, hi_e = spec.valves.exhaust.centreline_limits_deg
    assert b.ecl_btdc == (max(90.0, lo_e), min(126.0, hi_e))
    assert b.ecl_btdc[0] == 91.0  # the default engine's exhaust phaser starts at 91 deg BTDC
    assert b.icl_atdc == (100.0, 130.0) and b.spark_btdc == (0.0, 50.0)
    assert b.positions(3000, 400) == ("unblocked", "blocked")
    assert b.positions(3001, 200) == ("unblocked",)
    assert b.positions(2000, 401) == ("unblocked",)


def test_bad_bounds_are_one_line():
    with pytest.raises(EnginecalError, match=r"^icl_atdc: \[120, 110\]"):
        Bounds(icl_atdc=(120.0, 110.0))


def _fd(models, rpm, bmep, x, cmv, attr):
    g = np.zeros(3)
    for k in range(3):
        h = 1e-4 * max(abs(x[k]), 1.0)
        up, dn = x.copy(), x.copy()
        up[k] += h
        dn[k] -= h
        fu = getattr(models.evaluate(rpm, bmep, up[None], cmv, domain=False), attr)[0]
        fd = getattr(models.evaluate(rpm, bmep, dn[None], cmv, domain=False), attr)[0]
        g[k] = (fu - fd) / (2 * h)
    return g


@pytest.mark.parametrize("which", ["analytic", "mlp"])
@pytest.mark.parametrize("cmv", ["unblocked", "blocked"])
def test_gradients_match_finite_differences(which, cmv, models, mlp_models):
    m = models if which == "analytic" else mlp_models
    rng = np.random.default_rng(3)
    for _ in range(4):
        rpm, bmep = rng.uniform(1000, 3000), rng.uniform(80, 380)
        x = np.array([rng.uniform(102, 128), rng.uniform(93, 124), rng.uniform(5, 45)])
        ev = m.evaluate(rpm, bmep, x[None], cmv, gradient=True)
        for attr, grad in (("bsfc_g_per_kwh", ev.d_bsfc[0]), ("cov_imep_pct", ev.d_cov[0]),
                           ("map_kpa", ev.d_map[0])):
            fd = _fd(m, rpm, bmep, x, cmv, attr)
            assert np.allclose(grad, fd, rtol=2e-5, atol=1e-7 * max(1.0, np.abs(fd).max())), \
                (attr, grad, fd)


def test_batch_and_single_point_paths_agree(mlp_models):
    X = np.array([[110.0, 105.0, 25.0], [120.0, 100.0, 35.0], [104.0, 120.0, 10.0]])
    batch = mlp_models.evaluate(2000, 250, X, "unblocked", gradient=True)
    for i in range(3):
        one = mlp_models.evaluate(2000, 250, X[i:i + 1], "unblocked", gradient=True)
        assert one.bsfc_g_per_kwh[0] == pytest.approx(batch.bsfc_g_per_kwh[i], rel=1e-12)
        assert np.allclose(one.d_bsfc[0], batch.d_bsfc[i], rtol=1e-10)
        assert np.allclose(one.d_cov[0], batch.d_cov[i], rtol=1e-10)


def test_cov_law_with_overlap_chains_through_the_cams():
    eqs = {"unblocked": {"intercept": 0.2, "coefficients": {"burn_10_90_deg": 0.04,
                                                            "overlap_deg": 0.02}},
           "blocked": {"intercept": 0.1, "coefficients": {"map_kpa": -0.01,
                                                          "spark_btdc": 0.01}}}
    m = CalibrationModels(fuel=AnalyticModel("fuel_flow_kg_per_h"),
                          map=AnalyticModel("map_kpa"), burn=AnalyticModel("burn_10_90_deg"),
                          cov=ExpLinearCov(eqs), displacement_m3=2.4e-3)
    x = np.array([112.0, 104.0, 22.0])
    for cmv in ("unblocked", "blocked"):
        ev = m.evaluate(1800, 150, x[None], cmv, gradient=True)
        assert np.allclose(ev.d_cov[0], _fd(m, 1800, 150, x, cmv, "cov_imep_pct"), rtol=1e-6)
    ev = m.evaluate(1800, 150, x[None], "unblocked")
    overlap = 10.0 - (112.0 - 115.0) - (104.0 - 111.0)
    assert ev.cov_imep_pct[0] == pytest.approx(
        np.exp(0.2 + 0.04 * ev.burn_10_90_deg[0] + 0.02 * overlap), rel=1e-12)


def test_the_chapter4_cov_estimator_drops_in():
    cov_mod = pytest.importorskip("enginecal.sensors.cov")
    eqs = {"unblocked": {"intercept": -0.3, "coefficients": {"burn_10_90_deg": 0.055,
                                                             "map_kpa": -0.012}},
           "blocked": {"intercept": -0.75, "coefficients": {"burn_10_90_deg": 0.05,
                                                            "map_kpa": -0.010}}}
    est = cov_mod.CovEstimator(equations=eqs)
    law = as_cov_model(est)
    cols = {"cmv": np.array(["unblocked", "blocked"], dtype=object),
            "burn_10_90_deg": np.array([30.0, 20.0]), "map_kpa": np.array([40.0, 50.0])}
    cov, _ = law.value_and_gradient(cols)
    assert np.allclose(cov, est.predict(cols), rtol=1e-12)


def test_a_model_without_the_interface_is_refused():
    with pytest.raises(EnginecalError, match=r"^fuel: "):
        CalibrationModels(fuel=object(), map=AnalyticModel("map_kpa"),
                          burn=AnalyticModel("burn_10_90_deg"), cov={}, displacement_m3=2e-3)
