"""CLI: ``enginecal train``, ``predict``, ``model export-onnx`` and ``sensor maf|burn ...``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

__all__ = ["model_app", "predict_cmd", "sensor_app", "train_cmd"]

model_app = typer.Typer(help="Saved surrogate models: export.", no_args_is_help=True)
sensor_app = typer.Typer(help="Virtual sensors: MAF with ambient compensation, burn duration.",
                         no_args_is_help=True)
maf_app = typer.Typer(help="Virtual air-flow sensor (dissertation ch. 3, Fig. 3-7).",
                      no_args_is_help=True)
burn_app = typer.Typer(help="Virtual 10-90 % burn-duration sensor (§4.3, Fig. 4-2).",
                       no_args_is_help=True)
sensor_app.add_typer(maf_app, name="maf")
sensor_app.add_typer(burn_app, name="burn")


def _structure(text: str) -> tuple[int, int, int, int]:
    parts = text.split("-")
    if len(parts) != 4 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise ValueError(f"structure: {text!r}: write i-h1-h2-o, e.g. 5-18-18-1")
    i, h1, h2, o = (int(p) for p in parts)
    if o != 1:
        raise ValueError(f"structure: {text!r}: one output per network (o = 1)")
    return i, h1, h2, o


def _names(text: str, field: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise ValueError(f"{field}: {text!r}: give comma-separated column names")
    return names


def train_cmd(
    data: Annotated[Path, typer.Option("--data", help="Training table (.parquet or .csv).")],
    inputs: Annotated[str, typer.Option("--inputs", help="Input columns, comma-separated.")],
    output: Annotated[str, typer.Option("--output", help="Output column.")],
    out: Annotated[Path, typer.Option("--out", help="Model file (.json or .npz).")],
    structure: Annotated[str | None, typer.Option(
        "--structure", help="Fixed structure i-h1-h2-o, e.g. 5-18-18-1.")] = None,
    search: Annotated[bool, typer.Option(
        "--search", help="Structure search of Fig. 3-6 instead of a fixed structure.")] = False,
    gamma: Annotated[float, typer.Option("--gamma", help="msereg ratio γ (3-2); 1 = mse.")] = 1.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of split and weights.")] = 0,
    test_fraction: Annotated[float, typer.Option("--test-fraction")] = 0.2,
    restarts: Annotated[int, typer.Option("--restarts", help="Trainings per structure.")] = 3,
    epochs: Annotated[int, typer.Option("--epochs", help="LM epochs per training.")] = 300,
    start: Annotated[int, typer.Option("--start", help="Search: first hidden size.")] = 2,
    max_hidden: Annotated[int, typer.Option("--max-hidden", help="Search: largest.")] = 30,
    early_stopping: Annotated[bool, typer.Option("--early-stopping")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Train an MLP surrogate (Levenberg-Marquardt) and save it; prints structure and errors."""
    from enginecal.surrogate import (
        ErrorCriterion,
        MLPSurrogate,
        error_metrics,
        save_model,
        split_indices,
        structure_search,
    )
    from enginecal.surrogate.data import check_training_data, read_table

    if (structure is None) == (not search):
        raise ValueError("structure: give exactly one of --structure i-h1-h2-o or --search")
    if out.suffix.lower() not in (".json", ".npz"):
        raise ValueError(f"out: {str(out)!r}: use a .json or .npz model file")
    table = read_table(data)
    names = _names(inputs, "inputs")
    Xm, yv, names, _cats, _ = check_training_data(table, output, inputs=names)
    crit = ErrorCriterion()
    stratify = "cmv" if "cmv" in names else None
    if search:
        res = structure_search(table, output, inputs=names, start=start, max_hidden=max_hidden,
                               n_restarts=restarts, test_fraction=test_fraction, gamma=gamma,
                               max_epochs=epochs, early_stopping=early_stopping, seed=seed,
                               stratify=stratify)
        model, mtr, mte, met = res.model, res.train_metrics, res.test_metrics, res.met
        tried = len({h["structure"] for h in res.history})
    else:
        i, h1, h2, _o = _structure(structure)
        if i != len(names):
            raise ValueError(f"structure: {structure!r}: {i} inputs, but --inputs names "
                             f"{len(names)}")
        groups = Xm[:, names.index("cmv")] if stratify else None
        tr, te = split_indices(len(yv), test_fraction, seed, groups)
        sub = lambda idx: {n: np.asarray(table[n])[idx] for n in names}  # noqa: E731
        model = MLPSurrogate((h1, h2), gamma=gamma, n_restarts=restarts, max_epochs=epochs,
                             early_stopping=early_stopping, seed=seed)
        model.fit(sub(tr), yv[tr], inputs=names, output=output)
        mtr = error_metrics(yv[tr], model.predict(sub(tr)))
        mte = error_metrics(yv[te], model.predict(sub(te)))
        met, _ = crit.accepts(mtr, mte)
        tried = 1
    save_model(model, out, extra={"train": mtr, "test": mte, "criterion_met": bool(met),
                                  "data": str(data), "seed": seed, "gamma": gamma})
    summary = {"structure": model.structure_, "train_rmse": mtr["rmse"],
               "test_rmse": mte["rmse"], "test_within_5pct": mte["within"],
               "test_rel_rmse": mte["rel_rmse"], "criterion_met": bool(met),
               "n_train": mtr["n"], "n_test": mte["n"], "structures_tried": tried,
               "fit_seconds": model.fit_seconds_, "out": str(out)}
    if as_json:
        typer.echo(json.dumps(summary))
        return
    t = Table(title=f"{output} network")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    for k, v in summary.items():
        t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    Console().print(t)


def predict_cmd(
    model_path: Annotated[Path, typer.Option("--model", help="Model file (.json/.npz).")],
    data: Annotated[Path, typer.Option("--data", help="Input table (.parquet or .csv).")],
    out: Annotated[Path, typer.Option("--out", help="Output table (.parquet or .csv).")],
    check_domain: Annotated[bool, typer.Option(
        "--check-domain", help="Add in_domain and domain_reason columns.")] = False,
) -> None:
    """Evaluate a saved model on a table; writes the inputs plus the predicted column."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from enginecal.surrogate import load_model
    from enginecal.surrogate.data import read_table

    if out.suffix.lower() not in (".parquet", ".csv"):
        raise ValueError(f"out: {str(out)!r}: use .parquet or .csv")
    model = load_model(model_path)
    table = read_table(data)
    y = model.predict(table)
    cols = {k: (v.tolist() if v.dtype.kind == "O" else v) for k, v in table.items()}
    cols[model.output_name_] = y
    n_out = 0
    if check_domain:
        X = model._matrix(table)
        reasons = model.domain_.reasons(X, model.feature_names_in_)
        cols["in_domain"] = np.array([r == "" for r in reasons])
        cols["domain_reason"] = reasons
        n_out = sum(r != "" for r in reasons)
    t = pa.table(cols)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".parquet":
        pq.write_table(t, out)
    else:
        pacsv.write_csv(t, out)
    msg = f"{len(y)} rows -> {out}"
    if check_domain:
        msg += f"; {n_out} outside the model's validity domain"
    typer.echo(msg)


@model_app.command("export-onnx")
def export_onnx_cmd(
    model_path: Annotated[Path, typer.Argument(help="Model file (.json/.npz).")],
    out: Annotated[Path, typer.Option("--out", help="ONNX file.")],
) -> None:
    """Export a saved model to ONNX (float64; checked against onnxruntime)."""
    from enginecal.surrogate import export_onnx, load_model

    model = load_model(model_path)
    path = export_onnx(model, out)
    err = _onnx_check(model, path)
    typer.echo(f"{model.structure_} -> {path}; onnxruntime max relative difference {err:.1e}")


def _onnx_check(model, path) -> float:
    import onnxruntime as ort

    rng = np.random.default_rng(0)
    X = rng.uniform(model.x_lo_, model.x_hi_, (256, model.n_features_in_))
    for j, n in enumerate(model.feature_names_in_):
        if n in model.categories_:
            X[:, j] = np.round(X[:, j])
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    y = sess.run(None, {"x": X})[0][:, 0]
    ref = model.predict(X)
    return float(np.max(np.abs(y - ref) / np.maximum(np.abs(ref), 1e-300)))


@maf_app.command("build")
def maf_build(
    store: Annotated[list[Path], typer.Option(
        "--store", help="Campaign store(s) or exports; repeat. Runs at p_amb = 101.325 kPa "
        "train the reference network, the others the compensation.")],
    out: Annotated[Path, typer.Option("--out", help="Sensor file (.json).")] = Path(
        "work/maf_sensor.json"),
    engine: Annotated[Path | None, typer.Option(
        "--engine", help="Engine TOML the campaigns ran on (default: the bundled engine).")] = None,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    restarts: Annotated[int, typer.Option("--restarts")] = 5,
    epochs: Annotated[int, typer.Option("--epochs")] = 300,
    start: Annotated[int, typer.Option("--start", help="First hidden size (reference).")] = 4,
    max_hidden: Annotated[int, typer.Option("--max-hidden", help="Largest hidden size.")] = 30,
    temperature_exponent: Annotated[float | None, typer.Option(
        "--temperature-exponent", help="n of ṁ ∝ (T_ref/T)^n; default: measured on the "
        "engine (9 high-fidelity runs at T_ref ± 30 K).")] = None,
    figures: Annotated[Path | None, typer.Option(
        "--figures", help="Folder for the §3.6 figures.")] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Build the virtual MAF sensor (Fig. 3-7) from MAF campaigns."""
    from enginecal.engines.spec import load_engine
    from enginecal.sensors.maf import (
        MAF_INPUTS,
        build_maf_sensor,
        parity_figures,
        plot_maf_figures,
    )
    from enginecal.sensors.runs import read_runs

    spec = load_engine(engine)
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
        typer.echo(json.dumps(summary))
        return
    print_maf_summary(summary, Console())
    typer.echo(f"sensor -> {out}")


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


def print_maf_summary(summary: dict, console: Console) -> None:
    t = Table(title="virtual MAF sensor (Fig. 3-7)")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    for k, v in summary.items():
        t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    console.print(t)


@maf_app.command("predict")
def maf_predict(
    rpm: Annotated[float, typer.Option("--rpm", help="Engine speed [rpm].")],
    icl_atdc: Annotated[float, typer.Option("--icl-atdc", help="Intake centreline [deg].")],
    ecl_btdc: Annotated[float, typer.Option("--ecl-btdc", help="Exhaust centreline [deg].")],
    map_kpa: Annotated[float, typer.Option("--map-kpa", help="Manifold pressure [kPa].")],
    cmv: Annotated[str, typer.Option("--cmv", help="unblocked | blocked")],
    p_amb_kpa: Annotated[float, typer.Option("--p-amb-kpa")] = 101.325,
    t_amb_k: Annotated[float, typer.Option("--t-amb-k")] = 298.15,
    sensor_path: Annotated[Path | None, typer.Option(
        "--sensor", help="Sensor file (default: work/maf_sensor.json if it exists, else the "
        "bundled sensor of the default engine).")] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Virtual cylinder air flow [kg/h] at one operating point."""
    from enginecal.sensors.maf import BUNDLED_SENSOR, MafSensor

    if cmv not in ("unblocked", "blocked"):
        raise ValueError(f"cmv: {cmv!r}: allowed 'unblocked' or 'blocked'")
    if sensor_path is None:
        local = Path("work/maf_sensor.json")
        sensor_path = local if local.is_file() else BUNDLED_SENSOR
    sensor = MafSensor.load(sensor_path)
    c = sensor.components(rpm, icl_atdc, ecl_btdc, map_kpa, cmv, p_amb_kpa, t_amb_k)
    res = {"air_flow_kg_per_h": float(c["air_flow_kg_per_h"][0]),
           "reference_kg_per_h": float(c["reference"][0]),
           "pressure_similarity_kg_per_h": float(c["similarity"][0]),
           "compensation_factor": float(c["compensation"][0]),
           "temperature_factor": float(c["temperature"][0]),
           "in_domain": bool(c["in_domain"][0]), "sensor": str(sensor_path)}
    if as_json:
        typer.echo(json.dumps(res))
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
    seed: Annotated[int, typer.Option("--seed")] = 0,
    restarts: Annotated[int, typer.Option("--restarts")] = 5,
    epochs: Annotated[int, typer.Option("--epochs")] = 300,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Build the burn-duration sensor (rpm, ICL, ECL, MAP, spark, CMV -> burn_10_90_deg)."""
    from enginecal.sensors.burn import BURN_INPUTS, build_burn_sensor
    from enginecal.sensors.runs import read_runs

    runs, counts = read_runs(store, require=[*BURN_INPUTS, "burn_10_90_deg"])
    sensor = build_burn_sensor(runs, seed=seed, n_restarts=restarts, max_epochs=epochs)
    sensor.report["runs"] = counts
    sensor.save(out)
    r = sensor.report
    s = {"structure": sensor.model.structure_, "criterion_met": r["criterion_met"],
         "train_rmse_deg": r["train_rmse"], "test_rmse_deg": r["test_rmse"],
         "test_within_5pct": r["test_within_5pct"], "holdout_within_5pct": r["holdout"]["within"],
         "holdout_rmse_deg": r["holdout"]["rmse"], "runs": counts}
    if as_json:
        typer.echo(json.dumps(s))
        return
    for k, v in s.items():
        typer.echo(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}")
    typer.echo(f"sensor -> {out}")
