"""``enginecal simulate``, ``enginecal wot`` and ``enginecal testcell``: run the engine model."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from enginecal.cli._common import (
    CmvOpt,
    EclOpt,
    EngineOpt,
    IclOpt,
    json_scalar,
    print_point_table,
    spark_value,
    text_value,
)
from enginecal.engines.spec import load_engine

__all__ = ["app"]

app = typer.Typer()


@app.command("simulate")
def simulate(
    rpm: Annotated[float, typer.Option("--rpm", help="Engine speed [rev/min], 500..7000.")],
    engine: EngineOpt = None,
    throttle_dia_cm: Annotated[
        float | None, typer.Option("--throttle-dia-cm", help="Equivalent throttle diameter [cm].")
    ] = None,
    bmep_kpa: Annotated[
        float | None, typer.Option("--bmep-kpa", help="Target BMEP [kPa] (throttle solved).")
    ] = None,
    icl_atdc: IclOpt = None,
    ecl_btdc: EclOpt = None,
    spark_btdc: Annotated[
        str, typer.Option("--spark-btdc", help="Spark advance [deg BTDC] or 'mbt'.")
    ] = "mbt",
    cmv: CmvOpt = "unblocked",
    p_amb_kpa: Annotated[float, typer.Option("--p-amb-kpa", help="Ambient pressure.")] = 101.325,
    t_amb_k: Annotated[float, typer.Option("--t-amb-k", help="Ambient temperature.")] = 298.15,
    traces: Annotated[
        Path | None, typer.Option("--traces", help="Write crank-angle traces (Parquet).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """One converged operating point of the high-fidelity engine (docs/design.md §6.1 outputs)."""
    from enginecal.sim.engine import Engine, run_operating_point
    from enginecal.sim.operating_point import OUTPUT_KEYS, OperatingPoint

    spec = load_engine(engine)
    op = OperatingPoint(
        rpm=rpm, throttle_dia_cm=throttle_dia_cm, bmep_kpa=bmep_kpa, icl_atdc=icl_atdc,
        ecl_btdc=ecl_btdc, spark_btdc=spark_value(spark_btdc), cmv=cmv, p_amb_kpa=p_amb_kpa,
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
        table.add_row(k, text_value(v))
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
    engine: EngineOpt = None,
    rpm: Annotated[
        str, typer.Option("--rpm", help="START:STOP:STEP or one speed [rev/min].")
    ] = "1000:6500:500",
    icl_atdc: IclOpt = None,
    ecl_btdc: EclOpt = None,
    cmv: CmvOpt = "unblocked",
    as_json: Annotated[bool, typer.Option("--json", help="Print {'points': [...]}.")] = False,
) -> None:
    """Full-load (WOT) curve at MBT spark: torque, power, η_v, ... per speed."""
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
    print_point_table(
        f"{spec.name}: full load (WOT, MBT spark)", rows,
        ["rpm", "spark_btdc", "torque_nm", "power_kw", "bmep_kpa", "vol_eff", "bsfc_g_per_kwh",
         "residual_fraction", "burn_10_90_deg", "exhaust_temp_k", "converged"],
    )


@app.command("testcell")
def testcell(
    rpm: Annotated[float, typer.Option("--rpm", help="Engine speed [rev/min], 500..7000.")],
    engine: EngineOpt = None,
    throttle_dia_cm: Annotated[
        float | None, typer.Option("--throttle-dia-cm", help="Equivalent throttle diameter [cm].")
    ] = None,
    bmep_kpa: Annotated[
        float | None, typer.Option("--bmep-kpa", help="Target BMEP [kPa] (throttle solved).")
    ] = None,
    icl_atdc: IclOpt = None,
    ecl_btdc: EclOpt = None,
    spark_btdc: Annotated[
        str, typer.Option("--spark-btdc", help="Spark advance [deg BTDC] or 'mbt'.")
    ] = "mbt",
    cmv: CmvOpt = "unblocked",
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
    from enginecal.sim.engine import Engine
    from enginecal.sim.operating_point import OperatingPoint
    from enginecal.sim.variability import run_test_cell, write_test_cell

    spec = load_engine(engine)
    op = OperatingPoint(
        rpm=rpm, throttle_dia_cm=throttle_dia_cm, bmep_kpa=bmep_kpa, icl_atdc=icl_atdc,
        ecl_btdc=ecl_btdc, spark_btdc=spark_value(spark_btdc), cmv=cmv, p_amb_kpa=p_amb_kpa,
        t_amb_k=t_amb_k,
    ).check_against(spec)
    if out is not None and out.suffix.lower() != ".parquet":
        raise ValueError(f"out: {str(out)!r}: the file must end in .parquet")
    result = run_test_cell(Engine(spec), op, cycles=cycles, seed=seed)
    if out is not None:
        write_test_cell(result, out)
    summary = {k: json_scalar(v) for k, v in result.summary.items() if not hasattr(v, "__len__")
               or isinstance(v, str)}
    point = {k: json_scalar(v) for k, v in result.operating_point.items()}
    if as_json:
        typer.echo(json.dumps({"summary": summary, "operating_point": point}, indent=2))
        return
    table = Table(title=f"{spec.name}: virtual test cell, {cycles} cycles, seed {seed}")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for k, v in [*point.items(), *summary.items()]:
        table.add_row(k, text_value(v))
    Console().print(table)
