"""Engine descriptions: the EngineSpec schema, its TOML loader and the bundled engines.

>>> from enginecal.engines import load_engine
>>> spec = load_engine()            # the dissertation's 2.4 L I4 (bundled default)
>>> round(spec.geometry.displacement_m3 * 1e3, 3)
2.429
"""

from enginecal.engines.spec import (
    DEFAULT_ENGINE_FILE,
    Chamber,
    Combustion,
    EngineSpec,
    EngineSpecError,
    Exhaust,
    ExhaustValves,
    Friction,
    Fuel,
    Geometry,
    HeatTransfer,
    Intake,
    IntakeValves,
    Valves,
    Variability,
    default_engine_text,
    engine_from_dict,
    format_validation_error,
    load_engine,
)

__all__ = [
    "DEFAULT_ENGINE_FILE",
    "Chamber",
    "Combustion",
    "EngineSpec",
    "EngineSpecError",
    "Exhaust",
    "ExhaustValves",
    "Friction",
    "Fuel",
    "Geometry",
    "HeatTransfer",
    "Intake",
    "IntakeValves",
    "Valves",
    "Variability",
    "default_engine_text",
    "engine_from_dict",
    "format_validation_error",
    "load_engine",
]
