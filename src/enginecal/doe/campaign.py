"""Run a DoE plan of any run kind on a local process pool or Dask, crash-safely.

The plan names its run kind (:mod:`enginecal.doe.runners`: ``point``, ``testcell``, and the
kinds later stages register). Each worker process sets the kind up once (the engine model:
flame tables, 1-D network) and runs the rows it is given; the main process hands every row
the warm start of the nearest finished run (in the plan's normalised input space) when the
kind uses warm starts, records each result in the store as soon as it arrives
(:mod:`enginecal.doe.store`: one committed transaction per run, so a killed campaign loses at
most the runs in flight) and shows a progress bar (done, failed, remaining, rate, ETA). Rows
already in the store are skipped, so running the same campaign again resumes it. A row that
raises, diverges or exceeds the per-run timeout is stored as ``failed`` with its reason and
the campaign goes on.

Timeouts. The local pool is this module's own: one pipe per worker process. A run that
exceeds its limit is ended by terminating its worker process (SIGKILL) — nothing inside the
run is interrupted, so no library state can be corrupted and no handler can swallow the
timeout — and a fresh worker takes the slot. The clock starts when the row is handed to a
ready worker (engine builds are not counted). With Dask the client times a run out from
submission (worker slots are never oversubscribed then) and cancels it.

Load sampling (kind ``point``): rows with ``load_fraction`` get ``bmep_kpa`` = fraction ×
full-load BMEP at their speed (the dissertation's sampling, docs/design.md §6.3). Two bases,
named by the plan's ``full_load``: ``"curve"`` (default), a full-load curve computed once per
campaign (WOT, MBT spark, default cams, 500 rpm grid, linear interpolation); ``"row"``, each
row's own full load — the row is run at wide-open throttle at its own cams, spark and CMV,
then solved for its fraction of that BMEP (capped by the plan's ``load_limits``;
:func:`enginecal.doe.runners.row_full_load_target`), so that no target is above what the
row's settings can reach (the ``calibration`` plan).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable, Sequence
from multiprocessing.connection import wait as mp_wait
from pathlib import Path

import numpy as np

import enginecal
from enginecal.doe.runners import (
    DEFAULT_KIND,
    Runner,
    RunResult,
    get_runner,
    operating_point_from_row,
)
from enginecal.engines.spec import EngineSpec
from enginecal.errors import bad

__all__ = ["RunTimeout", "full_load_bmep_function", "operating_point_from_row", "run_campaign"]

MAX_WORKERS = 256
_WORKER = None  # Dask workers: (runner name, spec json, context)


class RunTimeout(Exception):
    """A run exceeded the campaign's per-run timeout (raised nowhere inside a run: the
    campaign ends the worker process; kept for callers that catch it by name)."""


def _terminate(_signum, _frame):
    """SIGTERM ends a campaign like Ctrl-C: finished runs are already committed."""
    raise KeyboardInterrupt


def _reason(exc: BaseException) -> str:
    text = str(exc).strip()
    msg = text.splitlines()[0] if text else ""
    return f"{type(exc).__name__}: {msg}"[:500]


def _run_one(runner: Runner, ctx, row: dict, warm) -> tuple:
    """One row → (run_id, status, outputs | reason, wall_s, warm)."""
    t0 = time.perf_counter()
    try:
        res = runner.run(ctx, row, warm if runner.warm_start else None)
        if not isinstance(res, RunResult):
            res = RunResult(dict(res))
        return (row["run_id"], "finished", dict(res.outputs), time.perf_counter() - t0,
                res.warm_start)
    except Exception as exc:  # every failure is recorded with its reason
        return (row["run_id"], "failed", _reason(exc), time.perf_counter() - t0, None)


# ---------------------------------------------------------------------------------------------
# Local pool: one pipe per worker process; a timed-out worker is killed and replaced
# ---------------------------------------------------------------------------------------------


def _worker_main(conn, kind: str, module: str, spec_json: str) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process handles Ctrl-C
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        runner = get_runner(kind, module)
        ctx = runner.setup(EngineSpec.model_validate_json(spec_json))
    except Exception as exc:
        conn.send(("init_failed", _reason(exc)))
        return
    try:
        conn.send(("ready", None))
    except OSError:
        return
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        row, warm = task
        result = _run_one(runner, ctx, row, warm)
        try:
            conn.send(("result", result))
        except (OSError, ValueError):  # the campaign process is gone: nothing to report to
            return


class _Worker:
    def __init__(self, mpctx, runner: Runner, spec_json: str):
        self.conn, child = mpctx.Pipe(duplex=True)
        self.proc = mpctx.Process(target=_worker_main,
                                  args=(child, runner.name, runner.module, spec_json),
                                  daemon=True)
        self.proc.start()
        child.close()
        self.ready = False
        self.row: dict | None = None
        self.t_start = 0.0

    def give(self, row: dict, warm) -> None:
        self.conn.send((row, warm))
        self.row, self.t_start = row, time.perf_counter()

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(timeout=10)
        self.conn.close()

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self.proc.join(timeout=5)
        self.kill()


def _mp_context():
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")


def _execute(todo, store, spec, runner, workers, timeout_s, progress, keys, scale, seed) -> None:
    if not todo:
        return
    todo = _ordered(todo, keys)
    previous_term = signal.signal(signal.SIGTERM, _terminate)
    mpctx = _mp_context()
    spec_json = spec.model_dump_json()
    pool: list[_Worker] = []
    n_init_failures = 0
    try:
        pool = [_Worker(mpctx, runner, spec_json) for _ in range(min(workers, len(todo)))]
        with _progress(progress) as bar:
            task = bar.add_task("runs", total=len(todo), failed=0, rate="")
            rec = _Recorder(store, keys, scale, seed, bar, task)
            queue = list(todo)
            while (queue and pool) or any(w.row is not None for w in pool):
                for w in pool:
                    if w.ready and w.row is None and queue:
                        row = queue.pop(0)
                        w.give(row, _nearest(row, rec.done, keys, scale)
                               if runner.warm_start else None)
                now = time.perf_counter()
                deadlines = [w.t_start + timeout_s - now for w in pool
                             if w.row is not None and timeout_s]
                wait_s = max(0.0, min(deadlines)) if deadlines else 1.0
                ready = mp_wait([w.conn for w in pool] + [w.proc.sentinel for w in pool],
                                timeout=min(wait_s, 1.0))
                for i, w in enumerate(list(pool)):
                    msg = None
                    if w.conn in ready:
                        try:
                            msg = w.conn.recv()
                        except (EOFError, OSError):
                            msg = ("died", None)
                    elif w.proc.sentinel in ready and not w.conn.poll():
                        msg = ("died", None)
                    if msg is None:
                        if w.row is not None and timeout_s and \
                                time.perf_counter() - w.t_start > timeout_s:
                            row = w.row
                            w.kill()
                            rec.record(row, (row["run_id"], "failed",
                                             f"timeout after {timeout_s:g} s",
                                             time.perf_counter() - w.t_start, None))
                            pool[i] = _Worker(mpctx, runner, spec_json) if queue else None
                        continue
                    kind, payload = msg
                    if kind == "ready":
                        w.ready = True
                    elif kind == "result":
                        row, w.row = w.row, None
                        rec.record(row, payload)
                    elif kind == "init_failed":
                        n_init_failures += 1
                        w.kill()
                        raise bad("engine", "worker setup failed", payload)
                    else:  # the worker process died (crash, out of memory, killed)
                        row = w.row
                        w.kill()  # joins it: its exit code is known from here on
                        code = w.proc.exitcode
                        if row is not None:
                            rec.record(row, (row["run_id"], "failed",
                                             f"worker process died (exit code {code})",
                                             time.perf_counter() - w.t_start, None))
                        n_init_failures += row is None
                        if n_init_failures > 3 * len(pool):
                            raise bad("workers", "worker processes keep dying",
                                      f"last exit code {code}")
                        pool[i] = _Worker(mpctx, runner, spec_json) if queue else None
                pool = [w for w in pool if w is not None]  # ended workers not needed again
    finally:
        for w in pool:
            if w.row is not None:
                w.kill()
            else:
                w.stop()
        signal.signal(signal.SIGTERM, previous_term)


# ---------------------------------------------------------------------------------------------
# Dask
# ---------------------------------------------------------------------------------------------


def _run_row_dask(kind: str, module: str, spec_json: str, row: dict, warm):
    """Dask task: one row on a worker process (the runner context is built once per worker)."""
    global _WORKER
    if _WORKER is None or _WORKER[:2] != (kind, spec_json):
        runner = get_runner(kind, module)
        _WORKER = (kind, spec_json, runner.setup(EngineSpec.model_validate_json(spec_json)))
    return _run_one(get_runner(kind, module), _WORKER[2], row, warm)


def _execute_dask(todo, store, spec, runner, timeout_s, progress, keys, scale, seed, client,
                  scheduler, local_cluster) -> None:
    from distributed import Client, LocalCluster
    from distributed import wait as dwait

    if not todo:
        return
    todo = _ordered(todo, keys)
    cluster = None
    own = client is None
    if own:
        if scheduler:
            client = Client(scheduler)
        else:
            if local_cluster < 1:
                raise bad("local_cluster", f"{local_cluster}", "must be >= 1")
            cluster = LocalCluster(n_workers=local_cluster, threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
    spec_json = spec.model_dump_json()
    n_slots = max(sum(client.nthreads().values()), 1)
    try:
        with _progress(progress) as bar:
            task = bar.add_task("runs", total=len(todo), failed=0, rate="")
            rec = _Recorder(store, keys, scale, seed, bar, task)
            queue = list(todo)
            running: dict = {}
            # with a timeout, no more runs in flight than worker slots, so that the client-side
            # clock (from submission) measures run time, not queueing
            limit = n_slots if timeout_s else 2 * n_slots
            while queue or running:
                while queue and len(running) < limit:
                    row = queue.pop(0)
                    warm = _nearest(row, rec.done, keys, scale) if runner.warm_start else None
                    fut = client.submit(_run_row_dask, runner.name, runner.module, spec_json,
                                        row, warm, pure=False, retries=2)
                    running[fut] = (row, time.perf_counter())
                try:  # distributed.wait raises on timeout instead of returning
                    finished, _ = dwait(list(running), timeout=1.0,
                                        return_when="FIRST_COMPLETED")
                except TimeoutError:
                    finished = set()
                now = time.perf_counter()
                for fut in list(running):
                    row, t_sub = running[fut]
                    if fut in finished:
                        running.pop(fut)
                        try:
                            result = fut.result()
                        except Exception as exc:  # the worker died repeatedly, etc.
                            result = (row["run_id"], "failed", _reason(exc), now - t_sub, None)
                        rec.record(row, result)
                    elif timeout_s and now - t_sub > timeout_s:
                        running.pop(fut)
                        fut.cancel()
                        rec.record(row, (row["run_id"], "failed",
                                         f"timeout after {timeout_s:g} s", now - t_sub, None))
    finally:
        if own:
            client.close()
            if cluster is not None:
                cluster.close()


# ---------------------------------------------------------------------------------------------
# Shared parts
# ---------------------------------------------------------------------------------------------


def full_load_bmep_function(spec: EngineSpec, rpm_lo: float, rpm_hi: float,
                            engine=None) -> Callable[[float], float]:
    """Full-load BMEP [kPa] against speed [rpm]: WOT at MBT on a 500 rpm grid, interpolated."""
    from enginecal.sim.engine import full_load_curve

    lo = max(500.0, math.floor(rpm_lo / 500.0) * 500.0)
    hi = min(7000.0, math.ceil(rpm_hi / 500.0) * 500.0)
    speeds = np.arange(lo, hi + 1.0, 500.0)
    pts = full_load_curve(spec, speeds, engine=engine)
    bmep = np.array([p["bmep_kpa"] for p in pts])
    return lambda rpm: float(np.interp(rpm, speeds, bmep))


_ORDER_KEYS = ("rpm", "throttle_dia_cm", "bmep_kpa", "load_fraction", "icl_atdc", "ecl_btdc",
               "spark_btdc", "p_amb_kpa", "t_amb_k")


def _numeric_keys(rows: Sequence[dict]) -> list[str]:
    keys = []
    for k in _ORDER_KEYS:
        if rows and all(isinstance(r.get(k), int | float) and not isinstance(r.get(k), bool)
                        and math.isfinite(r.get(k)) for r in rows):
            keys.append(k)
    return keys


def _ordered(todo: list[dict], keys: list[str]) -> list[dict]:
    """Rows in speed order, so that warm starts come from near neighbours."""
    return sorted(todo, key=lambda r: (tuple(float(r[k]) for k in keys[:2]), r["run_id"]))


def _nearest(row: dict, done: list[tuple[np.ndarray, str, dict]], keys, scale) -> dict | None:
    done = [d for d in done if d[2] is not None]
    if not done or not keys:
        return None
    x = np.array([float(row[k]) for k in keys]) / scale
    same = [d for d in done if d[1] == row.get("cmv")] or done
    dist = [float(np.sum((d[0] - x) ** 2)) for d in same]
    return same[int(np.argmin(dist))][2]


def _check_options(workers, timeout_s, local_cluster) -> None:
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or not 1 <= workers <= MAX_WORKERS):
        raise bad("workers", f"{workers!r}", f"a whole number, 1 to {MAX_WORKERS}")
    if timeout_s is not None and (not isinstance(timeout_s, int | float)
                                  or not math.isfinite(timeout_s) or timeout_s <= 0):
        raise bad("timeout_s", f"{timeout_s!r}", "a finite number of seconds > 0")
    if local_cluster is not None and (isinstance(local_cluster, bool)
                                      or not isinstance(local_cluster, int)
                                      or not 1 <= local_cluster <= MAX_WORKERS):
        raise bad("local_cluster", f"{local_cluster!r}", f"a whole number, 1 to {MAX_WORKERS}")


def run_campaign(plan, store_path: str | Path, spec: EngineSpec, *, workers: int | None = None,
                 timeout_s: float | None = None, allow_mismatch: bool = False,
                 retry_failed: bool = False,
                 progress: bool = True, full_load_bmep: Callable[[float], float] | None = None,
                 scheduler: str | None = None, local_cluster: int | None = None,
                 dask_client=None) -> dict:
    """Run the pending rows of a plan (a PlanTable) into the store; returns the store status.

    Parameters
    ----------
    plan : PlanTable
        The sampled plan; ``plan.kind`` names the run kind (:mod:`enginecal.doe.runners`).
    store_path : path
        The SQLite result store (created, or resumed when it is ours; any other file is
        refused before anything is written to it).
    spec : EngineSpec
        The engine.
    workers : int, optional
        Local worker processes (default: all cores).
    timeout_s : float, optional
        Per-run wall-clock limit [s], finite and > 0; default the run kind's
        ``default_timeout_s``.
    allow_mismatch : bool
        Resume a store written for another engine spec, plan or code version (default:
        refused).
    retry_failed : bool
        Run the plan's failed rows again (their failure records are replaced by the new
        outcome; finished rows are never rerun).
    progress : bool
        Show a progress bar (finished / failed runs, rate, ETA).
    full_load_bmep : callable, optional
        Full-load BMEP [kPa] at a speed [rev/min], for run kinds whose plans give the load in
        percent of full load.
    scheduler, local_cluster, dask_client
        Dask distributed instead of the local pool: a scheduler address
        (``"tcp://HOST:PORT"``), a LocalCluster of ``local_cluster`` single-threaded worker
        processes started here, or an existing client. A lost worker's runs are rescheduled.

    Returns
    -------
    dict
        ``finished``, ``failed``, ``pending`` (run counts) and ``failure_reasons`` of the
        store after the run; each run's inputs and outputs (docs/design.md §6.1 keys, in their
        units) are in the store.

    Raises
    ------
    EnginecalError
        One line, before any run or store write: bad ``workers`` / ``timeout_s`` /
        ``local_cluster``, an unknown run kind, rows the run kind refuses, a store that is not
        ours or was written for another engine or plan.

    Checked in tests/doe/test_campaign.py (every row stored once, resume without duplicates,
    failed runs recorded with their reason, SIGKILL then resume, Dask matches the local pool)
    and tests/doe/test_store.py; design in docs/design.md §6.3.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import enginecal as ec
    >>> tmp = tempfile.TemporaryDirectory()
    >>> store = pathlib.Path(tmp.name) / "maf.sqlite"
    >>> plan = ec.load_plan("maf").sample(4, seed=0)
    >>> try:
    ...     ec.run_campaign(plan, store, ec.load_engine(), workers=0)
    ... except ec.EnginecalError as err:
    ...     print(err)
    workers: 0: a whole number, 1 to 256
    >>> store.exists()
    False
    >>> status = ec.run_campaign(plan, store, ec.load_engine(), workers=2)  # doctest: +SKIP
    >>> status["finished"] + status["failed"]  # doctest: +SKIP
    4
    >>> tmp.cleanup()
    """
    from enginecal.doe.store import RunStore, set_plan_size

    _check_options(workers, timeout_s, local_cluster)
    runner = get_runner(getattr(plan, "kind", DEFAULT_KIND) or DEFAULT_KIND)
    if timeout_s is None:
        timeout_s = runner.default_timeout_s
    workers = workers or os.cpu_count() or 1
    rows = [dict(r) for r in plan.rows]
    if runner.check is not None:
        for r in rows:
            runner.check(r, spec)
    with RunStore.open(store_path, spec_hash=spec.spec_hash(), plan_hash=plan.plan_hash,
                       plan_name=plan.name, code_version=enginecal.__version__,
                       allow_mismatch=allow_mismatch, run_kind=runner.name) as store:
        set_plan_size(store, len(rows))
        if retry_failed:  # the plan's failed rows are pending again
            store.forget_failed([r["run_id"] for r in rows])
        todo_ids = set(store.pending([r["run_id"] for r in rows]))
        todo = [r for r in rows if r["run_id"] in todo_ids]
        if todo and runner.prepare is not None:
            todo = runner.prepare(todo, spec, {"full_load_bmep": full_load_bmep,
                                               "all_rows": rows})
        keys = _numeric_keys(todo)
        scale = np.array([max(np.ptp([float(r[k]) for r in todo]), 1e-9) for k in keys]) \
            if todo else np.ones(0)
        if dask_client is not None or scheduler or local_cluster:
            _execute_dask(todo, store, spec, runner, timeout_s, progress, keys, scale,
                          plan.seed, dask_client, scheduler, local_cluster)
        else:
            _execute(todo, store, spec, runner, workers, timeout_s, progress, keys, scale,
                     plan.seed)
        return store.status(plan_size=len(rows))


def _progress(progress: bool):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn("[bold]campaign"), BarColumn(), MofNCompleteColumn(),
        TextColumn("failed {task.fields[failed]}"), TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
    )
    return Progress(*columns, disable=not progress, transient=False)


class _Recorder:
    """Records results in the store as they arrive and keeps the finished runs' warm starts."""

    def __init__(self, store, keys, scale, seed, bar, task):
        self.store, self.keys, self.scale, self.seed = store, keys, scale, seed
        self.bar, self.task = bar, task
        self.done: list[tuple[np.ndarray, str, dict]] = []
        self.n_fail = 0
        self.t0 = time.perf_counter()

    def record(self, row, result) -> None:
        run_id, status, payload, wall, warm = result
        inputs = {k: v for k, v in row.items() if k != "run_id"}
        if status == "finished":
            self.store.record(run_id, inputs, payload, "finished", None, wall_time_s=wall,
                              seed=self.seed)
            if self.keys:
                self.done.append((np.array([float(row[k]) for k in self.keys]) / self.scale,
                                  row.get("cmv"), warm))
        else:
            self.n_fail += 1
            self.store.record(run_id, inputs, None, "failed", payload, wall_time_s=wall,
                              seed=self.seed)
        n_done = self.bar.tasks[self.task].completed + 1
        rate = n_done / max(time.perf_counter() - self.t0, 1e-9)
        self.bar.update(self.task, advance=1, failed=self.n_fail, rate=f"{rate:.2f} runs/s")
