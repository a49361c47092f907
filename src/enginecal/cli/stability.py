"""``enginecal stability …``: the combustion-stability virtual sensor (dissertation ch. 4).

* ``collect`` runs the virtual test cell over the stability region (≤ 3000 rpm, ≤ 400 kPa
  BMEP, MBT spark, both CMV positions) and writes the table (Parquet or CSV);
* ``fit`` runs the regression analysis of §4.5 (OLS of ln COV, Box–Cox check, backward
  elimination), prints every elimination step and the final coefficients with t and p values,
  and saves the final equations (4-21/4-22 form) as a JSON model;
* ``predict`` evaluates a saved model: COV of IMEP [%] from burn duration and MAP.

Bad input raises ``ValueError`` with one line ``<field>: <value>: <what is allowed>``; the
root CLI (:func:`enginecal.cli.main`) prints it as ``error: …`` and exits 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from enginecal.engines.spec import load_engine

app = typer.Typer()
stability_app = typer.Typer(
    help="Combustion-stability virtual sensor: COV of IMEP by regression (chapter 4).",
    no_args_is_help=True,
)
app.add_typer(stability_app, name="stability")


@stability_app.command("collect")
def collect(
    out: Annotated[Path, typer.Option("--out", help="Output table: FILE.parquet or FILE.csv")],
    engine: Annotated[
        Path | None, typer.Option("--engine", help="Engine TOML file (default: bundled engine).")
    ] = None,
    n_per_cmv: Annotated[
        int, typer.Option("--n-per-cmv", help="Operating points per CMV position.")
    ] = 60,
    cycles: Annotated[int, typer.Option("--cycles", help="Consecutive cycles per point.")] = 84,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the design and the cycles.")] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", help="No per-point progress.")] = False,
) -> None:
    """Run the virtual test cell over the stability region; write one row per point."""
    from enginecal.sensors.stability import collect_stability_data

    if Path(out).suffix.lower() not in (".parquet", ".csv"):
        raise ValueError(f"out: {str(out)!r}: the file must end in .parquet or .csv")
    if n_per_cmv < 1:
        raise ValueError(f"n_per_cmv: {n_per_cmv}: must be ≥ 1")
    if cycles < 2:
        raise ValueError(f"cycles: {cycles}: must be ≥ 2")
    spec = load_engine(engine)
    table = collect_stability_data(spec, n_per_cmv=n_per_cmv, cycles=cycles, seed=seed,
                                   progress=not quiet, out=out)
    ok = table["ok"].astype(bool)
    for cmv in ("unblocked", "blocked"):
        m = table["cmv"] == cmv
        typer.echo(f"{cmv}: {int((ok & m).sum())} of {int(m.sum())} points ok")
    typer.echo(f"wrote {out}")


@stability_app.command("fit")
def fit(
    data: Annotated[Path, typer.Option("--data", help="Stability table (.parquet or .csv).")],
    alpha: Annotated[
        float, typer.Option("--alpha", help="Significance level of the t-tests.")
    ] = 0.05,
    out: Annotated[
        Path, typer.Option("--out", help="Where to save the model (JSON).")
    ] = Path("work/cov_model.json"),
    figures: Annotated[
        Path | None, typer.Option("--figures", help="Folder for the diagnostic figures.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Per CMV position: OLS of ln(COV), Box–Cox check, backward elimination; save the model."""
    from enginecal.sensors.stability import (
        fit_stability,
        print_fit_report,
        read_stability_table,
        write_stability_figures,
    )

    if Path(out).suffix.lower() != ".json":
        raise ValueError(f"out: {str(out)!r}: the model file must end in .json")
    table = read_stability_table(data)
    result = fit_stability(table, alpha=alpha)
    est = result.estimator()
    est.meta["data"] = str(data)
    est.to_json(out)
    paths = write_stability_figures(result, figures) if figures is not None else []
    if as_json:
        doc = result.to_dict()
        doc["model"] = str(out)
        doc["equations"] = {c: est.equation_text(c) for c in est.equations}
        doc["figures"] = [str(p) for p in paths]
        typer.echo(json.dumps(_finite(doc), indent=2))
        return
    console = Console()
    print_fit_report(result, console)
    console.print(f"model written to {out}")
    if paths:
        console.print(f"{len(paths)} figures written to {figures}")


@stability_app.command("predict")
def predict(
    model: Annotated[Path, typer.Option("--model", help="Model JSON from `stability fit`.")],
    burn_10_90_deg: Annotated[
        float, typer.Option("--burn-10-90-deg", help="10–90 % burn duration [deg CA].")
    ],
    map_kpa: Annotated[float, typer.Option("--map-kpa", help="Manifold pressure [kPa].")],
    cmv: Annotated[str, typer.Option("--cmv", help="unblocked | blocked")],
    spark_btdc: Annotated[
        float | None,
        typer.Option("--spark-btdc", help="Spark [deg BTDC], if the equation kept it."),
    ] = None,
    rpm: Annotated[
        float | None, typer.Option("--rpm", help="Speed [rev/min], if the equation kept it.")
    ] = None,
    overlap_deg: Annotated[
        float | None,
        typer.Option("--overlap-deg", help="Valve overlap [deg CA], if the equation kept it."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """COV of IMEP [%] from a saved model (flags inputs outside the fitted domain)."""
    from enginecal.sensors.stability import CovEstimator

    est = CovEstimator.from_json(model)
    res = est.evaluate(cmv, burn_10_90_deg=burn_10_90_deg, map_kpa=map_kpa,
                       spark_btdc=spark_btdc, rpm=rpm, overlap_deg=overlap_deg)
    c = cmv.strip().lower()
    if as_json:
        typer.echo(json.dumps({"cov_imep_pct": res["cov_imep_pct"], "cmv": c,
                               "extrapolated": res["extrapolated"], "outside": res["outside"],
                               "equation": est.equation_text(c)}, indent=2))
        return
    typer.echo(f"cov_imep_pct: {res['cov_imep_pct']:.3f}")
    if res["extrapolated"]:
        print("warning: extrapolation outside the fitted domain of "
              + ", ".join(res["outside"]), file=sys.stderr)


def _finite(x):
    """JSON-safe copy: NaN/inf → None."""
    import math

    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


__all__ = ["app", "stability_app"]
