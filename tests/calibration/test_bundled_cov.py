"""The bundled COV model of the default engine: it is the chapter-4 regression of the bundled
stability collection (reproducible from it) and has the dissertation's signs."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from enginecal.calibration.models import bundled_model_path, load_cov_model
from enginecal.engines.spec import load_engine
from enginecal.sensors.cov import CovEstimator
from enginecal.sensors.stability import read_stability_table

DATA = resources.files("enginecal.sensors") / "data" / "stability_runs.parquet"


def test_bundled_cov_model_is_the_regression_of_the_bundled_collection():
    table = read_stability_table(str(DATA))
    assert int(table["ok"].sum()) == len(table) == 120  # 60 points per CMV, none failed
    est = load_cov_model(bundled_model_path("cov"))
    refit = CovEstimator(cam_reference=CovEstimator.cam_reference_from_spec(load_engine())
                         ).fit(table)
    for cmv in ("unblocked", "blocked"):
        assert est.variables_of(cmv) == refit.variables_of(cmv)
        a, b = est.equations_[cmv], refit.equations_[cmv]
        assert a["intercept"] == pytest.approx(b["intercept"], rel=1e-9)
        for k, v in a["coefficients"].items():
            assert v == pytest.approx(b["coefficients"][k], rel=1e-9)


def test_bundled_cov_model_has_the_physical_signs_and_predicts_the_collection():
    est = load_cov_model(bundled_model_path("cov"))
    table = read_stability_table(str(DATA))
    for cmv in ("unblocked", "blocked"):
        c = est.equations_[cmv]["coefficients"]
        # a longer burn destabilises, a denser charge stabilises (dissertation eqs. 4-21/4-22)
        assert c["burn_10_90_deg"] > 0 and c.get("map_kpa", -1.0) < 0
        m = (table["cmv"] == cmv).to_numpy()
        rows = {k: table[k].to_numpy()[m] for k in table.columns}
        pred = est.predict({**rows, "cmv": np.full(m.sum(), cmv, dtype=object)})
        ly = np.log(rows["cov_imep_pct"])
        # the log-linear law explains most of the variance of ln COV
        r2 = 1 - np.sum((ly - np.log(pred)) ** 2) / np.sum((ly - ly.mean()) ** 2)
        assert r2 > 0.7, (cmv, r2)
