"""``enginecal doe plan|run|status|export``: design-of-experiments campaigns.

Every check comes before work: the plan file, the store (verified read-only to be an
enginecal run store before anything is written to it), the output path (not an input, its
folder writable) and the option ranges; bad input is one line and exit 2.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer

from enginecal.cli._common import (
    EngineOpt,
    check_out,
    check_seed,
    console,
    emit_json,
    kv_table,
    load_spec,
    text_value,
)
from enginecal.errors import bad

__all__ = ["app", "doe_app"]

app = typer.Typer()
doe_app = typer.Typer(help="Design-of-experiments campaigns: plans, runs, store.",
                      no_args_is_help=True)
app.add_typer(doe_app, name="doe")

MAX_WORKERS = 256


@doe_app.command("plan")
def doe_plan(
    plan: Annotated[str, typer.Option(
        "--plan", help="A bundled plan (maf, maf_reference, burn, calibration, stability) or "
                       "FILE.toml.")],
    n: Annotated[int, typer.Option(
        "--n", help="Number of runs (per level of the plan's split_by factor, e.g. per CMV "
                    "position for the stability plan), 1..100000.")],
    out: Annotated[Path, typer.Option("--out", help="Plan table to write (FILE.parquet).")],
    seed: Annotated[int, typer.Option("--seed", help="Seed of the design, 0..4294967295.")] = 0,
    engine: EngineOpt = None,
) -> None:
    """Sample a plan (maximin LHS, Sobol or factorial as the plan file says) to Parquet.

    The plan is checked against the engine it is for (--engine, default the bundled one):
    cam ranges outside the engine's cam authority are refused here, not at run time.

    Example: enginecal doe plan --plan maf --n 200 --seed 0 --out work/plan.parquet
    """
    from enginecal.doe.plan import load_plan

    check_seed(seed)
    dest = check_out(out, "out", inputs=[plan] if plan.endswith(".toml") else (),
                     suffixes=(".parquet",))
    spec = load_spec(engine)
    table = load_plan(plan).sample(n, seed=seed, spec=spec)
    table.to_parquet(dest)
    typer.echo(f"plan {table.name} ({table.kind}): {len(table.rows)} runs, seed {seed}, "
               f"hash {table.plan_hash[:12]} -> {out}")


@doe_app.command("run")
def doe_run(
    plan_file: Annotated[Path, typer.Argument(help="Plan table (Parquet) from `doe plan`.")],
    store: Annotated[Path, typer.Option(
        "--store", help="Result store (SQLite file): created, or resumed if it is one of ours.")],
    engine: EngineOpt = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="Local worker processes, 1..256 (default: "
                                                   "cores).")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address tcp://HOST:PORT.")
    ] = None,
    local_cluster: Annotated[
        int | None, typer.Option("--local-cluster", help="Start a Dask LocalCluster of N "
                                                         "workers, 1..256.")
    ] = None,
    timeout_s: Annotated[
        float | None, typer.Option("--timeout-s", help="Per-run timeout [s] (default: the run "
                                                       "kind's, 900 s for point, 3600 s for "
                                                       "testcell).")
    ] = None,
    allow_mismatch: Annotated[
        bool, typer.Option("--allow-mismatch", help="Add rows to a store of another spec/plan.")
    ] = False,
    retry_failed: Annotated[
        bool, typer.Option("--retry-failed", help="Run the plan's failed rows again (e.g. after "
                                                  "a timeout); finished rows are kept.")
    ] = False,
) -> None:
    """Run the plan's pending rows into the store (resumes; failed runs are recorded).

    Kill it at any time; running it again resumes. Prints the store status as one JSON line.

    Example: enginecal doe run work/plan.parquet --store work/runs.sqlite --workers 2
    """
    from enginecal.doe.campaign import run_campaign
    from enginecal.doe.plan import read_plan_table
    from enginecal.doe.store import verify_store

    if sum(x is not None for x in (workers, scheduler, local_cluster)) > 1:
        raise bad("workers/scheduler/local_cluster", "more than one given",
                  "choose one of --workers, --scheduler, --local-cluster")
    for name, v in (("workers", workers), ("local_cluster", local_cluster)):
        if v is not None and not 1 <= v <= MAX_WORKERS:
            raise bad(name, f"{v}", f"must be within 1..{MAX_WORKERS}")
    if timeout_s is not None and not (math.isfinite(timeout_s) and timeout_s > 0):
        raise bad("timeout_s", f"{timeout_s}", "must be a finite number of seconds > 0")
    table = read_plan_table(plan_file, "plan")
    if Path(store).exists() and Path(plan_file).resolve() == Path(store).resolve():
        raise bad("store", repr(str(store)), "is the plan file: choose another store path")
    check_out(store, "store", inputs=[plan_file], suffixes=None)
    verify_store(store, allow_new=True)
    spec = load_spec(engine)
    status = run_campaign(table, store, spec, workers=workers, timeout_s=timeout_s,
                          allow_mismatch=allow_mismatch, retry_failed=retry_failed,
                          scheduler=scheduler, local_cluster=local_cluster)
    typer.echo(json.dumps(status))


@doe_app.command("status")
def doe_status(
    store: Annotated[Path, typer.Argument(help="Result store (SQLite file).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Counts of finished, failed and pending runs, and the failure reasons (read-only).

    Example: enginecal doe status work/runs.sqlite --json
    """
    from enginecal.doe.store import read_status

    status = read_status(store)
    if as_json:
        emit_json(status)
        return
    kv_table(f"store {store}", [(k, text_value(v if not isinstance(v, dict) else
                                               json.dumps(v))) for k, v in status.items()],
             out=console())


@doe_app.command("export")
def doe_export(
    store: Annotated[Path, typer.Argument(help="Result store (SQLite file).")],
    out: Annotated[Path, typer.Option("--out", help="FILE.parquet or FILE.csv to write.")],
) -> None:
    """Export the store's runs (inputs, outputs, status, reason, timing) to Parquet or CSV.

    Written atomically; the store is opened read-only.

    Example: enginecal doe export work/runs.sqlite --out work/runs.parquet
    """
    from enginecal.doe.store import export_store, verify_store

    verify_store(store)
    dest = check_out(out, "out", inputs=[store], suffixes=(".parquet", ".csv"))
    path = export_store(store, dest)
    typer.echo(f"exported -> {path}")
