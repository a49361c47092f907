"""Reading campaign results: the rows of a store, and finished runs as training tables.

* :func:`store_rows` — every run of a store (read-only; the store is verified first), one
  flat dict per run (:meth:`enginecal.doe.store.RunStore.rows`);
* :func:`read_runs` — the finished, settled runs of one or more stores or their exports as
  columns, for training surrogates and sensors.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from enginecal.doe.store import RunStore, verify_store
from enginecal.io import read_table

__all__ = ["STORE_SUFFIXES", "read_runs", "store_rows"]

STORE_SUFFIXES = (".sqlite", ".db", ".sqlite3")
"""File extensions read as run stores (others as exported tables)."""


def store_rows(path: str | os.PathLike[str], status: str | None = None) -> list[dict[str, Any]]:
    """The runs of a store (or those with ``status``), flattened, ordered by run id.

    The store is opened read-only after :func:`~enginecal.doe.store.verify_store` (a file that
    is not a run store is a one-line error)."""
    verify_store(path)
    with RunStore.open_read(path) as store:
        return store.rows(status)


def read_runs(sources: str | Path | Sequence[str | Path], *,
              require: Sequence[str] = ()) -> tuple[dict[str, np.ndarray], dict]:
    """Finished, converged runs of one or more campaigns as columns, plus counts.

    ``sources``: run stores (``.sqlite``/``.db``, read-only) or their exports (``.parquet``,
    ``.csv``). Failed runs, and runs that did not settle within the cycle limit
    (``converged`` false: beyond the misfire limit at closed throttle, where cycles do not
    repeat), are left out and counted. Plan inputs that clash with an output name
    (``in_spark_btdc``/``out_spark_btdc``) are merged: the applied value (output) wins.
    ``require``: columns that must be present (one-line error otherwise).
    """
    paths = [Path(sources)] if isinstance(sources, str | Path) else [Path(s) for s in sources]
    if not paths:
        raise ValueError("store: none given: at least one campaign store or export is needed")
    tables = []
    for p in paths:
        if not p.is_file():
            raise ValueError(f"store: {str(p)!r}: file not found")
        if p.suffix.lower() in STORE_SUFFIXES:
            rows = store_rows(p)
            cols = {k: np.asarray([r.get(k) for r in rows], dtype=object) for k in
                    (rows[0] if rows else {})}
        else:
            cols = read_table(p, "store", allowed=("csv", "parquet"))
        tables.append(_merge_clashes(cols))
    names = [n for n in tables[0] if all(n in t for t in tables[1:])]
    merged = {n: np.concatenate([np.asarray(t[n], dtype=object) for t in tables]) for n in names}
    n_all = len(next(iter(merged.values()))) if merged else 0
    keep = np.ones(n_all, dtype=bool)
    counts = {"rows": n_all, "failed": 0, "not_settled": 0}
    if "status" in merged:
        ok = merged["status"] == "finished"
        counts["failed"] = int(np.sum(~ok))
        keep &= ok
    if "converged" in merged:
        conv = np.array([bool(v) if v is not None else False for v in merged["converged"]])
        counts["not_settled"] = int(np.sum(keep & ~conv))
        keep &= conv
    missing = [c for c in require if c not in merged]
    if missing:
        raise ValueError(f"columns: {missing[0]!r} missing in {', '.join(map(str, paths))}: "
                         f"need {', '.join(require)}")
    out = {}
    for n, v in merged.items():
        v = v[keep]
        try:
            out[n] = v.astype(float)
        except (TypeError, ValueError):
            out[n] = v
    counts["used"] = int(keep.sum())
    if "spec_hash" in merged:
        counts["spec_hashes"] = sorted({str(v) for v in merged["spec_hash"][keep]})
    return out, counts


def _merge_clashes(cols: dict) -> dict:
    cols = dict(cols)
    for k in list(cols):
        if k.startswith("out_") and f"in_{k[4:]}" in cols:
            base = k[4:]
            cols[base] = cols.pop(k)
            cols[f"plan_{base}"] = cols.pop(f"in_{base}")
    return cols
