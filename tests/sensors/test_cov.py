"""CovEstimator on the one estimator interface: fit(table) → self, predict(table | mapping),
exact gradients (also through the overlap computed from the cams), in_domain, save/load."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from enginecal.errors import EnginecalError, NotFittedError
from enginecal.estimator import Estimator
from enginecal.sensors.cov import CovEstimator
from enginecal.sensors.stability import fit_stability

REF = {"overlap_deg": 20.0, "icl_atdc": 115.0, "ecl_btdc": 111.0}


def _table(n=60, seed=2):
    rng = np.random.default_rng(seed)
    parts = []
    for cmv, (b0, b1, b2) in {"unblocked": (-1.0, 0.08, 0.010),
                              "blocked": (-0.8, 0.06, 0.012)}.items():
        burn, mp = rng.uniform(12, 35, n), rng.uniform(30, 90, n)
        parts.append(pd.DataFrame({
            "cov_imep_pct": np.exp(b0 + b1 * burn + b2 * mp + rng.normal(0, 0.1, n)),
            "burn_10_90_deg": burn, "spark_btdc": rng.uniform(10, 40, n), "map_kpa": mp,
            "rpm": rng.uniform(1000, 3000, n), "overlap_deg": rng.uniform(-20, 40, n),
            "cmv": cmv}))
    return pd.concat(parts, ignore_index=True)


@pytest.fixture(scope="module")
def table():
    return _table()


@pytest.fixture(scope="module")
def fitted(table):
    return CovEstimator().fit(table)


def _overlap_model():
    """Given equations using the overlap, fed from the cams through cam_reference."""
    eq = {"intercept": -1.5, "coefficients": {"burn_10_90_deg": 0.09, "overlap_deg": 0.02},
          "domain": {"burn_10_90_deg": [10.0, 40.0], "overlap_deg": [-20.0, 40.0]}}
    return CovEstimator({"unblocked": eq, "blocked": {**eq, "intercept": -1.2}},
                        cam_reference=REF)


def test_fit_returns_self_and_matches_the_analysis(table, fitted):
    est = CovEstimator()
    with pytest.raises(NotFittedError):
        est.predict({"burn_10_90_deg": 20.0, "map_kpa": 50.0, "cmv": "blocked"})
    assert est.fit(table) is est
    ref = fit_stability(table)
    for cmv in ("unblocked", "blocked"):
        f = ref.per_cmv[cmv].final
        assert est.variables_of(cmv) == f.variables
        assert est.equations_[cmv]["intercept"] == pytest.approx(f.coef["const"], rel=1e-12)
    assert est.input_names_ == ["burn_10_90_deg", "map_kpa", "cmv"]


def test_predict_table_and_mapping_agree(table, fitted):
    p = fitted.predict(table)
    assert p.shape == (len(table),) and np.all(np.isfinite(p)) and np.all(p > 0)
    for i in (0, 7, len(table) - 1):
        row = table.iloc[i]
        one = fitted.predict({"burn_10_90_deg": row["burn_10_90_deg"],
                              "map_kpa": row["map_kpa"], "cmv": row["cmv"]})
        assert one[0] == pytest.approx(p[i], rel=1e-12)
    cols = {k: table[k].to_numpy() for k in ("burn_10_90_deg", "map_kpa")}
    cols["cmv"] = table["cmv"].to_numpy(dtype=object)
    assert np.allclose(fitted.predict(cols), p, rtol=1e-12)


def test_gradient_is_exact(table, fitted):
    cols = fitted._columns(table.iloc[::9])
    g = fitted.predict_gradient(table.iloc[::9])
    fd = Estimator._predict_gradient(fitted, cols)  # central differences of the base class
    assert g.shape == (len(cols["cmv"]), 3) and np.all(g[:, 2] == 0.0)
    assert np.allclose(g, fd, rtol=1e-6, atol=1e-9)
    cov = fitted.predict(table.iloc[:1])[0]
    b = fitted.equations_[table.iloc[0]["cmv"]]["coefficients"]["burn_10_90_deg"]
    assert g[0, 0] == pytest.approx(cov * b, rel=1e-12)  # d exp(b0 + Σbx)/dx = COV · b


def test_gradient_through_the_overlap_computed_from_the_cams():
    est = _overlap_model()
    assert est.input_names_ == ["burn_10_90_deg", "icl_atdc", "ecl_btdc", "cmv"]
    q = {"burn_10_90_deg": np.array([20.0, 25.0]), "icl_atdc": np.array([110.0, 120.0]),
         "ecl_btdc": np.array([105.0, 115.0]), "cmv": np.array(["unblocked", "blocked"],
                                                              dtype=object)}
    cov = est.predict(q)
    overlap = REF["overlap_deg"] - (q["icl_atdc"] - 115.0) - (q["ecl_btdc"] - 111.0)
    b0 = np.array([-1.5, -1.2])
    assert np.allclose(cov, np.exp(b0 + 0.09 * q["burn_10_90_deg"] + 0.02 * overlap))
    g = est.predict_gradient(q)
    assert np.allclose(g[:, 1], -0.02 * cov) and np.allclose(g[:, 2], -0.02 * cov)
    assert np.allclose(g, Estimator._predict_gradient(est, est._columns(q)), rtol=1e-6)
    # the overlap itself may be given instead of the cams
    direct = est.predict({"burn_10_90_deg": 20.0, "overlap_deg": overlap[0], "cmv": "unblocked"})
    assert direct[0] == pytest.approx(cov[0], rel=1e-12)


def test_in_domain(table, fitted):
    assert fitted.in_domain(table).all()
    far = fitted.in_domain({"burn_10_90_deg": [20.0, 1e6, math.nan], "map_kpa": 50.0,
                            "cmv": "blocked"})
    assert list(far) == [True, False, False]
    with pytest.raises(EnginecalError, match=r"^burn_10_90_deg: nan: must be a finite number"):
        fitted.predict({"burn_10_90_deg": math.nan, "map_kpa": 50.0, "cmv": "blocked"})
    with pytest.raises(EnginecalError, match=r"^cmv: missing"):
        fitted.predict({"burn_10_90_deg": 20.0, "map_kpa": 50.0})


def test_save_load_round_trip_and_params(table, fitted, tmp_path):
    path = fitted.save(tmp_path / "cov.json")
    doc = json.loads(path.read_text())
    assert doc["format"] == "enginecal.cov_estimator" and doc["version"] == 2
    assert "enginecal_version" in doc
    back = CovEstimator.load(path)
    assert np.array_equal(back.predict(table), fitted.predict(table))
    assert back.get_params() == fitted.get_params()
    clone = CovEstimator(**fitted.get_params()).fit(table)
    assert np.array_equal(clone.predict(table), fitted.predict(table))
    est = CovEstimator().set_params(alpha=0.01, holdout_fraction=0.0)
    assert est.get_params()["alpha"] == 0.01
    with pytest.raises(EnginecalError, match=r"^colour: unknown parameter"):
        est.set_params(colour="red")
    over = _overlap_model().save(tmp_path / "ov.json")
    assert CovEstimator.load(over).input_names_ == ["burn_10_90_deg", "icl_atdc", "ecl_btdc",
                                                    "cmv"]


def test_corrupt_and_malformed_files(tmp_path, fitted):
    good = json.loads(fitted.save(tmp_path / "g.json").read_text())
    (tmp_path / "trunc.json").write_text(json.dumps(good)[:200])
    bad = dict(good, state={"equations": {"unblocked": {"intercept": 1.0}}})
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    nan = json.loads(json.dumps(good))
    nan["state"]["equations"]["blocked"]["intercept"] = "nan"
    (tmp_path / "nan.json").write_text(json.dumps(nan))
    for name in ("trunc.json", "bad.json", "nan.json", "missing.json"):
        with pytest.raises(EnginecalError) as exc:
            CovEstimator.load(tmp_path / name)
        assert "\n" not in str(exc.value) and str(exc.value).startswith("model")
