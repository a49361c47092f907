"""``enginecal doe plan|run|status|export``: design-of-experiments campaigns."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from enginecal.cli._common import EngineOpt, text_value
from enginecal.engines.spec import load_engine

__all__ = ["app", "doe_app"]

app = typer.Typer()
doe_app = typer.Typer(help="Design-of-experiments campaigns: plans, runs, store.",
                      no_args_is_help=True)
app.add_typer(doe_app, name="doe")


@doe_app.command("plan")
def doe_plan(
    plan: Annotated[str, typer.Option("--plan", help="maf | calibration | FILE.toml")],
    n: Annotated[int, typer.Option("--n", help="Number of runs.")],
    out: Annotated[Path, typer.Option("--out", help="Plan table (Parquet).")],
    seed: Annotated[int, typer.Option("--seed", help="Seed of the design.")] = 0,
) -> None:
    """Sample a plan (maximin LHS, Sobol or factorial as the plan file says) to Parquet."""
    from enginecal.doe.plan import load_plan

    if out.suffix.lower() != ".parquet":
        raise ValueError(f"out: {str(out)!r}: the plan table must end in .parquet")
    table = load_plan(plan).sample(n, seed=seed)
    table.to_parquet(out)
    typer.echo(f"plan {table.name}: {len(table.rows)} runs, seed {seed}, "
               f"hash {table.plan_hash[:12]} -> {out}")


@doe_app.command("run")
def doe_run(
    plan_file: Annotated[Path, typer.Argument(help="Plan table (Parquet) from `doe plan`.")],
    store: Annotated[Path, typer.Option("--store", help="Result store (SQLite file).")],
    engine: EngineOpt = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="Local worker processes (default: cores).")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address tcp://HOST:PORT.")
    ] = None,
    local_cluster: Annotated[
        int | None, typer.Option("--local-cluster", help="Start a Dask LocalCluster of N workers.")
    ] = None,
    timeout_s: Annotated[
        float | None, typer.Option("--timeout-s", help="Per-run timeout [s].")
    ] = None,
    allow_mismatch: Annotated[
        bool, typer.Option("--allow-mismatch", help="Add rows to a store of another spec/plan.")
    ] = False,
) -> None:
    """Run the plan's pending rows into the store (resumes; failed runs are recorded)."""
    from enginecal.doe.campaign import run_campaign
    from enginecal.doe.plan import read_plan_table

    spec = load_engine(engine)
    if sum(x is not None for x in (workers, scheduler, local_cluster)) > 1:
        raise ValueError("workers/scheduler/local_cluster: more than one given: choose one of "
                         "--workers, --scheduler, --local-cluster")
    table = read_plan_table(plan_file)
    status = run_campaign(table, store, spec, workers=workers, timeout_s=timeout_s,
                          allow_mismatch=allow_mismatch, scheduler=scheduler,
                          local_cluster=local_cluster)
    typer.echo(json.dumps(status))


@doe_app.command("status")
def doe_status(
    store: Annotated[Path, typer.Argument(help="Result store (SQLite file).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Counts of finished, failed and pending runs, and the failure reasons."""
    from enginecal.doe.store import read_status

    status = read_status(store)
    if as_json:
        typer.echo(json.dumps(status, indent=2))
        return
    table = Table(title=f"store {store}")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for k, v in status.items():
        table.add_row(k, text_value(v if not isinstance(v, dict) else json.dumps(v)))
    Console().print(table)


@doe_app.command("export")
def doe_export(
    store: Annotated[Path, typer.Argument(help="Result store (SQLite file).")],
    out: Annotated[Path, typer.Option("--out", help="FILE.parquet or FILE.csv")],
) -> None:
    """Export the store's runs (inputs, outputs, status, reason, timing) to Parquet or CSV."""
    from enginecal.doe.store import export_store

    path = export_store(store, out)
    typer.echo(f"exported -> {path}")
