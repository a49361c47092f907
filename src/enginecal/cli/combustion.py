"""``enginecal fit-combustion``: fit the combustion model to measured burn curves."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from enginecal.cli._common import (
    CmvOpt,
    EclOpt,
    EngineOpt,
    IclOpt,
    check_out,
    emit_json,
    json_scalar,
    kv_table,
    load_spec,
    print_point_table,
)
from enginecal.errors import bad

__all__ = ["app"]

app = typer.Typer()

RANGES = {
    "rpm": (300.0, 10000.0, "rev/min"),
    "spark_btdc": (-30.0, 70.0, "deg BTDC"),
    "p_ivc_kpa": (10.0, 400.0, "kPa"),
    "t_ivc_k": (250.0, 600.0, "K"),
    "residual_fraction": (0.0, 0.5, ""),
}
"""Accepted ranges of the operating-point options (checked before the engine is built)."""
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def _check_ranges(**values: float) -> None:
    import math

    for name, v in values.items():
        lo, hi, unit = RANGES[name]
        if not (math.isfinite(v) and lo <= v <= hi):
            raise bad(name, f"{v:g}", f"a finite number from {lo:g} to {hi:g}"
                      + (f" {unit}" if unit else ""))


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
    cmv: CmvOpt = "unblocked",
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
        Path | None, typer.Option("--figure", help="With --sequential: Fig. 2-16-style figure "
                                  "(.png, .pdf or .svg; its folder must exist).")
    ] = None,
    engine: EngineOpt = None,
    icl_atdc: IclOpt = None,
    ecl_btdc: EclOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Fit C_β (unblocked CMV), C_M (blocked) or both (with --mfb-blocked) to measured MFB.

    One MFB curve determines only the turbulence at spark, i.e. the product C_M·u'₀(C_β): an
    unblocked measurement fits C_β (C_M = 1), a blocked one C_M (C_β from the spec), and an
    unblocked plus a blocked one fit both, as in the dissertation's sequential procedure.

    Files (CSV or Parquet): columns crank_deg (deg ATDC firing) and mfb (0..1), or one
    cycle of pressure_kpa / pressure_bar / pressure_pa (converted by heat release).

    Example: enginecal fit-combustion --mfb unblocked.csv --mfb-blocked blocked.csv
    --rpm 2000 --spark-btdc 25 --p-ivc-kpa 50 --sequential --figure work/fit.png
    """
    from enginecal.io import check_input_file
    from enginecal.sim.combustion_fit import (
        CombustionFitProblem,
        fit_combustion,
        plot_calibration,
        read_mfb_file,
        sequential_calibration,
    )

    # every check before any work: options, then files, then the engine
    if cmv not in ("unblocked", "blocked"):
        raise ValueError(f"cmv: {cmv!r}: must be 'unblocked' or 'blocked'")
    _check_ranges(rpm=rpm, spark_btdc=spark_btdc, p_ivc_kpa=p_ivc_kpa, t_ivc_k=t_ivc_k,
                  residual_fraction=residual_fraction)
    if sequential and mfb_blocked is None:
        raise ValueError("sequential: set: needs --mfb-blocked (an unblocked and a blocked "
                         "measurement)")
    if figure is not None and not sequential:
        raise bad("figure", str(figure), "needs --sequential (the figure shows its sweeps)")
    check_input_file(mfb, "mfb")
    if mfb_blocked is not None:
        check_input_file(mfb_blocked, "mfb_blocked")
    check_out(figure, "figure", inputs=[mfb, mfb_blocked, engine], suffixes=FIGURE_SUFFIXES)
    measured = read_mfb_file(mfb, "mfb")
    measured_blocked = None if mfb_blocked is None else read_mfb_file(mfb_blocked,
                                                                      "mfb_blocked")
    spec = load_spec(engine)
    common = dict(spec=spec, rpm=rpm, spark_btdc=spark_btdc, p_ivc_pa=p_ivc_kpa * 1e3,
                  t_ivc_k=t_ivc_k, residual_fraction=residual_fraction, icl_atdc=icl_atdc,
                  ecl_btdc=ecl_btdc)
    if mfb_blocked is not None:
        problems = [
            CombustionFitProblem(cmv="unblocked", label=str(mfb), **common, **measured),
            CombustionFitProblem(cmv="blocked", label=str(mfb_blocked), **common,
                                 **measured_blocked),
        ]
        fit = ("c_m", "c_beta")
    else:
        problems = [CombustionFitProblem(cmv=cmv, label=str(mfb), **common, **measured)]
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
        seq = sequential_calibration(problems[0], problems[1])
        out["sequential"] = {
            "c_beta": float(seq["c_beta"]), "c_m": float(seq["c_m"]),
            "c_beta_table": [{k: json_scalar(v) for k, v in r.items()}
                             for r in seq["c_beta_table"]],
            "c_m_table": [{k: json_scalar(v) for k, v in r.items()} for r in seq["c_m_table"]],
        }
        if figure is not None:
            plot_calibration(seq, figure)
            out["sequential"]["figure"] = str(figure)
    if as_json:
        emit_json(out)
        return
    if sequential:
        for name in ("c_beta_table", "c_m_table"):
            rows = out["sequential"][name]
            print_point_table(f"sequential calibration: {name}", rows, list(rows[0]))
    kv_table(f"{spec.name}: combustion-model fit ({', '.join(fit)})",
             [(k, ", ".join(v) if isinstance(v, list) else v) for k, v in out.items()
              if k != "sequential"])
