"""CLI: ``enginecal sensor maf build|predict`` and ``enginecal sensor burn build``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from enginecal.cli._common import (
    CmvOpt,
    EngineOpt,
    JsonOpt,
    PAmbOpt,
    SeedOpt,
    TAmbOpt,
    check_out,
    check_seed,
    emit_json,
    finite,
    kv_table,
)
from enginecal.errors import bad, show_value

if TYPE_CHECKING:
    from rich.console import Console

__all__ = ["app", "maf_summary", "print_maf_summary", "sensor_app"]

app = typer.Typer()
sensor_app = typer.Typer(help="Virtual sensors: MAF with ambient compensation, burn duration.",
                         no_args_is_help=True)
maf_app = typer.Typer(help="Virtual air-flow sensor (dissertation ch. 3, Fig. 3-7).",
                      no_args_is_help=True)
burn_app = typer.Typer(help="Virtual 10-90 % burn-duration sensor (§4.3, Fig. 4-2).",
                       no_args_is_help=True)
sensor_app.add_typer(maf_app, name="maf")
sensor_app.add_typer(burn_app, name="burn")
app.add_typer(sensor_app, name="sensor")


@maf_app.command("build")
def maf_build(
    store: Annotated[list[Path], typer.Option(
        "--store", help="Campaign store(s) or exports; repeat. Runs at p_amb = 101.325 kPa "
        "train the reference network, the others the compensation.")],
    out: Annotated[Path, typer.Option("--out", help="Sensor file (.json).")] = Path(
        "work/maf_sensor.json"),
    engine: EngineOpt = None,
    seed: SeedOpt = 0,
    restarts: Annotated[int, typer.Option("--restarts")] = 5,
    epochs: Annotated[int, typer.Option("--epochs")] = 300,
    start: Annotated[int, typer.Option("--start", help="First hidden size (reference).")] = 4,
    max_hidden: Annotated[int, typer.Option("--max-hidden", help="Largest hidden size.")] = 30,
    temperature_exponent: Annotated[float | None, typer.Option(
        "--temperature-exponent", help="n of ṁ ∝ (T_ref/T)^n; default: measured on the "
        "engine (9 high-fidelity runs at T_ref ± 30 K).")] = None,
    figures: Annotated[Path | None, typer.Option(
        "--figures", help="Folder for the §3.6 figures.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Build the virtual MAF sensor (Fig. 3-7) from MAF campaigns.

    The sensor file never replaces a store and is written atomically. Example:

    \b
        enginecal sensor maf build --store work/ref.sqlite --store work/amb.sqlite \\
            --out work/maf_sensor.json --json
    """
    from enginecal.cli._common import load_spec
    from enginecal.io import check_input_file
    from enginecal.sensors.maf import (
        MAF_INPUTS,
        build_maf_sensor,
        parity_figures,
        plot_maf_figures,
    )
    from enginecal.sensors.runs import read_runs

    _check_build_options(seed, restarts, epochs, start, max_hidden)
    if temperature_exponent is not None:
        finite("temperature_exponent", temperature_exponent, "a number within 0..2")
        if not 0.0 <= temperature_exponent <= 2.0:
            raise bad("temperature_exponent", f"{temperature_exponent:g}",
                      "a number within 0..2 (1 = ideal gas)")
    for s in store:
        check_input_file(s, "store")
    check_out(out, "out", inputs=list(store), suffixes=[".json"])
    if figures is not None:
        if figures.exists() and not figures.is_dir():
            raise bad("figures", repr(str(figures)), "is a file: a folder is needed")
        check_out(figures / "maf_fig3-12_air_flow_vs_speed.png", "figures")
    spec = load_spec(engine)
    runs, counts = read_runs(store, require=[*MAF_INPUTS, "p_amb_kpa", "air_flow_kg_per_h"])
    check_spec(counts, spec)
    sensor = build_maf_sensor(runs, displacement_m3=spec.geometry.displacement_m3, seed=seed,
                              n_restarts=restarts, max_epochs=epochs, start=start,
                              max_hidden=max_hidden)
    sensor.report["runs"] = counts
    if temperature_exponent is None:
        sensor.calibrate_temperature(spec)
    else:
        sensor.temperature_exponent = float(temperature_exponent)
    sensor.save(out)
    if figures is not None:
        plot_maf_figures(sensor, figures, runs=runs)
        parity_figures(sensor, runs, figures)
    summary = maf_summary(sensor)
    if as_json:
        emit_json(summary)
        return
    print_maf_summary(summary)
    typer.echo(f"sensor -> {out}")


def _check_build_options(seed: int, restarts: int, epochs: int, start: int | None = None,
                         max_hidden: int | None = None) -> None:
    check_seed(seed)
    for name, v in (("restarts", restarts), ("epochs", epochs), ("start", start),
                    ("max_hidden", max_hidden)):
        if v is not None and v < 1:
            raise bad(name, f"{v}", "must be an integer >= 1")
    if start is not None and max_hidden is not None and max_hidden < start:
        raise bad("max_hidden", f"{max_hidden}", f"must be >= --start ({start})")


def check_spec(counts: dict, spec) -> None:
    """Refuse campaign runs of another engine (their rows carry the spec hash)."""
    hashes = counts.get("spec_hashes")
    if hashes and hashes != [spec.spec_hash()]:
        raise ValueError(f"store: spec hash {', '.join(h[:12] for h in hashes)}: the runs are "
                         f"not of engine {spec.name!r} ({spec.spec_hash()[:12]}); pass its "
                         "--engine")


def maf_summary(sensor) -> dict:
    """Structures, train/test/held-out errors of a built MAF sensor (for print or JSON)."""
    r = sensor.report
    s = {"reference_structure": sensor.reference.structure_,
         "reference_criterion_met": r["reference"]["criterion_met"],
         "reference_train_rmse_ve": r["reference"]["train_rmse"],  # speed-density η_sd [-]
         "reference_test_rmse_ve": r["reference"]["test_rmse"],
         "reference_test_within_5pct": r["reference"]["test_within_5pct"],
         "reference_holdout_within_5pct": r["reference_holdout"]["within"],
         "reference_holdout_rmse_kg_per_h": r["reference_holdout"]["rmse"]}
    if sensor.compensation is not None:
        s |= {"compensation_structure": sensor.compensation.structure_,
              "compensation_criterion_met": r["compensation"]["criterion_met"],
              "compensation_test_within_5pct": r["compensation"]["test_within_5pct"],
              "ambient_holdout_within_5pct": r["ambient_holdout"]["within"],
              "ambient_holdout_rmse_kg_per_h": r["ambient_holdout"]["rmse"],
              "ambient_holdout_within_5pct_similarity_only":
                  r["ambient_holdout_similarity_only"]["within"],
              "ambient_holdout_within_5pct_without_ambient_handling":
                  r["ambient_holdout_no_ambient_handling"]["within"]}
    s["temperature_exponent"] = sensor.temperature_exponent
    s["runs"] = r.get("runs")
    return s


def print_maf_summary(summary: dict, console: Console | None = None) -> None:
    """Print :func:`maf_summary` as a quantity / value table."""
    kv_table("virtual MAF sensor (Fig. 3-7)", summary.items(), out=console)


@maf_app.command("predict")
def maf_predict(
    rpm: Annotated[float, typer.Option("--rpm", help="Engine speed [rev/min].")],
    icl_atdc: Annotated[float, typer.Option(
        "--icl-atdc", help="Intake cam centreline [deg ATDC gas exchange].")],
    ecl_btdc: Annotated[float, typer.Option(
        "--ecl-btdc", help="Exhaust cam centreline [deg BTDC gas exchange].")],
    map_kpa: Annotated[float, typer.Option("--map-kpa", help="Manifold pressure [kPa].")],
    cmv: CmvOpt,
    p_amb_kpa: PAmbOpt = 101.325,
    t_amb_k: TAmbOpt = 298.15,
    sensor_path: Annotated[Path | None, typer.Option(
        "--sensor", help="Sensor file (default: work/maf_sensor.json if it exists, else the "
        "bundled sensor of the default engine).")] = None,
    allow_outside: Annotated[bool, typer.Option(
        "--allow-outside-domain", help="Evaluate a point outside the sensor's validity domain "
        "(flagged in_domain false) instead of refusing it.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Virtual cylinder air flow [kg/h] at one operating point.

    Every input is checked against the sensor's validity domain (the networks' training data,
    the ambient-temperature range of the correction); a point outside is refused unless
    --allow-outside-domain is given. Example:

    \b
        enginecal sensor maf predict --rpm 2000 --icl-atdc 115 --ecl-btdc 111 \\
            --map-kpa 60 --cmv blocked --p-amb-kpa 85 --t-amb-k 310 --json
    """
    from enginecal.sensors.maf import BUNDLED_SENSOR, MafSensor

    for name, v in (("rpm", rpm), ("icl_atdc", icl_atdc), ("ecl_btdc", ecl_btdc),
                    ("map_kpa", map_kpa), ("p_amb_kpa", p_amb_kpa), ("t_amb_k", t_amb_k)):
        finite(name, v)
    for name, v in (("rpm", rpm), ("map_kpa", map_kpa), ("p_amb_kpa", p_amb_kpa),
                    ("t_amb_k", t_amb_k)):
        if v <= 0.0:
            raise bad(name, f"{v:g}", "must be > 0")
    if cmv not in ("unblocked", "blocked"):
        raise bad("cmv", show_value(cmv), "allowed 'unblocked' or 'blocked'")
    if sensor_path is None:
        local = Path("work/maf_sensor.json")
        sensor_path = local if local.is_file() else BUNDLED_SENSOR
    sensor = MafSensor.load(sensor_path)
    point = {"rpm": rpm, "icl_atdc": icl_atdc, "ecl_btdc": ecl_btdc, "map_kpa": map_kpa,
             "cmv": cmv, "p_amb_kpa": p_amb_kpa, "t_amb_k": t_amb_k}
    reason = sensor.domain_reasons(point)[0]
    if reason and not allow_outside:
        raise bad("point", reason, "outside the sensor's validity domain "
                  "(--allow-outside-domain to evaluate it anyway)")
    c = sensor.components(rpm, icl_atdc, ecl_btdc, map_kpa, cmv, p_amb_kpa, t_amb_k)
    res = {"air_flow_kg_per_h": float(c["air_flow_kg_per_h"][0]),
           "reference_kg_per_h": float(c["reference"][0]),
           "pressure_similarity_kg_per_h": float(c["similarity"][0]),
           "compensation_factor": float(c["compensation"][0]),
           "temperature_factor": float(c["temperature"][0]),
           "in_domain": bool(c["in_domain"][0]), "sensor": str(sensor_path)}
    if reason:
        res["domain_reason"] = reason
    if as_json:
        emit_json(res)
        return
    typer.echo(f"air_flow_kg_per_h = {res['air_flow_kg_per_h']:.3f}"
               + ("" if res["in_domain"] else "  (outside the sensor's validity domain)")
               + f"  [sensor {sensor_path}]")


@burn_app.command("build")
def burn_build(
    store: Annotated[list[Path], typer.Option(
        "--store", help="Reference-ambient campaign store(s) or exports; repeat (plan burn, "
        "and maf_reference for the MBT runs).")],
    out: Annotated[Path, typer.Option("--out")] = Path("work/burn_sensor.json"),
    seed: SeedOpt = 0,
    restarts: Annotated[int, typer.Option("--restarts")] = 5,
    epochs: Annotated[int | None, typer.Option(
        "--epochs", help="LM epochs per network [default: 300; 1000 with --cascade]")] = None,
    cascade: Annotated[bool, typer.Option(
        "--cascade", help="A residual-fraction committee feeding a committee of six burn "
        "networks (the bundled sensor; the runs need residual_fraction; docs/design.md "
        "§6.4), instead of one network.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Build the burn-duration sensor (rpm, ICL, ECL, MAP, spark, CMV -> burn_10_90_deg).

    The sensor file never replaces a store and is written atomically. Example:

    \b
        enginecal sensor burn build --store work/burn.sqlite --store work/ref.sqlite \\
            --out work/burn_sensor.json
    """
    from enginecal.io import check_input_file
    from enginecal.sensors.burn import BURN_INPUTS, CASCADE_SETTINGS, build_burn_sensor
    from enginecal.sensors.runs import read_runs

    _check_build_options(seed, restarts, epochs)
    for s in store:
        check_input_file(s, "store")
    check_out(out, "out", inputs=list(store), suffixes=[".json"])
    need = [*BURN_INPUTS, "burn_10_90_deg", *(("residual_fraction",) if cascade else ())]
    runs, counts = read_runs(store, require=need)
    extra = dict(CASCADE_SETTINGS) if cascade else {"max_epochs": 300}
    if epochs is not None:
        extra["max_epochs"] = epochs
    sensor = build_burn_sensor(runs, seed=seed, n_restarts=restarts, **extra)
    sensor.report["runs"] = counts
    sensor.save(out)
    r = sensor.report
    s = {"structure": sensor.model.structure_, "criterion_met": r["criterion_met"],
         "train_rmse_deg": r["train_rmse"], "test_rmse_deg": r["test_rmse"],
         "test_within_5pct": r["test_within_5pct"], "holdout_within_5pct": r["holdout"]["within"],
         "holdout_rmse_deg": r["holdout"]["rmse"], "runs": counts}
    if as_json:
        emit_json(s)
        return
    for k, v in s.items():
        typer.echo(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}")
    typer.echo(f"sensor -> {out}")
