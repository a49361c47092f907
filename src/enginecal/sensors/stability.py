"""Combustion-stability virtual sensor: COV of IMEP by statistical regression (dissertation ch. 4).

The orchestration — collect, analyse, fit — of §4.4–4.5 (docs/design.md §6.5); the parts live
in their own modules:

* **Data** (:func:`collect_stability_data`): the bundled DoE plan ``stability``
  (:mod:`enginecal.doe.plans`, run kind ``testcell``: the virtual test cell, 84 consecutive
  cycles per point) run as a campaign (:func:`enginecal.doe.campaign.run_campaign`) — the
  crash-safe store, kill/resume, the local pool or Dask — over the region where stability
  matters: speed 1000–3000 rpm, BMEP 100–400 kPa, stoichiometric, spark at MBT, both CMV
  positions, cams spread by a maximin Latin hypercube per CMV position (or taken from a cam
  schedule). One row per point with the columns of :data:`TABLE_COLUMNS`; failed points are
  rows with ``ok = False`` and the one-line reason in ``error``.
* **Analysis** (:func:`fit_stability`): per CMV position, OLS of ln(COV_IMEP) on the five
  candidates of §4.3 with t-tests, the Box–Cox check and backward elimination — the
  statistics are :mod:`enginecal.analysis.regression`.
* **Sensor**: :class:`enginecal.sensors.cov.CovEstimator` (the final equations 4-21/4-22).
* **Figures**: :mod:`enginecal.sensors.stability_plots`.

Units are those of the public names: COV in %, angles in deg CA (spark deg BTDC), MAP in kPa,
speed in rev/min, valve overlap in deg CA at the spec's event lift.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from enginecal.analysis.regression import (
    BoxCoxCheck,
    EliminationStep,
    OLSFit,
    fit_ols,
    holdout_split,
    normal_probability_points,
)
from enginecal.analysis.regression import backward_elimination as _elimination
from enginecal.analysis.regression import box_cox_check as _box_cox
from enginecal.doe.runners import overlap_from_cams
from enginecal.errors import bad
from enginecal.io import check_input_file, check_output_path, read_table, write_table
from enginecal.sensors.cov import (
    CANDIDATES,
    CMV_POSITIONS,
    LABELS,
    RESPONSE,
    TABLE_COLUMNS,
    CovEstimator,
)
from enginecal.sensors.stability_plots import (
    plot_residuals,
    plot_response_surfaces,
    plot_trends,
    write_stability_figures,
)

DEFAULT_ICL_RANGE = (100.0, 130.0)
"""Intake centreline range [deg ATDC] of the calibration (docs/design.md §6.6)."""
DEFAULT_ECL_RANGE = (90.0, 126.0)
"""Exhaust centreline range [deg BTDC] of the calibration (docs/design.md §6.6); clipped to
the spec's phasing limits."""

MAX_POINTS_PER_CMV = 10_000
"""The most points per CMV position one collection may ask for."""


def box_cox_check(table, variables: Sequence[str] = CANDIDATES, alpha: float = 0.05,
                  ci_level: float = 0.95) -> BoxCoxCheck:
    """Box–Cox check of the log transform of cov_imep_pct (eqs. 4-17…4-20) on the candidate
    variables; see :func:`enginecal.analysis.regression.box_cox_check`."""
    return _box_cox(table, variables, alpha, ci_level)


def backward_elimination(table, variables: Sequence[str] = CANDIDATES, alpha: float = 0.05,
                         adj_r2_tol: float = 0.02, normality_alpha: float = 0.05,
                         ) -> tuple[OLSFit, list[EliminationStep]]:
    """Backward elimination of §4.5.3 (Fig. 4-6) over the candidate variables; see
    :func:`enginecal.analysis.regression.backward_elimination`."""
    return _elimination(table, variables, alpha, adj_r2_tol, normality_alpha)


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
    return overlap_from_cams(spec, icl_atdc, ecl_btdc)


def _number(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise bad(name, f"{v!r}", "must be a finite number")
    return float(v)


def stability_plan(spec, n_per_cmv: int = 60, seed: int = 0, rpm_min: float = 1000.0,
                   rpm_max: float = 3000.0, bmep_min_kpa: float = 100.0,
                   bmep_max_kpa: float = 400.0, icl_range=DEFAULT_ICL_RANGE,
                   ecl_range=DEFAULT_ECL_RANGE, cycles: int = 84,
                   cam_schedule: Callable[[float, float, str], tuple[float, float]] | None = None):
    """The sampled stability plan (a :class:`~enginecal.doe.plan.PlanTable`, kind
    ``testcell``): the bundled plan ``stability`` with these ranges.

    Per CMV position a maximin Latin hypercube (seed ``seed · 1000 + k`` for position k, 20
    candidates) over speed [rev/min], target BMEP [kPa] and the two cam centrelines (ICL deg
    ATDC, ECL deg BTDC, within ``icl_range``/``ecl_range`` ∩ the spec's phasing limits), spark
    "mbt", φ = 1, ``cycles`` cycles and one perturbation seed per point (``cycle_seed``,
    ``numpy.random.default_rng(seed)``). With ``cam_schedule(rpm, bmep_kpa, cmv) ->
    (icl_atdc, ecl_btdc)`` (e.g. the calibration maps of §5) the cams come from it instead
    (§4.4: cams at their best-bsfc settings).
    """
    from enginecal.doe.plan import load_plan, parse_plan

    if isinstance(n_per_cmv, bool) or not isinstance(n_per_cmv, int) or n_per_cmv < 1:
        raise bad("n_per_cmv", n_per_cmv, "must be an integer ≥ 1")
    if n_per_cmv > MAX_POINTS_PER_CMV:
        raise bad("n_per_cmv", n_per_cmv, f"at most {MAX_POINTS_PER_CMV}")
    if isinstance(cycles, bool) or not isinstance(cycles, int) or not 2 <= cycles <= 10_000:
        raise bad("cycles", cycles, "must be an integer ≥ 2 (at most 10000)")
    rpm_min, rpm_max = _number("rpm_min", rpm_min), _number("rpm_max", rpm_max)
    bmep_min_kpa = _number("bmep_min_kpa", bmep_min_kpa)
    bmep_max_kpa = _number("bmep_max_kpa", bmep_max_kpa)
    if not 500.0 <= rpm_min < rpm_max <= 7000.0:
        raise bad("rpm_min/rpm_max", f"{rpm_min:g}/{rpm_max:g}", "need 500 ≤ min < max ≤ 7000")
    if not 0.0 < bmep_min_kpa < bmep_max_kpa <= 2000.0:
        raise bad("bmep_min_kpa/bmep_max_kpa", f"{bmep_min_kpa:g}/{bmep_max_kpa:g}",
                  "need 0 < min < max ≤ 2000")
    lims = []
    for name, rng_, valve in (("icl_range", icl_range, spec.valves.intake),
                              ("ecl_range", ecl_range, spec.valves.exhaust)):
        lo, hi = (float(x) for x in valve.centreline_limits_deg)
        a, b = max(_number(name, rng_[0]), lo), min(_number(name, rng_[1]), hi)
        if not a < b:
            raise bad(name, f"{rng_[0]:g}..{rng_[1]:g}",
                      f"must overlap the cam phasing range {lo:g}..{hi:g} deg")
        lims.append((a, b))
    base = load_plan("stability").model_dump(mode="python")
    for key, (lo, hi) in (("rpm", (rpm_min, rpm_max)), ("bmep_kpa", (bmep_min_kpa, bmep_max_kpa)),
                          ("icl_atdc", lims[0]), ("ecl_btdc", lims[1])):
        base["factors"][key].update(low=lo, high=hi)
    base["fixed"]["cycles"] = cycles
    plan = parse_plan(base).sample(n_per_cmv, seed=seed)
    if cam_schedule is not None:
        for r in plan.rows:
            icl, ecl = (float(x) for x in cam_schedule(r["rpm"], r["bmep_kpa"], r["cmv"]))
            r["icl_atdc"], r["ecl_btdc"] = round(icl, 2), round(ecl, 2)
        plan.plan_hash = _hash_rows(plan)
    return plan


def _hash_rows(plan) -> str:
    """A plan hash that covers the rows (a cam schedule changes them)."""
    import hashlib
    import json

    payload = json.dumps({"plan": plan.plan_hash, "rows": plan.rows}, sort_keys=True,
                         separators=(",", ":"), default=str)
    return hashlib.sha256(payload.encode()).hexdigest()


def stability_design(spec, n_per_cmv: int = 60, seed: int = 0, rpm_min: float = 1000.0,
                     rpm_max: float = 3000.0, bmep_min_kpa: float = 100.0,
                     bmep_max_kpa: float = 400.0, icl_range=DEFAULT_ICL_RANGE,
                     ecl_range=DEFAULT_ECL_RANGE,
                     cam_schedule: Callable[[float, float, str], tuple[float, float]] | None = None,
                     ) -> list[dict]:
    """The operating points of a stability collection (list of dicts, both CMV positions):
    ``point``, ``cmv``, ``rpm``, ``bmep_target_kpa``, ``icl_atdc``, ``ecl_btdc`` of
    :func:`stability_plan`."""
    plan = stability_plan(spec, n_per_cmv, seed, rpm_min, rpm_max, bmep_min_kpa, bmep_max_kpa,
                          icl_range, ecl_range, cam_schedule=cam_schedule)
    return [{"point": r["run_id"], "cmv": r["cmv"], "rpm": r["rpm"],
             "bmep_target_kpa": r["bmep_kpa"], "icl_atdc": r["icl_atdc"],
             "ecl_btdc": r["ecl_btdc"]} for r in plan.rows]


_RESULT_COLUMNS = (
    *TABLE_COLUMNS, "bmep_kpa", "bmep_target_kpa", "icl_atdc", "ecl_btdc", "throttle_dia_cm",
    "imep_mean_kpa", "lnv_imep", "burn_10_90_std_deg", "residual_fraction", "cycles", "seed",
    "point", "ok", "error", "wall_s",
)

_OUTPUT_COLUMNS = ("cov_imep_pct", "burn_10_90_deg", "dpdtheta_max_bar_per_deg", "map_kpa",
                   "throttle_dia_cm", "imep_mean_kpa", "lnv_imep", "burn_10_90_std_deg",
                   "residual_fraction")


def stability_table_from_store(store_path: str | Path, spec=None, plan=None):
    """The stability table (pandas DataFrame, columns of :func:`collect_stability_data`) of
    a store filled by a ``stability`` campaign (read-only). With ``plan`` only its rows, in
    its order; ``spec`` computes ``overlap_deg`` for failed points."""
    import pandas as pd

    from enginecal.doe.results import store_rows

    got = {r["run_id"]: r for r in store_rows(store_path)}
    order = [r["run_id"] for r in plan.rows] if plan is not None else sorted(got)
    plan_rows = {r["run_id"]: r for r in plan.rows} if plan is not None else {}
    rows = []
    for rid in order:
        s = got.get(rid)
        src = s if s is not None else {}
        p = plan_rows.get(rid, {})

        def inp(k, default=math.nan, src=src, p=p):
            for key in (f"in_{k}", k):
                if src.get(key) is not None:
                    return src[key]
            return p.get(k, default)

        row = {c: math.nan for c in _RESULT_COLUMNS}
        icl, ecl = float(inp("icl_atdc")), float(inp("ecl_btdc"))
        row.update({"cmv": inp("cmv", ""), "rpm": float(inp("rpm")),
                    "bmep_target_kpa": float(inp("bmep_kpa")), "icl_atdc": icl,
                    "ecl_btdc": ecl, "cycles": int(inp("cycles", 0)),
                    "seed": int(inp("cycle_seed", 0)), "point": int(rid), "ok": False,
                    "error": "", "wall_s": float(src.get("wall_time_s") or math.nan)})
        if spec is not None and math.isfinite(icl) and math.isfinite(ecl):
            row["overlap_deg"] = overlap_deg(spec, icl, ecl)
        if s is None:
            row["error"] = "not run"
        elif s.get("status") != "finished":
            row["error"] = str(s.get("reason") or "failed")
        else:
            for k in _OUTPUT_COLUMNS:
                row[k] = _float(s.get(k))
            row["spark_btdc"] = _float(s.get("out_spark_btdc", s.get("spark_btdc")))
            row["bmep_kpa"] = _float(s.get("out_bmep_kpa", s.get("bmep_kpa")))
            row["overlap_deg"] = _float(s.get("overlap_deg", row["overlap_deg"]))
            finite = all(np.isfinite(row[c]) for c in (RESPONSE, *CANDIDATES))
            row["ok"] = bool(finite and row[RESPONSE] > 0.0)
            if not row["ok"]:
                row["error"] = "non-finite or non-positive test-cell result"
        rows.append(row)
    return pd.DataFrame(rows, columns=list(_RESULT_COLUMNS))


def _float(v) -> float:
    try:
        return float(v) if v is not None else math.nan
    except (TypeError, ValueError):
        return math.nan


def collect_stability_data(spec, n_per_cmv: int = 60, cycles: int = 84, seed: int = 0,
                           progress: bool = False, rpm_max: float = 3000.0,
                           bmep_max_kpa: float = 400.0, rpm_min: float = 1000.0,
                           bmep_min_kpa: float = 100.0, icl_range=DEFAULT_ICL_RANGE,
                           ecl_range=DEFAULT_ECL_RANGE, cam_schedule=None,
                           out: str | Path | None = None, engine=None,
                           only_cmv: str | None = None, store: str | Path | None = None,
                           workers: int | None = 1, timeout_s: float | None = None,
                           scheduler: str | None = None, local_cluster: int | None = None):
    """Run the virtual test cell over the stability region; return a pandas DataFrame.

    §4.4 of the dissertation: speed ≤ ``rpm_max`` [rev/min], BMEP ≤ ``bmep_max_kpa`` [kPa],
    stoichiometric, spark at MBT, both CMV positions, ``cycles`` consecutive cycles per point
    (84 in the dissertation) from which COV of IMEP [%] is computed. The design is
    :func:`stability_plan` (``n_per_cmv`` points per CMV position); it runs as a ``testcell``
    campaign (:func:`enginecal.doe.campaign.run_campaign`) into the SQLite ``store`` — give
    one to make the collection resumable (killed, it goes on from the points already
    stored); without it a temporary store is used. ``workers`` local processes (or Dask:
    ``scheduler`` / ``local_cluster``), ``timeout_s`` per point (default the kind's).

    Columns: :data:`TABLE_COLUMNS` (``burn_10_90_deg`` and ``dpdtheta_max_bar_per_deg`` are
    means over the cycles, ``map_kpa`` the converged plenum pressure, ``overlap_deg`` from
    :func:`overlap_deg`) and bmep_kpa, bmep_target_kpa, icl_atdc, ecl_btdc, throttle_dia_cm,
    imep_mean_kpa, lnv_imep, burn_10_90_std_deg, residual_fraction, cycles, seed, point, ok,
    error, wall_s. A point that fails (e.g. a BMEP target below the smallest throttle) is a row
    with ``ok = False``, NaN results and the one-line reason in ``error``; the collection goes
    on. With ``out`` (``.parquet`` or ``.csv``) the table is written (atomically) at the end.
    ``only_cmv`` runs only that position's points of the same design and seeds (the
    concatenated parts equal the full collection). ``engine`` is accepted for compatibility
    (the campaign's workers build their own).
    """
    from enginecal.doe.campaign import run_campaign

    del engine
    if out is not None:
        out = check_output_path(out, "out", inputs=[store] if store else (),
                                suffixes=(".parquet", ".csv"))
    plan = stability_plan(spec, n_per_cmv, seed, rpm_min, rpm_max, bmep_min_kpa, bmep_max_kpa,
                          icl_range, ecl_range, cycles, cam_schedule)
    if only_cmv is not None:
        if only_cmv not in CMV_POSITIONS:
            raise bad("only_cmv", repr(only_cmv), "must be 'unblocked' or 'blocked'")
        plan = plan.subset(lambda r: r["cmv"] == only_cmv)
    with tempfile.TemporaryDirectory(prefix="enginecal-stability-") as tmp:
        store_path = Path(store) if store is not None else Path(tmp) / "stability.sqlite"
        run_campaign(plan, store_path, spec, workers=workers, timeout_s=timeout_s,
                     progress=progress, scheduler=scheduler, local_cluster=local_cluster)
        table = stability_table_from_store(store_path, spec, plan)
    if out is not None:
        write_stability_table(table, out)
    return table


def write_stability_table(table, path: str | Path) -> Path:
    """Write a stability table to ``.parquet`` or ``.csv`` atomically; return the path."""
    path = check_output_path(path, "out", suffixes=(".parquet", ".csv"))
    return write_table(path, table, "out")


# =============================================================================================
# Reading and validating a table
# =============================================================================================


def read_stability_table(path: str | Path):
    """Read a stability table (``.parquet`` or ``.csv``) → validated pandas DataFrame.

    Validation is :func:`validate_stability_table` (one-line errors on bad data).
    """
    import pandas as pd

    path = Path(path)
    if path.suffix.lower() not in (".parquet", ".pq", ".csv"):
        raise bad("data", repr(str(path)), "a .parquet or .csv file")
    check_input_file(path, "data")
    cols = read_table(path, "data", allowed=("csv", "parquet"))
    return validate_stability_table(pd.DataFrame({k: list(v) if np.asarray(v).dtype == object
                                                  else v for k, v in cols.items()}))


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
            raise bad("columns", repr(col) + " missing", "need " + ", ".join(need))
    t = table.reset_index(drop=True)
    if "ok" in t.columns:
        t = t[t["ok"].astype(bool).to_numpy()]
    for col in (RESPONSE, *variables):
        try:
            vals = pd.to_numeric(t[col], errors="raise").to_numpy(dtype=float)
        except (TypeError, ValueError):
            row_i = next(i for i, v in zip(t.index, t[col], strict=True)
                         if not _is_number(v))
            raise bad(col, f"row {row_i} = {t[col][row_i]!r}", "must be a number") from None
        nonfinite = ~np.isfinite(vals)
        if nonfinite.any():
            i = int(np.argmax(nonfinite))
            raise bad(col, f"row {t.index[i]} = {vals[i]}", "must be a finite number")
        if col == RESPONSE and (vals <= 0.0).any():
            i = int(np.argmax(vals <= 0.0))
            raise bad(col, f"row {t.index[i]} = {vals[i]:g}", "must be > 0")
    cmv = t["cmv"].astype(str).str.strip().str.lower()
    wrong = ~cmv.isin(CMV_POSITIONS)
    if wrong.any():
        i = t.index[int(np.argmax(wrong.to_numpy()))]
        raise bad("cmv", f"row {i} = {t['cmv'][i]!r}", "must be 'unblocked' or 'blocked'")
    present = [c for c in CMV_POSITIONS if (cmv == c).any()]
    if len(present) < 2:
        what = f"only {present[0]!r} present" if present else "no rows"
        raise bad("cmv", what, "both CMV positions are needed")
    need_rows = len(variables) + 2
    for c in CMV_POSITIONS:
        n = int((cmv == c).sum())
        if n < need_rows:
            raise bad("data", f"{n} rows for cmv={c!r}",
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
# Regression analysis per CMV position (§4.5)
# =============================================================================================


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
        """The final equations as a fitted :class:`~enginecal.sensors.cov.CovEstimator`."""
        return CovEstimator.from_fit(self, cam_reference=cam_reference)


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
        raise bad("alpha", alpha, "must be within 0..1 (exclusive)")
    if not 0.0 <= holdout_fraction < 0.5:
        raise bad("holdout_fraction", holdout_fraction, "must be within 0..0.5")
    variables = list(variables)
    t = validate_stability_table(table, variables)
    per = {}
    for cmv in CMV_POSITIONS:
        rows = t[t["cmv"] == cmv].reset_index(drop=True)
        full = fit_ols(rows, variables)
        final, steps = _elimination(rows, variables, alpha, adj_r2_tol, normality_alpha)
        bc = _box_cox(rows, variables, alpha)
        domain = {v: (float(rows[v].min()), float(rows[v].max())) for v in variables}
        hold = None
        if holdout_fraction > 0.0:
            mask = holdout_split(len(rows), holdout_fraction, holdout_seed)
            train, test = rows[~mask], rows[mask]
            if len(train) >= len(variables) + 2:
                f_tr, _ = _elimination(train, variables, alpha, adj_r2_tol, normality_alpha)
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
# The printed report and the demo
# =============================================================================================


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
    est.save(model_path)
    figures = write_stability_figures(fit, out_dir)
    wall = time.perf_counter() - t0
    console.print(f"stability: wrote {data_path.name}, {model_path.name} and "
                  f"{len(figures)} figures to {out_dir} ({wall:.0f} s)")
    return {"data": data_path, "model": model_path, "figures": figures,
            "equations": {c: est.equation_text(c) for c in CMV_POSITIONS},
            "failed_points": failed, "wall_s": wall}


__all__ = [
    "CANDIDATES", "CMV_POSITIONS", "LABELS", "RESPONSE", "TABLE_COLUMNS", "BoxCoxCheck",
    "CmvAnalysis", "CovEstimator", "EliminationStep", "OLSFit", "StabilityFit",
    "backward_elimination", "box_cox_check", "collect_stability_data", "fit_ols",
    "fit_stability", "normal_probability_points", "overlap_deg", "plot_residuals",
    "plot_response_surfaces", "plot_trends", "print_fit_report", "read_stability_table",
    "run_stability_demo", "stability_design", "stability_plan", "stability_table_from_store",
    "validate_stability_table", "write_stability_figures", "write_stability_table",
]
