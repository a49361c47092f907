"""Closed-loop metrics of a torque-demand run (dissertation §7.6, Figs. 7-7 to 7-11).

From the rows of :func:`enginecal.control.scenario.run_scenario` (one per engine cycle, with
``torque_nm``, ``torque_demand_nm``, ``segment``, ``residual_fraction``, ``nox_g_per_s``,
``fuel_flow_kg_per_h``, ``cycle_time_s`` or ``time_s``) and, for a controller, its per-cycle
solve times and fallbacks:

* ``settle_cycles_5pct`` — per demand step (a segment whose demand differs from the previous
  one), the cycles from the step until the torque first lies within ±5 % of the new demand;
  the worst step's count (``None`` when a step never gets there: ``unsettled_steps`` counts
  them). The step acts from the step's first cycle: reaching the band in that cycle is 1;
* ``overshoot_pct`` — the largest excursion beyond the new demand in the step's direction,
  as a share of the step size [%] (0 when the torque never crosses the demand);
* ``residual_fraction_max`` [-], ``nox_peak_g_per_s`` [g/s], ``nox_total_g`` [g] (the per-cycle
  rate times the cycle time), ``fuel_total_g`` [g];
* ``solve_time_ms_median`` / ``_p99`` / ``_max`` [ms] and ``fallbacks`` (cycles where the
  solver failed or ran over its budget and the feed-forward command was sent).

Checked in tests/control/test_metrics.py on hand-made trajectories (known settle counts,
overshoot, integrals).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["METRIC_KEYS", "closed_loop_metrics"]

METRIC_KEYS = ("settle_cycles_5pct", "overshoot_pct", "residual_fraction_max",
               "nox_peak_g_per_s", "nox_total_g", "fuel_total_g", "solve_time_ms_median",
               "solve_time_ms_p99", "solve_time_ms_max", "fallbacks", "cycles")
"""The keys of :func:`closed_loop_metrics` that ``enginecal control --json`` prints."""

BAND = 0.05
"""The torque band [-] of ``settle_cycles_5pct``."""


def _cycle_times(rows: Sequence[dict]) -> np.ndarray:
    if rows and "cycle_time_s" in rows[0]:
        return np.array([float(r["cycle_time_s"]) for r in rows])
    t = np.array([float(r["time_s"]) for r in rows])
    return np.diff(np.concatenate(([0.0], t)))


def closed_loop_metrics(rows: Sequence[dict], solve_times_s: Sequence[float] = (),
                        fallbacks: int = 0) -> dict:
    """The metrics of one run (see the module docstring); ``solve_times_s`` [s] per solve."""
    n = len(rows)
    out: dict = {"cycles": n, "fallbacks": int(fallbacks)}
    torque = np.array([float(r["torque_nm"]) for r in rows])
    demand = np.array([float(r.get("torque_demand_nm", math.nan)) for r in rows])
    seg = np.array([int(r.get("segment", 0)) for r in rows])
    steps = []
    for k in range(1, n):
        if seg[k] != seg[k - 1] and np.isfinite(demand[k]) and np.isfinite(demand[k - 1]) \
                and demand[k] != demand[k - 1]:
            steps.append(k)
    settle, over, unsettled = [], [], 0
    for i, k in enumerate(steps):
        end = steps[i + 1] if i + 1 < len(steps) else n
        end = min(end, int(np.flatnonzero(seg == seg[k])[-1]) + 1)
        d_new, d_old = demand[k], demand[k - 1]
        tq = torque[k:end]
        inside = np.abs(tq - d_new) <= BAND * abs(d_new)
        if inside.any():
            settle.append(int(np.argmax(inside)) + 1)
        else:
            unsettled += 1
        direction = math.copysign(1.0, d_new - d_old)
        beyond = direction * (tq - d_new)
        over.append(100.0 * max(float(beyond.max()), 0.0) / abs(d_new - d_old))
    out["steps"] = len(steps)
    out["settle_cycles_5pct"] = (max(settle) if settle and not unsettled else None)
    out["settle_cycles_5pct_per_step"] = settle
    out["unsettled_steps"] = unsettled
    out["overshoot_pct"] = max(over) if over else 0.0
    dt = _cycle_times(rows)

    def col(name):
        return np.array([float(r.get(name, math.nan)) for r in rows])

    xres = col("residual_fraction")
    nox = col("nox_g_per_s")
    fuel = col("fuel_flow_kg_per_h")
    out["residual_fraction_max"] = float(np.nanmax(xres)) if n else None
    out["nox_peak_g_per_s"] = float(np.nanmax(nox)) if n else None
    out["nox_total_g"] = float(np.nansum(nox * dt))
    out["fuel_total_g"] = float(np.nansum(fuel / 3.6 * dt))  # kg/h → g/s
    st = np.asarray(solve_times_s, dtype=float) * 1e3
    out["solve_time_ms_median"] = float(np.median(st)) if st.size else None
    out["solve_time_ms_p99"] = float(np.percentile(st, 99)) if st.size else None
    out["solve_time_ms_max"] = float(st.max()) if st.size else None
    return out
