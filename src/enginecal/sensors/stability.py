"""Combustion-stability virtual sensor: COV of IMEP by statistical regression (dissertation ch. 4).

Three parts, following §4.4–4.5 of the dissertation and SYSTEM.md §6.5:

* **Data** (:func:`collect_stability_data`): the virtual test cell
  (:func:`enginecal.sim.variability.run_test_cell`, 84 consecutive cycles per point) over the
  region where stability matters — speed ≤ 3000 rpm, BMEP ≤ 400 kPa, stoichiometric, spark at
  MBT, both CMV positions, cams spread over their calibration range by a maximin Latin
  hypercube (or taken from a cam schedule once calibration maps exist). One row per point with
  the columns of :data:`TABLE_COLUMNS`; failed points are kept as rows with ``ok = False`` and
  the one-line reason in ``error``. :func:`read_stability_table` reads Parquet or CSV and
  validates it with one-line errors.
* **Analysis** (:func:`fit_stability`): per CMV position, OLS (statsmodels) of ln(COV_IMEP) on
  the five candidates of §4.3 — 10–90 % burn duration, spark timing, MAP, speed, valve overlap
  (eq. 4-16) — with coefficients, standard errors, t and p values and 95 % intervals (the layout
  of Tables 4-2 and 4-3, t-test 4-12…4-14); residual normality (Shapiro–Wilk, scipy); a
  Box–Cox check of the log transform (4-17…4-20); backward elimination of the least significant
  variable while the fit stays adequate (Fig. 4-6). Figures: trend scatters (Figs. 4-3, 4-4),
  residual normal-probability plot and histogram (Figs. 4-7, 4-8, eq. 4-15), response surfaces
  of the final equations (Figs. 4-9, 4-10).
* **Sensor** (:class:`CovEstimator`): the final equations, COV = exp(b0 + Σ b_j x_j) as in
  (4-21) and (4-22), per CMV position; JSON in and out; records its validity domain and flags
  extrapolation. It can be fed by a burn-duration sensor (§4.3) when only rpm, cams, MAP and
  spark are known (:meth:`CovEstimator.predict_from_sensor`).

Units are those of the public names: COV in %, angles in deg CA (spark deg BTDC), MAP in kPa,
speed in rev/min, valve overlap in deg CA at the spec's event lift.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

CMV_POSITIONS: tuple[str, ...] = ("unblocked", "blocked")
"""The two charge-motion-valve positions, analysed separately (§4.5.3)."""

CANDIDATES: tuple[str, ...] = ("burn_10_90_deg", "spark_btdc", "map_kpa", "rpm", "overlap_deg")
"""The five candidate explanatory variables of §4.3, in the dissertation's order (Δθ_10-90,
spark timing, MAP, speed N, valve overlap)."""

RESPONSE = "cov_imep_pct"
"""Response: COV of IMEP [%] over the N cycles of a point (its logarithm is regressed)."""

TABLE_COLUMNS: tuple[str, ...] = (
    "cov_imep_pct", "burn_10_90_deg", "dpdtheta_max_bar_per_deg", "spark_btdc", "map_kpa",
    "rpm", "overlap_deg", "cmv",
)
"""Columns every stability table has (the collector adds more: bmep_kpa, icl_atdc, …)."""

LABELS: dict[str, str] = {
    "cov_imep_pct": "COV of IMEP [%]",
    "burn_10_90_deg": "10–90 % burn duration [deg CA]",
    "dpdtheta_max_bar_per_deg": "(dp/dθ)max [bar/deg]",
    "spark_btdc": "spark [deg BTDC]",
    "map_kpa": "MAP [kPa]",
    "rpm": "speed [rev/min]",
    "overlap_deg": "valve overlap [deg CA]",
}

DEFAULT_ICL_RANGE = (100.0, 130.0)
"""Intake centreline range [deg ATDC] of the calibration (SYSTEM.md §6.6)."""
DEFAULT_ECL_RANGE = (90.0, 126.0)
"""Exhaust centreline range [deg BTDC] of the calibration (SYSTEM.md §6.6); clipped to the
spec's phasing limits."""


def _bad(field_name: str, value: Any, allowed: str) -> ValueError:
    return ValueError(f"{field_name}: {value}: {allowed}")


# =============================================================================================
# Data collection (§4.4)
# =============================================================================================


def overlap_deg(spec, icl_atdc: float, ecl_btdc: float) -> float:
    """Valve overlap at event lift [deg CA] at a cam setting.

    The spec's overlap (IVO deg BTDC + EVC deg ATDC at the default centrelines, §4.3 candidate 5)
    shifted by the phasing: retarding the intake (larger ICL, deg ATDC) opens it later, advancing
    the exhaust (larger ECL, deg BTDC) closes it earlier, so
    overlap = overlap₀ − (ICL − ICL₀) − (ECL − ECL₀). Negative values are a gap between EVC and
    IVO.
    """
    v = spec.valves
    return float(v.overlap_deg - (icl_atdc - v.intake.default_centreline)
                 - (ecl_btdc - v.exhaust.default_centreline))


def stability_design(spec, n_per_cmv: int = 60, seed: int = 0, rpm_min: float = 1000.0,
                     rpm_max: float = 3000.0, bmep_min_kpa: float = 100.0,
                     bmep_max_kpa: float = 400.0, icl_range=DEFAULT_ICL_RANGE,
                     ecl_range=DEFAULT_ECL_RANGE,
                     cam_schedule: Callable[[float, float, str], tuple[float, float]] | None = None,
                     ) -> list[dict]:
    """The operating points of a stability collection (list of dicts, both CMV positions).

    Per CMV position a maximin Latin hypercube (:func:`enginecal.doe.plan.maximin_lhs`, its own
    seed per position) over speed [rev/min], target BMEP [kPa] and the two cam centrelines
    (ICL deg ATDC, ECL deg BTDC, within ``icl_range``/``ecl_range`` ∩ the spec's phasing
    limits). With ``cam_schedule(rpm, bmep_kpa, cmv) -> (icl_atdc, ecl_btdc)`` (e.g. the
    calibration maps of §5) the cams come from it instead of the design (§4.4: cams at their
    best-bsfc settings). Spark is "mbt" and φ = 1 (stoichiometric) at every point.
    """
    from enginecal.doe.plan import maximin_lhs

    if not (isinstance(n_per_cmv, int) and n_per_cmv >= 1):
        raise _bad("n_per_cmv", n_per_cmv, "must be an integer ≥ 1")
    if not 500.0 <= rpm_min < rpm_max <= 7000.0:
        raise _bad("rpm_min/rpm_max", f"{rpm_min:g}/{rpm_max:g}", "need 500 ≤ min < max ≤ 7000")
    if not 0.0 < bmep_min_kpa < bmep_max_kpa:
        raise _bad("bmep_min_kpa/bmep_max_kpa", f"{bmep_min_kpa:g}/{bmep_max_kpa:g}",
                   "need 0 < min < max")
    lims = []
    for name, rng_, valve in (("icl_range", icl_range, spec.valves.intake),
                              ("ecl_range", ecl_range, spec.valves.exhaust)):
        lo, hi = (float(x) for x in valve.centreline_limits_deg)
        a, b = max(float(rng_[0]), lo), min(float(rng_[1]), hi)
        if not a < b:
            raise _bad(name, f"{rng_[0]:g}..{rng_[1]:g}",
                       f"must overlap the cam phasing range {lo:g}..{hi:g} deg")
        lims.append((a, b))
    (i_lo, i_hi), (e_lo, e_hi) = lims
    points = []
    for k, cmv in enumerate(CMV_POSITIONS):
        u = maximin_lhs(n_per_cmv, 4, seed=seed * 1000 + k, n_candidates=20)
        for j, row in enumerate(u):
            rpm = rpm_min + row[0] * (rpm_max - rpm_min)
            bmep = bmep_min_kpa + row[1] * (bmep_max_kpa - bmep_min_kpa)
            if cam_schedule is None:
                icl = i_lo + row[2] * (i_hi - i_lo)
                ecl = e_lo + row[3] * (e_hi - e_lo)
            else:
                icl, ecl = (float(x) for x in cam_schedule(rpm, bmep, cmv))
            points.append({"point": k * n_per_cmv + j, "cmv": cmv, "rpm": round(rpm, 1),
                           "bmep_target_kpa": round(bmep, 1), "icl_atdc": round(icl, 2),
                           "ecl_btdc": round(ecl, 2)})
    return points


_RESULT_COLUMNS = (
    *TABLE_COLUMNS, "bmep_kpa", "bmep_target_kpa", "icl_atdc", "ecl_btdc", "throttle_dia_cm",
    "imep_mean_kpa", "lnv_imep", "burn_10_90_std_deg", "residual_fraction", "cycles", "seed",
    "point", "ok", "error", "wall_s",
)


def collect_stability_data(spec, n_per_cmv: int = 60, cycles: int = 84, seed: int = 0,
                           progress: bool = False, rpm_max: float = 3000.0,
                           bmep_max_kpa: float = 400.0, rpm_min: float = 1000.0,
                           bmep_min_kpa: float = 100.0, icl_range=DEFAULT_ICL_RANGE,
                           ecl_range=DEFAULT_ECL_RANGE, cam_schedule=None,
                           out: str | Path | None = None, engine=None,
                           only_cmv: str | None = None):
    """Run the virtual test cell over the stability region; return a pandas DataFrame.

    §4.4 of the dissertation: speed ≤ ``rpm_max`` [rev/min], BMEP ≤ ``bmep_max_kpa`` [kPa],
    stoichiometric, spark at MBT, both CMV positions, ``cycles`` consecutive cycles per point
    (84 in the dissertation) from which COV of IMEP [%] is computed
    (:func:`enginecal.analysis.pressure.analyze_cycles`). The design is
    :func:`stability_design` (``n_per_cmv`` points per CMV position, maximin LHS of ``seed``).
    Each point has its own perturbation seed drawn from ``numpy.random.default_rng(seed)``.

    Columns: :data:`TABLE_COLUMNS` (``burn_10_90_deg`` and ``dpdtheta_max_bar_per_deg`` are
    means over the cycles, ``map_kpa`` the converged plenum pressure, ``overlap_deg`` from
    :func:`overlap_deg`) and bmep_kpa, bmep_target_kpa, icl_atdc, ecl_btdc, throttle_dia_cm,
    imep_mean_kpa, lnv_imep, burn_10_90_std_deg, residual_fraction, cycles, seed, point, ok,
    error, wall_s. A point that fails (e.g. a BMEP target below the smallest throttle) is a row
    with ``ok = False``, NaN results and the one-line reason in ``error``; the collection goes
    on. With ``out`` (``.parquet`` or ``.csv``) the table is rewritten after every point.
    ``only_cmv`` runs only that position's points of the same design and seeds (to split a
    collection across processes; the concatenated parts equal the full collection).
    """
    import pandas as pd

    from enginecal.sim.engine import Engine
    from enginecal.sim.operating_point import OperatingPoint
    from enginecal.sim.variability import run_test_cell

    if not (isinstance(cycles, int) and cycles >= 2):
        raise _bad("cycles", cycles, "must be an integer ≥ 2")
    if out is not None and Path(out).suffix.lower() not in (".parquet", ".csv"):
        raise _bad("out", repr(str(out)), "the file must end in .parquet or .csv")
    points = stability_design(spec, n_per_cmv, seed, rpm_min, rpm_max, bmep_min_kpa,
                              bmep_max_kpa, icl_range, ecl_range, cam_schedule)
    seeds = np.random.default_rng(seed).integers(0, 2**31 - 1, size=len(points))
    if only_cmv is not None:
        if only_cmv not in CMV_POSITIONS:
            raise _bad("only_cmv", repr(only_cmv), "must be 'unblocked' or 'blocked'")
        keep = [i for i, pt in enumerate(points) if pt["cmv"] == only_cmv]
        points, seeds = [points[i] for i in keep], seeds[keep]
    engine = Engine(spec) if engine is None else engine
    rows = []
    for pt, s in zip(points, seeds, strict=True):
        t0 = time.perf_counter()
        row = {c: math.nan for c in _RESULT_COLUMNS}
        row.update({"cmv": pt["cmv"], "rpm": pt["rpm"], "bmep_target_kpa": pt["bmep_target_kpa"],
                    "icl_atdc": pt["icl_atdc"], "ecl_btdc": pt["ecl_btdc"],
                    "overlap_deg": overlap_deg(spec, pt["icl_atdc"], pt["ecl_btdc"]),
                    "cycles": cycles, "seed": int(s), "point": pt["point"], "ok": False,
                    "error": ""})
        try:
            op = OperatingPoint(rpm=pt["rpm"], bmep_kpa=pt["bmep_target_kpa"],
                                icl_atdc=pt["icl_atdc"], ecl_btdc=pt["ecl_btdc"],
                                spark_btdc="mbt", cmv=pt["cmv"], phi=1.0)
            res = run_test_cell(engine, op, cycles=cycles, seed=int(s))
            sm, opr = res.summary, res.operating_point
            dp = np.array([c.get("dpdtheta_max_bar_per_deg", np.nan) for c in res.per_cycle],
                          dtype=float)
            row.update({
                "cov_imep_pct": float(sm["cov_imep_pct"]),
                "burn_10_90_deg": float(sm["burn_10_90_mean_deg"]),
                "burn_10_90_std_deg": float(sm["burn_10_90_std_deg"]),
                "dpdtheta_max_bar_per_deg": float(np.nanmean(dp)) if np.isfinite(dp).any()
                else math.nan,
                "spark_btdc": float(opr["spark_btdc"]), "map_kpa": float(opr["map_kpa"]),
                "bmep_kpa": float(opr["bmep_kpa"]),
                "throttle_dia_cm": float(opr["throttle_dia_cm"] or math.nan),
                "imep_mean_kpa": float(sm["imep_mean_kpa"]), "lnv_imep": float(sm["lnv_imep"]),
                "residual_fraction": float(opr["residual_fraction"]),
            })
            finite = all(np.isfinite(row[c]) for c in (RESPONSE, *CANDIDATES))
            row["ok"] = bool(finite and row[RESPONSE] > 0.0)
            if not row["ok"]:
                row["error"] = "non-finite or non-positive test-cell result"
        except Exception as exc:  # record the failure, keep collecting
            msg = str(exc).strip().splitlines()
            row["error"] = f"{type(exc).__name__}: {msg[0] if msg else ''}"[:300]
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
        if progress:
            status = (f"COV {row['cov_imep_pct']:.2f} %, 10-90 {row['burn_10_90_deg']:.1f} deg"
                      if row["ok"] else f"failed: {row['error']}")
            print(f"[{len(rows)}/{len(points)}] {pt['cmv']:9s} {pt['rpm']:6.0f} rpm "
                  f"{pt['bmep_target_kpa']:5.0f} kPa ICL {pt['icl_atdc']:.0f} "
                  f"ECL {pt['ecl_btdc']:.0f}: {status} ({row['wall_s']:.1f} s)",
                  file=sys.stderr, flush=True)
        if out is not None:
            write_stability_table(pd.DataFrame(rows, columns=list(_RESULT_COLUMNS)), out)
    return pd.DataFrame(rows, columns=list(_RESULT_COLUMNS))


def write_stability_table(table, path: str | Path) -> Path:
    """Write a stability table to ``.parquet`` or ``.csv`` atomically; return the path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise _bad("out", repr(str(path)), "the file must end in .parquet or .csv")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    if suffix == ".parquet":
        table.to_parquet(tmp, index=False)
    else:
        table.to_csv(tmp, index=False)
    tmp.replace(path)
    return path


# =============================================================================================
# Reading and validating a table
# =============================================================================================


def read_stability_table(path: str | Path):
    """Read a stability table (``.parquet`` or ``.csv``) → validated pandas DataFrame.

    Validation is :func:`validate_stability_table` (one-line ValueError on bad data).
    """
    import pandas as pd

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".pq", ".csv"):
        raise _bad("data", repr(str(path)), "a .parquet or .csv file")
    if not path.is_file():
        raise _bad("data", repr(str(path)), "file not found")
    try:
        table = pd.read_csv(path) if suffix == ".csv" else pd.read_parquet(path)
    except Exception as exc:  # unreadable file → one line
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise _bad("data", repr(str(path)), f"not a readable table ({first})") from None
    return validate_stability_table(table)


def validate_stability_table(table, variables: Sequence[str] = CANDIDATES):
    """Check a stability table and return the rows to analyse (a new DataFrame).

    Needs the columns ``cov_imep_pct`` and ``cmv`` and the ``variables`` (default the five
    candidates of §4.3). Rows with ``ok == False`` (failed collector points) are dropped first;
    then every remaining value must be finite, COV > 0 (its logarithm is regressed, eq. 4-16),
    ``cmv`` 'unblocked' or 'blocked', both positions present, and each position needs at least
    len(variables) + 2 rows (one residual degree of freedom beyond the constant). Rows are
    named by their 0-based position in the table given. Errors are one-line ValueErrors.
    """
    import pandas as pd

    if not isinstance(table, pd.DataFrame):
        table = pd.DataFrame(table)
    need = (RESPONSE, *variables, "cmv")
    for col in need:
        if col not in table.columns:
            raise _bad("columns", repr(col) + " missing", "need " + ", ".join(need))
    t = table.reset_index(drop=True)
    if "ok" in t.columns:
        t = t[t["ok"].astype(bool).to_numpy()]
    for col in (RESPONSE, *variables):
        try:
            vals = pd.to_numeric(t[col], errors="raise").to_numpy(dtype=float)
        except (TypeError, ValueError):
            bad = next(i for i, v in zip(t.index, t[col], strict=True)
                       if not _is_number(v))
            raise _bad(col, f"row {bad} = {t[col][bad]!r}", "must be a number") from None
        nonfinite = ~np.isfinite(vals)
        if nonfinite.any():
            i = int(np.argmax(nonfinite))
            raise _bad(col, f"row {t.index[i]} = {vals[i]}", "must be a finite number")
        if col == RESPONSE and (vals <= 0.0).any():
            i = int(np.argmax(vals <= 0.0))
            raise _bad(col, f"row {t.index[i]} = {vals[i]:g}", "must be > 0")
    cmv = t["cmv"].astype(str).str.strip().str.lower()
    wrong = ~cmv.isin(CMV_POSITIONS)
    if wrong.any():
        i = t.index[int(np.argmax(wrong.to_numpy()))]
        raise _bad("cmv", f"row {i} = {t['cmv'][i]!r}", "must be 'unblocked' or 'blocked'")
    present = [c for c in CMV_POSITIONS if (cmv == c).any()]
    if len(present) < 2:
        what = f"only {present[0]!r} present" if present else "no rows"
        raise _bad("cmv", what, "both CMV positions are needed")
    need_rows = len(variables) + 2
    for c in CMV_POSITIONS:
        n = int((cmv == c).sum())
        if n < need_rows:
            raise _bad("data", f"{n} rows for cmv={c!r}",
                       f"at least {need_rows} (variables + 2) are needed")
    out = t.copy()
    out["cmv"] = cmv
    for col in (RESPONSE, *variables):
        out[col] = pd.to_numeric(out[col]).astype(float)
    return out


def _is_number(v) -> bool:
    try:
        float(v)
    except (TypeError, ValueError):
        return False
    return True


# =============================================================================================
# Regression analysis (§4.5)
# =============================================================================================


@dataclass
class OLSFit:
    """OLS of ln(COV_IMEP) on some variables (eq. 4-16; t-test 4-12…4-14; Tables 4-2, 4-3).

    ``coef``/``std_err``/``t``/``p``/``ci_low``/``ci_high`` are keyed by ``const`` and the
    variable names (95 % intervals, or 1 − alpha of the fit). ``normality`` is the Shapiro–Wilk
    test of the residuals (scipy.stats.shapiro): statistic W and p value; ``sigma_ln`` the
    residual standard deviation on the ln scale.
    """

    variables: list[str]
    n: int
    coef: dict[str, float]
    std_err: dict[str, float]
    t: dict[str, float]
    p: dict[str, float]
    ci_low: dict[str, float]
    ci_high: dict[str, float]
    r2: float
    adj_r2: float
    sigma_ln: float
    normality: dict[str, Any]
    residuals: np.ndarray = field(repr=False)
    fitted_ln: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        """Plain-JSON form (residuals left out)."""
        terms = ["const", *self.variables]
        return {
            "variables": list(self.variables), "n": self.n, "r2": self.r2,
            "adj_r2": self.adj_r2, "sigma_ln": self.sigma_ln, "normality": self.normality,
            "terms": [{"term": k, "coef": self.coef[k], "std_err": self.std_err[k],
                       "t": self.t[k], "p": self.p[k], "ci_low": self.ci_low[k],
                       "ci_high": self.ci_high[k]} for k in terms],
        }


def fit_ols(table, variables: Sequence[str], ci_level: float = 0.95) -> OLSFit:
    """OLS of ln(cov_imep_pct) on ``variables`` with a constant (eqs. 4-5…4-14, 4-16).

    ``table``: a DataFrame (or mapping of columns) with cov_imep_pct [%] and the variables in
    their public units. Returns an :class:`OLSFit`; residual normality by Shapiro–Wilk.
    """
    import statsmodels.api as sm
    from scipy import stats

    y = np.log(np.asarray(table[RESPONSE], dtype=float))
    variables = list(variables)
    if variables:
        x = np.column_stack([np.asarray(table[v], dtype=float) for v in variables])
        exog = np.column_stack([np.ones(y.size), x])
    else:
        exog = np.ones((y.size, 1))
    res = sm.OLS(y, exog).fit()
    names = ["const", *variables]
    ci = np.asarray(res.conf_int(alpha=1.0 - ci_level))
    resid = np.asarray(res.resid)
    if resid.size >= 3 and np.ptp(resid) > 0:
        w, p_norm = stats.shapiro(resid)
    else:
        w, p_norm = math.nan, math.nan

    def d(vals) -> dict[str, float]:
        return {k: float(v) for k, v in zip(names, np.asarray(vals), strict=True)}

    return OLSFit(
        variables=variables, n=int(y.size), coef=d(res.params), std_err=d(res.bse),
        t=d(res.tvalues), p=d(res.pvalues), ci_low=d(ci[:, 0]), ci_high=d(ci[:, 1]),
        r2=float(res.rsquared), adj_r2=float(res.rsquared_adj),
        sigma_ln=float(np.sqrt(res.scale)),
        normality={"test": "shapiro-wilk", "statistic": float(w), "p_value": float(p_norm)},
        residuals=resid, fitted_ln=np.asarray(res.fittedvalues),
    )


@dataclass
class BoxCoxCheck:
    """Is the log transform of COV appropriate? (dissertation eqs. 4-17…4-20).

    * ``lambda_hat`` and ``lambda_ci``: maximum-likelihood Box–Cox exponent of the linear model
      z(λ) = Xβ + ε on the given variables (profile likelihood with the Jacobian term
      (λ − 1) Σ ln y, interval from the χ²₁ likelihood-ratio bound); ``log_in_ci`` says whether
      λ = 0 (eq. 4-17, ln) lies inside.
    * ``alpha_mean_power`` (with ``alpha_ci``): the exponent α of σ_y ∝ μ^α (eq. 4-20),
      estimated by regressing ln|y − μ̂| on ln μ̂ with μ̂ the fitted COV of the log model;
      ``lambda_variance = 1 − α`` is the variance-stabilising exponent of (4-20) (ln ⇔ α = 1).
    * ``breusch_pagan_p``: Breusch–Pagan test of the log-model residuals against the variables
      (statsmodels): small values mean the ln scale is still heteroscedastic.
    * ``log_appropriate``: λ = 0 inside the interval and Breusch–Pagan p ≥ alpha.
    """

    lambda_hat: float
    lambda_ci: tuple[float, float]
    log_in_ci: bool
    alpha_mean_power: float
    alpha_ci: tuple[float, float]
    lambda_variance: float
    breusch_pagan_p: float
    alpha: float
    log_appropriate: bool
    verdict: str

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def box_cox_check(table, variables: Sequence[str] = CANDIDATES, alpha: float = 0.05,
                  ci_level: float = 0.95) -> BoxCoxCheck:
    """Box–Cox check of the log transform of cov_imep_pct (eqs. 4-17…4-20); see BoxCoxCheck."""
    import statsmodels.api as sm
    from scipy import optimize, special, stats
    from statsmodels.stats.diagnostic import het_breuschpagan

    y = np.asarray(table[RESPONSE], dtype=float)
    x = np.column_stack([np.ones(y.size)] + [np.asarray(table[v], dtype=float)
                                             for v in variables])
    n = y.size
    sum_ln = float(np.sum(np.log(y)))
    # scale y by its geometric mean for conditioning (λ-independent shift of the likelihood)
    gm = math.exp(sum_ln / n)
    ys = y / gm
    q, _ = np.linalg.qr(x)

    def llf(lam: float) -> float:
        z = special.boxcox(ys, lam)
        r = z - q @ (q.T @ z)
        rss = float(r @ r)
        return -0.5 * n * math.log(max(rss, 1e-300) / n)  # Jacobian vanishes for ys (gm = 1)

    grid = np.linspace(-3.0, 4.0, 141)
    vals = np.array([llf(g) for g in grid])
    i = int(np.argmax(vals))
    lo_b, hi_b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    opt = optimize.minimize_scalar(lambda lam: -llf(lam), bounds=(lo_b, hi_b), method="bounded")
    lam_hat, l_max = float(opt.x), -float(opt.fun)
    cut = 0.5 * float(stats.chi2.ppf(ci_level, 1))

    def g(lam: float) -> float:
        return llf(lam) - (l_max - cut)

    lo = optimize.brentq(g, grid[0], lam_hat) if g(grid[0]) < 0 else -math.inf
    hi = optimize.brentq(g, lam_hat, grid[-1]) if g(grid[-1]) < 0 else math.inf
    log_in = bool(lo <= 0.0 <= hi)

    # (4-20): σ_y ∝ μ^α, from the log model's fitted means
    fit = sm.OLS(np.log(y), x).fit()
    mu = np.exp(np.asarray(fit.fittedvalues))
    absr = np.abs(y - mu)
    keep = absr > 0
    aux = sm.OLS(np.log(absr[keep]), sm.add_constant(np.log(mu[keep]))).fit()
    a_hat = float(aux.params[1])
    a_ci = tuple(float(v) for v in np.asarray(aux.conf_int(alpha=1.0 - ci_level))[1])
    bp_p = float(het_breuschpagan(np.asarray(fit.resid), x)[1]) if x.shape[1] > 1 else math.nan
    homo = not (bp_p < alpha)
    ok = log_in and homo
    if ok:
        verdict = (f"log transform appropriate: λ = {lam_hat:.2f} [{lo:.2f}, {hi:.2f}] contains 0,"
                   f" ln-scale residuals homoscedastic (Breusch–Pagan p = {bp_p:.3f})")
    else:
        why = []
        if not log_in:
            why.append(f"λ = {lam_hat:.2f} [{lo:.2f}, {hi:.2f}] excludes 0")
        if not homo:
            why.append(f"ln-scale residuals heteroscedastic (Breusch–Pagan p = {bp_p:.3g})")
        verdict = "log transform NOT appropriate: " + "; ".join(why)
    return BoxCoxCheck(lambda_hat=lam_hat, lambda_ci=(float(lo), float(hi)), log_in_ci=log_in,
                       alpha_mean_power=a_hat, alpha_ci=(a_ci[0], a_ci[1]),
                       lambda_variance=1.0 - a_hat, breusch_pagan_p=bp_p, alpha=alpha,
                       log_appropriate=ok, verdict=verdict)


@dataclass
class EliminationStep:
    """One step of backward elimination (Fig. 4-6): the fit, the variable tried, the decision.

    ``candidate`` is the least significant variable of ``fit`` (largest p above alpha), None
    when all are significant; ``reduced`` the fit without it; ``accepted`` whether it was
    dropped; ``reason`` one line.
    """

    step: int
    fit: OLSFit
    candidate: str | None
    reduced: OLSFit | None
    accepted: bool
    reason: str

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return {"step": self.step, "variables": list(self.fit.variables),
                "adj_r2": self.fit.adj_r2, "normality_p": self.fit.normality["p_value"],
                "p_values": {v: self.fit.p[v] for v in self.fit.variables},
                "candidate": self.candidate,
                "reduced_adj_r2": None if self.reduced is None else self.reduced.adj_r2,
                "reduced_normality_p": None if self.reduced is None
                else self.reduced.normality["p_value"],
                "accepted": self.accepted, "reason": self.reason}


def backward_elimination(table, variables: Sequence[str] = CANDIDATES, alpha: float = 0.05,
                         adj_r2_tol: float = 0.02, normality_alpha: float = 0.05,
                         ) -> tuple[OLSFit, list[EliminationStep]]:
    """Backward elimination of §4.5.3 (Fig. 4-6) on one CMV position's rows.

    Start from all ``variables``; repeatedly take the variable with the largest p value; if it
    is above ``alpha`` and the fit without it stays adequate — adjusted R² drops by no more
    than ``adj_r2_tol`` and the residuals stay normal (Shapiro–Wilk p ≥ ``normality_alpha``,
    or the current fit already failed that test) — drop it; otherwise stop and keep the current
    equations (the previous ones are the best, §4.5.3). Returns (final fit, steps).
    """
    current = fit_ols(table, variables)
    steps: list[EliminationStep] = []
    while True:
        k = len(steps) + 1
        if not current.variables:
            steps.append(EliminationStep(k, current, None, None, False, "no variables left"))
            break
        worst = max(current.variables, key=lambda v: current.p[v])
        if not current.p[worst] > alpha:
            steps.append(EliminationStep(k, current, None, None, False,
                                         f"all variables significant (p ≤ {alpha:g})"))
            break
        reduced = fit_ols(table, [v for v in current.variables if v != worst])
        d_adj = current.adj_r2 - reduced.adj_r2
        was_normal = not current.normality["p_value"] < normality_alpha
        still_normal = not reduced.normality["p_value"] < normality_alpha
        if d_adj > adj_r2_tol:
            steps.append(EliminationStep(
                k, current, worst, reduced, False,
                f"keep {worst} (p = {current.p[worst]:.3g}): adjusted R² would drop by "
                f"{d_adj:.3f} > {adj_r2_tol:g}"))
            break
        if was_normal and not still_normal:
            steps.append(EliminationStep(
                k, current, worst, reduced, False,
                f"keep {worst} (p = {current.p[worst]:.3g}): residuals would fail normality "
                f"(Shapiro–Wilk p = {reduced.normality['p_value']:.3g})"))
            break
        steps.append(EliminationStep(
            k, current, worst, reduced, True,
            f"drop {worst} (p = {current.p[worst]:.3g} > {alpha:g}): adjusted R² "
            f"{current.adj_r2:.3f} → {reduced.adj_r2:.3f}, Shapiro–Wilk p "
            f"{reduced.normality['p_value']:.3g}"))
        current = reduced
    return current, steps


@dataclass
class CmvAnalysis:
    """The analysis of one CMV position: full fit, elimination steps, final fit, Box–Cox check,
    domain of the data (min/max per candidate) and the hold-out error (None if not done)."""

    cmv: str
    n: int
    full: OLSFit
    steps: list[EliminationStep]
    final: OLSFit
    box_cox: BoxCoxCheck
    domain: dict[str, tuple[float, float]]
    holdout: dict | None = None

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return {"cmv": self.cmv, "n": self.n, "full": self.full.to_dict(),
                "steps": [s.to_dict() for s in self.steps], "final": self.final.to_dict(),
                "box_cox": self.box_cox.to_dict(),
                "domain": {k: list(v) for k, v in self.domain.items()},
                "holdout": self.holdout}


@dataclass
class StabilityFit:
    """Result of :func:`fit_stability`: per-CMV analyses and the settings used."""

    per_cmv: dict[str, CmvAnalysis]
    alpha: float
    adj_r2_tol: float
    variables: list[str]
    table: Any = field(repr=False, default=None)

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return {"alpha": self.alpha, "adj_r2_tol": self.adj_r2_tol,
                "variables": list(self.variables),
                "normality_test": "shapiro-wilk (scipy.stats.shapiro)",
                "per_cmv": {c: a.to_dict() for c, a in self.per_cmv.items()}}

    def estimator(self, cam_reference: dict | None = None) -> CovEstimator:
        """The final equations as a :class:`CovEstimator`."""
        return CovEstimator.from_fit(self, cam_reference=cam_reference)


def _holdout_split(n: int, fraction: float, seed: int) -> np.ndarray:
    """Boolean mask of the held-out rows (reproducible: numpy default_rng(seed))."""
    n_test = max(1, round(fraction * n))
    idx = np.random.default_rng(seed).permutation(n)[:n_test]
    mask = np.zeros(n, dtype=bool)
    mask[idx] = True
    return mask


def fit_stability(table, alpha: float = 0.05, variables: Sequence[str] = CANDIDATES,
                  adj_r2_tol: float = 0.02, normality_alpha: float = 0.05,
                  holdout_fraction: float = 0.2, holdout_seed: int = 0) -> StabilityFit:
    """The regression analysis of §4.5 per CMV position (Fig. 4-6, Tables 4-2/4-3).

    ``table``: a DataFrame / mapping with cov_imep_pct [%], cmv and the ``variables`` (public
    units: deg CA, deg BTDC, kPa, rev/min, deg CA); validated by
    :func:`validate_stability_table`. For each CMV position: OLS of ln(COV) on all variables
    (4-16), the Box–Cox check (4-17…4-20), :func:`backward_elimination` at significance
    ``alpha``. With ``holdout_fraction`` > 0 the whole procedure is repeated on a reproducible
    training split (``default_rng(holdout_seed)``) and the back-transformed prediction error
    exp(fit) − COV on the held-out rows is reported in COV percentage points (RMSE, MAE).
    """
    if not 0.0 < alpha < 1.0:
        raise _bad("alpha", alpha, "must be within 0..1 (exclusive)")
    if not 0.0 <= holdout_fraction < 0.5:
        raise _bad("holdout_fraction", holdout_fraction, "must be within 0..0.5")
    variables = list(variables)
    t = validate_stability_table(table, variables)
    per = {}
    for cmv in CMV_POSITIONS:
        rows = t[t["cmv"] == cmv].reset_index(drop=True)
        full = fit_ols(rows, variables)
        final, steps = backward_elimination(rows, variables, alpha, adj_r2_tol, normality_alpha)
        bc = box_cox_check(rows, variables, alpha)
        domain = {v: (float(rows[v].min()), float(rows[v].max())) for v in variables}
        hold = None
        if holdout_fraction > 0.0:
            mask = _holdout_split(len(rows), holdout_fraction, holdout_seed)
            train, test = rows[~mask], rows[mask]
            if len(train) >= len(variables) + 2:
                f_tr, _ = backward_elimination(train, variables, alpha, adj_r2_tol,
                                               normality_alpha)
                pred = np.exp(f_tr.coef["const"] + sum(
                    f_tr.coef[v] * test[v].to_numpy(dtype=float) for v in f_tr.variables))
                err = pred - test[RESPONSE].to_numpy(dtype=float)
                hold = {"fraction": holdout_fraction, "seed": holdout_seed,
                        "n_train": len(train), "n_test": len(test),
                        "variables": list(f_tr.variables),
                        "rmse_pct_points": float(np.sqrt(np.mean(err**2))),
                        "mae_pct_points": float(np.mean(np.abs(err))),
                        "cov_mean_pct": float(test[RESPONSE].mean())}
        per[cmv] = CmvAnalysis(cmv=cmv, n=len(rows), full=full, steps=steps, final=final,
                               box_cox=bc, domain=domain, holdout=hold)
    return StabilityFit(per_cmv=per, alpha=alpha, adj_r2_tol=adj_r2_tol, variables=variables,
                        table=t)


# =============================================================================================
# The sensor: COV = exp(b0 + Σ b_j x_j) per CMV position (eqs. 4-21, 4-22)
# =============================================================================================

MODEL_KIND = "enginecal.cov_estimator"
MODEL_VERSION = 1


class CovEstimator:
    """Real-time COV-of-IMEP estimator from the final regression equations (4-21, 4-22).

    Per CMV position: cov_imep_pct = exp(b0 + Σ_j b_j x_j) with the variables the elimination
    kept (the dissertation's: 10–90 % burn duration [deg CA] and MAP [kPa]); exp of the ln-scale
    fit, i.e. the median COV at those inputs. Each equation records its validity domain
    (min/max of every candidate in the data it was fitted on); inputs outside it are flagged as
    extrapolation. Saved as plain JSON (:meth:`to_json` / :meth:`from_json`).

    ``cam_reference`` = {"overlap_deg", "icl_atdc", "ecl_btdc"} at the default cams (from the
    engine spec) lets :meth:`predict_from_sensor` compute the valve overlap from ICL/ECL when an
    equation needs it (see :func:`overlap_deg`).
    """

    def __init__(self, equations: Mapping[str, Mapping[str, Any]], alpha: float = 0.05,
                 cam_reference: Mapping[str, float] | None = None, meta: dict | None = None):
        for cmv in CMV_POSITIONS:
            if cmv not in equations:
                raise _bad("equations", f"no equation for cmv={cmv!r}",
                           "both CMV positions are needed")
        self.equations = {c: {"intercept": float(e["intercept"]),
                              "coefficients": {k: float(v)
                                               for k, v in e["coefficients"].items()},
                              **{k: v for k, v in e.items()
                                 if k not in ("intercept", "coefficients")}}
                          for c, e in equations.items()}
        for c, e in self.equations.items():
            for v in e["coefficients"]:
                if v not in CANDIDATES:
                    raise _bad("equations", f"{c}: variable {v!r}",
                               "must be one of " + ", ".join(CANDIDATES))
        self.alpha = float(alpha)
        self.cam_reference = None if cam_reference is None else {
            k: float(cam_reference[k]) for k in ("overlap_deg", "icl_atdc", "ecl_btdc")}
        self.meta = dict(meta or {})

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def from_fit(cls, fit: StabilityFit, cam_reference: Mapping[str, float] | None = None,
                 ) -> CovEstimator:
        """The final equations of a :class:`StabilityFit` (with their t/p values and domain)."""
        eqs = {}
        for cmv, a in fit.per_cmv.items():
            f = a.final
            eqs[cmv] = {
                "intercept": f.coef["const"],
                "coefficients": {v: f.coef[v] for v in f.variables},
                "std_err": {k: f.std_err[k] for k in ("const", *f.variables)},
                "t": {k: f.t[k] for k in ("const", *f.variables)},
                "p": {k: f.p[k] for k in ("const", *f.variables)},
                "n": f.n, "adj_r2": f.adj_r2, "sigma_ln": f.sigma_ln,
                "normality_p": f.normality["p_value"],
                "domain": {k: list(v) for k, v in a.domain.items()},
                "holdout": a.holdout,
            }
        return cls(eqs, alpha=fit.alpha, cam_reference=cam_reference)

    @staticmethod
    def cam_reference_from_spec(spec) -> dict[str, float]:
        """The spec's overlap at the default centrelines (for :meth:`predict_from_sensor`)."""
        v = spec.valves
        return {"overlap_deg": float(v.overlap_deg),
                "icl_atdc": float(v.intake.default_centreline),
                "ecl_btdc": float(v.exhaust.default_centreline)}

    # -- evaluation --------------------------------------------------------------------------
    def variables(self, cmv: str) -> list[str]:
        """The variables of the equation for ``cmv``."""
        return list(self._eq(cmv)["coefficients"])

    def _eq(self, cmv: str) -> dict:
        c = str(cmv).strip().lower()
        if c not in self.equations:
            raise _bad("cmv", repr(cmv), "must be 'unblocked' or 'blocked'")
        return self.equations[c]

    def _inputs(self, cmv: str, values: Mapping[str, Any]) -> dict[str, np.ndarray]:
        eq = self._eq(cmv)
        need = list(eq["coefficients"])
        out = {}
        for v in need:
            if values.get(v) is None:
                raise _bad(v, "missing", f"the {cmv} equation needs " + ", ".join(need))
            arr = np.asarray(values[v], dtype=float)
            if not np.all(np.isfinite(arr)):
                raise _bad(v, arr if arr.ndim == 0 else "non-finite value",
                           "must be a finite number")
            out[v] = arr
        return out

    def evaluate(self, cmv: str, **values) -> dict[str, Any]:
        """COV and extrapolation flags: {"cov_imep_pct", "extrapolated", "outside"}.

        ``values``: the equation's variables by public name (scalars or arrays; others are
        ignored). ``extrapolated`` is True (per element) where any used variable lies outside
        the fitted domain; ``outside`` names those variables.
        """
        eq = self._eq(cmv)
        x = self._inputs(cmv, values)
        ln = eq["intercept"] + sum(b * x[v] for v, b in eq["coefficients"].items())
        cov = np.exp(np.asarray(ln, dtype=float))
        flag = np.zeros(np.shape(cov), dtype=bool)
        outside = []
        dom = eq.get("domain") or {}
        for v, arr in x.items():
            if v in dom:
                lo, hi = dom[v]
                o = (arr < lo) | (arr > hi)
                if np.any(o):
                    outside.append(v)
                flag = flag | o
        scalar = cov.ndim == 0
        return {"cov_imep_pct": float(cov) if scalar else cov,
                "extrapolated": bool(flag) if scalar else flag, "outside": outside}

    def predict(self, burn_10_90_deg=None, map_kpa=None, cmv: str = "unblocked", **others):
        """COV of IMEP [%] from 10–90 % burn duration [deg CA] and MAP [kPa] (eqs. 4-21/4-22).

        ``others`` (spark_btdc, rpm, overlap_deg) are needed only if the elimination kept them
        for that CMV position. Scalars give a float, arrays an array. See :meth:`evaluate` for
        the extrapolation flags.
        """
        return self.evaluate(cmv, burn_10_90_deg=burn_10_90_deg, map_kpa=map_kpa,
                             **others)["cov_imep_pct"]

    def predict_from_sensor(self, burn_sensor, rpm, icl_atdc, ecl_btdc, map_kpa, spark_btdc,
                            cmv: str = "unblocked"):
        """COV [%] when only rpm [rev/min], cams [deg], MAP [kPa] and spark [deg BTDC] are known.

        The 10–90 % burn duration comes from ``burn_sensor`` (the §4.3 virtual sensor, Fig.
        4-2). Expected interface: ``burn_sensor.predict(inputs)`` where ``inputs`` is a dict of
        1-D float arrays {"rpm", "icl_atdc", "ecl_btdc", "map_kpa", "spark_btdc"} plus "cmv"
        (array of str); it returns the burn duration [deg CA] as an array-like of the same
        length, or a mapping with key ``burn_10_90_deg``. Scalars in give a float out.
        """
        scalar = np.ndim(rpm) == 0
        rpm_a = np.atleast_1d(np.asarray(rpm, dtype=float))
        n = rpm_a.size

        def col(v):
            a = np.atleast_1d(np.asarray(v, dtype=float))
            return np.broadcast_to(a, (n,)).astype(float)

        inputs = {"rpm": rpm_a, "icl_atdc": col(icl_atdc), "ecl_btdc": col(ecl_btdc),
                  "map_kpa": col(map_kpa), "spark_btdc": col(spark_btdc),
                  "cmv": np.array([str(cmv)] * n)}
        if not hasattr(burn_sensor, "predict"):
            raise _bad("burn_sensor", type(burn_sensor).__name__,
                       "needs a predict(inputs) method returning burn_10_90_deg")
        out = burn_sensor.predict(inputs)
        if isinstance(out, Mapping):
            out = out["burn_10_90_deg"]
        burn = np.asarray(out, dtype=float).reshape(-1)
        if burn.size != n:
            raise _bad("burn_sensor", f"{burn.size} values for {n} inputs",
                       "predict must return one burn duration per input")
        values = {"burn_10_90_deg": burn, "map_kpa": inputs["map_kpa"],
                  "spark_btdc": inputs["spark_btdc"], "rpm": rpm_a}
        if "overlap_deg" in self.variables(cmv):
            if self.cam_reference is None:
                raise _bad("overlap_deg", "no cam reference",
                           "the equation needs valve overlap: build the estimator with "
                           "cam_reference (CovEstimator.cam_reference_from_spec)")
            r = self.cam_reference
            values["overlap_deg"] = (r["overlap_deg"] - (inputs["icl_atdc"] - r["icl_atdc"])
                                     - (inputs["ecl_btdc"] - r["ecl_btdc"]))
        cov = self.evaluate(cmv, **values)["cov_imep_pct"]
        return float(np.asarray(cov).reshape(-1)[0]) if scalar else cov

    def equation_text(self, cmv: str, digits: int = 4) -> str:
        """The equation as text, e.g. ``COV_IMEP = exp(-1.96 + 0.106·burn_10_90_deg + …)``."""
        eq = self._eq(cmv)
        s = f"COV_IMEP[%] = exp({eq['intercept']:.{digits}g}"
        for v, b in eq["coefficients"].items():
            s += f" {'-' if b < 0 else '+'} {abs(b):.{digits}g}·{v}"
        return s + ")"

    # -- JSON ----------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return {"kind": MODEL_KIND, "version": MODEL_VERSION,
                "form": "cov_imep_pct = exp(intercept + sum(coefficients[x] * x))",
                "source": "dissertation ch. 4, eqs. (4-16), (4-21), (4-22)",
                "alpha": self.alpha, "cam_reference": self.cam_reference,
                "equations": _jsonable(self.equations), "meta": _jsonable(self.meta)}

    def to_json(self, path: str | Path | None = None) -> str:
        """The model as a JSON string; written to ``path`` (atomically) when given."""
        text = json.dumps(self.to_dict(), indent=2, allow_nan=False)
        if path is not None:
            p = Path(path)
            p.parent.mkdir(parents=True, exist_ok=True)
            tmp = p.with_name(p.name + ".tmp")
            tmp.write_text(text + "\n", encoding="utf-8")
            tmp.replace(p)
        return text

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CovEstimator:
        """Inverse of :meth:`to_dict` (one-line ValueError on a wrong document)."""
        if not isinstance(d, Mapping) or d.get("kind") != MODEL_KIND:
            raise _bad("model", "not a COV estimator", f"kind must be {MODEL_KIND!r}")
        if d.get("version") != MODEL_VERSION:
            raise _bad("model", f"version {d.get('version')!r}", f"must be {MODEL_VERSION}")
        try:
            return cls(d["equations"], alpha=d.get("alpha", 0.05),
                       cam_reference=d.get("cam_reference"), meta=d.get("meta"))
        except (KeyError, TypeError) as exc:
            raise _bad("model", f"missing or wrong entry {exc}", "a COV estimator JSON") from None

    @classmethod
    def from_json(cls, source: str | Path) -> CovEstimator:
        """Read a model from a JSON file path (or a JSON string starting with '{')."""
        if isinstance(source, str) and source.lstrip().startswith("{"):
            text = source
        else:
            p = Path(source)
            if not p.is_file():
                raise _bad("model", repr(str(p)), "file not found")
            text = p.read_text(encoding="utf-8")
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise _bad("model", f"invalid JSON (line {exc.lineno})", "a COV estimator JSON") \
                from None
        return cls.from_dict(d)


def _jsonable(x):
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# =============================================================================================
# Figures (Figs. 4-3, 4-4, 4-7, 4-8, 4-9, 4-10) and the printed report
# =============================================================================================


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trends(table, out_dir: str | Path) -> list[Path]:
    """Trend scatters of COV of IMEP [%] against each candidate, one figure per CMV position.

    Figs. 4-3 (unblocked) and 4-4 (blocked) of the dissertation show COV against the 10–90 %
    burn duration and (dp/dθ)max; here also spark, MAP, speed and valve overlap (§4.4).
    Files ``stability_trends_<cmv>.png``.
    """
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = validate_stability_table(table)
    xs = ["burn_10_90_deg", "dpdtheta_max_bar_per_deg", "spark_btdc", "map_kpa", "rpm",
          "overlap_deg"]
    paths = []
    for cmv in CMV_POSITIONS:
        rows = t[t["cmv"] == cmv]
        fig, axes = plt.subplots(2, 3, figsize=(12, 7), constrained_layout=True)
        for ax, x in zip(axes.ravel(), xs, strict=True):
            if x in rows.columns:
                ax.scatter(rows[x], rows[RESPONSE], s=14, alpha=0.8)
            ax.set_xlabel(LABELS[x])
            ax.set_ylabel(LABELS[RESPONSE])
            ax.grid(alpha=0.3)
        fig.suptitle(f"COV of IMEP trends, CMV {cmv} ({len(rows)} points; cf. Figs. 4-3, 4-4)")
        p = out_dir / f"stability_trends_{cmv}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def normal_probability_points(residuals) -> tuple[np.ndarray, np.ndarray]:
    """(ordered residuals r_(i), Φ⁻¹(p_i)) with p_i = (i − 0.5)/N (eq. 4-15)."""
    from scipy import stats

    r = np.sort(np.asarray(residuals, dtype=float))
    p = (np.arange(1, r.size + 1) - 0.5) / r.size
    return r, stats.norm.ppf(p)


def plot_residuals(fit: StabilityFit, out_dir: str | Path) -> list[Path]:
    """Normal probability plot (eq. 4-15) and histogram of the final fit's ln-scale residuals.

    Figs. 4-7 (unblocked) and 4-8 (blocked). Files ``stability_residuals_<cmv>.png``.
    """
    from scipy import stats

    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for cmv, a in fit.per_cmv.items():
        f = a.final
        r, q = normal_probability_points(f.residuals)
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
        ax1.plot(r, q, "o", ms=4)
        s = f.sigma_ln if f.sigma_ln > 0 else 1.0
        line = np.array([r.min(), r.max()])
        ax1.plot(line, line / s, "-", lw=1, label=f"N(0, {s:.3f}²)")
        ax1.set_xlabel("residual of ln(COV)")
        ax1.set_ylabel("Φ⁻¹((i − 0.5)/N)")
        ax1.set_title(f"normal probability plot (Shapiro–Wilk p = "
                      f"{f.normality['p_value']:.3f})")
        ax1.grid(alpha=0.3)
        ax1.legend()
        ax2.hist(f.residuals, bins=max(5, min(20, f.n // 4)), density=True, alpha=0.7)
        xx = np.linspace(r.min() - s, r.max() + s, 200)
        ax2.plot(xx, stats.norm.pdf(xx, 0.0, s), "-", lw=1)
        ax2.set_xlabel("residual of ln(COV)")
        ax2.set_ylabel("density")
        ax2.set_title("histogram of the residuals")
        fig.suptitle(f"CMV {cmv}: ln(COV) ~ " + (" + ".join(f.variables) or "const")
                     + " (cf. Figs. 4-7, 4-8)")
        p = out_dir / f"stability_residuals_{cmv}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def plot_response_surfaces(fit: StabilityFit, out_dir: str | Path) -> list[Path]:
    """Response surfaces of the final equations over their data domain (Figs. 4-9, 4-10).

    Axes: the two kept variables of largest |t| (burn duration and MAP in the dissertation);
    further kept variables are held at their data mean; the data are overlaid. One kept
    variable gives a curve. Files ``stability_surface_<cmv>.png``.
    """
    plt = _plt()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    est = CovEstimator.from_fit(fit)
    t = fit.table
    paths = []
    for cmv, a in fit.per_cmv.items():
        f = a.final
        rows = t[t["cmv"] == cmv] if t is not None else None
        axes_vars = sorted(f.variables, key=lambda v: -abs(f.t[v]))[:2]
        means = {v: float(rows[v].mean()) if rows is not None else float(np.mean(a.domain[v]))
                 for v in f.variables}
        p = out_dir / f"stability_surface_{cmv}.png"
        if len(axes_vars) == 2:
            (v1, v2) = axes_vars
            g1 = np.linspace(*a.domain[v1], 40)
            g2 = np.linspace(*a.domain[v2], 40)
            m1, m2 = np.meshgrid(g1, g2)
            vals = {**{v: np.full(m1.shape, means[v]) for v in f.variables}, v1: m1, v2: m2}
            z = est.evaluate(cmv, **vals)["cov_imep_pct"]
            fig = plt.figure(figsize=(8, 6), constrained_layout=True)
            ax = fig.add_subplot(projection="3d")
            ax.plot_surface(m1, m2, z, cmap="viridis", alpha=0.75, linewidth=0)
            if rows is not None:
                ax.scatter(rows[v1], rows[v2], rows[RESPONSE], c="k", s=10)
            ax.set_xlabel(LABELS[v1])
            ax.set_ylabel(LABELS[v2])
            ax.set_zlabel(LABELS[RESPONSE])
        else:
            fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
            if axes_vars:
                v1 = axes_vars[0]
                g1 = np.linspace(*a.domain[v1], 100)
                ax.plot(g1, est.evaluate(cmv, **{v1: g1})["cov_imep_pct"], "-")
                if rows is not None:
                    ax.scatter(rows[v1], rows[RESPONSE], s=10, c="k")
                ax.set_xlabel(LABELS[v1])
            else:
                ax.axhline(math.exp(f.coef["const"]))
            ax.set_ylabel(LABELS[RESPONSE])
        fig.suptitle(f"CMV {cmv}: {est.equation_text(cmv, 3)} (cf. Figs. 4-9, 4-10)",
                     fontsize=9)
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def write_stability_figures(fit: StabilityFit, out_dir: str | Path) -> list[Path]:
    """All diagnostic figures of §4.4–4.5 into ``out_dir`` (trends, residuals, surfaces)."""
    return [*plot_trends(fit.table, out_dir), *plot_residuals(fit, out_dir),
            *plot_response_surfaces(fit, out_dir)]


def print_fit_report(fit: StabilityFit, console) -> None:
    """Print, per CMV position, every elimination step, the final coefficient table (layout of
    Tables 4-2/4-3: coefficient, std err, t, p, 95 % CI), adj. R², residual normality, the
    Box–Cox check and the hold-out error, on a rich console."""
    from rich.table import Table

    for cmv, a in fit.per_cmv.items():
        console.print(f"[bold]CMV {cmv}[/bold]: {a.n} points; {a.box_cox.verdict}")
        steps = Table(title=f"backward elimination, CMV {cmv} (alpha = {fit.alpha:g})",
                      title_justify="left")
        for col in ("step", "variables (p)", "adj R²", "SW p", "decision"):
            steps.add_column(col)
        for s in a.steps:
            vs = ", ".join(f"{v} ({s.fit.p[v]:.3g})" for v in s.fit.variables) or "—"
            steps.add_row(str(s.step), vs, f"{s.fit.adj_r2:.3f}",
                          f"{s.fit.normality['p_value']:.3f}", s.reason)
        console.print(steps)
        f = a.final
        tab = Table(title=f"final equation, CMV {cmv}: ln(COV_IMEP) (n = {f.n}, adj R² = "
                    f"{f.adj_r2:.3f}, Shapiro–Wilk p = {f.normality['p_value']:.3f})",
                    title_justify="left")
        for col in ("predictor", "coefficient", "std err", "t", "p", "95 % CI"):
            tab.add_column(col, justify="right" if col != "predictor" else "left")
        for k in ("const", *f.variables):
            tab.add_row(k, f"{f.coef[k]:.6g}", f"{f.std_err[k]:.3g}", f"{f.t[k]:.2f}",
                        f"{f.p[k]:.3g}", f"[{f.ci_low[k]:.4g}, {f.ci_high[k]:.4g}]")
        console.print(tab)
        if a.holdout:
            h = a.holdout
            console.print(f"held-out error ({h['n_test']} of {h['n_train'] + h['n_test']} "
                          f"points, seed {h['seed']}): RMSE {h['rmse_pct_points']:.3f} COV "
                          f"points, MAE {h['mae_pct_points']:.3f} (mean COV "
                          f"{h['cov_mean_pct']:.2f} %)")
    est = CovEstimator.from_fit(fit)
    for cmv in fit.per_cmv:
        console.print(f"[bold]{cmv}[/bold]: {est.equation_text(cmv)}", markup=True)


def run_stability_demo(out_dir: Path, console, n_per_cmv: int = 12, cycles: int = 40,
                       seed: int = 0, spec=None) -> dict:
    """Main-job demo of chapter 4: collect a small stability set, fit it, print, plot.

    Collects ``n_per_cmv`` points per CMV position at ``cycles`` cycles (``spec``, default the
    bundled engine), runs :func:`fit_stability` (alpha 0.05, 20 % hold-out), prints the
    elimination steps and final equations (4-21/4-22 form) on the rich ``console``, writes
    ``stability_data.parquet``, ``stability_cov_model.json`` and the figures into ``out_dir``.
    Returns {"data", "model", "figures", "equations", "failed_points", "wall_s"}.
    """
    from enginecal.engines.spec import load_engine

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    spec = load_engine(None) if spec is None else spec
    console.print(f"stability: collecting {n_per_cmv} points per CMV position, {cycles} cycles "
                  f"each (seed {seed}) …")
    data = collect_stability_data(spec, n_per_cmv=n_per_cmv, cycles=cycles, seed=seed)
    data_path = write_stability_table(data, out_dir / "stability_data.parquet")
    failed = int((~data["ok"].astype(bool)).sum())
    if failed:
        console.print(f"stability: {failed} point(s) failed: "
                      + "; ".join(sorted(set(data.loc[~data['ok'].astype(bool), 'error']))))
    fit = fit_stability(data, alpha=0.05)
    print_fit_report(fit, console)
    est = fit.estimator(cam_reference=CovEstimator.cam_reference_from_spec(spec))
    model_path = out_dir / "stability_cov_model.json"
    est.to_json(model_path)
    figures = write_stability_figures(fit, out_dir)
    wall = time.perf_counter() - t0
    console.print(f"stability: wrote {data_path.name}, {model_path.name} and "
                  f"{len(figures)} figures to {out_dir} ({wall:.0f} s)")
    return {"data": data_path, "model": model_path, "figures": figures,
            "equations": {c: est.equation_text(c) for c in CMV_POSITIONS},
            "failed_points": failed, "wall_s": wall}


__all__ = [
    "CANDIDATES", "CMV_POSITIONS", "RESPONSE", "TABLE_COLUMNS", "BoxCoxCheck", "CmvAnalysis",
    "CovEstimator", "EliminationStep", "OLSFit", "StabilityFit", "backward_elimination",
    "box_cox_check", "collect_stability_data", "fit_ols", "fit_stability",
    "normal_probability_points", "overlap_deg", "plot_residuals", "plot_response_surfaces",
    "plot_trends", "print_fit_report", "read_stability_table", "run_stability_demo",
    "stability_design", "validate_stability_table", "write_stability_figures",
    "write_stability_table",
]
