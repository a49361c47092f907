"""Check the maps on the high-fidelity engine (dissertation §5.3's verification, issue item 8).

At selected cells of a maps table the full engine simulation is run at the calibrated set
point in target-BMEP mode (the throttle is solved for the cell's BMEP) and the surrogate's
bsfc and MAP are compared with the engine's: ``error = model / engine − 1`` [%]. The
achieved BMEP is reported too (a target-BMEP solve that misses its target is visible).

:func:`engine_search` optimises directly on the simulation at one cell (a coarse grid over
the same decision variables) so that the surrogate's optimum can be compared with the
engine's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from enginecal.errors import bad

__all__ = ["engine_search", "select_cells", "verify_maps"]


def select_cells(table: dict[str, np.ndarray], objective: str, n: int) -> np.ndarray:
    """Indices of ``n`` calibrated cells of ``objective`` spread over the map (every k-th in
    speed-then-load order)."""
    ok = np.flatnonzero((np.asarray(table["objective"]).astype(str) == objective)
                        & np.asarray(table["in_domain"], bool))
    if ok.size == 0:
        return ok
    order = ok[np.lexsort((np.asarray(table["bmep_kpa"])[ok], np.asarray(table["rpm"])[ok]))]
    if n >= order.size:
        return order
    pick = np.unique(np.round(np.linspace(0, order.size - 1, n)).astype(int))
    return order[pick]


ENGINE_SEARCH_GRID: dict[str, tuple[float, ...]] = {
    "icl_atdc": (100.0, 110.0, 120.0, 130.0),
    "ecl_btdc": (91.0, 103.0, 114.0, 126.0),
    "spark_offset_deg": (-8.0, 0.0, 8.0),
}
"""The coarse grid of :func:`verify_maps`' engine search: ICL and ECL over the bounds of (5-3)
in about 10° steps, spark at the surrogate's optimum and 8° either side (48 engine runs per
cell)."""


def verify_maps(maps: Any, spec: Any = None, *, cells: int = 20, objective: str | None = None,
                engine: Any = None, engine_search_cells: int = 0,
                progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run the engine at ``cells`` set points of ``maps`` (path or table) and compare.

    Returns ``{"objective", "cells": [per-cell dicts], "bsfc_error_pct_mean_abs",
    "bsfc_error_pct_max_abs", "bmep_error_kpa_max_abs", "failed"}``. With
    ``engine_search_cells`` = k > 0, at k of the verified cells (spread over them) the engine
    is also optimised directly (:func:`engine_search` over :data:`ENGINE_SEARCH_GRID`, the
    spark offsets taken from the cell's calibrated spark and clipped to 0–50° BTDC) and the
    calibrated set point is compared with the engine's best: ``"engine_search"``, a list of
    ``{rpm, bmep_kpa, cmv, best, reference_gap_pct, reference_distance_deg, ...}``.
    """
    from enginecal.calibration.export import _pick_objective
    from enginecal.calibration.maps import read_maps
    from enginecal.engines.spec import load_engine
    from enginecal.sim.engine import Engine, run_operating_point
    from enginecal.sim.operating_point import OperatingPoint

    if not (isinstance(cells, int) and not isinstance(cells, bool) and cells >= 1):
        raise bad("--cells", repr(cells), "an integer ≥ 1")
    table = read_maps(maps) if not isinstance(maps, dict) else maps
    obj = _pick_objective(table, objective)
    spec = spec if spec is not None else load_engine()
    eng = engine or Engine(spec)
    idx = select_cells(table, obj, cells)
    rows, warm = [], None
    t0 = time.perf_counter()
    for k, i in enumerate(idx):
        r = {n: float(table[n][i]) for n in ("rpm", "bmep_kpa", "icl_atdc", "ecl_btdc",
                                             "spark_btdc", "bsfc_g_per_kwh", "map_kpa")}
        r["cmv"] = str(table["cmv"][i])
        row: dict[str, Any] = {"rpm": r["rpm"], "bmep_kpa": r["bmep_kpa"], "cmv": r["cmv"],
                               "icl_atdc": r["icl_atdc"], "ecl_btdc": r["ecl_btdc"],
                               "spark_btdc": r["spark_btdc"],
                               "bsfc_model_g_per_kwh": r["bsfc_g_per_kwh"],
                               "map_model_kpa": r["map_kpa"]}
        t1 = time.perf_counter()
        try:
            op = OperatingPoint(rpm=r["rpm"], bmep_kpa=r["bmep_kpa"], icl_atdc=r["icl_atdc"],
                                ecl_btdc=r["ecl_btdc"], spark_btdc=r["spark_btdc"],
                                cmv=r["cmv"])
            sol = run_operating_point(eng, op, warm)
            warm = sol.warm_start
            out = sol.outputs
            be = float(out["bsfc_g_per_kwh"])
            row.update({"ok": True, "bsfc_engine_g_per_kwh": be,
                        "bsfc_error_pct": 100.0 * (r["bsfc_g_per_kwh"] / be - 1.0),
                        "bmep_achieved_kpa": float(out["bmep_kpa"]),
                        "bmep_error_kpa": float(out["bmep_kpa"]) - r["bmep_kpa"],
                        "map_engine_kpa": float(out["map_kpa"]),
                        "map_error_pct": 100.0 * (r["map_kpa"] / float(out["map_kpa"]) - 1.0)})
        except (ValueError, RuntimeError, ArithmeticError) as exc:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            row.update({"ok": False, "error": msg})
        row["seconds"] = time.perf_counter() - t1
        rows.append(row)
        if progress is not None:
            progress(k + 1, len(idx))
    good = [r for r in rows if r.get("ok")]
    err = np.array([abs(r["bsfc_error_pct"]) for r in good])
    berr = np.array([abs(r["bmep_error_kpa"]) for r in good])
    rep = {"objective": obj, "cells": rows, "n_cells": len(rows),
           "failed": len(rows) - len(good),
           "bsfc_error_pct_mean_abs": float(err.mean()) if err.size else None,
           "bsfc_error_pct_max_abs": float(err.max()) if err.size else None,
           "bmep_error_kpa_max_abs": float(berr.max()) if berr.size else None,
           "seconds": time.perf_counter() - t0}
    if engine_search_cells > 0 and good:
        pick = np.unique(np.round(np.linspace(0, len(good) - 1,
                                              min(engine_search_cells, len(good))))
                         ).astype(int)
        run = _engine_runner(spec, eng)
        searches = []
        for i in pick:
            c = good[int(i)]
            spark = np.clip(c["spark_btdc"] + np.asarray(ENGINE_SEARCH_GRID["spark_offset_deg"]),
                            0.0, 50.0)
            s = engine_search(c["rpm"], c["bmep_kpa"], c["cmv"], ENGINE_SEARCH_GRID["icl_atdc"],
                              ENGINE_SEARCH_GRID["ecl_btdc"], np.unique(spark), run=run,
                              reference=(c["icl_atdc"], c["ecl_btdc"], c["spark_btdc"]))
            searches.append(s)
        rep["engine_search"] = searches
    return rep


def _engine_runner(spec: Any, engine: Any = None) -> Callable[[dict[str, Any]], dict]:
    from enginecal.sim.engine import Engine, run_operating_point
    from enginecal.sim.operating_point import OperatingPoint

    eng = engine or Engine(spec)
    state: dict[str, Any] = {"warm": None}

    def run(point: dict[str, Any]) -> dict:
        sol = run_operating_point(eng, OperatingPoint(**point), state["warm"])
        state["warm"] = sol.warm_start
        return dict(sol.outputs)
    return run


def engine_search(rpm: float, bmep_kpa: float, cmv: str, icl_atdc: Any, ecl_btdc: Any,
                  spark_btdc: Any, *, spec: Any = None, engine: Any = None,
                  run: Callable[[dict[str, Any]], dict] | None = None,
                  reference: Any = None) -> dict[str, Any]:
    """Coarse search on the high-fidelity engine at one cell: every combination of the given
    ICL, ECL and spark values [deg] in target-BMEP mode; the best bsfc wins.

    ``run`` (a callable: operating-point dict → outputs with ``bsfc_g_per_kwh``) replaces the
    simulation (tests); by default the engine of ``spec`` is run. With ``reference`` (a set
    point (ICL, ECL, spark), e.g. the surrogate's optimum) the result also holds that point's
    engine bsfc and how far it is from the engine's best: ``reference_gap_pct`` [%].
    """
    if run is None:
        from enginecal.engines.spec import load_engine

        run = _engine_runner(spec if spec is not None else load_engine(), engine)
    grid = [(float(i), float(e), float(s)) for i in np.atleast_1d(icl_atdc)
            for e in np.atleast_1d(ecl_btdc) for s in np.atleast_1d(spark_btdc)]
    if not grid:
        raise bad("engine_search", "empty grid", "at least one ICL, ECL and spark value")
    base = {"rpm": float(rpm), "bmep_kpa": float(bmep_kpa), "cmv": cmv}

    def one(x: tuple[float, float, float]) -> dict[str, Any]:
        row: dict[str, Any] = {"icl_atdc": x[0], "ecl_btdc": x[1], "spark_btdc": x[2]}
        try:
            out = run({**base, **row})
            row.update(ok=True, bsfc_g_per_kwh=float(out["bsfc_g_per_kwh"]),
                       bmep_achieved_kpa=float(out.get("bmep_kpa", np.nan)))
        except (ValueError, RuntimeError, ArithmeticError) as exc:
            row.update(ok=False, error=(str(exc).splitlines() or [type(exc).__name__])[0])
        return row

    t0 = time.perf_counter()
    rows = [one(x) for x in grid]
    good = [r for r in rows if r["ok"] and np.isfinite(r["bsfc_g_per_kwh"])]
    best = min(good, key=lambda r: r["bsfc_g_per_kwh"]) if good else None
    out: dict[str, Any] = {**base, "points": rows, "best": best, "failed": len(rows) - len(good)}
    if reference is not None and best is not None:
        ref = one(tuple(float(v) for v in reference))
        out["reference"] = ref
        if ref["ok"]:
            out["reference_gap_pct"] = 100.0 * (ref["bsfc_g_per_kwh"] / best["bsfc_g_per_kwh"]
                                                 - 1.0)
            out["reference_distance_deg"] = {
                k: ref[k] - best[k] for k in ("icl_atdc", "ecl_btdc", "spark_btdc")}
    out["seconds"] = time.perf_counter() - t0
    return out
