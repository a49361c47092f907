"""Optimal set-point maps over speed × BMEP (dissertation §5.4–5.6, Figs. 5-11 to 5-16).

:func:`calibrate` runs, for every cell of the grid at or below full load:

1. the two-step global optimisation of bsfc (5-3) per allowed CMV position
   (:func:`enginecal.calibration.optimize.optimise_cell`), giving x*(cell, CMV) (5-4);
2. the CMV choice per objective —
   * ``"fuel"``: the position of lower bsfc at x*;
   * ``"fuel+stability"`` (5-5): the position of lower ``bsfc + r·COV`` at x*, with the weight
     ratio ``r = w2/w1`` [(g/kWh)/%] given or ``"auto"``: the smallest ratio at which the
     blocked region covers every cell whose fuel-only (unblocked) optimum exceeds the COV
     limit (Fig. 5-11) — in closed form, ``r = max_c (bsfc_b − bsfc_ub)/(COV_ub − COV_b)`` over
     those cells (cells where the blocked CMV is not allowed or does not lower the COV cannot
     be covered and are reported);
   * or, with ``stability="constrained"``, bsfc minimised per position with COV ≤ limit as a
     hard constraint and the feasible position of lower bsfc;
3. the whole-map smoothing under the rate limits (:mod:`enginecal.calibration.smooth`),
   reporting the bsfc cost per cell.

The result's :attr:`CalibrationResult.table` is the long-form maps table (one row per cell and
objective), written as ``maps.parquet`` by :meth:`CalibrationResult.write`.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from enginecal.calibration.optimize import CellResult, fixed_cam_bsfc, optimise_cell
from enginecal.calibration.problem import Bounds, CalibrationModels
from enginecal.calibration.smooth import RateLimits, smooth_maps
from enginecal.errors import bad
from enginecal.io import json_safe

__all__ = ["MAP_COLUMNS", "OBJECTIVES", "CalibrationResult", "calibrate", "parse_axis",
           "read_maps"]

OBJECTIVES: tuple[str, ...] = ("fuel", "fuel+stability")
"""Objective names of the maps table."""

MAP_COLUMNS: tuple[str, ...] = (
    "rpm", "bmep_kpa", "objective", "cmv", "icl_atdc", "ecl_btdc", "spark_btdc",
    "bsfc_g_per_kwh", "cov_imep_pct", "map_kpa", "in_domain")
"""The columns every maps table has (more follow: burn_10_90_deg, bsfc_unsmoothed_g_per_kwh,
smoothing_cost_pct, cov_ok, sqp_iterations, solve_s and, with ``fixed_cams``,
bsfc_fixed_cam_g_per_kwh and bsfc_gain_vs_fixed_cam_pct = 100·(1 − bsfc / bsfc_fixed))."""

EXTRA_COLUMNS: tuple[str, ...] = ("burn_10_90_deg", "bsfc_unsmoothed_g_per_kwh",
                                  "smoothing_cost_pct", "cov_ok", "sqp_iterations", "solve_s",
                                  "bsfc_fixed_cam_g_per_kwh", "bsfc_gain_vs_fixed_cam_pct")

DEFAULT_LIMITS = RateLimits()
"""The default rate limits of :func:`calibrate`."""

NO_CMV = "none"
"""``cmv`` of a cell where no in-domain set point exists (values NaN, ``in_domain`` False)."""


def parse_axis(text: str, field_name: str = "--rpm") -> np.ndarray:
    """``"start:stop:step"`` (inclusive stop) or ``"a,b,c"`` as a sorted float array."""
    s = str(text).strip()
    try:
        if ":" in s:
            parts = [float(p) for p in s.split(":")]
            if len(parts) != 3:
                raise ValueError
            a, b, st = parts
            if not (st > 0 and b >= a):
                raise ValueError
            n = math.floor((b - a) / st + 1e-9) + 1
            if n > 10000:
                raise ValueError
            vals = a + st * np.arange(n)
        else:
            vals = np.array([float(p) for p in s.split(",") if p.strip()])
    except ValueError:
        raise bad(field_name, repr(s), "start:stop:step with step > 0 (e.g. 1000:6000:250) "
                  "or a comma list") from None
    if vals.size == 0 or not np.all(np.isfinite(vals)):
        raise bad(field_name, repr(s), "at least one finite value")
    return np.unique(vals)


def _full_load_fn(full_load: Any) -> Callable[[np.ndarray], np.ndarray] | None:
    if full_load is None:
        return None
    if callable(full_load):
        return lambda r: np.asarray(full_load(np.asarray(r, float)), float)
    try:
        r, b = (np.asarray(v, float) for v in full_load)
    except (TypeError, ValueError):
        raise bad("full_load", type(full_load).__name__,
                  "a callable rpm → BMEP [kPa] or (rpm values, BMEP values)") from None
    order = np.argsort(r)
    r, b = r[order], b[order]

    def fl(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        out = np.interp(x, r, b)
        return np.where((x < r[0] - 1e-9) | (x > r[-1] + 1e-9), -np.inf, out)  # no extrapolation
    return fl


@dataclass
class CalibrationResult:
    """Maps of one calibration (see :func:`calibrate`)."""

    table: dict[str, np.ndarray]
    w_ratio: float | None
    w_ratio_mode: str
    stability: str
    cov_limit_pct: float
    high_cov_cells: int
    uncovered_cells: list[tuple[float, float]]
    bounds: Bounds
    limits: RateLimits | None
    stats: dict[str, Any] = field(default_factory=dict)
    cam_reference: dict[str, float] | None = None

    def summary(self) -> dict[str, Any]:
        """Plain-data summary (ratio found, cell counts, timings, smoothing)."""
        t = self.table
        out: dict[str, Any] = {
            "w_ratio_g_per_kwh_per_pct": self.w_ratio, "w_ratio_mode": self.w_ratio_mode,
            "stability": self.stability, "cov_limit_pct": self.cov_limit_pct,
            "high_cov_cells": self.high_cov_cells,
            "uncovered_high_cov_cells": [list(c) for c in self.uncovered_cells],
            "bounds": self.bounds.to_dict(),
            "rate_limits": None if self.limits is None else self.limits.to_dict(),
            **self.stats}
        per = {}
        for obj in OBJECTIVES:
            m = t["objective"] == obj
            if not m.any():
                continue
            ok = m & t["in_domain"]
            per[obj] = {
                "cells": int(m.sum()), "cells_with_set_point": int(ok.sum()),
                "blocked_cells": int(np.sum(ok & (t["cmv"] == "blocked"))),
                "cov_above_limit_cells": int(np.sum(ok & (t["cov_imep_pct"] >
                                                          self.cov_limit_pct))),
                "mean_bsfc_g_per_kwh": _mean(t["bsfc_g_per_kwh"][ok]),
                "smoothing_cost_pct_mean": _mean(t["smoothing_cost_pct"][ok]),
                "smoothing_cost_pct_max": _max(t["smoothing_cost_pct"][ok]),
                "gain_vs_fixed_cam_pct_mean": _mean(t["bsfc_gain_vs_fixed_cam_pct"][ok]),
                "gain_vs_fixed_cam_pct_max": _max(t["bsfc_gain_vs_fixed_cam_pct"][ok]),
            }
        out["objectives"] = per
        if self.cam_reference is not None:  # the chapter-5 findings with their numbers
            from enginecal.calibration.findings import chapter5_findings

            out["findings"] = chapter5_findings(t, self.cam_reference)
        if len(per) == 2:  # bsfc cost of the stability objective per cell (Fig. 5-16 b)
            f = {(r, b): v for r, b, v, o in zip(t["rpm"], t["bmep_kpa"], t["bsfc_g_per_kwh"],
                                                 t["objective"], strict=True) if o == "fuel"}
            cost = np.array([100.0 * (v / f[(r, b)] - 1.0) for r, b, v, o in zip(
                t["rpm"], t["bmep_kpa"], t["bsfc_g_per_kwh"], t["objective"], strict=True)
                if o == "fuel+stability" and (r, b) in f])
            out["stability_cost_pct_mean"] = _mean(cost)
            out["stability_cost_pct_max"] = _max(cost)
        return out

    def write(self, out_dir: str | os.PathLike[str], *, figures: bool = True) -> dict[str, Path]:
        """Write ``maps.parquet``, ``calibration.json`` and (with ``figures``) PNG maps."""
        from enginecal.io import check_output_path, write_json, write_table

        d = Path(out_dir)
        if d.exists() and not d.is_dir():
            raise bad("--out", repr(str(d)), "is a file: give a folder")
        maps = check_output_path(d / "maps.parquet", "--out")
        summary = self.summary()
        paths = {"maps": write_table(maps, self.table, "--out",
                                     metadata={"enginecal.calibration":
                                               json.dumps(json_safe(summary))})}
        paths["summary"] = write_json(d / "calibration.json", json_safe(summary),
                                      format="enginecal.calibration.summary", version=1,
                                      field="--out")
        if figures:
            from enginecal.calibration.plots import write_map_figures

            paths.update(write_map_figures(self.table, d, cov_limit_pct=self.cov_limit_pct))
        return paths


def _mean(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def _max(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _auto_ratio(cells: list[tuple[float, float]], fuel: dict, limit: float,
                ) -> tuple[float, int, list[tuple[float, float]]]:
    """The smallest w2/w1 for which the blocked region covers every high-COV cell."""
    r_need = 0.0
    high = 0
    uncovered = []
    for c in cells:
        ub = fuel.get((c, "unblocked"))
        if ub is None or not ub.found or ub.cov_imep_pct <= limit:
            continue
        high += 1
        b = fuel.get((c, "blocked"))
        if b is None or not b.found or b.cov_imep_pct >= ub.cov_imep_pct:
            uncovered.append(c)
            continue
        r = (b.bsfc_g_per_kwh - ub.bsfc_g_per_kwh) / (ub.cov_imep_pct - b.cov_imep_pct)
        r_need = max(r_need, r)
    # ties go to the blocked CMV; the tiny margin keeps the covering cell covered in rounding
    return r_need * (1.0 + 1e-9) + 1e-12, high, uncovered


def calibrate(models: CalibrationModels, rpm: Sequence[float], bmep_kpa: Sequence[float], *,
              bounds: Bounds | None = None, objective: str = "both",
              w_ratio: float | str = "auto", cov_limit_pct: float = 3.0,
              stability: str = "weighted", full_load: Any = None,
              limits: RateLimits | None = DEFAULT_LIMITS, n_candidates: int = 256,
              n_starts: int = 3, seed: int = 0,
              fixed_cams: tuple[float, float] | None = None,
              progress: Callable[[int, int], None] | None = None) -> CalibrationResult:
    """Optimal CMV, ICL, ECL and spark maps (see the module docstring).

    Parameters
    ----------
    models : CalibrationModels
        Inverse networks and COV law.
    rpm, bmep_kpa : sequence of float
        Grid axes [rev/min], [kPa].
    objective : str
        ``"fuel"``, ``"fuel+stability"`` or ``"both"``.
    w_ratio : float or "auto"
        w2/w1 of (5-5) [(g/kWh) per % COV].
    cov_limit_pct : float
        COV_IMEP limit [%] (the auto rule's threshold; the constrained mode's bound).
    stability : str
        ``"weighted"`` (5-5) or ``"constrained"`` (COV ≤ limit hard).
    full_load : callable or (rpm, bmep_kpa) arrays, optional
        Full-load BMEP [kPa] per speed; cells above it are left out (never extrapolated;
        speeds outside the given curve too). None: cells are judged by the networks' domain.
    limits : RateLimits or None
        Rate limits of the smoothing; None skips smoothing.
    fixed_cams : (icl_atdc, ecl_btdc), optional
        Cams of the fixed-cam reference engine (Fig. 5-16 a; e.g. the spec's defaults): its
        bsfc at the bsfc-best spark, unblocked CMV, is added per cell.
    bounds : Bounds, optional
        Search ranges of ICL, ECL [deg] and spark [deg BTDC] and the CMV positions tried.
    n_candidates, n_starts, seed : int
        Candidates screened and SQP starts per cell, seed of the candidates.
    progress : callable, optional
        ``progress(done, total)`` after each cell and CMV position.

    Returns
    -------
    CalibrationResult
        ``table``: one row per cell and objective (``objective``, ``rpm`` [rev/min],
        ``bmep_kpa`` [kPa], ``cmv``, ``icl_atdc`` [deg ATDC], ``ecl_btdc`` [deg BTDC],
        ``spark_btdc`` [deg BTDC], ``bsfc_g_per_kwh`` [g/kWh], ``cov_imep_pct`` [%],
        ``map_kpa`` [kPa], ``burn_10_90_deg`` [deg CA], ``in_domain``, ``cov_ok``, smoothing
        and solver columns); ``w_ratio`` [(g/kWh)/%] used, ``high_cov_cells``,
        ``uncovered_cells``, ``stats``; :meth:`CalibrationResult.write` saves maps and
        figures, :func:`export_maps` writes DCM / CDFX / CSV.

    Raises
    ------
    EnginecalError
        One line for an unknown objective or stability mode, a non-positive COV limit, a
        negative ``w_ratio``, an empty grid or BMEP ≤ 0 (before any optimisation).

    Checked in tests/calibration/test_maps.py (every cell and objective present, the auto
    ratio is the smallest covering the high-COV cells, smoothed maps meet the rate limits
    exactly, the fixed-cam reference is never better than the optimum) and
    tests/calibration/test_optimize.py (each cell's optimum equals the global optimum of a
    dense grid), on analytic stand-in models (docs/design.md §6.6).

    Examples
    --------
    >>> import enginecal as ec
    >>> from enginecal.calibration.synthetic import synthetic_models
    >>> models = synthetic_models()  # analytic stand-ins, not the engine
    >>> res = ec.calibrate(models, [2000, 3000], [200, 400], objective="fuel",
    ...                    n_candidates=32, n_starts=1, limits=None)  # doctest: +SKIP
    >>> len(res.table["rpm"]), sorted(set(res.table["objective"].tolist()))  # doctest: +SKIP
    (4, ['fuel'])
    >>> ec.calibrate(models, [2000], [200], objective="power")
    Traceback (most recent call last):
    enginecal.errors.EnginecalError: objective: 'power': fuel, fuel+stability or both
    """
    t_start = time.perf_counter()
    if objective not in ("fuel", "fuel+stability", "both"):
        raise bad("objective", repr(objective), "fuel, fuel+stability or both")
    if stability not in ("weighted", "constrained"):
        raise bad("stability", repr(stability), "weighted or constrained")
    if not (isinstance(cov_limit_pct, int | float) and math.isfinite(cov_limit_pct)
            and cov_limit_pct > 0):
        raise bad("cov_limit_pct", repr(cov_limit_pct), "a positive COV limit [%]")
    if isinstance(w_ratio, str):
        if w_ratio.strip().lower() != "auto":
            try:
                w_ratio = float(w_ratio)
            except ValueError:
                raise bad("w_ratio", repr(w_ratio), "auto or a number ≥ 0") from None
        else:
            w_ratio = "auto"
    if not isinstance(w_ratio, str) and not (math.isfinite(w_ratio) and w_ratio >= 0):
        raise bad("w_ratio", f"{w_ratio:g}", "auto or a number ≥ 0 [(g/kWh)/%]")
    bounds = bounds or Bounds()
    objectives = OBJECTIVES if objective == "both" else (objective,)
    rpm_axis = np.unique(np.asarray(rpm, float))
    bmep_axis = np.unique(np.asarray(bmep_kpa, float))
    if rpm_axis.size == 0 or bmep_axis.size == 0:
        raise bad("grid", "empty", "at least one speed and one BMEP")
    if np.any(bmep_axis <= 0):
        raise bad("bmep_kpa", f"{bmep_axis.min():g}", "BMEP values > 0 kPa")
    fl = _full_load_fn(full_load)
    cells = [(float(r), float(b)) for r in rpm_axis for b in bmep_axis
             if fl is None or b <= float(fl(np.array([r]))[0]) + 1e-9]
    above = rpm_axis.size * bmep_axis.size - len(cells)

    # ---- step 1: per cell and CMV, the fuel-only optimum x* (5-3, 5-4)
    fuel: dict[tuple[tuple[float, float], str], CellResult] = {}
    constrained: dict[tuple[tuple[float, float], str], CellResult] = {}
    need_con = "fuel+stability" in objectives and stability == "constrained"
    jobs = [(c, p) for c in cells for p in bounds.positions(*c)]
    n_eval0 = models.n_evaluations
    t_cells = time.perf_counter()
    for k, (c, p) in enumerate(jobs):
        fuel[(c, p)] = optimise_cell(models, c[0], c[1], p, bounds, mode="fuel",
                                     cov_limit_pct=cov_limit_pct, n_candidates=n_candidates,
                                     n_starts=n_starts, seed=seed)
        if need_con:
            constrained[(c, p)] = optimise_cell(
                models, c[0], c[1], p, bounds, mode="constrained", cov_limit_pct=cov_limit_pct,
                n_candidates=n_candidates, n_starts=n_starts, seed=seed)
        if progress is not None:
            progress(k + 1, len(jobs))
    cell_seconds = time.perf_counter() - t_cells
    n_evals_cells = models.n_evaluations - n_eval0

    # ---- step 2: CMV choice per objective
    ratio: float | None = None
    high, uncovered = 0, []
    if "fuel+stability" in objectives and stability == "weighted":
        if w_ratio == "auto":
            ratio, high, uncovered = _auto_ratio(cells, fuel, cov_limit_pct)
        else:
            ratio = float(w_ratio)
            _, high, uncovered = _auto_ratio(cells, fuel, cov_limit_pct)
    elif "fuel+stability" in objectives:
        _, high, uncovered = _auto_ratio(cells, fuel, cov_limit_pct)

    chosen: dict[str, list[tuple[tuple[float, float], CellResult | None]]] = {}
    for obj in objectives:
        rows = []
        for c in cells:
            if obj == "fuel":
                opts = [fuel[(c, p)] for p in bounds.positions(*c) if fuel[(c, p)].found]
                best = min(opts, key=lambda r: r.bsfc_g_per_kwh) if opts else None
            elif stability == "weighted":
                opts = [fuel[(c, p)] for p in bounds.positions(*c) if fuel[(c, p)].found]
                # blocked listed last wins ties (the auto ratio makes covering cells ties)
                best = None
                for r in opts:
                    j = r.bsfc_g_per_kwh + ratio * r.cov_imep_pct
                    if best is None or j <= best[0]:
                        best = (j, r)
                best = best[1] if best else None
            else:
                opts = [constrained[(c, p)] for p in bounds.positions(*c)
                        if constrained[(c, p)].found]
                ok = [r for r in opts if r.cov_ok]
                best = (min(ok, key=lambda r: r.bsfc_g_per_kwh) if ok else
                        min(opts, key=lambda r: r.cov_imep_pct) if opts else None)
            rows.append((c, best))
        chosen[obj] = rows

    # ---- step 3: smoothing per objective (whole map, CMV fixed) and the table
    cols: dict[str, list[Any]] = {k: [] for k in (*MAP_COLUMNS, *EXTRA_COLUMNS)}
    smooth_stats = {}
    for obj, rows in chosen.items():
        found = [(c, r) for c, r in rows if r is not None]
        X = np.array([r.x for _, r in found]).reshape(-1, 3)
        if limits is not None and found:
            mode = ("fuel" if obj == "fuel" else
                    "weighted" if stability == "weighted" else "constrained")
            sm = smooth_maps(models, np.array([c[0] for c, _ in found]),
                             np.array([c[1] for c, _ in found]),
                             np.array([r.cmv for _, r in found]), X, limits, bounds=bounds,
                             mode=mode, w_ratio=ratio or 0.0, cov_limit_pct=cov_limit_pct)
            smooth_stats[obj] = {"seconds": sm.seconds, "iterations": sm.iterations,
                                 "violation_before_deg": sm.violation_before_deg,
                                 "violation_after_deg": sm.violation_after_deg,
                                 "cells_out_of_domain": int(np.sum(~sm.in_domain)),
                                 "cells_pinned": len(sm.pinned)}
        else:
            sm = None
        k = 0
        for c, r in rows:
            cols["rpm"].append(c[0])
            cols["bmep_kpa"].append(c[1])
            cols["objective"].append(obj)
            if r is None:
                cols["cmv"].append(NO_CMV)
                for n in ("icl_atdc", "ecl_btdc", "spark_btdc", "bsfc_g_per_kwh",
                          "cov_imep_pct", "map_kpa", "burn_10_90_deg",
                          "bsfc_unsmoothed_g_per_kwh", "smoothing_cost_pct", "solve_s"):
                    cols[n].append(np.nan)
                cols["in_domain"].append(False)
                cols["cov_ok"].append(False)
                cols["sqp_iterations"].append(0)
                continue
            cols["cmv"].append(r.cmv)
            if sm is not None:
                x = sm.x[k]
                vals = (sm.bsfc_g_per_kwh[k], sm.cov_imep_pct[k], sm.map_kpa[k],
                        sm.burn_10_90_deg[k], bool(sm.in_domain[k]), float(sm.cost_pct[k]))
            else:
                x = r.x
                vals = (r.bsfc_g_per_kwh, r.cov_imep_pct, r.map_kpa, r.burn_10_90_deg,
                        r.in_domain, 0.0)
            k += 1
            for n, v in zip(("icl_atdc", "ecl_btdc", "spark_btdc"), x, strict=True):
                cols[n].append(float(v))
            cols["bsfc_g_per_kwh"].append(float(vals[0]))
            cols["cov_imep_pct"].append(float(vals[1]))
            cols["map_kpa"].append(float(vals[2]))
            cols["burn_10_90_deg"].append(float(vals[3]))
            cols["in_domain"].append(bool(vals[4]))
            cols["bsfc_unsmoothed_g_per_kwh"].append(float(r.bsfc_g_per_kwh))
            cols["smoothing_cost_pct"].append(float(vals[5]))
            cols["cov_ok"].append(bool(vals[1] <= cov_limit_pct * (1 + 1e-6)))
            cols["sqp_iterations"].append(int(r.sqp_iterations))
            cols["solve_s"].append(float(r.seconds))
    if fixed_cams is not None:
        ref = {c: fixed_cam_bsfc(models, c[0], c[1], float(fixed_cams[0]),
                                 float(fixed_cams[1]), "unblocked", bounds)[0] for c in cells}
        for r_, b_, bs in zip(cols["rpm"], cols["bmep_kpa"], cols["bsfc_g_per_kwh"],
                              strict=True):
            f = ref[(r_, b_)]
            cols["bsfc_fixed_cam_g_per_kwh"].append(f)
            cols["bsfc_gain_vs_fixed_cam_pct"].append(100.0 * (1.0 - bs / f))
    else:
        cols["bsfc_fixed_cam_g_per_kwh"] = [np.nan] * len(cols["rpm"])
        cols["bsfc_gain_vs_fixed_cam_pct"] = [np.nan] * len(cols["rpm"])
    table = {k: np.asarray(v, dtype=object if k in ("objective", "cmv") else None)
             for k, v in cols.items()}
    table["in_domain"] = table["in_domain"].astype(bool)
    table["cov_ok"] = table["cov_ok"].astype(bool)
    table["sqp_iterations"] = table["sqp_iterations"].astype(np.int64)
    for n in table:
        if table[n].dtype == object and n not in ("objective", "cmv"):
            table[n] = table[n].astype(float)
    iters = np.array([r.sqp_iterations for r in fuel.values()], dtype=float)
    secs = np.array([r.seconds for r in fuel.values()], dtype=float)
    stats = {
        "cells": len(cells), "cells_above_full_load": above, "cell_problems": len(jobs),
        "cell_seconds_total": cell_seconds,
        "seconds_per_cell_problem": float(secs.mean()) if secs.size else None,
        "sqp_iterations_per_cell_problem": float(iters.mean()) if iters.size else None,
        "network_evaluations": n_evals_cells,
        "network_evaluations_per_s": n_evals_cells / cell_seconds if cell_seconds else None,
        "smoothing": smooth_stats, "seconds_total": time.perf_counter() - t_start,
        "rpm_axis": rpm_axis.tolist(), "bmep_axis_kpa": bmep_axis.tolist(),
    }
    return CalibrationResult(table=table, w_ratio=ratio,
                             w_ratio_mode=("auto" if w_ratio == "auto" else "given")
                             if ratio is not None else "n/a",
                             stability=stability, cov_limit_pct=float(cov_limit_pct),
                             high_cov_cells=high, uncovered_cells=uncovered, bounds=bounds,
                             limits=limits, stats=stats,
                             cam_reference=dict(models.cam_reference))


def read_maps(path: str | os.PathLike[str], field_name: str = "maps") -> dict[str, np.ndarray]:
    """A maps table (Parquet or CSV) with its columns checked."""
    from enginecal.io import read_table

    t = read_table(path, field_name, columns=MAP_COLUMNS, allowed=("parquet", "csv"))
    t["objective"] = np.asarray(t["objective"]).astype(str).astype(object)
    t["cmv"] = np.asarray(t["cmv"]).astype(str).astype(object)
    t["in_domain"] = np.asarray(t["in_domain"]).astype(bool)
    for n in ("rpm", "bmep_kpa", "icl_atdc", "ecl_btdc", "spark_btdc", "bsfc_g_per_kwh",
              "cov_imep_pct", "map_kpa"):
        t[n] = np.asarray(t[n], dtype=float)
    return t
