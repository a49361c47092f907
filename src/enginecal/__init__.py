"""enginecal: simulate, sample, learn, calibrate and control a high-DOF spark-ignition engine.

The public API, for ``import enginecal as ec``::

    spec = ec.load_engine()                          # the bundled 2.4 L I4 (or a TOML path)
    sol = ec.simulate(rpm=2000, bmep_kpa=200)        # one converged operating point
    sol.outputs["bsfc_g_per_kwh"]

    eng = ec.Engine(spec)                            # build once, run many points
    sol = ec.run_operating_point(eng, ec.OperatingPoint(rpm=2500, throttle_dia_cm=2.0))

    model = ec.MLPSurrogate(hidden=(8, 8)).fit(table, "air_flow_kg_per_h")
    maf = ec.MafSensor.load(path)                    # virtual sensors share one interface
    cov = ec.CovEstimator().fit(stability_table)     # COV of IMEP (chapter 4)

Names are imported on first use, so ``import enginecal`` stays fast (the simulator compiles
numba kernels, the surrogates load onnx only when asked). See docs/index.md.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS: dict[str, str] = {
    # errors and plumbing
    "EnginecalError": "enginecal.errors",
    "NotFittedError": "enginecal.errors",
    "Estimator": "enginecal.estimator",
    "read_table": "enginecal.io",
    "write_table": "enginecal.io",
    # engines
    "EngineSpec": "enginecal.engines.spec",
    "load_engine": "enginecal.engines.spec",
    # simulation
    "OperatingPoint": "enginecal.sim.operating_point",
    "Engine": "enginecal.sim.engine",
    "EngineSolution": "enginecal.sim.engine",
    "run_operating_point": "enginecal.sim.engine",
    "solve_mbt": "enginecal.sim.engine",
    "solve_bmep": "enginecal.sim.engine",
    "full_load_curve": "enginecal.sim.engine",
    "simulate": "enginecal.sim.api",
    "engine_for": "enginecal.sim.api",
    "ClosedCylinder": "enginecal.sim.cylinder",
    "IVCState": "enginecal.sim.cylinder",
    "run_test_cell": "enginecal.sim.variability",
    # analysis
    "analyze_cycles": "enginecal.analysis.pressure",
    "read_pressure_file": "enginecal.analysis.io",
    # design of experiments
    "load_plan": "enginecal.doe.plan",
    "run_campaign": "enginecal.doe.campaign",
    # surrogates and sensors
    "MLPSurrogate": "enginecal.surrogate.mlp",
    "MafSensor": "enginecal.sensors.maf",
    "BurnDurationSensor": "enginecal.sensors.burn",
    "CovEstimator": "enginecal.sensors.cov",
    # calibration maps (chapter 5)
    "calibrate": "enginecal.calibration",
    "export_maps": "enginecal.calibration",
    # transient engine and control-oriented model (chapter 6)
    "TransientEngine": "enginecal.sim.transient",
    "ControlOrientedModel": "enginecal.control.com",
    "load_com": "enginecal.control.com",
    "load_scenario": "enginecal.control.scenario",
}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'enginecal' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
