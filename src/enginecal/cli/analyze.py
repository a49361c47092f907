"""``enginecal analyze``: cylinder-pressure analysis of a measured file (any single cylinder)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from enginecal.cli._common import (
    EngineOpt,
    check_out,
    emit_json,
    json_scalar,
    kv_table,
    print_point_table,
)
from enginecal.errors import bad

__all__ = ["app"]

app = typer.Typer()

_ANALYZE_CYCLE_KEYS = [
    "cycle", "imep_gross_kpa", "imep_net_kpa", "pmep_kpa", "mfb10_deg", "mfb50_deg",
    "mfb90_deg", "burn_10_90_deg", "peak_pressure_bar", "peak_pressure_deg", "combustion",
]

# accepted ranges of the numeric options (checked before the file is read)
INDEX_RANGE = (1.05, 1.67)
RANGES = {
    "gamma": INDEX_RANGE,
    "rw_index": INDEX_RANGE,
    "peg_index": INDEX_RANGE,
    "map_kpa": (1.0, 1000.0),
    "tdc_offset_deg": (-720.0, 720.0),
    "spark_btdc": (-60.0, 90.0),
}
DEFAULT_GAMMA = 1.32
DEFAULT_RW_INDEX = 1.32
DEFAULT_PEG_INDEX = 1.32

_EPILOG = """
\b
Accepted files: CSV, Parquet or MDF4, one row (sample) per crank angle:
  cycle          integer cycle number (rows of a cycle in crank order)
  crank_deg      crank angle, deg: -360..360 or 0..720, increasing within a
                 cycle (one wrap 719.5 -> 0 allowed), uniform step <= 1 deg;
                 0 = firing TDC after subtracting --tdc-offset-deg (the
                 recorded angle of firing TDC: 360 for a 0..720 record that
                 starts at gas-exchange TDC)
  pressure_kpa   cylinder pressure, kPa (or pressure_bar, bar; pressure_pa, Pa)

Other column or channel names: --cycle-channel, --crank-channel,
--pressure-channel with --pressure-unit kPa|bar|Pa. A full cycle (720 deg)
gives net IMEP and PMEP; a trace covering -180..180 deg gives gross IMEP only.
Cycles with fewer samples than the others (a record cut short) are dropped and
counted.

Geometry of your engine: --bore-mm, --stroke-mm, --rod-mm, --compression-ratio,
or --geometry FILE.toml holding bore_mm, stroke_mm, rod_mm, compression_ratio
(options override the file), or --engine ENGINE.toml. With none of them the
bundled engine's geometry is used, and a warning says so.

\b
Example: a single-cylinder engine, 0..720 deg record, firing TDC at 360 deg:
  $ head -2 cell.csv
  cycle,crank_deg,pressure_bar
  1,0.0,1.013
  $ enginecal analyze cell.csv --bore-mm 79.5 --stroke-mm 95.5 --rod-mm 159 \\
      --compression-ratio 11 --tdc-offset-deg 360 --spark-btdc 22 --json
"""


def _checked(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    lo, hi = RANGES[name]
    if not (math.isfinite(value) and lo <= value <= hi):
        unit = {"map_kpa": " kPa", "tdc_offset_deg": " deg",
                "spark_btdc": " deg BTDC (negative: after TDC)"}.get(name, "")
        raise bad(name, f"{value:g}", f"a finite number from {lo:g} to {hi:g}{unit}")
    return float(value)


@app.command("analyze", epilog=_EPILOG)
def analyze(
    file: Annotated[Path, typer.Argument(help="Pressure file: CSV, Parquet or MDF4 (.mf4).")],
    fmt: Annotated[
        str | None, typer.Option("--format", help="csv | parquet | mdf (default: extension).")
    ] = None,
    bore_mm: Annotated[
        float | None, typer.Option("--bore-mm", help="Cylinder bore, mm.")] = None,
    stroke_mm: Annotated[
        float | None, typer.Option("--stroke-mm", help="Piston stroke, mm.")] = None,
    rod_mm: Annotated[
        float | None, typer.Option("--rod-mm", help="Connecting-rod length (centres), mm.")
    ] = None,
    compression_ratio: Annotated[
        float | None, typer.Option("--compression-ratio", help="Geometric compression ratio.")
    ] = None,
    geometry: Annotated[
        Path | None,
        typer.Option("--geometry", help="Geometry-only TOML: bore_mm, stroke_mm, rod_mm, "
                     "compression_ratio."),
    ] = None,
    engine: EngineOpt = None,
    cycle_channel: Annotated[
        str | None, typer.Option("--cycle-channel", help="Column or MDF channel of the cycle "
                                 "number (default cycle).")
    ] = None,
    crank_channel: Annotated[
        str | None, typer.Option("--crank-channel", help="Column or MDF channel of the crank "
                                 "angle in deg (default crank_deg).")
    ] = None,
    pressure_channel: Annotated[
        str | None, typer.Option("--pressure-channel", help="Column or MDF channel of the "
                                 "pressure (default pressure_kpa, pressure_bar, pressure_pa).")
    ] = None,
    pressure_unit: Annotated[
        str | None, typer.Option("--pressure-unit", help="kPa | bar | Pa: unit of the pressure "
                                 "column (default: from its name).")
    ] = None,
    gamma: Annotated[
        float, typer.Option("--gamma", help="Ratio of specific heats of the apparent heat "
                            "release, 1.05..1.67.")
    ] = DEFAULT_GAMMA,
    rw_index: Annotated[
        float, typer.Option("--rw-index", help="Polytropic index of the Rassweiler-Withrow "
                            "mass fraction burned, 1.05..1.67.")
    ] = DEFAULT_RW_INDEX,
    peg: Annotated[str, typer.Option("--peg", help="Pegging: none | map | polytropic.")] = "none",
    peg_index: Annotated[
        float, typer.Option("--peg-index", help="Polytropic index of --peg polytropic "
                            "(fit over -100..-60 deg), 1.05..1.67.")
    ] = DEFAULT_PEG_INDEX,
    map_kpa: Annotated[
        float | None, typer.Option("--map-kpa", help="Manifold pressure, kPa, for --peg map "
                                   "(pressure at intake BDC).")
    ] = None,
    tdc_offset_deg: Annotated[
        float, typer.Option("--tdc-offset-deg", help="Recorded crank angle of firing TDC, deg.")
    ] = 0.0,
    spark_btdc: Annotated[
        float | None, typer.Option("--spark-btdc", help="Spark advance, deg before TDC "
                                   "(positive before TDC).")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Also save the JSON result to this .json file.")
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON object: geometry, warnings, summary, "
                           "cycles.")
    ] = False,
) -> None:
    """Cylinder-pressure analysis of a measured file: IMEP, PMEP, COV, MFB, burn durations.

    Works for any single cylinder: give its geometry. Implausible input (a TDC offset
    missing, a spark advance of the wrong sign, motored cycles, cycles stitched across a
    block boundary, incomplete cycles) is reported as warning lines on stderr and in the
    JSON "warnings".
    """
    import numpy as np

    from enginecal.analysis.checks import plausibility_warnings
    from enginecal.analysis.geometry import resolve_geometry
    from enginecal.analysis.io import read_pressure_file
    from enginecal.analysis.pressure import analyze_cycles
    from enginecal.io import json_safe, write_json

    # every option is checked before any file is read
    peg_key = peg.strip().lower()
    if peg_key not in ("none", "map", "polytropic"):
        raise bad("peg", repr(peg), "none, map or polytropic")
    for name, value in (("gamma", gamma), ("rw_index", rw_index),
                        ("peg_index", peg_index), ("map_kpa", map_kpa),
                        ("tdc_offset_deg", tdc_offset_deg), ("spark_btdc", spark_btdc)):
        _checked(name, value)
    if peg_key == "map" and map_kpa is None:
        raise bad("map_kpa", "missing", "a manifold pressure in kPa is needed for --peg map")
    check_out(out, "out", inputs=[file, geometry, engine], suffixes=[".json"])
    geo, info = resolve_geometry(bore_mm=bore_mm, stroke_mm=stroke_mm, rod_mm=rod_mm,
                                 compression_ratio=compression_ratio, geometry_file=geometry,
                                 engine_file=engine)
    data = read_pressure_file(
        file, fmt, cycle_channel=cycle_channel, crank_channel=crank_channel,
        pressure_channel=pressure_channel, pressure_unit=pressure_unit,
    )
    kw = dict(gamma=gamma, polytropic_n=rw_index, peg_polytropic_n=peg_index,
              peg=None if peg_key == "none" else peg_key,
              map_pa=None if map_kpa is None else map_kpa * 1e3)
    per_cycle, summary = analyze_cycles(
        data["cycle"], data["crank_deg"], data["pressure_pa"], geo,
        tdc_offset_deg=tdc_offset_deg,
        spark_deg=None if spark_btdc is None else -spark_btdc, **kw,
    )
    if not per_cycle:
        raise bad("cycle", "no complete cycle", "at least one cycle with the typical length")
    warnings = [] if info.announcement is None else [
        {"code": "bundled_geometry", "message": info.announcement}]
    warnings += plausibility_warnings(data, per_cycle, summary, geo,
                                      tdc_offset_deg=tdc_offset_deg, spark_btdc=spark_btdc,
                                      analysis_kw=kw)
    cycles = [
        {"cycle": json_scalar(r["cycle"]),
         **{k: json_scalar(v) for k, v in r.items() if not isinstance(v, np.ndarray)}}
        for r in per_cycle
    ]
    body = {
        "file": str(file),
        "geometry": info.as_dict(),
        "options": {"gamma": gamma, "rw_index": rw_index, "peg": peg_key,
                    "peg_index": peg_index, "map_kpa": map_kpa,
                    "tdc_offset_deg": tdc_offset_deg, "spark_btdc": spark_btdc},
        "warnings": [w["message"] for w in warnings],
        "summary": {k: json_scalar(v) for k, v in summary.items()},
        "cycles": cycles,
    }
    body = json_safe(body)
    if out is not None:
        write_json(out, body, format="enginecal.pressure_analysis", version=1, field="out")
    for w in warnings:
        typer.echo(f"warning: {w['message']}", err=True)
    if as_json:
        emit_json(body)
        return
    src = info.source + (f" {info.path}" if info.path else "") + (
        f" ({info.engine})" if info.engine else "")
    geometry_rows = [("geometry", src), ("bore_mm", info.bore_mm), ("stroke_mm", info.stroke_mm),
                     ("rod_mm", info.rod_mm), ("compression_ratio", info.compression_ratio)]
    kv_table(f"{file.name}: {summary['cycles']} cycles",
             [*geometry_rows, *((k, ", ".join(map(str, v)) if isinstance(v, list) else v)
                                for k, v in summary.items())], headers=("summary", "value"))
    shown = cycles if len(cycles) <= 6 else [*cycles[:3], *cycles[-3:]]
    title = "cycles" if len(cycles) <= 6 else "first and last cycles"
    print_point_table(title, shown, _ANALYZE_CYCLE_KEYS)
