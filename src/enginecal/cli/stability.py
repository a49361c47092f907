"""``enginecal stability …``: the combustion-stability virtual sensor (dissertation ch. 4).

* ``collect`` runs the bundled ``stability`` plan (virtual test cell, 84 cycles per point,
  ≤ 3000 rpm, ≤ 400 kPa BMEP, MBT spark, both CMV positions) as a campaign into a store
  (resumable: ``--store``) and writes the table (Parquet or CSV);
* ``fit`` runs the regression analysis of §4.5 (OLS of ln COV, Box–Cox check, backward
  elimination), prints every elimination step and the final coefficients with t and p values,
  and saves the final equations (4-21/4-22 form) as a JSON model (atomically: a failed fit
  keeps the model it was to replace);
* ``predict`` evaluates a saved model: COV of IMEP [%] from burn duration and MAP (and the
  variables the elimination kept); inputs outside the fitted domain are refused unless
  ``--extrapolate``, a non-finite result always.

Bad input is one line ``error: <field>: <value>: <what is allowed>`` and exit 2.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from enginecal.cli._common import (
    EngineOpt,
    check_out,
    check_seed,
    console,
    emit_json,
    finite,
    load_spec,
)
from enginecal.errors import bad

__all__ = ["app", "stability_app"]

app = typer.Typer()
stability_app = typer.Typer(
    help="Combustion-stability virtual sensor: COV of IMEP by regression (chapter 4).",
    no_args_is_help=True,
)
app.add_typer(stability_app, name="stability")

MAX_N_PER_CMV = 10_000
MAX_CYCLES = 10_000


@stability_app.command("collect")
def collect(
    out: Annotated[Path, typer.Option("--out", help="Output table: FILE.parquet or FILE.csv")],
    engine: EngineOpt = None,
    n_per_cmv: Annotated[
        int, typer.Option("--n-per-cmv", help="Operating points per CMV position, 1..10000.")
    ] = 60,
    cycles: Annotated[int, typer.Option("--cycles", help="Consecutive cycles per point, "
                                                         "2..10000.")] = 84,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the design and the cycles.")] = 0,
    store: Annotated[
        Path | None, typer.Option("--store", help="Run store (SQLite) to make the collection "
                                                  "resumable: killed, run it again.")
    ] = None,
    workers: Annotated[int, typer.Option("--workers", help="Local worker processes, "
                                                           "1..256.")] = 1,
    timeout_s: Annotated[
        float | None, typer.Option("--timeout-s", help="Per-point timeout [s] (default 3600).")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
) -> None:
    """Run the virtual test cell over the stability region; write one row per point.

    Example: enginecal stability collect --n-per-cmv 60 --cycles 84 --seed 0
    --store work/stability.sqlite --out work/stability.parquet
    """
    from enginecal.doe.store import verify_store
    from enginecal.sensors.stability import collect_stability_data

    dest = check_out(out, "out", inputs=[store] if store else (), suffixes=(".parquet", ".csv"))
    if not 1 <= n_per_cmv <= MAX_N_PER_CMV:
        raise bad("n_per_cmv", f"{n_per_cmv}", f"must be within 1..{MAX_N_PER_CMV}")
    if not 2 <= cycles <= MAX_CYCLES:
        raise bad("cycles", f"{cycles}", f"must be within 2..{MAX_CYCLES}")
    if not 1 <= workers <= 256:
        raise bad("workers", f"{workers}", "must be within 1..256")
    if timeout_s is not None and not (math.isfinite(timeout_s) and timeout_s > 0):
        raise bad("timeout_s", f"{timeout_s}", "must be a finite number of seconds > 0")
    check_seed(seed)
    if store is not None:
        check_out(store, "store", inputs=[out])
        verify_store(store, allow_new=True)
    spec = load_spec(engine)
    table = collect_stability_data(spec, n_per_cmv=n_per_cmv, cycles=cycles, seed=seed,
                                   progress=not quiet, out=dest, store=store, workers=workers,
                                   timeout_s=timeout_s)
    ok = table["ok"].astype(bool)
    for cmv in ("unblocked", "blocked"):
        m = table["cmv"] == cmv
        typer.echo(f"{cmv}: {int((ok & m).sum())} of {int(m.sum())} points ok")
    typer.echo(f"wrote {out}")


@stability_app.command("fit")
def fit(
    data: Annotated[Path, typer.Option("--data", help="Stability table (.parquet or .csv).")],
    alpha: Annotated[
        float, typer.Option("--alpha", help="Significance level of the t-tests, 0..1.")
    ] = 0.05,
    out: Annotated[
        Path, typer.Option("--out", help="Where to save the model (JSON).")
    ] = Path("work/cov_model.json"),
    figures: Annotated[
        Path | None, typer.Option("--figures", help="Folder for the diagnostic figures.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Per CMV position: OLS of ln(COV), Box–Cox check, backward elimination; save the model.

    Example: enginecal stability fit --data work/stability.parquet --out work/cov_model.json
    """
    from enginecal.sensors.cov import CovEstimator
    from enginecal.sensors.stability import print_fit_report, read_stability_table
    from enginecal.sensors.stability_plots import write_stability_figures

    finite("alpha", alpha)
    if not 0.0 < alpha < 1.0:
        raise bad("alpha", f"{alpha}", "must be within 0..1 (exclusive)")
    dest = check_out(out, "out", inputs=[data], suffixes=(".json",))
    if figures is not None and figures.exists() and not figures.is_dir():
        raise bad("figures", repr(str(figures)), "is a file: give a folder")
    table = read_stability_table(data)
    est = CovEstimator(alpha=alpha, meta={"data": str(data)}).fit(table)
    result = est.fit_
    est.save(dest)  # atomic: the previous model is replaced only by a complete new one
    paths = write_stability_figures(result, figures) if figures is not None else []
    if as_json:
        doc = result.to_dict()
        doc["model"] = str(out)
        doc["equations"] = {c: est.equation_text(c) for c in est.equations_}
        doc["figures"] = [str(p) for p in paths]
        emit_json(doc)
        return
    con = console(markup=True)  # the report's own bold headings; no user text in it
    print_fit_report(result, con)
    con.print(f"model written to {out}")
    if paths:
        con.print(f"{len(paths)} figures written to {figures}")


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
    extrapolate: Annotated[
        bool, typer.Option("--extrapolate", help="Evaluate inputs outside the fitted domain "
                                                 "(with a warning) instead of refusing them.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """COV of IMEP [%] from a saved model; inputs outside the fitted domain are refused.

    Example: enginecal stability predict --model work/cov_model.json --burn-10-90-deg 22
    --map-kpa 50 --cmv unblocked
    """
    from enginecal.sensors.cov import CovEstimator

    values = {"burn_10_90_deg": burn_10_90_deg, "map_kpa": map_kpa, "spark_btdc": spark_btdc,
              "rpm": rpm, "overlap_deg": overlap_deg}
    for k, v in values.items():
        finite(k, v)
    est = CovEstimator.load(model, "model")
    res = est.evaluate(cmv, **values)
    c = cmv.strip().lower()
    if res["extrapolated"] and not extrapolate:
        v = res["outside"][0]
        lo, hi = est.equations_[c]["domain"][v]
        raise bad(v, f"{values[v]:g}", f"outside the fitted domain {lo:.4g}..{hi:.4g} of the "
                                       f"{c} equation (pass --extrapolate to evaluate anyway)")
    if not math.isfinite(res["cov_imep_pct"]):
        raise bad("cov_imep_pct", f"{res['cov_imep_pct']}", "the model gives no finite COV "
                                                            "at these inputs")
    if as_json:
        emit_json({"cov_imep_pct": res["cov_imep_pct"], "cmv": c,
                   "extrapolated": res["extrapolated"], "outside": res["outside"],
                   "equation": est.equation_text(c)})
        return
    typer.echo(f"cov_imep_pct: {res['cov_imep_pct']:.3f}")
    if res["extrapolated"]:
        print("warning: extrapolation outside the fitted domain of "
              + ", ".join(res["outside"]), file=sys.stderr)
