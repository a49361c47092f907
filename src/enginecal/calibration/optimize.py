"""Two-step global optimisation of one map cell (dissertation §5.5).

Step 1 evaluates a space-filling set of candidate set points ``(ICL, ECL, spark)`` — a
scrambled Sobol sequence over the bounds — in one vectorised call of the networks, drops the
candidates outside the networks' validity domain and keeps the best few (distinct) ones.
Step 2 runs SQP (scipy ``minimize(method="SLSQP")``) from each of them, with the exact
gradient of the objective (the networks' input gradients chained through bsfc and the COV
law) and the bounds of (5-3), in variables scaled to [0, 1].

The validity domain is not differentiable (a distance-to-data test), so it is enforced by
construction: the SQP box is the bounds narrowed to the networks' training ranges, and an SQP
end point that lies outside the domain is pulled back along the segment from its (in-domain)
start by bisection to the last in-domain point. Every reported optimum is therefore inside
the domain; a cell where no candidate is inside is reported as such (``in_domain = False``,
no set point), never extrapolated.

Objectives (``mode``): ``"fuel"`` minimises bsfc (5-3); ``"constrained"`` minimises bsfc with
COV_IMEP ≤ ``cov_limit_pct`` as a hard constraint; ``"weighted"`` minimises
``bsfc + w_ratio·COV`` (w1 = 1, the ratio in (g/kWh)/%).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc
from threadpoolctl import threadpool_limits

from enginecal.calibration.problem import Bounds, CalibrationModels
from enginecal.errors import bad

__all__ = ["CellResult", "fixed_cam_bsfc", "grid_search_cell", "optimise_cell"]

MODES = ("fuel", "constrained", "weighted")


@dataclass
class CellResult:
    """The optimum of one (rpm, BMEP, CMV) cell."""

    rpm: float
    bmep_kpa: float
    cmv: str
    x: np.ndarray  # (ICL, ECL, spark) [deg]; NaN where no in-domain point exists
    bsfc_g_per_kwh: float
    cov_imep_pct: float
    map_kpa: float
    burn_10_90_deg: float
    objective: float
    in_domain: bool
    cov_ok: bool = True
    sqp_iterations: int = 0
    n_evaluations: int = 0
    seconds: float = 0.0
    starts: list[dict[str, Any]] = field(default_factory=list)

    @property
    def found(self) -> bool:
        """An in-domain set point was found."""
        return bool(self.in_domain and np.all(np.isfinite(self.x)))


def _objective_values(ev, mode: str, w_ratio: float, cov_limit_pct: float) -> np.ndarray:
    if mode == "weighted":
        return ev.bsfc_g_per_kwh + w_ratio * ev.cov_imep_pct
    if mode == "constrained":  # candidates: infeasible ones ranked after every feasible one
        over = np.maximum(ev.cov_imep_pct - cov_limit_pct, 0.0)
        return ev.bsfc_g_per_kwh + np.where(over > 0, 1e6 + 1e4 * over, 0.0)
    return ev.bsfc_g_per_kwh


def _check_mode(mode: str, w_ratio: float, cov_limit_pct: float) -> None:
    if mode not in MODES:
        raise bad("mode", repr(mode), "one of " + ", ".join(MODES))
    if not (np.isfinite(w_ratio) and w_ratio >= 0):
        raise bad("w_ratio", f"{w_ratio:g}", "a number ≥ 0 [(g/kWh)/%]")
    if not (np.isfinite(cov_limit_pct) and cov_limit_pct > 0):
        raise bad("cov_limit_pct", f"{cov_limit_pct:g}", "a positive COV limit [%]")


def _pick_starts(X: np.ndarray, f: np.ndarray, n_starts: int, min_dist: float) -> list[int]:
    """Indices of the best ``n_starts`` candidates, at least ``min_dist`` apart (scaled)."""
    order = np.argsort(f, kind="stable")
    picked: list[int] = []
    for i in order:
        if not np.isfinite(f[i]):
            break
        if all(np.linalg.norm(X[i] - X[j]) >= min_dist for j in picked):
            picked.append(int(i))
        if len(picked) >= n_starts:
            break
    return picked


def optimise_cell(models: CalibrationModels, rpm: float, bmep_kpa: float, cmv: str,
                  bounds: Bounds | None = None, *, mode: str = "fuel", w_ratio: float = 0.0,
                  cov_limit_pct: float = 3.0, n_candidates: int = 256, n_starts: int = 3,
                  seed: int = 0, maxiter: int = 100, ftol: float = 1e-10) -> CellResult:
    """Two-step global optimum of one cell (see the module docstring).

    Parameters
    ----------
    models : CalibrationModels
        Inverse networks and COV law.
    rpm, bmep_kpa : float
        The cell [rev/min], [kPa].
    cmv : str
        ``"unblocked"`` or ``"blocked"``.
    bounds : Bounds
        Decision bounds (default: those of (5-3)).
    mode, w_ratio, cov_limit_pct
        Objective (``"fuel"``, ``"constrained"``, ``"weighted"``), weight ratio w2/w1
        [(g/kWh)/%] and COV limit [%].
    n_candidates : int
        Step-1 candidates (a power of two keeps the Sobol sequence balanced).
    n_starts : int
        SQP starts (the best distinct in-domain candidates).
    """
    # one BLAS thread: SLSQP's small dense algebra next to busy cores is ~10x slower threaded
    with threadpool_limits(limits=1, user_api="blas"):
        return _optimise_cell(models, rpm, bmep_kpa, cmv, bounds, mode=mode, w_ratio=w_ratio,
                              cov_limit_pct=cov_limit_pct, n_candidates=n_candidates,
                              n_starts=n_starts, seed=seed, maxiter=maxiter, ftol=ftol)


def _optimise_cell(models, rpm, bmep_kpa, cmv, bounds, *, mode, w_ratio, cov_limit_pct,
                   n_candidates, n_starts, seed, maxiter, ftol) -> CellResult:
    t0 = time.perf_counter()
    _check_mode(mode, w_ratio, cov_limit_pct)
    bounds = bounds or Bounds()
    n_eval0 = models.n_evaluations
    lo, hi = models.domain_bounds(bounds)
    span = np.where(hi > lo, hi - lo, 1.0)
    nan3 = np.full(3, np.nan)
    if np.any(hi < lo) or not models.knows_cmv(cmv):
        return CellResult(rpm, bmep_kpa, cmv, nan3, np.nan, np.nan, np.nan, np.nan, np.nan,
                          False, seconds=time.perf_counter() - t0)

    # ---- step 1: space-filling candidates, all at once
    m = max(int(np.ceil(np.log2(max(n_candidates, 2)))), 1)
    Z = qmc.Sobol(d=3, scramble=True, seed=seed).random_base2(m)[:n_candidates]
    Xc = lo + Z * span
    ev = models.evaluate(rpm, bmep_kpa, Xc, cmv)
    fc = np.where(ev.in_domain, _objective_values(ev, mode, w_ratio, cov_limit_pct), np.inf)
    starts = _pick_starts(Z, fc, n_starts, min_dist=0.15)
    if not starts:
        return CellResult(rpm, bmep_kpa, cmv, nan3, np.nan, np.nan, np.nan, np.nan, np.nan,
                          False, n_evaluations=models.n_evaluations - n_eval0,
                          seconds=time.perf_counter() - t0)
    f_scale = float(np.abs(ev.bsfc_g_per_kwh[starts[0]])) or 1.0

    # ---- step 2: SQP from each start, exact gradients, scaled variables z in [0, 1]^3
    cache: dict[str, Any] = {}

    def at(z: np.ndarray):
        key = z.tobytes()
        if cache.get("key") != key:
            x = lo + np.clip(z, 0.0, 1.0) * span
            cache["key"], cache["ev"] = key, models.evaluate(rpm, bmep_kpa, x[None, :], cmv,
                                                             gradient=True, domain=False)
        return cache["ev"]

    def fun(z):
        e = at(z)
        v = e.bsfc_g_per_kwh[0] + (w_ratio * e.cov_imep_pct[0] if mode == "weighted" else 0.0)
        return float(v) / f_scale

    def jac(z):
        e = at(z)
        g = e.d_bsfc[0] + (w_ratio * e.d_cov[0] if mode == "weighted" else 0.0)
        return g * span / f_scale

    constraints = []
    if mode == "constrained":
        constraints = [{"type": "ineq",
                        "fun": lambda z: np.array([cov_limit_pct - at(z).cov_imep_pct[0]]),
                        "jac": lambda z: -(at(z).d_cov[0] * span)[None, :]}]

    finals: list[tuple[float, np.ndarray, dict[str, Any]]] = []
    n_iter = 0
    for i in starts:
        z0 = Z[i]
        res = minimize(fun, z0, jac=jac, method="SLSQP", bounds=[(0.0, 1.0)] * 3,
                       constraints=constraints,
                       options={"maxiter": maxiter, "ftol": ftol})
        n_iter += int(res.nit)
        z = np.clip(res.x, 0.0, 1.0)
        info = {"start": (lo + z0 * span).tolist(), "nit": int(res.nit),
                "status": int(res.status), "message": str(res.message)}
        z, pulled = _pull_into_domain(models, rpm, bmep_kpa, cmv, lo, span, z0, z)
        info["pulled_back"] = pulled
        finals.append((0.0, z, info))
    # candidates themselves compete too (an SQP run never makes a start worse in practice,
    # but a pulled-back end point can be worse than its start)
    Zall = np.vstack([z for _, z, _ in finals] + [Z[i] for i in starts])
    Xall = lo + Zall * span
    ev2 = models.evaluate(rpm, bmep_kpa, Xall, cmv)
    f2 = np.where(ev2.in_domain, _objective_values(ev2, mode, w_ratio, cov_limit_pct), np.inf)
    k = int(np.argmin(f2))
    infos = [inf for _, _, inf in finals]
    for j, inf in enumerate(infos):
        inf["objective"] = float(f2[j])
    cov_ok = bool(ev2.cov_imep_pct[k] <= cov_limit_pct * (1 + 1e-6)) if mode == "constrained" \
        else bool(ev2.cov_imep_pct[k] <= cov_limit_pct)
    obj = float(_objective_values(ev2, "weighted" if mode == "weighted" else "fuel",
                                  w_ratio, cov_limit_pct)[k])
    return CellResult(
        rpm=float(rpm), bmep_kpa=float(bmep_kpa), cmv=cmv, x=Xall[k].copy(),
        bsfc_g_per_kwh=float(ev2.bsfc_g_per_kwh[k]), cov_imep_pct=float(ev2.cov_imep_pct[k]),
        map_kpa=float(ev2.map_kpa[k]), burn_10_90_deg=float(ev2.burn_10_90_deg[k]),
        objective=obj, in_domain=bool(ev2.in_domain[k]), cov_ok=cov_ok, sqp_iterations=n_iter,
        n_evaluations=models.n_evaluations - n_eval0, seconds=time.perf_counter() - t0,
        starts=infos)


def _pull_into_domain(models, rpm, bmep_kpa, cmv, lo, span, z0, z1, n_bisect: int = 20):
    """``z1`` if in the domain, else the last in-domain point on the segment z0 → z1."""
    ok = models.evaluate(rpm, bmep_kpa, (lo + z1 * span)[None, :], cmv).in_domain[0]
    if ok:
        return z1, False
    a, b = 0.0, 1.0  # z0 + a(z1 - z0) inside, + b outside
    for _ in range(n_bisect):
        t = 0.5 * (a + b)
        zt = z0 + t * (z1 - z0)
        if models.evaluate(rpm, bmep_kpa, (lo + zt * span)[None, :], cmv).in_domain[0]:
            a = t
        else:
            b = t
    return z0 + a * (z1 - z0), True


def grid_search_cell(models: CalibrationModels, rpm: float, bmep_kpa: float, cmv: str,
                     bounds: Bounds | None = None, *, mode: str = "fuel",
                     w_ratio: float = 0.0, cov_limit_pct: float = 3.0,
                     points: tuple[int, int, int] = (31, 36, 51)) -> CellResult:
    """Dense grid search over the same bounds (reference for the global-optimum test)."""
    t0 = time.perf_counter()
    _check_mode(mode, w_ratio, cov_limit_pct)
    bounds = bounds or Bounds()
    lo, hi = models.domain_bounds(bounds)
    axes = [np.linspace(lo[k], hi[k], points[k]) for k in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    ev = models.evaluate(rpm, bmep_kpa, G, cmv)
    f = np.where(ev.in_domain, _objective_values(ev, mode, w_ratio, cov_limit_pct), np.inf)
    k = int(np.argmin(f))
    found = bool(np.isfinite(f[k]))
    return CellResult(float(rpm), float(bmep_kpa), cmv, G[k] if found else np.full(3, np.nan),
                      float(ev.bsfc_g_per_kwh[k]), float(ev.cov_imep_pct[k]),
                      float(ev.map_kpa[k]), float(ev.burn_10_90_deg[k]),
                      float(_objective_values(ev, "weighted" if mode == "weighted" else "fuel",
                                              w_ratio, cov_limit_pct)[k]), found,
                      cov_ok=bool(ev.cov_imep_pct[k] <= cov_limit_pct),
                      n_evaluations=len(G), seconds=time.perf_counter() - t0)


def fixed_cam_bsfc(models: CalibrationModels, rpm: float, bmep_kpa: float, icl_atdc: float,
                   ecl_btdc: float, cmv: str = "unblocked", bounds: Bounds | None = None,
                   n_grid: int = 101) -> tuple[float, float]:
    """bsfc [g/kWh] of the fixed-cam engine (Fig. 5-16 a): cams held at ``icl_atdc`` /
    ``ecl_btdc``, spark at the bsfc-best advance (MBT on the surrogate): a vectorised grid
    over the spark bounds refined by a bounded scalar search. Returns ``(bsfc, spark)``;
    NaN where no in-domain spark exists."""
    from scipy.optimize import minimize_scalar

    bounds = bounds or Bounds()
    lo, hi = bounds.spark_btdc
    s = np.linspace(lo, hi, n_grid)
    X = np.column_stack([np.full(n_grid, icl_atdc), np.full(n_grid, ecl_btdc), s])
    ev = models.evaluate(rpm, bmep_kpa, X, cmv)
    f = np.where(ev.in_domain, ev.bsfc_g_per_kwh, np.inf)
    k = int(np.argmin(f))
    if not np.isfinite(f[k]):
        return float("nan"), float("nan")
    a, b = s[max(k - 1, 0)], s[min(k + 1, n_grid - 1)]

    def bsfc(sp: float) -> float:
        e = models.evaluate(rpm, bmep_kpa, np.array([[icl_atdc, ecl_btdc, sp]]), cmv)
        return float(e.bsfc_g_per_kwh[0]) if e.in_domain[0] else np.inf

    if b > a:
        r = minimize_scalar(bsfc, bounds=(a, b), method="bounded",
                            options={"xatol": 1e-4 * (hi - lo)})
        if np.isfinite(r.fun) and r.fun < f[k]:
            return float(r.fun), float(r.x)
    return float(f[k]), float(s[k])
