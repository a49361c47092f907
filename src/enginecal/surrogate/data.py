"""Tables in, checked matrices out: the one validation layer in front of every surrogate.

Inputs arrive as an (N, i) array or as a table (dict of columns, pyarrow Table, pandas
DataFrame, or a CSV/Parquet file read by :func:`read_table`). Text columns are categorical
inputs coded 0, 1, …; the CMV keeps the docs/design.md §4 order (``unblocked`` = 0,
``blocked`` = 1) so that every model codes it the same way. Every problem is a ValueError
with one line ``<field>: <value>: <what is allowed>``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from enginecal.errors import one_line, show_value
from enginecal.io import columns_of, read_table

__all__ = ["KNOWN_CATEGORIES", "as_matrix", "check_training_data", "columns_of", "read_table",
           "structure_string"]
# ``read_table`` and ``columns_of`` are enginecal.io's, re-exported for older callers.

KNOWN_CATEGORIES: dict[str, tuple[str, ...]] = {"cmv": ("unblocked", "blocked")}
"""Fixed level order of known categorical inputs (code = index)."""


def structure_string(n_in: int, h1: int, h2: int, n_out: int = 1) -> str:
    """The dissertation's notation ``i-h1-h2-o`` (§3.5.2)."""
    return f"{n_in}-{h1}-{h2}-{n_out}"


def _is_table(X) -> bool:
    return isinstance(X, Mapping) or hasattr(X, "column_names") or (
        hasattr(X, "columns") and hasattr(X, "to_numpy"))


def _encode(name: str, col: np.ndarray, levels: Sequence[str] | None, allow_new: bool):
    """Column → float codes; returns (codes, levels) (levels None for a numeric column)."""
    if col.dtype.kind != "O":
        if levels is not None:
            codes = col.astype(float)
            bad = ~np.isin(codes, np.arange(len(levels)))
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"{name}: row {i} = {col[i]!r}: allowed {list(levels)} "
                                 f"or codes 0..{len(levels) - 1}")
            return codes, levels
        return col.astype(float), None
    text = [str(v) for v in col]
    if levels is None:
        if not allow_new:
            raise ValueError(f"{one_line(name, 80)}: {show_value(text[0])}: a numeric input is "
                             "expected")
        known = KNOWN_CATEGORIES.get(name)
        seen = sorted(set(text))
        levels = list(known) if known and set(seen) <= set(known) else seen
    index = {lv: k for k, lv in enumerate(levels)}
    codes = np.empty(len(text))
    for i, t in enumerate(text):
        if t not in index:
            raise ValueError(f"{one_line(name, 80)}: row {i} = {show_value(t)}: allowed "
                             f"{list(levels)}")
        codes[i] = index[t]
    return codes, list(levels)


def check_training_data(X, y=None, *, inputs: Sequence[str] | None = None,
                        output: str | None = None, n_params: int | None = None):
    """Validate training data → (X (N, i) float, y (N,), input names, categories, output name).

    Errors (one line each): a missing column, NaN or infinite values (column and row), a
    constant output or input, a second output column, fewer rows than ``n_params``.
    """
    cats: dict[str, list[str]] = {}
    if _is_table(X):
        cols = columns_of(X)
        if isinstance(y, str):
            output, y = y, None
        if not inputs:
            raise ValueError("inputs: none given: name the input columns of the table")
        need = [*inputs] + ([output] if y is None else [])
        if y is None and not output:
            raise ValueError("output: none given: name the output column")
        missing = [c for c in need if c not in cols]
        if missing:
            raise ValueError(f"columns: {show_value(missing[0])} missing: the table has "
                             f"{one_line(', '.join(sorted(cols)), 300)}")
        names = list(inputs)
        mats = []
        for n in names:
            codes, lv = _encode(n, cols[n], None, allow_new=True)
            if lv is not None:
                cats[n] = lv
            mats.append(codes)
        Xm = np.column_stack(mats) if mats else np.empty((0, 0))
        if y is None:
            yv = cols[output]
            if yv.dtype.kind == "O":
                raise ValueError(f"{output}: {yv[0]!r}: the output must be numeric")
            yv = yv.astype(float)
        else:
            yv = np.asarray(y, dtype=float)
        out_name = output or "y"
    else:
        Xm = np.asarray(X, dtype=float)
        if Xm.ndim != 2:
            raise ValueError(f"X: shape {Xm.shape}: a 2-D array (rows, inputs) is needed")
        names = list(inputs) if inputs else [f"x{k}" for k in range(Xm.shape[1])]
        if len(names) != Xm.shape[1]:
            raise ValueError(f"inputs: {len(names)} names: X has {Xm.shape[1]} columns")
        if y is None:
            raise ValueError("y: none given: the output values are needed")
        yv = np.asarray(y, dtype=float)
        out_name = output or "y"
    if yv.ndim == 2 and yv.shape[1] == 1:
        yv = yv[:, 0]
    if yv.ndim != 1:
        raise ValueError(f"{out_name}: shape {yv.shape}: one output column is supported "
                         "(train one network per output, as the dissertation does)")
    if len(yv) != len(Xm):
        raise ValueError(f"{out_name}: {len(yv)} rows: the inputs have {len(Xm)}")
    for j, n in enumerate(names):
        bad = ~np.isfinite(Xm[:, j])
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{n}: row {i} = {float(Xm[i, j])!r}: inputs must be finite "
                             "(drop or fill the row)")
    bad = ~np.isfinite(yv)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{out_name}: row {i} = {float(yv[i])!r}: outputs must be finite "
                         "(drop or fill the row)")
    if len(yv) < 2 or np.ptp(yv) == 0.0:
        raise ValueError(f"{out_name}: constant {float(yv[0]) if len(yv) else 'empty'!r}: "
                         "the output must vary to be learned")
    for j, n in enumerate(names):
        if np.ptp(Xm[:, j]) == 0.0:
            raise ValueError(f"{n}: constant {float(Xm[0, j])!r}: an input must vary (drop it)")
    if n_params is not None and len(yv) < n_params:
        raise ValueError(f"data: {len(yv)} rows: the network has {n_params} parameters; at "
                         f"least {n_params} rows are needed (or a smaller structure)")
    return Xm, yv, names, cats, out_name


def as_matrix(X, names: Sequence[str], categories: Mapping[str, Sequence[str]],
              n_in: int, *, strict: bool = True) -> np.ndarray:
    """Query inputs (array, table or one-point mapping) → (N, i) float matrix in the model's
    column order (categorical inputs as their codes; scalars in a mapping are broadcast).

    ``strict`` (for predictions): a non-finite value or an unknown category is a one-line
    error. ``strict=False`` (for domain tests): such entries become NaN, so that the row
    is reported outside the domain instead.
    """
    if _is_table(X):
        from enginecal.estimator import as_columns

        cols = as_columns(X, field="X")
        missing = [n for n in names if n not in cols]
        if missing:
            raise ValueError(f"columns: {show_value(missing[0])} missing: the model needs "
                             f"{one_line(', '.join(names), 300)}")
        mats = []
        for n in names:
            col = np.asarray(cols[n])
            if col.ndim == 0:
                col = col.reshape(1)
            if strict:
                codes, _ = _encode(n, col, categories.get(n), allow_new=False)
            else:
                codes = _encode_lenient(col, categories.get(n))
            mats.append(codes)
        Xm = np.column_stack(mats)
    else:
        try:
            Xm = np.asarray(X, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"X: {type(X).__name__}: a numeric (N, {n_in}) array or a table "
                             f"with columns {', '.join(names)}") from None
        if Xm.ndim == 1:
            Xm = Xm.reshape(1, -1)
    if Xm.ndim != 2 or Xm.shape[1] != n_in:
        raise ValueError(f"X: shape {Xm.shape}: the model takes {n_in} inputs "
                         f"({', '.join(names)})")
    if strict:
        bad = ~np.isfinite(Xm)
        if bad.any():
            i, j = (int(v) for v in np.argwhere(bad)[0])
            raise ValueError(f"{names[j]}: row {i} = {Xm[i, j]!r}: inputs must be finite")
    return Xm


def _encode_lenient(col: np.ndarray, levels: Sequence[str] | None) -> np.ndarray:
    """Codes of a query column, NaN where a value is not a number / not a known level."""
    if levels is None:
        if col.dtype.kind == "O":
            out = np.full(len(col), np.nan)
            for i, v in enumerate(col):
                try:
                    out[i] = float(v)
                except (TypeError, ValueError):
                    pass
            return out
        return col.astype(float)
    if col.dtype.kind != "O":
        codes = col.astype(float)
        return np.where(np.isin(codes, np.arange(len(levels))), codes, np.nan)
    index = {lv: float(k) for k, lv in enumerate(levels)}
    return np.array([index.get(str(v), np.nan) for v in col])
