"""``enginecal transient`` and ``enginecal com build``: the engine in transient, the COM.

``transient`` runs a scenario (bundled name or TOML file) on the high-fidelity transient plant
or on the control-oriented model, one row per engine cycle; ``--out`` writes the trajectory as
Parquet, CSV or MDF4 (``.mf4``, what INCA and MDA open) and a figure next to it. Torque-demand
segments are run open loop through the COM's static inverse (feed-forward).

``com build`` fits the control-oriented model to steady high-fidelity data (collected here, or
read with ``--data``) and saves it as JSON.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Annotated

import typer

from enginecal.cli._common import (
    EngineOpt,
    JsonOpt,
    check_out,
    emit_json,
    kv_table,
    load_spec,
)
from enginecal.errors import bad

__all__ = ["SUMMARY_COLUMNS", "app", "com_app"]

app = typer.Typer()
com_app = typer.Typer(help="The control-oriented model (chapter 6): build it.")
app.add_typer(com_app, name="com")

SUMMARY_COLUMNS = ("rpm", "torque_nm", "map_kpa", "residual_fraction", "air_mg_per_cyl",
                   "nox_g_per_s", "throttle_deg", "icl_atdc", "ecl_btdc", "spark_btdc", "cmv",
                   "throttle_deg_cmd", "icl_atdc_cmd", "ecl_btdc_cmd", "spark_btdc_cmd",
                   "cmv_cmd")
"""Columns whose final values the ``--json`` summary carries."""

TRAJECTORY_SUFFIXES = (".parquet", ".mf4", ".csv")
MAX_CYCLES = 20000


def _columns(rows: list[dict]) -> dict[str, list[float]]:
    keys: list[str] = []
    for r in rows:
        for k in r:
            if k not in keys and k != "scenario_wall_time_s":
                keys.append(k)
    return {k: [float(r.get(k, math.nan)) for r in rows] for k in keys}


def _figure(path: Path, cols: dict, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from enginecal.io import atomic_path

    t = cols["time_s"]
    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    ax[0, 0].plot(t, cols["torque_nm"], label="brake torque")
    if "torque_demand_nm" in cols and any(math.isfinite(v) for v in cols["torque_demand_nm"]):
        ax[0, 0].plot(t, cols["torque_demand_nm"], "--", label="demand")
    ax[0, 0].set_ylabel("torque [N m]")
    ax[0, 0].legend()
    ax[0, 1].plot(t, cols["map_kpa"])
    ax[0, 1].set_ylabel("MAP [kPa]")
    ax[1, 0].plot(t, cols["rpm"])
    ax[1, 0].set_ylabel("speed [rpm]")
    for k, style in (("throttle_deg", "-"), ("icl_atdc", "-"), ("ecl_btdc", "-"),
                     ("spark_btdc", "-")):
        ax[1, 1].plot(t, cols[k], style, label=k)
    ax[1, 1].set_ylabel("actuators [deg]")
    ax[1, 1].legend(fontsize=8)
    for a in ax[1]:
        a.set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path, "figure") as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


@app.command("transient")
def transient(
    scenario: Annotated[str, typer.Option("--scenario", metavar="NAME|FILE.toml",
                                          help="A bundled scenario name or a TOML file.")],
    plant: Annotated[str, typer.Option("--plant", metavar="hifi|com",
                                       help="hifi: the high-fidelity engine; com: the "
                                            "control-oriented model.")] = "com",
    out: Annotated[Path | None, typer.Option(
        "--out", metavar="PATH",
        help="Trajectory file, .parquet | .mf4 | .csv (one row per engine cycle); a figure "
             "<stem>.png is written next to it.")] = None,
    figure: Annotated[Path | None, typer.Option("--figure", metavar="PATH.png",
                                                help="Figure file (default: next to --out).")]
    = None,
    com_file: Annotated[Path | None, typer.Option(
        "--com", metavar="PATH", help="COM file (default: the bundled one).")] = None,
    max_cycles: Annotated[int, typer.Option("--max-cycles", metavar="N",
                                            help=f"Stop after N cycles, 1..{MAX_CYCLES}.")]
    = MAX_CYCLES,
    engine: EngineOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Run a transient scenario cycle by cycle on the high-fidelity engine or the COM.

    Columns (one row per engine cycle): cycle, time_s, rpm, torque_nm, map_kpa,
    residual_fraction, air_mg_per_cyl, nox_g_per_s, fuel_flow_kg_per_h, the actual actuator
    positions throttle_deg, icl_atdc [deg ATDC], ecl_btdc [deg BTDC], spark_btdc, cmv
    (0 unblocked .. 1 blocked) and their commands *_cmd, torque_demand_nm, segment.

    \b
    Examples:
      enginecal transient --plant com --scenario throttle_step_1500 --json
      enginecal transient --plant hifi --scenario cam_step_2000 --out work/cam.parquet
      enginecal transient --plant hifi --scenario my_steps.toml --out work/steps.mf4
    """
    from enginecal.control.scenario import load_scenario

    if plant not in ("hifi", "com"):
        raise bad("plant", plant, "hifi | com")
    if not 1 <= max_cycles <= MAX_CYCLES:
        raise bad("max-cycles", max_cycles, f"1..{MAX_CYCLES}")
    sc = load_scenario(scenario)
    inputs = [Path(scenario)] if scenario.endswith(".toml") else []
    if engine is not None:
        inputs.append(engine)
    if com_file is not None:
        inputs.append(com_file)
    check_out(out, "out", inputs=inputs, suffixes=TRAJECTORY_SUFFIXES)
    if figure is None and out is not None:
        figure = Path(out).with_suffix(".png")
    check_out(figure, "figure", inputs=inputs + ([out] if out else []), suffixes=(".png",))
    spec = load_spec(engine)
    sc.check_against(spec)
    t0 = time.perf_counter()
    rows = run_transient(sc, plant, spec, com_file, max_cycles)
    wall = time.perf_counter() - t0
    cols = _columns(rows)
    if out is not None:
        from enginecal.io import write_table

        write_table(out, cols, "out", metadata={"plant": plant, "scenario": sc.name,
                                                "engine": spec.name})
    if figure is not None:
        _figure(figure, cols, f"{sc.name} on the {plant} plant")
    final = {k: cols[k][-1] for k in SUMMARY_COLUMNS if k in cols}
    summary = {"plant": plant, "scenario": sc.name, "cycles": len(rows),
               "wall_time_s": wall, "simulated_time_s": cols["time_s"][-1], "final": final}
    if out is not None:
        summary["out"] = str(out)
    if figure is not None:
        summary["figure"] = str(figure)
    if json_out:
        emit_json(summary)
        return
    kv_table(f"{sc.name} on the {plant} plant: {len(rows)} cycles in "
             f"{wall:.1f} s", final.items())


def run_transient(sc, plant: str, spec, com_file=None, max_cycles: int = MAX_CYCLES) -> list:
    """Rows of a scenario on a plant ("hifi" | "com"), torque demands by COM feed-forward."""
    from enginecal.control.com import load_com
    from enginecal.control.com_plant import ComPlant, com_feedforward
    from enginecal.control.scenario import RecordingPlant, make_load, run_scenario
    from enginecal.engines.sections_transient import transient_sections

    sections = transient_sections(spec)
    com = None
    if plant == "com" or sc.needs_torque_demand:
        com = load_com(com_file)
    controller = com_feedforward(com) if sc.needs_torque_demand else None
    if plant == "com":
        init = sc.initial
        start = {"rpm": init.rpm, "throttle_deg": init.throttle_deg, "bmep_kpa": init.bmep_kpa,
                 "spark_btdc": init.spark_btdc, "icl_atdc": init.icl_atdc,
                 "ecl_btdc": init.ecl_btdc, "cmv": init.cmv}
        p0 = ComPlant(com, start, None, sections)
        load = make_load(sc, p0.start_torque_nm)
        the_plant = ComPlant(com, start, load, sections)
    else:
        from enginecal.sim.engine import Engine, SimulationOptions, run_operating_point
        from enginecal.sim.transient import TransientEngine

        # the start converged tighter than the steady default (0.5 %/cycle), which leaves a
        # part-load point up to ~2 % from its periodic state: the plant would drift there first
        eng = Engine(spec, SimulationOptions(tolerance=1e-3, max_cycles=40))
        op = sc.initial.operating_point(spec)
        sol = run_operating_point(eng, op)
        load = make_load(sc, sol.outputs["torque_nm"])
        the_plant = TransientEngine(eng, op, load=load, sections=sections, solution=sol)
    n = [0]

    class _Stop(Exception):
        pass

    def progress(row):
        n[0] += 1
        if n[0] >= max_cycles:
            raise _Stop

    rec = RecordingPlant(the_plant)
    try:
        run_scenario(sc, rec, controller, progress)
    except _Stop:
        pass
    return rec.rows


@com_app.command("build")
def com_build(
    out: Annotated[Path, typer.Option("--out", metavar="PATH.json",
                                      help="COM file to write.")] = Path("work/com.json"),
    data: Annotated[Path | None, typer.Option(
        "--data", metavar="PATH", help="Steady high-fidelity runs (.parquet/.csv) to fit on; "
                                       "default: collect them now.")] = None,
    n: Annotated[int, typer.Option("--n", metavar="N",
                                   help="Steady points of the broad plan, 50..2000.")] = 240,
    n_dense: Annotated[int, typer.Option(
        "--n-dense", metavar="N", help="Steady points of the dense part-load plan, 0..2000.")]
    = 100,
    n_fine: Annotated[int, typer.Option(
        "--n-fine", metavar="N", help="Steady points of the second, finely settled dense "
        "plan, 0..2000.")] = 300,
    maps: Annotated[Path | None, typer.Option(
        "--maps", metavar="PATH", help="Set-point maps (maps.parquet of `enginecal calibrate`): "
        "with them, --n-ff more points where the feed-forward runs (a first fit sets their "
        "throttle; docs/design.md §6.5).")] = None,
    n_ff: Annotated[int, typer.Option(
        "--n-ff", metavar="N", help="Points of the feed-forward plan (with --maps), "
        "0..2000.")] = 200,
    save_data: Annotated[Path | None, typer.Option(
        "--save-data", metavar="PATH", help="Also write the collected runs (.parquet).")] = None,
    seed: Annotated[int, typer.Option("--seed", metavar="N", help="Seed of plan and fit.")] = 0,
    engine: EngineOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Fit the control-oriented model (throttle area polynomial, manifold constant, networks
    for air flow, torque, residual fraction, bsfc and NOx) to the high-fidelity engine.

    \b
    Examples:
      enginecal com build --n 240 --n-dense 100 --out work/com.json --save-data work/runs.parquet
      enginecal com build --data work/com_runs.parquet --out work/com.json --json
    """
    from enginecal.control.com_data import collect_com_dataset
    from enginecal.control.com_fit import fit_com
    from enginecal.io import read_table, write_table

    if not 50 <= n <= 2000:
        raise bad("n", n, "50..2000")
    if not 0 <= n_dense <= 2000:
        raise bad("n-dense", n_dense, "0..2000")
    if not 0 <= n_fine <= 2000:
        raise bad("n-fine", n_fine, "0..2000")
    if not 0 <= n_ff <= 2000:
        raise bad("n-ff", n_ff, "0..2000")
    if maps is not None:
        from enginecal.io import check_input_file

        check_input_file(maps, "maps")
    inputs = [p for p in (data, engine) if p is not None]
    check_out(out, "out", inputs=inputs, suffixes=(".json",))
    check_out(save_data, "save-data", inputs=[*inputs, out], suffixes=(".parquet",))
    spec = load_spec(engine)
    t0 = time.perf_counter()
    if data is not None:
        cols = read_table(data, "data")
    else:
        cols = collect_com_dataset(spec, n=n, n_dense=n_dense, n_fine=n_fine, seed=seed)
        if maps is not None:
            from enginecal.control.com_data import with_feedforward_plan

            cols = with_feedforward_plan(spec, cols, maps, n=n_ff, seed=seed)
        if save_data is not None:
            write_table(save_data, cols, "save-data")
    com = fit_com(spec, cols, seed=seed)
    com.save(out)
    summary = {"out": str(out), "rows": com.info["rows"], "wall_time_s":
               time.perf_counter() - t0, "throttle_fit_rel_rms":
               com.info["throttle_fit"]["rel_rms"],
               "networks": {k: {"structure": v["structure"], "rel_rmse": v["rel_rmse"]}
                            for k, v in com.info["networks"].items()}}
    if json_out:
        emit_json(summary)
        return
    kv_table(f"COM written to {out}", [
        ("rows", summary["rows"]), ("throttle area rel. rms", summary["throttle_fit_rel_rms"]),
        *((f"{k} network rel. rmse", v["rel_rmse"]) for k, v in summary["networks"].items())])
