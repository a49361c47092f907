"""Steady training data of the control-oriented model, from the high-fidelity engine.

A Latin-hypercube plan over speed, throttle plate angle, both cams, spark and CMV (the COM's
inputs, chapter 6), each point a converged :meth:`enginecal.sim.engine.Engine.simulate` run,
warm-started from the nearest previous point (points sorted by CMV, speed and throttle). The
rows carry the plan inputs and the steady outputs the COM networks learn (air flow, torque,
residual fraction, bsfc, NOx) with the MAP the networks take as an input.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["COM_DENSE_RANGES", "COM_PLAN_RANGES", "collect_com_data", "collect_com_dataset",
           "collect_feedforward_plan", "com_plan", "concat_runs", "feedforward_plan",
           "with_feedforward_plan"]

COM_PLAN_RANGES: dict[str, tuple[float, float]] = {
    "rpm": (1000.0, 4000.0),
    "throttle_deg": (6.0, 40.0),
    "icl_atdc": (95.0, 135.0),
    "ecl_btdc": (91.0, 131.0),
    "spark_btdc": (10.0, 45.0),
}
"""Plan ranges: the speeds of the chapter 6/7 scenarios (1500–3300 rpm) with margin, throttle
angles of part load to near full load, the cams' phasing ranges, a spark band around MBT."""

COLUMNS = ("rpm", "throttle_deg", "icl_atdc", "ecl_btdc", "spark_btdc", "cmv", "map_kpa",
           "air_flow_kg_per_h", "torque_nm", "residual_fraction", "bsfc_g_per_kwh",
           "nox_ei_g_per_kg", "fuel_flow_kg_per_h", "imep_net_kpa", "converged", "cycles")


COM_DENSE_RANGES: dict[str, tuple[float, float]] = {
    "rpm": (1200.0, 3600.0),
    "throttle_deg": (8.0, 26.0),
    "icl_atdc": (95.0, 135.0),
    "ecl_btdc": (91.0, 131.0),
    "spark_btdc": (18.0, 40.0),
}
"""A second, denser plan over the region the chapter 6/7 scenarios run in (part load near the
default spark), where the COM's steady torque must be within a few percent."""


def com_plan(n: int, seed: int = 0, blocked_fraction: float = 0.3,
             ranges: dict[str, tuple[float, float]] | None = None) -> list[dict]:
    """``n`` plan points (scrambled LHS from scipy, seeded) over ``ranges`` (default
    :data:`COM_PLAN_RANGES`), CMV blocked in a ``blocked_fraction`` of them; sorted for warm
    starts (CMV, speed, throttle)."""
    from scipy.stats import qmc

    rng_ = COM_PLAN_RANGES if ranges is None else ranges
    names = list(rng_)
    u = qmc.LatinHypercube(d=len(names) + 1, seed=seed).random(n)
    pts = []
    for row in u:
        p = {k: rng_[k][0] + row[i] * (rng_[k][1] - rng_[k][0]) for i, k in enumerate(names)}
        p["cmv"] = 1.0 if row[-1] < blocked_fraction else 0.0
        pts.append(p)
    pts.sort(key=lambda p: (p["cmv"], round(p["rpm"] / 250.0), p["throttle_deg"]))
    return pts


def feedforward_plan(com, maps, n: int = 200, seed: int = 0,
                     rpm_range: tuple[float, float] = (1200.0, 3600.0),
                     torque_range_nm: tuple[float, float] = (10.0, 130.0),
                     spark_retard_deg: float = 15.0, cam_band_deg: float = 8.0) -> list[dict]:
    """``n`` points where the controllers run: a Latin hypercube (seed ``seed + 11``) over
    speed, torque demand, spark retard and both cams' offsets; each point is the map-based
    feed-forward command of that demand (:class:`enginecal.control.feedforward.FeedForward`
    on ``com`` and ``maps``: the maps' cams, spark and CMV, the COM's throttle), with the
    spark retarded by up to ``spark_retard_deg`` and the cams moved by up to ±``cam_band_deg``
    (the NMPC's reserve and its cam excursions; cams clipped to the COM plan's ranges).

    The other plans hold the cams at random positions; the maps put them elsewhere (at
    3000 rpm and 60 N m ICL 104°, ECL 91°), and there a COM fitted without these points
    under-predicted the engine by 5 %, so the feed-forward's torque settled outside ±5 % of
    the demand on the engine. Sorted for warm starts as :func:`com_plan`."""
    from scipy.stats import qmc

    from enginecal.control.feedforward import FeedForward

    ff = FeedForward(com, maps)
    u = qmc.LatinHypercube(d=5, seed=seed + 11).random(n)
    lo_i, hi_i = COM_PLAN_RANGES["icl_atdc"]
    lo_e, hi_e = COM_PLAN_RANGES["ecl_btdc"]
    pts = []
    for row in u:
        rpm = rpm_range[0] + row[0] * (rpm_range[1] - rpm_range[0])
        tq = torque_range_nm[0] + row[1] * (torque_range_nm[1] - torque_range_nm[0])
        r = ff.reference(rpm, tq)
        pts.append({"rpm": rpm, "throttle_deg": float(r.throttle_deg),
                    "icl_atdc": float(np.clip(r.icl_atdc + (row[3] - 0.5) * 2 * cam_band_deg,
                                              lo_i, hi_i)),
                    "ecl_btdc": float(np.clip(r.ecl_btdc + (row[4] - 0.5) * 2 * cam_band_deg,
                                              lo_e, hi_e)),
                    "spark_btdc": float(np.clip(r.spark_btdc - row[2] * spark_retard_deg,
                                                0.0, 50.0)),
                    "cmv": float(r.cmv)})
    pts.sort(key=lambda p: (p["cmv"], round(p["rpm"] / 250.0), p["throttle_deg"]))
    return pts


def collect_feedforward_plan(spec, com, maps, n: int = 200, seed: int = 0,
                             progress: Callable[[int, int, dict], None] | None = None) -> dict:
    """Plan 3 of the COM's data: :func:`feedforward_plan` run on the engine at
    :data:`FINE_TOLERANCE`, with ``plan`` = 3. ``com`` is a COM fitted to plans 0–2 (it only
    sets the throttle of each point)."""
    cols = collect_com_data(spec, n=n, tolerance=FINE_TOLERANCE, progress=progress,
                            points=feedforward_plan(com, maps, n=n, seed=seed))
    cols["plan"] = np.full(len(cols["rpm"]), 3.0)
    return cols


def with_feedforward_plan(spec, cols: dict, maps, n: int = 200, seed: int = 0,
                          extra: dict | None = None,
                          progress: Callable[[int, int, dict], None] | None = None) -> dict:
    """``cols`` (plans 0–2) with plan 3 added: a COM fitted to ``cols`` (and ``extra``, as
    :func:`enginecal.control.com_fit.fit_com` takes it) sets the throttle of
    :func:`collect_feedforward_plan`'s points. ``cols`` is returned as it is when ``n`` is 0
    or it already holds plan 3."""
    from enginecal.control.com_fit import fit_com

    if n <= 0 or np.any(np.asarray(cols["plan"]) == 3):
        return cols
    first = fit_com(spec, cols, seed=seed, extra=extra)
    ff = collect_feedforward_plan(spec, first, maps, n=n, seed=seed, progress=progress)
    return concat_runs([cols, {k: ff[k] for k in cols}])


def collect_com_data(spec, n: int = 240, seed: int = 0, tolerance: float = 0.002,
                     progress: Callable[[int, int, dict], None] | None = None,
                     ranges: dict[str, tuple[float, float]] | None = None,
                     points: list[dict] | None = None) -> dict:
    """Run the plan on the high-fidelity engine; returns columns (dict of arrays).

    ``tolerance`` is the steady solver's per-cycle settling tolerance (tighter than the 0.5 %
    default, so the data sit close to the periodic state the transient plant settles to).
    ``points``: run these (keys as :func:`com_plan`'s) instead of the plan.
    """
    from enginecal.sim.engine import Engine, SimulationOptions
    from enginecal.sim.operating_point import OperatingPoint

    eng = Engine(spec, SimulationOptions(tolerance=tolerance, max_cycles=40))
    rows = []
    warm = None
    last_key = None
    plan = com_plan(n, seed, ranges=ranges) if points is None else list(points)
    n = len(plan)
    for i, p in enumerate(plan):
        d_cm = spec.intake.throttle_equivalent_diameter_m(p["throttle_deg"]) * 100.0
        op = OperatingPoint(rpm=p["rpm"], throttle_dia_cm=max(d_cm, 0.3),
                            icl_atdc=p["icl_atdc"], ecl_btdc=p["ecl_btdc"],
                            spark_btdc=p["spark_btdc"],
                            cmv="blocked" if p["cmv"] > 0.5 else "unblocked")
        key = p["cmv"]
        t0 = time.perf_counter()
        try:
            sol = eng.simulate(op, warm if key == last_key else None)
        except Exception as exc:  # a failed point is skipped and reported
            if progress is not None:
                progress(i, n, {"error": str(exc).splitlines()[0]})
            continue
        warm, last_key = sol.warm_start, key
        o = sol.outputs
        row = {**p, **{k: float(o[k]) for k in COLUMNS if k in o and k not in p}}
        row["converged"] = float(bool(o["converged"]))
        row["cycles"] = float(o["cycles"])
        row["wall_time_s"] = time.perf_counter() - t0
        if not all(math.isfinite(row[k]) for k in ("map_kpa", "air_flow_kg_per_h",
                                                   "torque_nm")):
            continue
        rows.append(row)
        if progress is not None:
            progress(i, n, row)
    cols = {k: np.array([r[k] for r in rows], dtype=float) for k in (*COLUMNS, "wall_time_s")}
    return cols


FINE_TOLERANCE = 5e-4
"""Settling tolerance of the fine dense plan (the broad and dense plans: 0.002)."""


def collect_com_dataset(spec, n: int = 240, n_dense: int = 100, seed: int = 0,
                        n_fine: int = 300,
                        progress: Callable[[int, int, dict], None] | None = None,
                        parts: Sequence[int] = (0, 1, 2)) -> dict:
    """The COM's training set, with a ``plan`` column:

    0. the broad plan (``n`` runs, seed ``seed``);
    1. the dense plan over the scenarios' region (``n_dense`` runs, seed ``seed + 1``);
    2. a second dense plan over the same region (``n_fine`` runs, seed ``seed + 7``) settled
       to :data:`FINE_TOLERANCE`. The scenarios' light-load points are where the steady
       torque is a small difference of large terms (27 N m of brake torque at 3000 rpm and
       40 kPa); with plans 0 and 1 alone the torque network missed the engine there by
       3.1–3.7 % (target 3 %), with plan 2 by at most 2.4 %, and 1.3–2.4 % at every other
       validation point.

    ``parts``: the plans to run (the others are left out), e.g. ``(2,)`` to add plan 2 to
    an existing set.
    """
    plans = {0: dict(n=n, seed=seed), 1: dict(n=n_dense, seed=seed + 1, ranges=COM_DENSE_RANGES),
             2: dict(n=n_fine, seed=seed + 7, ranges=COM_DENSE_RANGES,
                     tolerance=FINE_TOLERANCE)}
    out = []
    for k in parts:
        if plans[k]["n"] > 0:
            c = collect_com_data(spec, progress=progress, **plans[k])
            c["plan"] = np.full(len(c["rpm"]), float(k))
            out.append(c)
    return concat_runs(out)


def concat_runs(parts: list[dict]) -> dict:
    """Columns of several collections one after the other, with the ``plan`` index column
    (a part's own ``plan`` column where it has one, else its position)."""
    keys = [k for k in parts[0] if k != "plan"]
    out = {k: np.concatenate([np.asarray(p[k], dtype=float) for p in parts]) for k in keys}
    out["plan"] = np.concatenate([np.asarray(p["plan"], dtype=float) if "plan" in p
                                  else np.full(len(p["rpm"]), float(i))
                                  for i, p in enumerate(parts)])
    return out


def sensor_campaign_runs(rpm_range: tuple[float, float], paths=None) -> dict:
    """Steady reference-ambient runs of the bundled sensor campaigns (``maf_reference``,
    ``maf_reference2``, ``burn``) and of the calibration campaign where it is bundled
    (101.325 kPa, 298.15 K, the default engine) within
    ``rpm_range`` [rev/min], as extra training rows for the COM networks (:func:`fit_com`'s
    ``extra``): columns rpm, map_kpa, icl_atdc, ecl_btdc, spark_btdc (the applied spark),
    cmv (0/1), air_flow_kg_per_h, torque_nm, residual_fraction, bsfc_g_per_kwh,
    nox_ei_g_per_kg. Only finished, converged runs are kept."""
    from importlib import resources

    from enginecal.doe.results import read_runs

    if paths is None:
        base = resources.files("enginecal.sensors") / "data"
        paths = [str(base / f"{n}_runs.parquet")
                 for n in ("maf_reference", "maf_reference2", "burn")]
        cal = resources.files("enginecal.calibration") / "data" / "calibration_runs.parquet"
        if cal.is_file():  # the calibration campaign: fixed spark 0-50, every load
            paths.append(str(cal))
    keep = ("rpm", "map_kpa", "icl_atdc", "ecl_btdc", "spark_btdc", "air_flow_kg_per_h",
            "torque_nm", "residual_fraction", "bsfc_g_per_kwh", "nox_ei_g_per_kg")
    runs, _ = read_runs(paths, require=(*keep, "cmv"))  # finished, converged; applied spark
    rpm = np.asarray(runs["rpm"], dtype=float)
    ok = (rpm >= rpm_range[0]) & (rpm <= rpm_range[1])
    out = {k: np.asarray(runs[k], dtype=float)[ok] for k in keep}
    out["cmv"] = (np.asarray(runs["cmv"]).astype(str) == "blocked").astype(float)[ok]
    return out
