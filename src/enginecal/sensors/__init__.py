"""Virtual sensors: MAF (chapter 3), burn duration (§4.3), COV of IMEP (chapter 4).

Every sensor is an :class:`enginecal.estimator.Estimator` (``fit(table)``, ``predict(table or
mapping)``, ``predict_gradient``, ``in_domain``, ``save`` / ``load``). The names below are
imported on first use, so ``import enginecal.sensors`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "MafSensor": "enginecal.sensors.maf",
    "build_maf_sensor": "enginecal.sensors.maf",
    "BUNDLED_SENSOR": "enginecal.sensors.maf",
    "BurnDurationSensor": "enginecal.sensors.burn",
    "build_burn_sensor": "enginecal.sensors.burn",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'enginecal.sensors' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
