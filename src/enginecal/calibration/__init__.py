"""Optimal set-point maps (dissertation chapter 5): the per-cell problem on inverse networks,
the two-step global optimiser, the CMV choice with combustion stability, whole-map smoothing
under actuator rate limits, and the exports to DCM 2.0, ASAM CDFX 2.0 and CSV.

* :class:`CalibrationModels`, :class:`Bounds` — the problem of Fig. 5-5 (eqs. 5-1, 5-3).
* :func:`optimise_cell`, :func:`grid_search_cell` — §5.5.
* :func:`calibrate` → :class:`CalibrationResult` (``maps.parquet``) — §5.4–5.6.
* :class:`RateLimits`, :func:`smooth_maps` — rate limits of (5-3)/(5-5).
* :func:`export_maps`, :func:`read_dcm`, :func:`read_cdfx` — ECU exchange formats.
* :func:`verify_maps`, :func:`engine_search` (``enginecal.calibration.verify``) — the maps
  checked on the high-fidelity engine.
* :mod:`enginecal.calibration.synthetic` — stand-ins for tests and benchmarks only.

Example (any fitted networks with ``predict`` / ``predict_gradient`` / ``in_domain`` over
rpm, bmep_kpa, icl_atdc, ecl_btdc, spark_btdc, cmv, and a COV estimator)::

    from enginecal.calibration import Bounds, CalibrationModels, calibrate, export_maps
    from enginecal.engines.spec import load_engine

    spec = load_engine()
    models = CalibrationModels.from_spec(spec, fuel=fuel_net, map=map_net, burn=burn_net,
                                         cov=cov_estimator)
    res = calibrate(models, range(1000, 6001, 250), range(50, 901, 50),
                    bounds=Bounds.from_spec(spec), objective="both", w_ratio="auto",
                    full_load=(wot_rpm, wot_bmep_kpa))
    res.write("work/cal")                     # maps.parquet, calibration.json, figures
    export_maps("work/cal/maps.parquet", "dcm", "work/cal/maps.dcm")
"""

from enginecal.calibration.export import export_maps, load_labels, read_cdfx, read_dcm
from enginecal.calibration.maps import (
    MAP_COLUMNS,
    OBJECTIVES,
    CalibrationResult,
    calibrate,
    parse_axis,
    read_maps,
)
from enginecal.calibration.optimize import CellResult, grid_search_cell, optimise_cell
from enginecal.calibration.problem import (
    Bounds,
    CalibrationModels,
    ExpLinearCov,
    ModelAdapter,
    as_cov_model,
    bsfc_g_per_kwh,
)
from enginecal.calibration.smooth import RateLimits, enforce_limits, max_violation, smooth_maps

__all__ = [
    "MAP_COLUMNS",
    "OBJECTIVES",
    "Bounds",
    "CalibrationModels",
    "CalibrationResult",
    "CellResult",
    "ExpLinearCov",
    "ModelAdapter",
    "RateLimits",
    "as_cov_model",
    "bsfc_g_per_kwh",
    "calibrate",
    "enforce_limits",
    "export_maps",
    "grid_search_cell",
    "load_labels",
    "max_violation",
    "optimise_cell",
    "parse_axis",
    "read_cdfx",
    "read_dcm",
    "read_maps",
    "smooth_maps",
]
