"""The one shape of everything in enginecal that learns (scikit-learn's estimator contract).

Every learned model — the MLP surrogate, the MAF and burn-duration sensors, the COV-of-IMEP
estimator, and the calibration and control models built on them — derives from
:class:`Estimator` and so offers the same methods:

==========================  =================================================================
``fit(table, y=None)``      learn from a table (dict of columns, pyarrow, pandas); returns self
``predict(X)``              a table or a mapping of one point → ``numpy`` array, shape (N,)
``predict_gradient(X)``     d(output)/d(input) for the numeric inputs, shape (N, n_inputs)
``in_domain(X)``            bool array: inside the data the model was fitted on
``save(path)`` / ``load``   one JSON file with the ``format`` / ``version`` header (io.py)
``get_params`` / ``set_params``  the constructor's parameters, read from its signature
==========================  =================================================================

Learned attributes end in ``_`` and exist only after ``fit``; using an unfitted estimator
raises :class:`~enginecal.errors.NotFittedError`. ``input_names_`` lists the inputs in the
column order of ``predict_gradient`` (a categorical input such as ``cmv`` has a zero column:
a position switch has no derivative). See docs/estimators.md.

A subclass implements ``fit``, ``_predict(cols)``, optionally ``_predict_gradient(cols)``
and ``_in_domain(cols)``, and the pair ``_to_state()`` / ``_from_state(state)`` that turns
the learned attributes into plain JSON data and back.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from enginecal.errors import NotFittedError, bad
from enginecal.io import columns_of, json_safe, read_json, write_json

__all__ = ["Estimator", "as_columns"]


def as_columns(X: Any, names: list[str] | tuple[str, ...] | None = None,
               field: str = "X") -> dict[str, np.ndarray]:
    """Inputs as ``{name: 1-D array}`` of one common length.

    ``X`` is a table (dict of columns, pyarrow Table, pandas DataFrame), a mapping of one
    point (scalars), or — when ``names`` is given — an (N, len(names)) array. Scalars in a
    mapping are broadcast to the length of the longest column.
    """
    if (isinstance(X, np.ndarray) and X.dtype != object) or isinstance(X, list | tuple):
        if names is None:
            raise bad(field, "an array", "a table or mapping with named columns is needed")
        a = np.atleast_2d(np.asarray(X, dtype=float))
        if a.ndim != 2 or a.shape[1] != len(names):
            raise bad(field, f"array of shape {np.shape(X)}",
                      f"(N, {len(names)}) with columns {', '.join(names)}")
        return {n: a[:, i] for i, n in enumerate(names)}
    cols = columns_of(X, field)
    lengths = {k: np.atleast_1d(v).shape[0] for k, v in cols.items()}
    n = max(lengths.values(), default=0)
    out = {}
    for k, v in cols.items():
        a = np.atleast_1d(v)
        if a.ndim != 1:
            raise bad(k, f"shape {a.shape}", "one value or a 1-D column per input")
        if a.shape[0] == 1 and n > 1:
            a = np.broadcast_to(a, (n,))
        elif a.shape[0] != n:
            raise bad(k, f"{a.shape[0]} values", f"every column needs {n} (or 1)")
        out[k] = a
    return out


class Estimator:
    """Base class of the learned models (see the module docstring for the contract).

    Class attributes a subclass sets: ``_format`` (the saved file's ``format``, e.g.
    ``"enginecal.sensor.burn"``), ``_version`` (its version) and ``_fitted_attr`` (a learned
    attribute whose presence means "fitted").

    Methods (units are those of the subclass's columns, e.g. ``map_kpa`` [kPa]):
    ``fit(table)`` returns ``self``; ``predict(X)`` an array of shape (N,) in the output's
    unit; ``predict_gradient(X)`` shape (N, len(``input_names_``)), output unit per input
    unit; ``in_domain(X)`` a bool array; ``save(path)`` the written ``Path``;
    ``load(path)`` the estimator. Unfitted use raises :class:`~enginecal.errors.NotFittedError`.

    Checked in tests/test_estimators.py, the conformance test every subclass passes (fit
    returns self, predict on tables / mappings / pyarrow / pandas agree, gradients match
    central differences, save/load round trips exactly, non-finite numbers are never saved);
    the contract is described in docs/estimators.md.

    Examples
    --------
    >>> import enginecal as ec
    >>> model = ec.MLPSurrogate(hidden=(8, 8))
    >>> model.is_fitted(), model.get_params()["hidden"]
    (False, (8, 8))
    >>> try:
    ...     model.predict({"rpm": 2000.0})
    ... except ec.NotFittedError as err:
    ...     print(err)
    MLPSurrogate: not fitted: call fit (or load a saved one) before predict
    """

    _format: ClassVar[str] = "enginecal.estimator"
    _version: ClassVar[int] = 1
    _fitted_attr: ClassVar[str] = "input_names_"

    # ---------------------------------------------------------------- parameters
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p.name for p in sig.parameters.values()
                if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Constructor parameters by name (read from the ``__init__`` signature)."""
        return {k: getattr(self, k) for k in self._param_names()}

    def set_params(self, **params: Any) -> Estimator:
        """Set constructor parameters; an unknown name is a one-line error."""
        valid = self._param_names()
        for k, v in params.items():
            if k not in valid:
                raise bad(k, "unknown parameter", f"allowed: {', '.join(valid)}")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        sig = inspect.signature(type(self).__init__)
        parts = []
        for k, v in self.get_params().items():
            default = sig.parameters[k].default
            try:
                same = default is not inspect.Parameter.empty and bool(default == v)
            except (TypeError, ValueError):
                same = False
            if not same:
                parts.append(f"{k}={v!r}" if not hasattr(v, "_format") else
                             f"{k}={type(v).__name__}(...)")
        return f"{type(self).__name__}({', '.join(parts)})"

    # ---------------------------------------------------------------- fitted state
    def is_fitted(self) -> bool:
        """True once :meth:`fit` (or :meth:`load`) has run."""
        return hasattr(self, self._fitted_attr)

    def _check_fitted(self, what: str = "predict") -> None:
        if not self.is_fitted():
            raise NotFittedError(type(self).__name__, what)

    # ---------------------------------------------------------------- the contract
    def fit(self, table: Any, y: Any = None) -> Estimator:  # pragma: no cover - abstract
        """Learn from ``table``; returns ``self``."""
        raise NotImplementedError

    def _columns(self, X: Any) -> dict[str, np.ndarray]:
        return as_columns(X, list(getattr(self, "input_names_", [])) or None)

    def predict(self, X: Any) -> np.ndarray:
        """The model's output for a table or one point (mapping of scalars), shape (N,)."""
        self._check_fitted("predict")
        return np.asarray(self._predict(self._columns(X)), dtype=float).reshape(-1)

    def predict_gradient(self, X: Any) -> np.ndarray:
        """d(output)/d(input), shape (N, len(input_names_)), physical units per input unit;
        zero columns for categorical inputs."""
        self._check_fitted("predict_gradient")
        cols = self._columns(X)
        g = np.asarray(self._predict_gradient(cols), dtype=float)
        n = len(next(iter(cols.values()))) if cols else 0
        return g.reshape(n, len(self.input_names_))

    def in_domain(self, X: Any) -> np.ndarray:
        """Bool per row: the inputs lie inside the domain of the fitting data."""
        self._check_fitted("in_domain")
        return np.asarray(self._in_domain(self._columns(X)), dtype=bool).reshape(-1)

    def _predict(self, cols: dict[str, np.ndarray]) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _predict_gradient(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        """Default: central finite differences of ``_predict`` in each numeric input (a
        subclass with an analytic gradient overrides this)."""
        n = len(next(iter(cols.values())))
        out = np.zeros((n, len(self.input_names_)))
        for j, name in enumerate(self.input_names_):
            x = np.asarray(cols[name])
            if x.dtype.kind not in "fiu":
                continue
            x = x.astype(float)
            h = 1e-6 * np.maximum(np.abs(x), 1.0)
            up, dn = dict(cols), dict(cols)
            up[name], dn[name] = x + h, x - h
            out[:, j] = (np.asarray(self._predict(up)) - np.asarray(self._predict(dn))) / (2 * h)
        return out

    def _in_domain(self, cols: dict[str, np.ndarray]) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    # ---------------------------------------------------------------- files
    def _to_state(self) -> dict[str, Any]:  # pragma: no cover - abstract
        """Learned state (and anything else needed to rebuild) as plain JSON data."""
        raise NotImplementedError

    @classmethod
    def _from_state(cls, state: dict[str, Any], params: dict[str, Any],
                    source: str) -> Estimator:  # pragma: no cover - abstract
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """The estimator as plain data: header, ``params`` and ``state``."""
        self._check_fitted("save")
        return {"format": self._format, "version": self._version,
                "class": type(self).__name__,
                "params": json_safe(self.get_params()), "state": self._to_state()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "model") -> Estimator:
        """Rebuild from :meth:`to_dict` data (header checked; one-line errors)."""
        if not isinstance(d, Mapping) or d.get("format") != cls._format:
            got = d.get("format") if isinstance(d, Mapping) else type(d).__name__
            raise bad(source, f"format {got!r}", f"not an enginecal {cls._format} file")
        if d.get("version") != cls._version:
            raise bad(source, f"version {d.get('version')!r}",
                      f"this enginecal reads version {cls._version}")
        try:
            return cls._from_state(dict(d["state"]), dict(d.get("params") or {}), source)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            if isinstance(exc, ValueError) and hasattr(exc, "field"):
                raise
            msg = str(exc).splitlines()[0] if str(exc) else ""
            raise bad(source, "malformed file", f"{type(exc).__name__}: {msg}") from None

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the fitted estimator to one JSON file, atomically (``format`` / ``version``
        header; non-finite numbers are refused, so a broken model is never saved)."""
        d = self.to_dict()
        return write_json(path, {k: v for k, v in d.items() if k not in ("format", "version")},
                          format=self._format, version=self._version, field="out")

    @classmethod
    def load(cls, path: str | os.PathLike[str], field: str = "model") -> Estimator:
        """Read a file written by :meth:`save`."""
        d = read_json(path, field, format=cls._format, version=cls._version)
        return cls.from_dict(d, f"{field} {str(path)!r}")

