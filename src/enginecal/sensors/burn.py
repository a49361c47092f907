"""Virtual sensor of the 10–90 % burn duration (dissertation §4.3, Fig. 4-2).

A network ``Δθ_10-90(rpm, ICL, ECL, MAP, spark, CMV)`` [deg CA] found by the structure search
of Fig. 3-6 on reference-ambient campaigns: the spark sweep of plan ``burn`` together with
the MBT-spark runs of the MAF campaigns (plan ``maf_reference``), which carry the same six
inputs and the burn duration; the speed enters as ln(rpm). Runs without a 90 % burn point
before EVO (misfires at late spark and low load) and motored runs are left out and counted.
It feeds the COV_IMEP estimator of chapter 4
(:class:`enginecal.sensors.stability.CovEstimator`) when only speed, cams, MAP and spark are
known: ``burn_sensor.predict(inputs)`` takes a dict of columns (``rpm``, ``icl_atdc``,
``ecl_btdc``, ``map_kpa``, ``spark_btdc``, ``cmv``) and returns the burn duration per row.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from enginecal.surrogate import (
    ErrorCriterion,
    MLPSurrogate,
    error_metrics,
    model_from_dict,
    split_indices,
    structure_search,
)
from enginecal.surrogate.store import model_to_dict, read_json_file, write_json_file

__all__ = ["BURN_INPUTS", "BurnDurationSensor", "build_burn_sensor"]

BURN_INPUTS = ("rpm", "icl_atdc", "ecl_btdc", "map_kpa", "spark_btdc", "cmv")
FEATURES = ("ln_rpm", "icl_atdc", "ecl_btdc", "map_kpa", "spark_btdc", "cmv")
OUTPUT = "burn_10_90_deg"


def _features(inputs) -> dict:
    """Network features: the speed as ln(rpm) (stretches the low speeds, as the MAF sensor)."""
    f = {k: np.atleast_1d(np.asarray(inputs[k])) for k in BURN_INPUTS}
    f["ln_rpm"] = np.log(f.pop("rpm").astype(float))
    return f
_FORMAT = "enginecal.sensor.burn"


@dataclass
class BurnDurationSensor:
    """The burn-duration network and the report of how it was found."""

    model: MLPSurrogate
    report: dict = field(default_factory=dict)

    def predict(self, inputs) -> np.ndarray:
        """10–90 % burn duration [deg CA] for a table of the six inputs (rpm [rev/min], cams
        [deg], MAP [kPa], spark [deg BTDC], cmv)."""
        return self.model.predict(_features(inputs))

    def in_domain(self, inputs) -> np.ndarray:
        return self.model.in_domain(_features(inputs))

    def to_dict(self) -> dict:
        return {"format": _FORMAT, "version": 1, "model": model_to_dict(self.model),
                "report": self.report}

    def save(self, path: str | Path) -> Path:
        """Write the sensor as one JSON file (atomically)."""
        return write_json_file(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> BurnDurationSensor:
        d = read_json_file(path, "sensor", _FORMAT, "burn-duration sensor")
        return cls(model=model_from_dict(d["model"], "burn sensor"),
                   report=dict(d.get("report", {})))


def build_burn_sensor(runs: dict, *, seed: int = 0, holdout_fraction: float = 0.1,
                      criterion: ErrorCriterion | None = None, start: int = 4,
                      max_hidden: int = 30, n_restarts: int = 5, max_epochs: int = 300,
                      gamma: float = 1.0,
                      progress: Callable[[dict], None] | None = None) -> BurnDurationSensor:
    """Structure search on campaign runs; ``holdout_fraction`` (stratified by CMV) is kept
    out of the search and reported as the validation in ``report['holdout']``."""
    need = [*BURN_INPUTS, OUTPUT]
    missing = [c for c in need if c not in runs]
    if missing:
        raise ValueError(f"columns: {missing[0]!r} missing: the burn sensor needs "
                         f"{', '.join(need)}")
    burned = np.isfinite(np.asarray(runs[OUTPUT], dtype=float))
    n_misfired = int(np.sum(~burned))  # no 90 % burn point before EVO: left out, counted
    if "imep_net_kpa" in runs:  # motored points (closed throttle), as for the MAF sensor
        burned &= np.asarray(runs["imep_net_kpa"], dtype=float) > 0.0
    runs = {k: np.asarray(v)[burned] for k, v in runs.items()}
    n = len(runs["rpm"])
    groups = (np.asarray(runs["cmv"]) == "blocked").astype(int)
    fit_i, hold_i = split_indices(n, holdout_fraction, seed + 303, groups)
    fit = {k: np.asarray(v)[fit_i] for k, v in runs.items()}
    hold = {k: np.asarray(v)[hold_i] for k, v in runs.items()}
    fit_t = _features(fit) | {OUTPUT: np.asarray(fit[OUTPUT], dtype=float)}
    crit = criterion or ErrorCriterion()
    res = structure_search(fit_t, OUTPUT, inputs=list(FEATURES), start=start,
                           max_hidden=max_hidden, n_restarts=n_restarts, max_epochs=max_epochs,
                           gamma=gamma, criterion=crit, seed=seed, stratify="cmv",
                           progress=progress)
    rep = res.report(fit_t, OUTPUT)
    rep["holdout"] = error_metrics(np.asarray(hold[OUTPUT], dtype=float),
                                   res.model.predict(_features(hold)), crit.tolerance)
    rep["holdout_index"] = hold_i.tolist()
    rep["criterion"] = crit.describe()
    rep["runs_without_90pct_burn_left_out"] = n_misfired
    return BurnDurationSensor(model=res.model, report=rep)
