"""Files of the calibration's models: the bundled inverse networks of the default engine and
COV-estimator files.

The bundled inverse networks (``enginecal/calibration/data/{fuel,map,burn}_inverse.json``) come
from the default engine's calibration campaign (``calibration_runs.parquet``,
scripts/build_calibration_data.py); the COV estimator (``cov_model.json``) from its stability
collection. A file not bundled yet makes the commands ask for it, in one line.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Any

from enginecal.errors import bad

__all__ = ["BUNDLED_FILES", "bundled_maps_path", "bundled_model_path", "load_cov_model"]

BUNDLED_FILES: dict[str, str] = {"fuel": "fuel_inverse.json", "map": "map_inverse.json",
                                 "burn": "burn_inverse.json", "cov": "cov_model.json"}
_OPTION = {"fuel": "--fuel-model", "map": "--map-model", "burn": "--burn-model",
           "cov": "--cov-model"}


def bundled_model_path(role: str) -> Path:
    """Path of a bundled model (``fuel``, ``map``, ``burn``, ``cov``); a one-line error while
    the default engine's calibration networks are not bundled yet."""
    if role not in BUNDLED_FILES:
        raise bad("role", repr(role), "one of " + ", ".join(BUNDLED_FILES))
    p = Path(str(resources.files("enginecal.calibration").joinpath("data", BUNDLED_FILES[role])))
    if not p.is_file():
        if role == "cov":
            raise bad("--cov-model", "not given", "no bundled COV model yet (the default "
                      "engine's stability collection is not bundled): pass --cov-model (from "
                      "'enginecal stability fit'), or --synthetic to try the command")
        raise bad(_OPTION[role], "not given", "no bundled calibration model yet (the default "
                  "engine's calibration campaign has not been run): pass --fuel-model, "
                  "--map-model, --burn-model and --cov-model, or --synthetic to try the command")
    return p


def bundled_maps_path() -> Path:
    """The default engine's calibrated maps (``maps_default.parquet``: ``enginecal calibrate``
    on the bundled engine and networks, scripts/build_default_maps.py), the feed-forward
    controller's default maps."""
    p = Path(str(resources.files("enginecal.calibration").joinpath("data",
                                                                   "maps_default.parquet")))
    if not p.is_file():
        raise bad("--maps", "not given", "no bundled maps of the default engine: pass the "
                  "maps.parquet of 'enginecal calibrate'")
    return p


def load_cov_model(path: str | os.PathLike[str], field: str = "cov") -> Any:
    """A COV law from a JSON file: a saved :class:`enginecal.sensors.cov.CovEstimator`, or any
    JSON object with ``equations`` (``{cmv: {"intercept", "coefficients"}}``)."""
    from enginecal.calibration.problem import ExpLinearCov
    from enginecal.io import read_json

    d = read_json(path, field)
    if "equations" in d and isinstance(d["equations"], dict) and "state" not in d:
        return ExpLinearCov(d["equations"])
    from enginecal.sensors.cov import CovEstimator

    return CovEstimator.load(path, field)
