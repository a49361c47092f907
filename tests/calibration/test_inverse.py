"""Inverse networks (enginecal.calibration.inverse) on the synthetic stand-in engine: the
domain filter of (5-3), log outputs, and the hold-out drawn from the calibration runs only."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.calibration.inverse import (
    INVERSE_INPUTS,
    calibration_training_table,
    fit_inverse_network,
    parity_figure,
)
from enginecal.calibration.problem import Bounds
from enginecal.calibration.synthetic import training_table


def _bounds():
    return Bounds()


def test_training_table_keeps_only_the_calibration_domain():
    t = training_table(400, seed=2)
    t["cmv"][:5] = "blocked"
    t["rpm"][:5] = 4500.0  # blocked above 3000 rpm: outside (5-3)
    t["icl_atdc"][5] = 131.0  # beyond the ICL bound
    t["bmep_kpa"][6] = -5.0  # motored
    out = calibration_training_table(t, _bounds(), source="calibration")
    assert len(out["rpm"]) == 400 - 7
    assert set(out["source"]) == {"calibration"}
    blocked = out["cmv"] == "blocked"
    assert np.all(out["rpm"][blocked] <= 3000.0) and np.all(out["bmep_kpa"][blocked] <= 400.0)
    with pytest.raises(ValueError, match=r"^runs.fuel_flow_kg_per_h: missing column"):
        calibration_training_table({k: t[k] for k in INVERSE_INPUTS}, _bounds())


def test_fuel_network_is_fitted_on_its_log_and_held_out_on_calibration_rows(tmp_path):
    cal = calibration_training_table(training_table(700, seed=3), _bounds(), "calibration")
    other = calibration_training_table(training_table(300, seed=4), _bounds(), "sensor")
    m = fit_inverse_network([cal, other], "fuel", start=6, max_hidden=6, n_restarts=2,
                            max_epochs=200)
    rep = m.extra_["report"]
    assert m.output_transform == "log" and m.feature_names_in_ == list(INVERSE_INPUTS)
    assert rep["rows"] == {"calibration": len(cal["rpm"]), "sensor": len(other["rpm"])}
    assert rep["holdout_rows"]["n"] == rep["holdout"]["n"] == round(0.1 * len(cal["rpm"]))
    # the search judged the structures on calibration rows only (20 % of those not held out)
    assert rep["n_test"] == pytest.approx(0.2 * (len(cal["rpm"]) - rep["holdout"]["n"]), abs=2)
    # the smooth stand-in engine is learned to well within the ±5 % criterion
    assert rep["holdout"]["within"] >= 0.95 and rep["criterion_met_on_holdout"]
    y, p = np.asarray(m.extra_["parity"]["y"]), np.asarray(m.extra_["parity"]["pred"])
    assert np.mean(np.abs(p / y - 1.0) <= 0.05) == pytest.approx(rep["holdout"]["within"])
    m.save(tmp_path / "fuel.json")
    from enginecal.surrogate import MLPSurrogate

    back = MLPSurrogate.load(tmp_path / "fuel.json")
    assert back.extra_["report"]["holdout"] == rep["holdout"]
    path = parity_figure({"fuel": m}, tmp_path / "parity.png")
    assert path.stat().st_size > 5000
    with pytest.raises(ValueError, match=r"^role: 'torque': one of fuel, map, burn"):
        fit_inverse_network([cal], "torque")
