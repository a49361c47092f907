"""``enginecal analyze``: cylinder-pressure analysis of a measured file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from enginecal.cli._common import EngineOpt, json_scalar, print_point_table, text_value
from enginecal.engines.spec import load_engine

__all__ = ["app"]

app = typer.Typer()

_ANALYZE_CYCLE_KEYS = [
    "cycle", "imep_gross_kpa", "imep_net_kpa", "pmep_kpa", "mfb10_deg", "mfb50_deg",
    "mfb90_deg", "burn_10_90_deg", "peak_pressure_bar", "peak_pressure_deg",
]


@app.command("analyze")
def analyze(
    file: Annotated[Path, typer.Argument(help="Pressure file: CSV, Parquet or MDF4 (.mf4).")],
    fmt: Annotated[
        str | None, typer.Option("--format", help="csv | parquet | mdf (default: extension).")
    ] = None,
    engine: EngineOpt = None,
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
        {"cycle": json_scalar(r["cycle"]),
         **{k: json_scalar(v) for k, v in r.items() if not isinstance(v, np.ndarray)}}
        for r in per_cycle
    ]
    if as_json:
        out = {"summary": {k: json_scalar(v) for k, v in summary.items()}, "cycles": cycles}
        typer.echo(json.dumps(out, indent=2))
        return
    table = Table(title=f"{file.name}: {summary['cycles']} cycles ({spec.name})")
    table.add_column("summary")
    table.add_column("value", justify="right")
    for k, v in summary.items():
        table.add_row(k, text_value(v))
    Console().print(table)
    shown = cycles if len(cycles) <= 6 else [*cycles[:3], *cycles[-3:]]
    title = "cycles" if len(cycles) <= 6 else "first and last cycles"
    print_point_table(title, shown, _ANALYZE_CYCLE_KEYS)
