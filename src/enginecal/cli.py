"""The ``enginecal`` command line (console script ``enginecal = enginecal.cli:main``).

Structure, for adding commands:

* ``app`` is the root Typer app. A stage adds its commands as a sub-app
  (``stage_app = typer.Typer(...)``; ``app.add_typer(stage_app, name="stage")``, like
  ``engine_app`` below) or as a top-level command (``@app.command()``, e.g. ``enginecal demo``).
* Commands contain no error handling for bad user input: they raise ``ValueError``
  (:class:`~enginecal.engines.spec.EngineSpecError`, pydantic ``ValidationError`` or a plain
  ``ValueError`` whose message is ``<field>: <value>: <what is allowed>``). :func:`main` prints
  each message line as ``error: <line>`` on stderr and exits with code 2, without a traceback.
  Set ``ENGINECAL_TRACEBACK=1`` to see the traceback instead (for debugging).
* Usage errors (unknown option, missing argument) are reported by Typer, also with code 2.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import BaseModel, ValidationError
from rich.console import Console
from rich.table import Table
from rich.text import Text

from enginecal import __version__
from enginecal.engines.spec import (
    EngineSpec,
    EngineSpecError,
    format_validation_error,
    load_engine,
)

USER_ERROR_EXIT_CODE = 2
"""Exit code for bad user input (invalid engine file, out-of-range value, usage error)."""

app = typer.Typer(
    name="enginecal",
    help="Simulate, sample, learn, calibrate and control a spark-ignition engine.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"enginecal {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            help="Print the version and exit.",
            callback=_print_version,
            is_eager=True,
        ),
    ] = False,
) -> None:
    """Simulate, sample, learn, calibrate and control a spark-ignition engine."""


# ---------------------------------------------------------------------------------------------
# enginecal engine ...
# ---------------------------------------------------------------------------------------------

engine_app = typer.Typer(
    help="Inspect and validate engine description files (TOML).", no_args_is_help=True
)
app.add_typer(engine_app, name="engine")

_EnginePath = Annotated[
    Path | None,
    typer.Argument(
        help="Engine TOML file; the bundled default engine when omitted.", show_default=False
    ),
]


@engine_app.command("show")
def engine_show(
    path: _EnginePath = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the validated model as JSON.")
    ] = False,
) -> None:
    """Print an engine spec: one table per section (or JSON with --json)."""
    spec = load_engine(path)
    if as_json:
        typer.echo(spec.model_dump_json(indent=2))
        return
    _print_spec_tables(spec, Console())


@engine_app.command("check")
def engine_check(
    path: Annotated[Path, typer.Argument(help="Engine TOML file to validate.")],
) -> None:
    """Validate an engine file: prints `ok: <name> (<hash>)`, or every error and exits 2."""
    spec = load_engine(path)
    typer.echo(f"ok: {spec.name} ({spec.spec_hash()[:12]})")


# ---------------------------------------------------------------------------------------------
# enginecal simulate / wot
# ---------------------------------------------------------------------------------------------

_EngineOpt = Annotated[
    Path | None, typer.Option("--engine", help="Engine TOML file (default: the bundled engine).")
]
_IclOpt = Annotated[
    float | None, typer.Option("--icl-atdc", help="Intake centreline [deg ATDC gas exchange].")
]
_EclOpt = Annotated[
    float | None, typer.Option("--ecl-btdc", help="Exhaust centreline [deg BTDC gas exchange].")
]
_CmvOpt = Annotated[str, typer.Option("--cmv", help="unblocked | blocked")]


def _spark_value(text: str) -> float | str:
    if text.strip().lower() == "mbt":
        return "mbt"
    try:
        return float(text)
    except ValueError:
        raise ValueError(
            f"spark_btdc: {text!r}: must be a number of deg BTDC (0..50) or 'mbt'"
        ) from None


def _print_point_table(title: str, rows: list[dict[str, Any]], keys: list[str]) -> None:
    table = Table(title=title)
    for k in keys:
        table.add_column(k, justify="right")
    for row in rows:
        table.add_row(*(_text_value(row.get(k)) for k in keys))
    Console(width=max(Console().width, 160)).print(table)


def _text_value(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


@app.command("simulate")
def simulate(
    rpm: Annotated[float, typer.Option("--rpm", help="Engine speed [rev/min], 500..7000.")],
    engine: _EngineOpt = None,
    throttle_dia_cm: Annotated[
        float | None, typer.Option("--throttle-dia-cm", help="Equivalent throttle diameter [cm].")
    ] = None,
    bmep_kpa: Annotated[
        float | None, typer.Option("--bmep-kpa", help="Target BMEP [kPa] (throttle solved).")
    ] = None,
    icl_atdc: _IclOpt = None,
    ecl_btdc: _EclOpt = None,
    spark_btdc: Annotated[
        str, typer.Option("--spark-btdc", help="Spark advance [deg BTDC] or 'mbt'.")
    ] = "mbt",
    cmv: _CmvOpt = "unblocked",
    p_amb_kpa: Annotated[float, typer.Option("--p-amb-kpa", help="Ambient pressure.")] = 101.325,
    t_amb_k: Annotated[float, typer.Option("--t-amb-k", help="Ambient temperature.")] = 298.15,
    traces: Annotated[
        Path | None, typer.Option("--traces", help="Write crank-angle traces (Parquet).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """One converged operating point of the high-fidelity engine (SYSTEM.md §6.1 outputs)."""
    import json

    from enginecal.sim.engine import Engine, run_operating_point
    from enginecal.sim.operating_point import OUTPUT_KEYS, OperatingPoint

    spec = load_engine(engine)
    op = OperatingPoint(
        rpm=rpm, throttle_dia_cm=throttle_dia_cm, bmep_kpa=bmep_kpa, icl_atdc=icl_atdc,
        ecl_btdc=ecl_btdc, spark_btdc=_spark_value(spark_btdc), cmv=cmv, p_amb_kpa=p_amb_kpa,
        t_amb_k=t_amb_k,
    ).check_against(spec)
    eng = Engine(spec)
    sol = run_operating_point(eng, op, record_traces=traces is not None)
    icl, ecl = op.cams(spec)
    inputs = {
        "rpm": rpm, "throttle_dia_cm": sol.outputs.get("throttle_dia_cm"), "bmep_kpa": bmep_kpa,
        "icl_atdc": icl, "ecl_btdc": ecl, "spark_btdc": sol.outputs.get("spark_btdc"),
        "cmv": cmv, "p_amb_kpa": p_amb_kpa, "t_amb_k": t_amb_k, "engine": spec.name,
    }
    result = {k: sol.outputs[k] for k in OUTPUT_KEYS}
    if traces is not None:
        from enginecal.sim.traces import write_traces

        write_traces(sol, spec, traces)
    if as_json:
        typer.echo(json.dumps({**result, "inputs": inputs}, indent=2))
        return
    table = Table(title=f"{spec.name}: operating point")
    table.add_column("input / output")
    table.add_column("value", justify="right")
    for k, v in [*inputs.items(), *result.items()]:
        table.add_row(k, _text_value(v))
    Console().print(table)


def _rpm_range(text: str) -> list[float]:
    try:
        parts = [float(x) for x in text.split(":")]
    except ValueError:
        raise ValueError(
            f"rpm: {text!r}: must be START:STOP:STEP (e.g. 1000:6500:500) or one value"
        ) from None
    if len(parts) == 1:
        return parts
    if len(parts) != 3 or parts[2] <= 0 or parts[1] < parts[0]:
        raise ValueError(f"rpm: {text!r}: must be START:STOP:STEP with STEP > 0, STOP >= START")
    start, stop, step = parts
    n = math.floor((stop - start) / step + 1e-9) + 1
    return [start + i * step for i in range(n)]


@app.command("wot")
def wot(
    engine: _EngineOpt = None,
    rpm: Annotated[
        str, typer.Option("--rpm", help="START:STOP:STEP or one speed [rev/min].")
    ] = "1000:6500:500",
    icl_atdc: _IclOpt = None,
    ecl_btdc: _EclOpt = None,
    cmv: _CmvOpt = "unblocked",
    as_json: Annotated[bool, typer.Option("--json", help="Print {'points': [...]}.")] = False,
) -> None:
    """Full-load (WOT) curve at MBT spark: torque, power, η_v, ... per speed."""
    import json

    from enginecal.sim.engine import full_load_curve
    from enginecal.sim.operating_point import OUTPUT_KEYS

    spec = load_engine(engine)
    speeds = _rpm_range(rpm)
    points = full_load_curve(spec, speeds, icl_atdc=icl_atdc, ecl_btdc=ecl_btdc, cmv=cmv)
    rows = [{"rpm": p["rpm"], **{k: p[k] for k in OUTPUT_KEYS}, "spark_btdc": p["spark_btdc"]}
            for p in points]
    if as_json:
        typer.echo(json.dumps({"points": rows}, indent=2))
        return
    _print_point_table(
        f"{spec.name}: full load (WOT, MBT spark)", rows,
        ["rpm", "spark_btdc", "torque_nm", "power_kw", "bmep_kpa", "vol_eff", "bsfc_g_per_kwh",
         "residual_fraction", "burn_10_90_deg", "exhaust_temp_k", "converged"],
    )


# ---------------------------------------------------------------------------------------------
# enginecal analyze
# ---------------------------------------------------------------------------------------------

_ANALYZE_CYCLE_KEYS = [
    "cycle", "imep_gross_kpa", "imep_net_kpa", "pmep_kpa", "mfb10_deg", "mfb50_deg",
    "mfb90_deg", "burn_10_90_deg", "peak_pressure_bar", "peak_pressure_deg",
]


def _json_scalar(v: Any) -> Any:
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


@app.command("analyze")
def analyze(
    file: Annotated[Path, typer.Argument(help="Pressure file: CSV, Parquet or MDF4 (.mf4).")],
    fmt: Annotated[
        str | None, typer.Option("--format", help="csv | parquet | mdf (default: extension).")
    ] = None,
    engine: _EngineOpt = None,
    cycle_channel: Annotated[
        str | None, typer.Option("--cycle-channel", help="MDF channel of the cycle number.")
    ] = None,
    crank_channel: Annotated[
        str | None, typer.Option("--crank-channel", help="MDF channel of the crank angle [deg].")
    ] = None,
    pressure_channel: Annotated[
        str | None, typer.Option("--pressure-channel", help="MDF channel of the pressure.")
    ] = None,
    pressure_unit: Annotated[
        str | None, typer.Option("--pressure-unit", help="kPa | bar | Pa (MDF pressure unit).")
    ] = None,
    gamma: Annotated[
        float, typer.Option("--gamma", help="Ratio of specific heats (also the RW/peg index).")
    ] = 1.32,
    peg: Annotated[str, typer.Option("--peg", help="none | map | polytropic")] = "none",
    map_kpa: Annotated[
        float | None, typer.Option("--map-kpa", help="Manifold pressure [kPa] for --peg map.")
    ] = None,
    tdc_offset_deg: Annotated[
        float, typer.Option("--tdc-offset-deg", help="Recorded crank angle of firing TDC.")
    ] = 0.0,
    spark_btdc: Annotated[
        float | None, typer.Option("--spark-btdc", help="Spark advance [deg BTDC].")
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print {'summary': {...}, 'cycles': [...]}.")
    ] = False,
) -> None:
    """Cylinder-pressure analysis of a measured file: IMEP, COV, MFB, burn duration per cycle."""
    import json

    import numpy as np

    from enginecal.analysis.io import read_pressure_file
    from enginecal.analysis.pressure import CylinderGeometry, analyze_cycles

    peg_key = peg.strip().lower()
    if peg_key not in ("none", "map", "polytropic"):
        raise ValueError(f"peg: {peg!r}: must be none, map or polytropic")
    if peg_key == "map" and map_kpa is None:
        raise ValueError("map_kpa: missing: a manifold pressure in kPa is needed for --peg map")
    spec = load_engine(engine)
    data = read_pressure_file(
        file, fmt, cycle_channel=cycle_channel, crank_channel=crank_channel,
        pressure_channel=pressure_channel, pressure_unit=pressure_unit,
    )
    per_cycle, summary = analyze_cycles(
        data["cycle"], data["crank_deg"], data["pressure_pa"], CylinderGeometry.from_spec(spec),
        gamma=gamma, polytropic_n=gamma, tdc_offset_deg=tdc_offset_deg,
        peg=None if peg_key == "none" else peg_key,
        map_pa=None if map_kpa is None else map_kpa * 1e3,
        spark_deg=None if spark_btdc is None else -spark_btdc,
    )
    cycles = [
        {"cycle": _json_scalar(r["cycle"]),
         **{k: _json_scalar(v) for k, v in r.items() if not isinstance(v, np.ndarray)}}
        for r in per_cycle
    ]
    if as_json:
        out = {"summary": {k: _json_scalar(v) for k, v in summary.items()}, "cycles": cycles}
        typer.echo(json.dumps(out, indent=2))
        return
    table = Table(title=f"{file.name}: {summary['cycles']} cycles ({spec.name})")
    table.add_column("summary")
    table.add_column("value", justify="right")
    for k, v in summary.items():
        table.add_row(k, _text_value(v))
    Console().print(table)
    shown = cycles if len(cycles) <= 6 else [*cycles[:3], *cycles[-3:]]
    title = "cycles" if len(cycles) <= 6 else "first and last cycles"
    _print_point_table(title, shown, _ANALYZE_CYCLE_KEYS)


# ---------------------------------------------------------------------------------------------
# enginecal doe ...
# ---------------------------------------------------------------------------------------------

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
    engine: _EngineOpt = None,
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
    import json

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
    import json

    from enginecal.doe.store import read_status

    status = read_status(store)
    if as_json:
        typer.echo(json.dumps(status, indent=2))
        return
    table = Table(title=f"store {store}")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for k, v in status.items():
        table.add_row(k, _text_value(v if not isinstance(v, dict) else json.dumps(v)))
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


# ---------------------------------------------------------------------------------------------
# enginecal demo
# ---------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------
# enginecal testcell
# ---------------------------------------------------------------------------------------------


@app.command("testcell")
def testcell(
    rpm: Annotated[float, typer.Option("--rpm", help="Engine speed [rev/min], 500..7000.")],
    engine: _EngineOpt = None,
    throttle_dia_cm: Annotated[
        float | None, typer.Option("--throttle-dia-cm", help="Equivalent throttle diameter [cm].")
    ] = None,
    bmep_kpa: Annotated[
        float | None, typer.Option("--bmep-kpa", help="Target BMEP [kPa] (throttle solved).")
    ] = None,
    icl_atdc: _IclOpt = None,
    ecl_btdc: _EclOpt = None,
    spark_btdc: Annotated[
        str, typer.Option("--spark-btdc", help="Spark advance [deg BTDC] or 'mbt'.")
    ] = "mbt",
    cmv: _CmvOpt = "unblocked",
    p_amb_kpa: Annotated[float, typer.Option("--p-amb-kpa", help="Ambient pressure.")] = 101.325,
    t_amb_k: Annotated[float, typer.Option("--t-amb-k", help="Ambient temperature.")] = 298.15,
    cycles: Annotated[int, typer.Option("--cycles", help="Consecutive cycles.")] = 84,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the perturbations.")] = 0,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write the traces (long form, Parquet).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """N consecutive cycles with cycle-to-cycle variability; COV of IMEP and burn statistics."""
    import json

    from enginecal.sim.engine import Engine
    from enginecal.sim.operating_point import OperatingPoint
    from enginecal.sim.variability import run_test_cell, write_test_cell

    spec = load_engine(engine)
    op = OperatingPoint(
        rpm=rpm, throttle_dia_cm=throttle_dia_cm, bmep_kpa=bmep_kpa, icl_atdc=icl_atdc,
        ecl_btdc=ecl_btdc, spark_btdc=_spark_value(spark_btdc), cmv=cmv, p_amb_kpa=p_amb_kpa,
        t_amb_k=t_amb_k,
    ).check_against(spec)
    if out is not None and out.suffix.lower() != ".parquet":
        raise ValueError(f"out: {str(out)!r}: the file must end in .parquet")
    result = run_test_cell(Engine(spec), op, cycles=cycles, seed=seed)
    if out is not None:
        write_test_cell(result, out)
    summary = {k: _json_scalar(v) for k, v in result.summary.items() if not hasattr(v, "__len__")
               or isinstance(v, str)}
    point = {k: _json_scalar(v) for k, v in result.operating_point.items()}
    if as_json:
        typer.echo(json.dumps({"summary": summary, "operating_point": point}, indent=2))
        return
    table = Table(title=f"{spec.name}: virtual test cell, {cycles} cycles, seed {seed}")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for k, v in [*point.items(), *summary.items()]:
        table.add_row(k, _text_value(v))
    Console().print(table)


# ---------------------------------------------------------------------------------------------
# enginecal fit-combustion
# ---------------------------------------------------------------------------------------------


@app.command("fit-combustion")
def fit_combustion_cmd(
    mfb: Annotated[
        Path, typer.Option("--mfb", help="Measured MFB (crank_deg, mfb) or one pressure cycle.")
    ],
    rpm: Annotated[float, typer.Option("--rpm", help="Engine speed [rev/min].")],
    spark_btdc: Annotated[float, typer.Option("--spark-btdc", help="Spark [deg BTDC].")],
    p_ivc_kpa: Annotated[float, typer.Option("--p-ivc-kpa", help="Pressure at IVC [kPa].")],
    t_ivc_k: Annotated[float, typer.Option("--t-ivc-k", help="Temperature at IVC [K].")] = 330.0,
    residual_fraction: Annotated[
        float, typer.Option("--residual-fraction", help="Residual mass fraction [-].")
    ] = 0.1,
    cmv: _CmvOpt = "unblocked",
    mfb_blocked: Annotated[
        Path | None,
        typer.Option("--mfb-blocked", help="A second measurement with the CMV blocked (same "
                     "point): fits C_M and C_β together (Fig. 2-6)."),
    ] = None,
    sequential: Annotated[
        bool, typer.Option("--sequential", help="With --mfb-blocked: also the Fig. 2-6 sweeps "
                           "(C_β on the unblocked, then C_M on the blocked measurement).")
    ] = False,
    figure: Annotated[
        Path | None, typer.Option("--figure", help="With --sequential: Fig. 2-16-style PNG.")
    ] = None,
    engine: _EngineOpt = None,
    icl_atdc: _IclOpt = None,
    ecl_btdc: _EclOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Fit C_β (unblocked CMV), C_M (blocked) or both (with --mfb-blocked) to measured MFB.

    One MFB curve determines only the turbulence at spark, i.e. the product C_M·u'₀(C_β): an
    unblocked measurement fits C_β (C_M = 1), a blocked one C_M (C_β from the spec), and an
    unblocked plus a blocked one fit both, as in the dissertation's sequential procedure.
    """
    import json

    from enginecal.sim.combustion_fit import (
        CombustionFitProblem,
        fit_combustion,
        plot_calibration,
        read_mfb_file,
        sequential_calibration,
    )

    spec = load_engine(engine)
    if cmv not in ("unblocked", "blocked"):
        raise ValueError(f"cmv: {cmv!r}: must be 'unblocked' or 'blocked'")
    common = dict(spec=spec, rpm=rpm, spark_btdc=spark_btdc, p_ivc_pa=p_ivc_kpa * 1e3,
                  t_ivc_k=t_ivc_k, residual_fraction=residual_fraction, icl_atdc=icl_atdc,
                  ecl_btdc=ecl_btdc)
    if mfb_blocked is not None:
        problems = [
            CombustionFitProblem(cmv="unblocked", label=str(mfb), **common, **read_mfb_file(mfb)),
            CombustionFitProblem(cmv="blocked", label=str(mfb_blocked), **common,
                                 **read_mfb_file(mfb_blocked)),
        ]
        fit = ("c_m", "c_beta")
    else:
        problems = [CombustionFitProblem(cmv=cmv, label=str(mfb), **common,
                                         **read_mfb_file(mfb))]
        fit = ("c_m",) if cmv == "blocked" else ("c_beta",)
    res = fit_combustion(problems if len(problems) > 1 else problems[0], fit=fit)
    out = {
        **{k: float(v) for k, v in res.values.items()},  # c_m, c_beta (fitted or held)
        "fitted": list(res.fitted),
        "rms_mfb": float(res.rms_mfb),
        "mfb10_error_deg": float(res.mfb10_error_deg),
        "mfb50_error_deg": float(res.mfb50_error_deg),
        "mfb90_error_deg": float(res.mfb90_error_deg),
        "evaluations": int(res.n_evaluations),
    }
    if sequential:
        if mfb_blocked is None:
            raise ValueError("sequential: set: needs --mfb-blocked (an unblocked and a blocked "
                             "measurement)")
        seq = sequential_calibration(problems[0], problems[1])
        out["sequential"] = {
            "c_beta": float(seq["c_beta"]), "c_m": float(seq["c_m"]),
            "c_beta_table": [{k: _json_scalar(v) for k, v in r.items()}
                             for r in seq["c_beta_table"]],
            "c_m_table": [{k: _json_scalar(v) for k, v in r.items()} for r in seq["c_m_table"]],
        }
        if figure is not None:
            plot_calibration(seq, figure)
            out["sequential"]["figure"] = str(figure)
    if as_json:
        typer.echo(json.dumps(out, indent=2))
        return
    if sequential:
        for name in ("c_beta_table", "c_m_table"):
            rows = out["sequential"][name]
            _print_point_table(f"sequential calibration: {name}", rows, list(rows[0]))
    table = Table(title=f"{spec.name}: combustion-model fit ({', '.join(fit)})")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for k, v in out.items():
        if k != "sequential":
            table.add_row(k, _text_value(", ".join(v) if isinstance(v, list) else v))
    Console().print(table)


# ---------------------------------------------------------------- stages in their own modules
from enginecal.commands.stability import stability_app  # noqa: E402
from enginecal.commands.surrogate import (  # noqa: E402
    model_app,
    predict_cmd,
    print_maf_summary,
    sensor_app,
    train_cmd,
)

app.command("train")(train_cmd)
app.command("predict")(predict_cmd)
app.add_typer(model_app, name="model")
app.add_typer(sensor_app, name="sensor")
app.add_typer(stability_app, name="stability")


@app.command("demo")
def demo(
    engine: Annotated[
        Path | None,
        typer.Option("--engine", help="Engine TOML file (default: the bundled engine)."),
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Folder for the figures.")] = Path("work"),
    as_json: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
) -> None:
    """The default engine: full-load torque/power curve, part-load points, closed cycles."""
    import json

    from enginecal.demo import (
        DEMO_COLUMNS,
        demo_rows,
        plot_demo,
        plot_flame_maps,
        plot_full_load,
        plot_imep_per_cycle,
        run_campaign_demo,
        run_demo,
        run_engine_demo,
        run_maf_sensor_demo,
        run_test_cell_demo,
    )
    from enginecal.sensors.stability import run_stability_demo

    spec = load_engine(engine)
    results, cyl = run_demo(spec)
    rows = demo_rows(results)
    from enginecal.sim.engine import Engine

    eng = Engine(spec, cylinder=cyl)
    wot, part = run_engine_demo(spec, eng)
    cells = run_test_cell_demo(eng)
    campaign = run_campaign_demo(spec, out)
    console = Console(width=max(Console().width, 110), quiet=as_json)
    maf = run_maf_sensor_demo(spec, [c["store"] for c in campaign.values()], out, eng)
    stability = run_stability_demo(out, console, n_per_cmv=9, cycles=30, spec=spec)
    figs = [
        plot_full_load(wot, out / "demo_full_load_torque_power.png"),
        plot_imep_per_cycle(cells, out / "demo_test_cell_imep_per_cycle.png"),
        plot_demo(results, out / "demo_cylinder_pressure_mfb.png"),
        plot_flame_maps(cyl, out / "demo_flame_front_area_maps.png"),
    ]
    if as_json:
        cov = {cmv: r.summary["cov_imep_pct"] for cmv, r in cells.items()}
        typer.echo(json.dumps({"full_load": wot, "part_load": part, "closed_cycles": rows,
                               "test_cell_cov_imep_pct": cov, "campaign": campaign,
                               "maf_sensor": maf, "stability": stability,
                               "figures": [str(f) for f in figs]}, indent=2, default=str))
        return
    _print_point_table(
        f"{spec.name}: full load (WOT, MBT spark)", wot,
        ["rpm", "spark_btdc", "torque_nm", "power_kw", "bmep_kpa", "vol_eff",
         "bsfc_g_per_kwh", "residual_fraction", "burn_10_90_deg", "exhaust_temp_k"],
    )
    _print_point_table(
        "part load (target BMEP, MBT spark)", part,
        ["rpm", "bmep_kpa", "throttle_dia_cm", "spark_btdc", "map_kpa", "bsfc_g_per_kwh",
         "residual_fraction", "pmep_kpa", "burn_10_90_deg", "nox_ei_g_per_kg"],
    )
    first = results[0].inputs
    table = Table(
        title=(
            f"closed cycle IVC→EVO at {first['rpm']:.0f} rpm, "
            f"p_IVC {first['p_ivc_kpa']:.0f} kPa, T_IVC {first['t_ivc_k']:.0f} K, "
            f"residual {first['residual_fraction']:.2f}, CMV {first['cmv']}"
        )
    )
    for _, header, _ in DEMO_COLUMNS:
        table.add_column(header, justify="right")
    for row in rows:
        table.add_row(*(fmt.format(row[key]) for key, _, fmt in DEMO_COLUMNS))
    console.print(table)
    console.print("*IMEP of the closed part of the cycle (∫p dV from IVC to EVO over V_d).")
    for cmv, r in cells.items():
        s = r.summary
        console.print(
            f"test cell, 2000 rpm / 200 kPa, CMV {cmv}: {s['cycles']} cycles, "
            f"COV_IMEP {s['cov_imep_pct']:.2f} %, LNV {s['lnv_imep']:.3f}, "
            f"MFB50 {s['mfb50_mean_deg']:.1f}° ± {s['mfb50_std_deg']:.1f}°, "
            f"10–90 {s['burn_10_90_mean_deg']:.1f}°, spark {r.operating_point['spark_btdc']:.1f}°"
        )
    for name, c in campaign.items():
        console.print(f"campaign {name}: {c['finished']} finished, {c['failed']} failed, "
                      f"{c['pending']} pending -> {c['export']}")
    print_maf_summary(maf["summary"], console)
    console.print(f"MAF sensor (demo campaigns only) -> {maf['sensor']}")
    from enginecal.sensors.maf import BUNDLED_SENSOR, MafSensor

    rep = MafSensor.load(BUNDLED_SENSOR).report
    console.print(
        f"bundled MAF sensor ({rep['n_reference_runs']} + {rep['n_ambient_runs']} runs): "
        f"{rep['reference']['structure']} / {rep['compensation']['structure']}, held-out runs "
        f"within ±5 %: {rep['reference_holdout']['within']:.1%} (reference ambient), "
        f"{rep['ambient_holdout']['within']:.1%} (0.7-1.3 atm)")
    for fig in figs + maf["figures"]:
        console.print(f"figure: {fig}")


def _sections(model: BaseModel, prefix: str = "") -> list[tuple[str, BaseModel]]:
    """(TOML section name, section model) for every section of a spec, depth first."""
    out: list[tuple[str, BaseModel]] = []
    for name in type(model).model_fields:
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            full = f"{prefix}{name}"
            if "sources" in type(value).model_fields:
                out.append((full, value))
            out.extend(_sections(value, f"{full}."))
    return out


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, tuple):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return "-" if value is None else str(value)


def _derived(section: BaseModel) -> list[tuple[str, Any]]:
    """Public properties of a section (SI values and derived quantities), by name."""
    out = []
    for cls in type(section).__mro__:
        for name, attr in vars(cls).items():
            if isinstance(attr, property) and not name.startswith(("_", "model_")):
                out.append((name, getattr(section, name)))
        if cls is BaseModel:
            break
    return sorted(set(out), key=lambda item: item[0])


def _print_spec_tables(spec: EngineSpec, console: Console) -> None:
    console.print(f"[bold]{spec.name}[/bold]  (spec hash {spec.spec_hash()[:12]})", markup=True)
    if spec.description:
        console.print(spec.description, markup=False, highlight=False)
    for name, section in _sections(spec):
        table = Table(title=Text(f"[{name}]", style="bold"), title_justify="left")
        table.add_column("key", no_wrap=True)
        table.add_column("value")
        table.add_column("unit", no_wrap=True)
        table.add_column("source")
        sources = getattr(section, "sources", None) or {}
        for field, info in type(section).model_fields.items():
            if field == "sources" or isinstance(getattr(section, field), BaseModel):
                continue
            extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
            table.add_row(
                field,
                _text(getattr(section, field)),
                str(extra.get("unit", "")),
                sources.get(field, ""),
            )
        console.print(table, markup=False)
        derived = [(k, v) for k, v in _derived(section) if not callable(v)]
        if derived:
            dtable = Table(title=Text(f"[{name}] derived values (SI)"), title_justify="left")
            dtable.add_column("property", no_wrap=True)
            dtable.add_column("value")
            for key, value in derived:
                dtable.add_row(key, _text(value))
            console.print(dtable, markup=False)
    console.print(f"valve overlap at event lift: {spec.valves.overlap_deg:g} deg CA")


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------


def user_error_lines(exc: ValueError) -> list[str]:
    """The one-line messages of a user-input error (one per problem)."""
    if isinstance(exc, EngineSpecError):
        return list(exc.lines)
    if isinstance(exc, ValidationError):
        return format_validation_error(exc)
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines or [type(exc).__name__]


def main(argv: Sequence[str] | None = None) -> None:
    """Run the CLI (argv: arguments without the program name; None = sys.argv[1:]).

    Exits the process: 0 on success, 2 with ``error: ...`` lines on stderr for bad input.
    """
    try:
        app(args=None if argv is None else list(argv), prog_name="enginecal")
    except ValueError as exc:  # EngineSpecError and pydantic ValidationError included
        if os.environ.get("ENGINECAL_TRACEBACK"):
            raise
        for line in user_error_lines(exc):
            typer.echo(f"error: {line}", err=True)
        sys.exit(USER_ERROR_EXIT_CODE)


if __name__ == "__main__":
    main()
