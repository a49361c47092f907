"""Crash-safe result store for simulation campaigns: one SQLite file, one row per finished run.

Design
------
* One file, stdlib :mod:`sqlite3`, ``journal_mode=WAL``, ``synchronous=FULL``. Each
  :meth:`RunStore.record` call is its own transaction (``BEGIN IMMEDIATE`` … ``COMMIT``), so a
  SIGKILL of the campaign loses at most the runs that were still in flight. WAL alone already
  makes a committed row survive a *process* crash with ``synchronous=NORMAL``; ``FULL`` also
  fsyncs the WAL at every commit, so a committed row survives an OS crash or power cut too. A
  simulation run takes seconds, one fsync per run costs milliseconds: FULL is the cheap, safe
  choice.
* Nothing is pickled. Inputs and outputs are stored as JSON text (numpy scalars and arrays are
  converted with ``.item()`` / ``.tolist()``; NaN and ±inf are kept, as Python's json writes
  them).
* Rows are never overwritten: inserting an existing ``run_id`` is rejected (``record`` returns
  False) and the first row is kept, so resuming a campaign (``pending`` → run → ``record``)
  cannot duplicate or lose rows.
* Concurrency: the design is **one writer process** (the campaign's main process, which gathers
  results from its workers and records them) with one connection, used from one thread. Other
  processes may read at the same time — e.g. ``RunStore.open_read(path).status()`` while the
  campaign runs — WAL lets readers see the last committed state without blocking the writer.
  Do not share a connection across ``fork``; open the store in the process that uses it.

The ``meta`` table records which engine spec, plan and code version the store was made for;
opening it again for a different spec or plan is refused unless ``allow_mismatch=True``.
"""

from __future__ import annotations

import csv
import json
import operator
import os
import sqlite3
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from enginecal.errors import bad, one_line
from enginecal.io import atomic_path, check_output_path

__all__ = ["STATUSES", "RunStore", "export_store", "read_status", "set_plan_size",
           "verify_store"]

STATUSES = ("finished", "failed")
SCHEMA_VERSION = "1"
_BUSY_TIMEOUT_MS = 10_000
# Columns every flattened row starts with; input/output names equal to one of these are prefixed.
_BASE_COLUMNS = (
    "run_id",
    "status",
    "reason",
    "wall_time_s",
    "seed",
    "spec_hash",
    "code_version",
    "finished_at",
)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    run_id       INTEGER PRIMARY KEY,
    status       TEXT NOT NULL CHECK (status IN ('finished', 'failed')),
    inputs_json  TEXT NOT NULL,
    outputs_json TEXT,
    reason       TEXT,
    wall_time_s  REAL,
    seed         INTEGER,
    spec_hash    TEXT NOT NULL,
    code_version TEXT NOT NULL,
    finished_at  TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_status ON runs (status);
"""

_INSERT = (
    "INSERT INTO runs (run_id, status, inputs_json, outputs_json, reason, wall_time_s, seed,"
    " spec_hash, code_version, finished_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
    " ON CONFLICT (run_id) DO NOTHING"
)


def _json_default(obj: Any) -> Any:
    """numpy arrays/scalars (and anything else with tolist/item) → plain Python for JSON."""
    for attr in ("tolist", "item"):
        fn = getattr(obj, attr, None)
        if callable(fn):
            return fn()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _dumps(obj: Mapping[str, Any]) -> str:
    return json.dumps(dict(obj), default=_json_default, allow_nan=True, separators=(",", ":"))


def _short(h: str) -> str:
    return str(h)[:12]


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _shown(p: Path) -> str:
    return one_line(repr(str(p)), 200)


_SQLITE_MAGIC = b"SQLite format 3\x00"
_RUN_COLUMNS = {"run_id", "status", "inputs_json", "outputs_json", "reason", "wall_time_s",
                "seed", "spec_hash", "code_version", "finished_at"}


def verify_store(path: str | os.PathLike[str], *, allow_new: bool = False,
                 field: str = "store") -> dict[str, str] | None:
    """Check, read-only, that ``path`` is an enginecal run store; return its ``meta`` table.

    Nothing is written: the file header is read, then the database is opened with
    ``mode=ro`` and its tables and columns are compared with the store's schema. With
    ``allow_new`` a missing or empty file is fine (returns None: a new store may be made
    there).

    Raises
    ------
    EnginecalError
        One line: not found, a directory, not an SQLite file, a corrupt SQLite file, or an
        SQLite file that is not a run store (someone else's database is never altered).
    """
    p = Path(path)
    shown = _shown(p)
    try:
        if p.is_dir():
            raise bad(field, shown, "is a directory: a store file (.sqlite) is needed")
        if not p.exists():
            if allow_new:
                return None
            raise bad(field, shown, "no such store file")
        if p.stat().st_size == 0:
            if allow_new:
                return None
            raise bad(field, shown, "empty file: not a run store")
        with open(p, "rb") as fh:
            head = fh.read(len(_SQLITE_MAGIC))
    except OSError as exc:
        raise bad(field, shown, f"cannot be read ({one_line(exc, 200)})") from None
    if head != _SQLITE_MAGIC:
        raise bad(field, shown, "not an SQLite file: give an enginecal run store (.sqlite) "
                                "or a new file name")
    try:
        conn = sqlite3.connect(p.resolve().as_uri() + "?mode=ro", uri=True,
                               isolation_level=None, timeout=_BUSY_TIMEOUT_MS / 1000)
    except sqlite3.Error as exc:
        raise bad(field, shown, f"cannot be opened ({one_line(exc, 200)})") from None
    try:
        tables = {r[0] for r in conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {"meta", "runs"} <= tables:
            have = ", ".join(sorted(tables)[:8]) or "none"
            raise bad(field, shown, f"an SQLite file but not an enginecal run store (tables: "
                                    f"{have}); nothing was changed")
        cols = {r[1] for r in conn.execute("PRAGMA table_info(runs)")}
        meta = dict(conn.execute("SELECT key, value FROM meta"))
        if not _RUN_COLUMNS <= cols or "schema_version" not in meta:
            raise bad(field, shown, "an SQLite file but not an enginecal run store (other "
                                    "columns); nothing was changed")
        if meta["schema_version"] != SCHEMA_VERSION:
            raise bad(field, shown, f"store schema {meta['schema_version']!r}: this enginecal "
                                    f"reads schema {SCHEMA_VERSION}")
        return meta
    except sqlite3.DatabaseError as exc:
        raise bad(field, shown, f"corrupt SQLite file ({one_line(exc, 200)})") from None
    finally:
        conn.close()


class RunStore:
    """A campaign's results in one SQLite file. Open with :meth:`open` (writer) or
    :meth:`open_read` (read-only, safe while the writer runs); use as a context manager."""

    def __init__(
        self,
        conn: sqlite3.Connection,
        path: Path,
        *,
        spec_hash: str | None,
        code_version: str | None,
        read_only: bool,
    ) -> None:
        self._conn: sqlite3.Connection | None = conn
        self.path = path
        self.spec_hash = spec_hash
        self.code_version = code_version
        self.read_only = read_only

    # ------------------------------------------------------------------ opening / closing
    @classmethod
    def open(
        cls,
        path: str | os.PathLike[str],
        *,
        spec_hash: str,
        plan_hash: str,
        plan_name: str,
        code_version: str,
        allow_mismatch: bool = False,
        run_kind: str | None = None,
    ) -> RunStore:
        """Create the store at ``path`` or open an existing one for writing.

        An existing file is first checked read-only (:func:`verify_store`): a file that is not
        SQLite, or SQLite that is not an enginecal run store, is refused before anything is
        written to it. An existing store made for a different ``spec_hash`` or ``plan_hash``
        (or another ``run_kind``) is refused with a ValueError unless ``allow_mismatch`` (then
        new rows carry this call's spec_hash and code_version; ``meta`` keeps the original
        values). ``run_kind`` (the plan's kind, e.g. ``"point"``) is recorded in ``meta``.
        """
        for name, val in (
            ("spec_hash", spec_hash),
            ("plan_hash", plan_hash),
            ("plan_name", plan_name),
            ("code_version", code_version),
        ):
            if not isinstance(val, str) or not val:
                raise ValueError(f"store: {name} must be a non-empty string, got {val!r}")
        p = Path(path)
        existing = verify_store(p, allow_new=True)
        if existing is not None:
            if run_kind is not None and existing.get("run_kind", "point") != run_kind \
                    and not allow_mismatch:
                raise bad("store", _shown(p), f"holds {existing.get('run_kind', 'point')!r} "
                          f"runs, not {run_kind!r}; use another store")
            if (existing.get("spec_hash") != spec_hash or existing.get("plan_hash") != plan_hash) \
                    and not allow_mismatch:
                raise ValueError(
                    f"store: {p}: made for engine spec {_short(existing.get('spec_hash', '?'))}"
                    f" / plan {_short(existing.get('plan_hash', '?'))}, not {_short(spec_hash)}"
                    f" / {_short(plan_hash)}; pass allow_mismatch to add rows anyway"
                )
        try:
            conn = sqlite3.connect(p, isolation_level=None, timeout=_BUSY_TIMEOUT_MS / 1000)
        except sqlite3.Error as e:
            raise bad("store", _shown(p), f"cannot be opened ({e})") from None
        try:
            mode = conn.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                raise ValueError(f"store: {p}: cannot use WAL journal (got {mode!r})")
            conn.execute("PRAGMA synchronous=FULL")
            conn.execute(f"PRAGMA busy_timeout={_BUSY_TIMEOUT_MS}")
            conn.execute("BEGIN IMMEDIATE")
            for stmt in _SCHEMA.split(";"):
                if stmt.strip():
                    conn.execute(stmt)
            meta = dict(conn.execute("SELECT key, value FROM meta"))
            if not meta:
                conn.executemany(
                    "INSERT INTO meta (key, value) VALUES (?, ?)",
                    [
                        ("schema_version", SCHEMA_VERSION),
                        ("spec_hash", spec_hash),
                        ("plan_hash", plan_hash),
                        ("plan_name", plan_name),
                        ("code_version", code_version),
                        ("created_at", _now()),
                        *([("run_kind", run_kind)] if run_kind is not None else []),
                    ],
                )
            conn.execute("COMMIT")
        except sqlite3.DatabaseError as e:
            conn.close()
            raise ValueError(f"store: {p}: not a usable SQLite run store ({e})") from None
        except BaseException:
            conn.close()
            raise
        if meta and (meta.get("spec_hash") != spec_hash or meta.get("plan_hash") != plan_hash):
            if not allow_mismatch:
                conn.close()
                raise ValueError(
                    f"store: {p}: made for engine spec {_short(meta.get('spec_hash', '?'))}"
                    f" / plan {_short(meta.get('plan_hash', '?'))}, not {_short(spec_hash)}"
                    f" / {_short(plan_hash)}; pass allow_mismatch to add rows anyway"
                )
        return cls(conn, p, spec_hash=spec_hash, code_version=code_version, read_only=False)

    @classmethod
    def open_read(cls, path: str | os.PathLike[str]) -> RunStore:
        """Open an existing store read-only (e.g. for ``status()`` while the campaign writes)."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"store: {p}: no such store")
        uri = p.resolve().as_uri() + "?mode=ro"
        conn = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=_BUSY_TIMEOUT_MS / 1000)
        try:
            conn.execute(f"PRAGMA busy_timeout={_BUSY_TIMEOUT_MS}")
            conn.execute("SELECT count(*) FROM meta").fetchone()
        except sqlite3.DatabaseError as e:
            conn.close()
            raise ValueError(f"store: {p}: not a usable SQLite run store ({e})") from None
        return cls(conn, p, spec_hash=None, code_version=None, read_only=True)

    def close(self) -> None:
        """Close the connection (idempotent). Committed rows are already on disk."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._conn is None else ("read-only" if self.read_only else "open")
        return f"RunStore({str(self.path)!r}, {state})"

    @property
    def conn(self) -> sqlite3.Connection:
        if self._conn is None:
            raise ValueError(f"store: {self.path}: store is closed")
        return self._conn

    @property
    def meta(self) -> dict[str, str]:
        """The ``meta`` table: spec_hash, plan_hash, plan_name, code_version, created_at, …"""
        return dict(self.conn.execute("SELECT key, value FROM meta"))

    # ------------------------------------------------------------------ writing
    def _row(
        self,
        run_id: int,
        inputs: Mapping[str, Any],
        outputs: Mapping[str, Any] | None,
        status: str,
        reason: str | None,
        wall_time_s: float | None,
        seed: int | None,
    ) -> tuple:
        if isinstance(run_id, bool):
            raise TypeError(f"store: run_id must be an int, got {run_id!r}")
        rid = operator.index(run_id)
        if status not in STATUSES:
            raise ValueError(f"store: run {rid}: status must be one of {STATUSES}, got {status!r}")
        if not isinstance(inputs, Mapping):
            raise TypeError(f"store: run {rid}: inputs must be a dict, got {type(inputs).__name__}")
        if outputs is not None and not isinstance(outputs, Mapping):
            raise TypeError(
                f"store: run {rid}: outputs must be a dict or None, got {type(outputs).__name__}"
            )
        if status == "finished" and outputs is None:
            raise ValueError(f"store: run {rid}: a finished run needs outputs")
        wt = None if wall_time_s is None else float(wall_time_s)
        sd = None if seed is None else operator.index(seed)
        return (
            rid,
            status,
            _dumps(inputs),
            None if outputs is None else _dumps(outputs),
            None if reason is None else str(reason),
            wt,
            sd,
            self.spec_hash,
            self.code_version,
            _now(),
        )

    def _writable(self) -> sqlite3.Connection:
        if self.read_only:
            raise ValueError(f"store: {self.path}: opened read-only")
        return self.conn

    def record(
        self,
        run_id: int,
        inputs: Mapping[str, Any],
        outputs: Mapping[str, Any] | None,
        status: str,
        reason: str | None = None,
        *,
        wall_time_s: float | None,
        seed: int | None,
    ) -> bool:
        """Insert one run in its own committed transaction.

        Returns True if stored, False if ``run_id`` is already in the store (the existing row is
        kept untouched). A finished run needs ``outputs``; a failed run should give ``reason``.
        """
        row = self._row(run_id, inputs, outputs, status, reason, wall_time_s, seed)
        conn = self._writable()
        conn.execute("BEGIN IMMEDIATE")
        try:
            n = conn.execute(_INSERT, row).rowcount
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        return n == 1

    def record_many(self, records: Iterable[Mapping[str, Any]]) -> int:
        """Insert a batch in one transaction; each record is a mapping of :meth:`record`'s
        arguments (``run_id``, ``inputs``, ``outputs``, ``status``, optional ``reason``,
        ``wall_time_s``, ``seed``). All are validated first; duplicates (with the store or within
        the batch) are skipped. Returns the number of rows inserted."""
        rows = [
            self._row(
                r["run_id"],
                r["inputs"],
                r.get("outputs"),
                r["status"],
                r.get("reason"),
                r.get("wall_time_s"),
                r.get("seed"),
            )
            for r in records
        ]
        conn = self._writable()
        conn.execute("BEGIN IMMEDIATE")
        try:
            n = 0
            for row in rows:
                n += conn.execute(_INSERT, row).rowcount
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        return n

    # ------------------------------------------------------------------ reading
    def done_ids(self) -> set[int]:
        """Every run_id in the store (finished or failed)."""
        return {r[0] for r in self.conn.execute("SELECT run_id FROM runs")}

    def pending(self, run_ids: Iterable[int]) -> list[int]:
        """The plan ids not yet in the store, in the given order, without repeats."""
        done = self.done_ids()
        out: list[int] = []
        seen: set[int] = set()
        for rid in run_ids:
            i = operator.index(rid)
            if i not in done and i not in seen:
                seen.add(i)
                out.append(i)
        return out

    def forget_failed(self, run_ids: Iterable[int] | None = None) -> int:
        """Remove failed runs (all, or those of ``run_ids``) so that a resumed campaign runs
        them again (``doe run --retry-failed``: after a timeout or a fixed bug). Finished
        runs are never touched. One committed transaction; returns how many were removed."""
        conn = self._writable()
        conn.execute("BEGIN IMMEDIATE")
        try:
            if run_ids is None:
                n = conn.execute("DELETE FROM runs WHERE status = 'failed'").rowcount
            else:
                ids = [(operator.index(i),) for i in run_ids]
                n = sum(conn.execute("DELETE FROM runs WHERE status = 'failed' AND run_id = ?",
                                     i).rowcount for i in ids)
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        return n

    def status(self, plan_size: int | None = None) -> dict[str, Any]:
        """``{"finished", "failed", "failure_reasons": {reason: count}}`` plus ``"pending"``
        (plan_size minus stored rows, at least 0) when ``plan_size`` is given. A failed run
        without a reason counts under ``"unspecified"``."""
        conn = self.conn
        counts = dict.fromkeys(STATUSES, 0)
        counts.update(conn.execute("SELECT status, count(*) FROM runs GROUP BY status"))
        reasons: dict[str, int] = {}
        q = "SELECT reason, count(*) FROM runs WHERE status = 'failed' GROUP BY reason"
        for reason, n in conn.execute(q):
            key = "unspecified" if reason is None else reason
            reasons[key] = reasons.get(key, 0) + n
        out: dict[str, Any] = {"finished": counts["finished"], "failed": counts["failed"]}
        if plan_size is not None:
            out["pending"] = max(
                operator.index(plan_size) - counts["finished"] - counts["failed"], 0
            )
        out["failure_reasons"] = dict(sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0])))
        return out

    def rows(self, status: str | None = None) -> list[dict[str, Any]]:
        """All runs (or those with ``status``), ordered by run_id, flattened to one dict each.

        Columns: ``run_id, status, reason, wall_time_s, seed, spec_hash, code_version,
        finished_at``, then every input name, then every output name (first-seen order across
        rows). Names keep their plain form; only on a clash — an input or output named like a
        base column, or a name that is both an input and an output — the input column becomes
        ``in_<name>`` and the output column ``out_<name>``. Every row has every column (None
        where a run lacks it, e.g. the outputs of a failed run).
        """
        if status is not None and status not in STATUSES:
            raise ValueError(f"store: status must be one of {STATUSES} or None, got {status!r}")
        sql = (
            "SELECT run_id, status, reason, wall_time_s, seed, spec_hash, code_version,"
            " finished_at, inputs_json, outputs_json FROM runs"
        )
        args: tuple = ()
        if status is not None:
            sql += " WHERE status = ?"
            args = (status,)
        raw = self.conn.execute(sql + " ORDER BY run_id", args).fetchall()
        parsed = [(r[:8], json.loads(r[8]), {} if r[9] is None else json.loads(r[9])) for r in raw]
        in_names: dict[str, None] = {}
        out_names: dict[str, None] = {}
        for _, ins, outs in parsed:
            in_names.update(dict.fromkeys(ins))
            out_names.update(dict.fromkeys(outs))
        base = set(_BASE_COLUMNS)
        in_col = {k: f"in_{k}" if (k in base or k in out_names) else k for k in in_names}
        out_col = {k: f"out_{k}" if (k in base or k in in_names) else k for k in out_names}
        result: list[dict[str, Any]] = []
        for head, ins, outs in parsed:
            row = dict(zip(_BASE_COLUMNS, head, strict=True))
            for k, c in in_col.items():
                row[c] = ins.get(k)
            for k, c in out_col.items():
                row[c] = outs.get(k)
            result.append(row)
        return result

    def export(self, path: str | os.PathLike[str], *, status: str | None = None) -> Path:
        """Write :meth:`rows` to ``.parquet`` (pyarrow) or ``.csv`` (stdlib csv), atomically
        (:func:`enginecal.io.atomic_path`: a temporary file in the same folder, fsync'd, then
        renamed over ``path``; on any failure ``path`` is left as it was).

        CSV cells: None → empty, lists/dicts → JSON, everything else ``str()`` (floats round-trip).
        """
        dest = Path(path)
        suffix = dest.suffix.lower()
        if suffix not in (".parquet", ".csv"):
            raise ValueError(f"store: {dest}: export needs a .parquet or .csv path")
        rows = self.rows(status)
        columns = list(rows[0]) if rows else list(_BASE_COLUMNS)
        with atomic_path(dest, "out") as tmp:
            if suffix == ".csv":
                with open(tmp, "w", newline="", encoding="utf-8") as fh:
                    w = csv.writer(fh)
                    w.writerow(columns)
                    for r in rows:
                        w.writerow([_csv_cell(r[c]) for c in columns])
            else:
                import pyarrow as pa
                import pyarrow.parquet as pq

                table = (
                    pa.Table.from_pylist(rows)
                    if rows
                    else pa.table({c: pa.array([], pa.null()) for c in columns})
                )
                pq.write_table(table, tmp)
        return dest


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v, allow_nan=True)
    return str(v)


def set_plan_size(store: RunStore, plan_size: int) -> None:
    """Record the plan's number of rows in ``meta`` (so ``read_status`` can count pending)."""
    with store.conn:
        store.conn.execute(
            "INSERT OR REPLACE INTO meta (key, value) VALUES ('plan_size', ?)", (str(plan_size),)
        )


def read_status(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Status of a store on disk (read-only): finished, failed, pending, failure_reasons."""
    p = Path(path)
    meta = verify_store(p)
    with RunStore.open_read(p) as store:
        size = meta.get("plan_size")
        out = store.status(plan_size=int(size) if size is not None else None)
        out["plan_name"] = meta.get("plan_name")
        out["run_kind"] = meta.get("run_kind", "point")
        return out


def export_store(path: str | os.PathLike[str], out: str | os.PathLike[str]) -> Path:
    """Export a store on disk to ``out`` (.parquet or .csv), atomically.

    The store is checked read-only first; ``out`` must not be the store itself, a folder, or
    in a folder that cannot be written (one-line errors, nothing written)."""
    p = Path(path)
    verify_store(p)
    dest = check_output_path(out, "out", inputs=[p], suffixes=(".parquet", ".csv"))
    with RunStore.open_read(p) as store:
        return store.export(dest)
