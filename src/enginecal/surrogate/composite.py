"""Helpers for estimators built from MLP surrogates (the virtual sensors).

A sensor such as :class:`enginecal.sensors.maf.MafSensor` is an
:class:`enginecal.estimator.Estimator` whose learned state holds one or more
:class:`~enginecal.surrogate.mlp.MLPSurrogate` networks and a report. This module keeps what
they share: the JSON form of the structure-search criterion (a constructor parameter), the
check of saved parameters, the rebuild of a nested network with its expected inputs, and the
chain rule of the ``ln(rpm)`` feature.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from enginecal.errors import bad
from enginecal.io import json_safe
from enginecal.surrogate.mlp import MLPSurrogate
from enginecal.surrogate.search import ErrorCriterion

__all__ = ["criterion_from_json", "criterion_to_json", "nested_network", "params_from_json",
           "params_to_json"]


def criterion_to_json(crit: ErrorCriterion | None) -> dict | None:
    """The criterion as ``{"tolerance", "fraction", "overfit_ratio"}`` (None stays None)."""
    if crit is None:
        return None
    return {"tolerance": crit.tolerance, "fraction": crit.fraction,
            "overfit_ratio": crit.overfit_ratio}


def criterion_from_json(d: Any, source: str) -> ErrorCriterion | None:
    """Inverse of :func:`criterion_to_json` (an :class:`ErrorCriterion` passes through)."""
    if d is None or isinstance(d, ErrorCriterion):
        return d
    if not isinstance(d, Mapping):
        raise bad(f"{source}: params.criterion", type(d).__name__,
                  "an object with tolerance, fraction, overfit_ratio")
    unknown = sorted(set(d) - {"tolerance", "fraction", "overfit_ratio"})
    if unknown:
        raise bad(f"{source}: params.criterion.{unknown[0]}", "unknown key",
                  "allowed: tolerance, fraction, overfit_ratio")
    return ErrorCriterion(**{k: float(v) for k, v in d.items()})


def params_to_json(est) -> dict:
    """``est.get_params()`` as plain JSON data (the criterion as an object)."""
    p = est.get_params()
    if "criterion" in p:
        p["criterion"] = criterion_to_json(p["criterion"])
    return json_safe(p)


def params_from_json(cls, params: Mapping[str, Any], source: str,
                     tuples: Sequence[str] = ()) -> dict:
    """Saved parameters checked against ``cls``'s constructor (an unknown key is a one-line
    error); lists named in ``tuples`` become tuples, the criterion an ErrorCriterion."""
    valid = cls._param_names()
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise bad(f"{source}: params.{unknown[0]}", "unknown parameter",
                  f"allowed: {', '.join(valid)}")
    out = dict(params)
    for k in tuples:
        if out.get(k) is not None:
            out[k] = tuple(float(v) for v in out[k])
    if "criterion" in out:
        out["criterion"] = criterion_from_json(out["criterion"], source)
    return out


def nested_network(d: Any, source: str, inputs: Sequence[str]) -> MLPSurrogate:
    """A saved network inside a sensor file, which must take exactly ``inputs``."""
    if not isinstance(d, Mapping):
        raise bad(source, type(d).__name__, "a saved network (JSON object) is needed")
    m = MLPSurrogate.from_dict(dict(d), source)
    if list(m.feature_names_in_) != list(inputs):
        raise bad(f"{source}: inputs", ",".join(m.feature_names_in_),
                  f"this network takes {','.join(inputs)}")
    return m


def ln_rpm(rpm: np.ndarray) -> np.ndarray:
    """ln(rpm) without warnings (NaN for rpm ≤ 0 or NaN: the domain test rejects those)."""
    r = np.asarray(rpm, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r > 0.0, np.log(np.where(r > 0.0, r, 1.0)), np.nan)
