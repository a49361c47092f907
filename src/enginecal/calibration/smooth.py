"""Smooth set-point maps: actuator rate limits between neighbouring cells, enforced in one
whole-map problem (the way CAGE's sum optimisation and ASCMO's global optimisation do it).

Limits (settable, :class:`RateLimits`), for neighbouring cells of the speed × BMEP grid::

    |ΔICL|, |ΔECL| ≤ C1 · |Δrpm|        |ΔICL|, |ΔECL| ≤ C2 · |ΔBMEP|
    |Δspark|       ≤ S1 · |Δrpm|        |Δspark|       ≤ S2 · |ΔBMEP|

By default they bind between neighbours of the same CMV region (the spark legitimately jumps
where the CMV switches, the burn rate changing by up to half); ``across_cmv=True`` also ties
the cams across region boundaries.

The problem: all cells' set points stacked, the CMV of each cell fixed, minimise
``Σ_cells J_c(x_c) / J_c(x_c⁰)`` (J = bsfc, bsfc + r·COV, or bsfc with COV ≤ limit) subject to
the limits and the bounds. It is solved by a penalty continuation — L-BFGS-B (bounds) on
``Σ J_c/J_c⁰ + μ·Σ_edges max(0, |Δ| − cap)²`` with μ raised 10⁻² … 10⁶, started from the
per-cell optima, every cell evaluated in one vectorised network call with exact gradients —
and ends with an exact feasibility step: per variable, the midpoint of the lower and upper
Lipschitz envelopes ``L_i = min_j (v_j + d_ij)``, ``U_i = max_j (v_j − d_ij)`` (``d`` the
shortest-path distance over the limit graph, scipy ``csgraph``). Both envelopes satisfy
every limit by the triangle inequality, so their midpoint does, and a point that already
satisfies them is left unchanged. The caps are shrunk by 1e-9 (relative) for the rounding, so
the final maps satisfy every limit exactly.

The validity domain is not differentiable; a cell that the smoothing moves out of the
networks' domain is pinned at its (in-domain) per-cell optimum and the problem solved again
with its neighbours adapting (at most three rounds; the cells still outside are reported and
flagged ``in_domain = False``, and the exports mark them instead of writing their values).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path
from threadpoolctl import threadpool_limits

from enginecal.calibration.problem import Bounds, CalibrationModels
from enginecal.errors import bad

__all__ = ["Edges", "RateLimits", "SmoothResult", "enforce_limits", "map_edges",
           "max_violation", "smooth_maps"]

_SHRINK = 1e-9


@dataclass(frozen=True)
class RateLimits:
    """Actuator rate limits between neighbouring map cells.

    Parameters
    ----------
    cam_deg_per_rpm, cam_deg_per_kpa : float
        C1 [deg per rev/min] and C2 [deg per kPa] for both cams.
    spark_deg_per_rpm, spark_deg_per_kpa : float
        The spark limits [deg per rev/min], [deg per kPa].
    across_cmv : bool
        Also limit the cams between neighbours of different CMV position.
    """

    cam_deg_per_rpm: float = 0.01
    cam_deg_per_kpa: float = 0.05
    spark_deg_per_rpm: float = 0.01
    spark_deg_per_kpa: float = 0.06
    across_cmv: bool = False

    def __post_init__(self) -> None:
        for k in ("cam_deg_per_rpm", "cam_deg_per_kpa", "spark_deg_per_rpm",
                  "spark_deg_per_kpa"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise bad(k, f"{v!r}", "a positive rate limit")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Edges:
    """Neighbour pairs ``(a, b)`` of cell indices and the cap [deg] per decision variable."""

    a: np.ndarray
    b: np.ndarray
    caps: np.ndarray  # (n_edges, 3); inf where a variable is not limited on that edge


def map_edges(rpm: np.ndarray, bmep_kpa: np.ndarray, cmv: np.ndarray,
              limits: RateLimits) -> Edges:
    """Neighbour edges of cells on a speed × BMEP grid (cells given by their coordinates;
    neighbours are adjacent grid lines in one direction, both cells present)."""
    rpm = np.asarray(rpm, float)
    bmep = np.asarray(bmep_kpa, float)
    cmv = np.asarray(cmv).astype(str)
    r_axis = np.unique(rpm)
    b_axis = np.unique(bmep)
    ir = np.searchsorted(r_axis, rpm)
    ib = np.searchsorted(b_axis, bmep)
    index = {(int(i), int(j)): k for k, (i, j) in enumerate(zip(ir, ib, strict=True))}
    a, b, caps = [], [], []
    for (i, j), k in index.items():
        for di, dj in ((1, 0), (0, 1)):
            m = index.get((i + di, j + dj))
            if m is None:
                continue
            same = cmv[k] == cmv[m]
            if di:
                d = abs(r_axis[i + 1] - r_axis[i])
                cam, spark = limits.cam_deg_per_rpm * d, limits.spark_deg_per_rpm * d
            else:
                d = abs(b_axis[j + 1] - b_axis[j])
                cam, spark = limits.cam_deg_per_kpa * d, limits.spark_deg_per_kpa * d
            cam_cap = cam if (same or limits.across_cmv) else np.inf
            spark_cap = spark if same else np.inf
            if not np.isfinite(cam_cap) and not np.isfinite(spark_cap):
                continue
            a.append(k)
            b.append(m)
            caps.append((cam_cap, cam_cap, spark_cap))
    return Edges(np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64),
                 np.asarray(caps, dtype=float).reshape(-1, 3))


def max_violation(X: np.ndarray, edges: Edges) -> float:
    """Largest ``|Δ| − cap`` over all edges and variables [deg] (≤ 0: every limit holds)."""
    if edges.a.size == 0:
        return -np.inf
    d = np.abs(X[edges.a] - X[edges.b]) - edges.caps
    return float(np.max(d))


def enforce_limits(X: np.ndarray, edges: Edges) -> np.ndarray:
    """The midpoint of the lower and upper Lipschitz envelopes of ``X`` per variable (see the
    module docstring): satisfies every limit exactly, leaves a feasible ``X`` unchanged."""
    X = np.asarray(X, dtype=float)
    out = X.copy()
    n = X.shape[0]
    if edges.a.size == 0:
        return out
    for k in range(X.shape[1]):
        cap = edges.caps[:, k]
        m = np.isfinite(cap)
        if not m.any():
            continue
        w = cap[m] * (1.0 - _SHRINK)
        g = coo_matrix((np.maximum(w, 1e-300), (edges.a[m], edges.b[m])), shape=(n, n)).tocsr()
        D = shortest_path(g, method="D", directed=False)
        v = X[:, k]
        low = np.min(v[None, :] + D, axis=1)
        high = np.max(v[None, :] - D, axis=1)
        out[:, k] = 0.5 * (low + high)
    return out


@dataclass
class SmoothResult:
    """The smoothed set points and what smoothing cost."""

    x: np.ndarray  # (n, 3)
    bsfc_g_per_kwh: np.ndarray
    cov_imep_pct: np.ndarray
    map_kpa: np.ndarray
    burn_10_90_deg: np.ndarray
    in_domain: np.ndarray
    cost_pct: np.ndarray  # bsfc increase over the per-cell optimum [%]
    violation_before_deg: float
    violation_after_deg: float
    iterations: int
    seconds: float
    stages: list[dict[str, Any]] = field(default_factory=list)
    pinned: list[int] = field(default_factory=list)  # cells held at their per-cell optimum


def smooth_maps(models: CalibrationModels, rpm: np.ndarray, bmep_kpa: np.ndarray,
                cmv: np.ndarray, X0: np.ndarray, limits: RateLimits, *,
                bounds: Bounds | None = None, mode: str = "fuel", w_ratio: float = 0.0,
                cov_limit_pct: float = 3.0, mu_stages: tuple[float, ...] = (
                    1e-2, 1e0, 1e2, 1e4, 1e6), maxiter: int = 500) -> SmoothResult:
    """Whole-map smoothing from the per-cell optima ``X0`` (n, 3) (see the module docstring).

    ``mode``: ``"fuel"`` (J = bsfc), ``"weighted"`` (bsfc + ``w_ratio``·COV) or
    ``"constrained"`` (bsfc, COV ≤ ``cov_limit_pct`` as a penalty raised with μ; the final
    COV is reported, the rate limits are exact).
    """
    t0 = time.perf_counter()
    bounds = bounds or Bounds()
    rpm = np.asarray(rpm, float)
    bmep = np.asarray(bmep_kpa, float)
    cmv = np.asarray(cmv).astype(str).astype(object)
    X0 = np.asarray(X0, dtype=float).reshape(-1, 3)
    n = X0.shape[0]
    lo, hi = models.domain_bounds(bounds)
    span = np.where(hi > lo, hi - lo, 1.0)
    edges = map_edges(rpm, bmep, cmv, limits)
    ev0 = models.evaluate(rpm, bmep, X0, cmv)
    bsfc0 = ev0.bsfc_g_per_kwh
    J0 = bsfc0 + (w_ratio * ev0.cov_imep_pct if mode == "weighted" else 0.0)
    viol0 = max_violation(X0, edges)
    fin = np.isfinite(edges.caps)
    caps = np.where(fin, edges.caps, 0.0)
    iters = 0
    stages = []

    def objective(zflat: np.ndarray, mu: float):
        X = lo + zflat.reshape(n, 3) * span
        ev = models.evaluate(rpm, bmep, X, cmv, gradient=True, domain=False)
        J = ev.bsfc_g_per_kwh.copy()
        G = ev.d_bsfc.copy()
        if mode == "weighted":
            J += w_ratio * ev.cov_imep_pct
            G += w_ratio * ev.d_cov
        f = float(np.sum(J / J0))
        G = G / J0[:, None]
        if mode == "constrained":
            over = np.maximum(ev.cov_imep_pct - cov_limit_pct, 0.0)
            f += mu * float(over @ over)
            G += 2.0 * mu * over[:, None] * ev.d_cov
        if edges.a.size:
            d = X[edges.a] - X[edges.b]
            ex = np.where(fin, np.maximum(np.abs(d) - caps, 0.0), 0.0)
            f += mu * float(np.sum(ex * ex))
            gd = 2.0 * mu * ex * np.sign(d)
            np.add.at(G, edges.a, gd)
            np.subtract.at(G, edges.b, gd)
        return f, (G * span).ravel()

    z0 = ((X0 - lo) / span).clip(0.0, 1.0).ravel()
    z = z0.copy()
    pinned = np.zeros(n, dtype=bool)
    rounds = 0
    while True:
        rounds += 1
        if (edges.a.size and viol0 > 0) or mode == "constrained":
            # a pinned cell (it left the validity domain in an earlier round) stays at its
            # in-domain per-cell optimum; its neighbours adapt to it
            box = [(float(v), float(v)) if pinned[i // 3] else (0.0, 1.0)
                   for i, v in enumerate(z0)]
            z = np.where(np.repeat(pinned, 3), z0, z)
            for mu in mu_stages:
                # one BLAS thread: threaded BLAS on these small vectors was measured ~10x slower
                with threadpool_limits(limits=1, user_api="blas"):
                    res = minimize(objective, z, args=(mu,), jac=True, method="L-BFGS-B",
                                   bounds=box,
                                   options={"maxiter": maxiter, "ftol": 1e-14, "gtol": 1e-10})
                z = res.x
                iters += int(res.nit)
                Xs = lo + z.reshape(n, 3) * span
                stages.append({"mu": mu, "nit": int(res.nit), "round": rounds,
                               "violation_deg": max_violation(Xs, edges)})
        Xs = lo + z.reshape(n, 3) * span
        Xs = enforce_limits(Xs, edges)
        Xs = np.clip(Xs, lo, hi)  # a no-op for envelopes of in-bound points; kept as a guard
        ev = models.evaluate(rpm, bmep, Xs, cmv)
        left = ~ev.in_domain & ev0.in_domain & ~pinned
        if not left.any() or rounds >= 3:
            break
        pinned |= left
    cost = 100.0 * (ev.bsfc_g_per_kwh / bsfc0 - 1.0)
    return SmoothResult(x=Xs, bsfc_g_per_kwh=ev.bsfc_g_per_kwh, cov_imep_pct=ev.cov_imep_pct,
                        map_kpa=ev.map_kpa, burn_10_90_deg=ev.burn_10_90_deg,
                        in_domain=ev.in_domain, cost_pct=cost, violation_before_deg=viol0,
                        violation_after_deg=max_violation(Xs, edges), iterations=iters,
                        seconds=time.perf_counter() - t0, stages=stages,
                        pinned=np.flatnonzero(pinned).tolist())

