"""The dissertation's chapter-5 findings, checked with numbers on a calibration's maps (§5.6).

:func:`chapter5_findings` takes the long table of :func:`enginecal.calibration.calibrate`
(both objectives, with the fixed-cam reference of ``fixed_cams``) and returns, per finding,
the numbers it rests on and whether it holds on this engine:

1. **di-VVT beats fixed cams at low–mid speed part load** (Fig. 5-16 a): the bsfc gain of the
   fuel-optimal maps over the fixed-cam engine (default cams, bsfc-best spark), mean over the
   cells at ≤ 3000 rpm and ≤ 400 kPa BMEP, against the mean at the other cells; holds when the
   part-load mean exceeds 2 % and the other cells' mean.
2. **More valve overlap at part load** (Figs. 5-12, 5-13): mean overlap of the fuel-optimal
   maps at ≤ 300 kPa against ≥ 600 kPa; holds when larger.
3. **The blocked region grows under the stability objective** (Figs. 5-14, 5-15): blocked
   cells with set points, fuel + stability against fuel only; holds when more.
4. **Stability costs at most about 4 % bsfc** (Fig. 5-16 b): the largest per-cell bsfc
   increase of fuel + stability over fuel only, over the cells whose fuel-only optimum still
   runs — COV of IMEP ≤ ``misfire_cov_pct`` (10 %, the drivability limit of docs/physics.md
   §10); holds when ≤ 4 %. The largest cost over all cells is reported beside it
   (``cost_max_all_cells_pct``, ``holds_all_cells``) with the count of cells left out: a
   fuel-only optimum beyond the misfire limit is not a calibration the stable one could be
   compared with (on the default engine the fuel-only optimum at 1000 rpm / 150 kPa, at the
   largest valve overlap with COV 20 % predicted, misfires on the engine itself).

Overlap from the cams as everywhere here: overlap = overlap₀ − (ICL − ICL₀) − (ECL − ECL₀)
[deg CA] about the engine's default cams (:attr:`CalibrationModels.cam_reference`).

Checked in tests/calibration/test_findings.py on the synthetic stand-in engine (each number
recomputed from the table by hand, and a finding that fails is reported as not holding).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["chapter5_findings"]


def _mean(a: np.ndarray) -> float | None:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def chapter5_findings(table: Mapping[str, Any], cam_reference: Mapping[str, float],
                      part_rpm_max: float = 3000.0, part_bmep_max_kpa: float = 400.0,
                      stability_cost_max_pct: float = 4.0, misfire_cov_pct: float = 10.0
                      ) -> dict[str, dict[str, Any]]:
    """The four findings (module docstring): ``{name: {"holds": bool | None, ...numbers,
    "statement": str}}``; ``holds`` is None where the table lacks what the finding needs
    (e.g. only one objective, no fixed-cam reference)."""
    t = {k: np.asarray(v) for k, v in table.items()}
    obj = t["objective"].astype(str)
    ok = t["in_domain"].astype(bool)
    rpm = t["rpm"].astype(float)
    bmep = t["bmep_kpa"].astype(float)
    fuel = ok & (obj == "fuel")
    stab = ok & (obj == "fuel+stability")
    out: dict[str, dict[str, Any]] = {}

    gain = t.get("bsfc_gain_vs_fixed_cam_pct", np.full(len(rpm), np.nan)).astype(float)
    part = fuel & (rpm <= part_rpm_max) & (bmep <= part_bmep_max_kpa)
    rest = fuel & ~part
    g_part, g_rest = _mean(gain[part]), _mean(gain[rest])
    holds = None if g_part is None else bool(g_part > 2.0 and (g_rest is None
                                                                or g_part > g_rest))
    out["divvt_gain_part_load"] = {
        "holds": holds, "gain_part_load_mean_pct": g_part, "gain_elsewhere_mean_pct": g_rest,
        "cells_part_load": int(part.sum()),
        "statement": (f"fuel-optimal di-VVT vs fixed cams, ≤ {part_rpm_max:g} rpm and "
                      f"≤ {part_bmep_max_kpa:g} kPa: {_fmt(g_part)} % mean bsfc gain "
                      f"(elsewhere {_fmt(g_rest)} %)")}

    o0 = float(cam_reference["overlap_deg"])
    overlap = o0 - (t["icl_atdc"].astype(float) - float(cam_reference["icl_atdc"])) - (
        t["ecl_btdc"].astype(float) - float(cam_reference["ecl_btdc"]))
    lo, hi = _mean(overlap[fuel & (bmep <= 300.0)]), _mean(overlap[fuel & (bmep >= 600.0)])
    out["overlap_part_load"] = {
        "holds": None if lo is None or hi is None else bool(lo > hi),
        "overlap_part_load_mean_deg": lo, "overlap_high_load_mean_deg": hi,
        "statement": (f"fuel-optimal overlap: {_fmt(lo)}° CA mean at ≤ 300 kPa, "
                      f"{_fmt(hi)}° CA at ≥ 600 kPa")}

    nb_f = int(np.sum(fuel & (t["cmv"].astype(str) == "blocked")))
    nb_s = int(np.sum(stab & (t["cmv"].astype(str) == "blocked")))
    have_both = bool(fuel.any() and stab.any())
    out["blocked_region_grows"] = {
        "holds": bool(nb_s > nb_f) if have_both else None,
        "blocked_cells_fuel": nb_f, "blocked_cells_fuel_stability": nb_s,
        "statement": f"blocked-CMV cells: {nb_f} fuel only, {nb_s} fuel + stability"}

    cost, runs = None, None
    if have_both:
        bsfc = t["bsfc_g_per_kwh"].astype(float)
        cov = t.get("cov_imep_pct", np.full(len(rpm), np.nan)).astype(float)
        ref = {(r, b): (v, c) for r, b, v, c in zip(rpm[fuel], bmep[fuel], bsfc[fuel],
                                                     cov[fuel], strict=True)}
        pairs = [(100.0 * (v / ref[(r, b)][0] - 1.0), ref[(r, b)][1])
                 for r, b, v in zip(rpm[stab], bmep[stab], bsfc[stab], strict=True)
                 if (r, b) in ref]
        if pairs:
            cost = np.array([p[0] for p in pairs])
            runs = ~(np.array([p[1] for p in pairs]) > misfire_cov_pct)  # NaN COV: kept
    c_all = None if cost is None else float(cost.max())
    sel = None if cost is None or not runs.any() else cost[runs]
    c_max = None if sel is None else float(sel.max())
    c_mean = None if sel is None else float(sel.mean())
    n_out = 0 if cost is None else int((~runs).sum())
    out["stability_cost"] = {
        "holds": None if c_max is None else bool(c_max <= stability_cost_max_pct),
        "cost_max_pct": c_max, "cost_mean_pct": c_mean,
        "cost_max_all_cells_pct": c_all,
        "holds_all_cells": None if c_all is None else bool(c_all <= stability_cost_max_pct),
        "cells_fuel_optimum_beyond_misfire_limit": n_out,
        "misfire_cov_pct": misfire_cov_pct,
        "statement": (f"bsfc cost of the stability objective where the fuel-only optimum runs "
                      f"(COV ≤ {misfire_cov_pct:g} %): {_fmt(c_max)} % at most, "
                      f"{_fmt(c_mean)} % mean; over all cells {_fmt(c_all)} % at most, "
                      f"{n_out} cells' fuel-only optimum beyond the misfire limit "
                      f"(dissertation: at most about {stability_cost_max_pct:g} %)")}
    return out


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.1f}"
