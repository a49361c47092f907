"""Benchmark: converged operating points of the full high-fidelity engine (1-D + two-zone).

For idle, 2000 rpm / 200 kPa, 3000 rpm / 500 kPa and 6000 rpm WOT it prints the median wall
time per converged operating point after compilation (cold start, i.e. no warm start), the
cycles to converge, the number of cells, the compile time and the peak memory; plus the time of
the same points warm-started from their own solution (what a DoE campaign with nearest-neighbour
warm starts sees). The BMEP points are first solved for their throttle diameter (root finding,
not timed), then timed at that diameter. Target: median ≤ 0.5 s per converged point on one core,
peak memory ≤ 500 MB.

``--accuracy`` adds the convergence error of a settled point (issue 16: "the converged outputs
stay within 0.5 % of today's" needs to know how far today's are from the periodic state): each
point is also run to a relative change of 2e-5 per cycle (up to 150 cycles, from the
inlet-temperature preset start; the periodic state does not depend on the start), and the
BMEP, η_v and MAP of the settled point are compared with it, for the default cold start
(inlet duct and air box at ambient) and for ``SimulationOptions(preset_inlet_temperature=True)``
(docs/physics.md §16.4), with the cycles and CPU time of each. ~1 min more.

    python benchmarks/bench_sim.py [--repeat 3] [--json] [--accuracy]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

from enginecal.engines.spec import load_engine
from enginecal.sim.engine import Engine, SimulationOptions, run_operating_point
from enginecal.sim.operating_point import OperatingPoint

POINTS = (
    ("idle 700 rpm", dict(rpm=700.0, throttle_dia_cm=0.5, spark_btdc=15.0)),
    ("2000 rpm / 200 kPa", dict(rpm=2000.0, bmep_kpa=200.0, spark_btdc=30.0)),
    ("3000 rpm / 500 kPa", dict(rpm=3000.0, bmep_kpa=500.0, spark_btdc=30.0)),
    ("6000 rpm WOT", dict(rpm=6000.0, throttle_dia_cm=4.2, spark_btdc=30.0)),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--accuracy", action="store_true",
                    help="also the settled points' error against the periodic state")
    args = ap.parse_args()

    spec = load_engine()
    t0 = time.perf_counter()
    eng = Engine(spec)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_operating_point(eng, OperatingPoint(rpm=2000.0, throttle_dia_cm=2.0, spark_btdc=25.0))
    t_compile = time.perf_counter() - t0

    rows = []
    for name, kw in POINTS:
        op = OperatingPoint(**kw)
        if op.bmep_kpa is not None:
            sol = run_operating_point(eng, op)
            op = op.model_copy(update={"bmep_kpa": None,
                                       "throttle_dia_cm": sol.outputs["throttle_dia_cm"]})
        cold, warm, cycles, cycles_warm, last = [], [], [], [], None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            sol = eng.simulate(op)
            cold.append(time.perf_counter() - t0)
            cycles.append(sol.outputs["cycles"])
            t0 = time.perf_counter()
            sol_w = eng.simulate(op, sol.warm_start)
            warm.append(time.perf_counter() - t0)
            cycles_warm.append(sol_w.outputs["cycles"])
            last = sol
        o = last.outputs
        rows.append({
            "point": name,
            "throttle_dia_cm": op.throttle_dia_cm,
            "median_s": statistics.median(cold),
            "cycles": int(statistics.median(cycles)),
            "median_warm_s": statistics.median(warm),
            "cycles_warm": int(statistics.median(cycles_warm)),
            "converged": bool(o["converged"]),
            "bmep_kpa": o["bmep_kpa"],
            "vol_eff": o["vol_eff"],
        })
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    overall = statistics.median([r["median_s"] for r in rows])
    summary = {
        "cells": eng.n_cells,
        "build_s": t_build,
        "compile_and_first_point_s": t_compile,
        "median_s_per_converged_point": overall,
        "peak_memory_mb": peak_mb,
        "points": rows,
    }
    if args.accuracy:
        summary["accuracy"] = accuracy(spec, rows)
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    print(f"cells: {eng.n_cells}; engine build (flame tables, network): {t_build:.2f} s; "
          f"compile + first point: {t_compile:.2f} s")
    print(f"{'point':22s} {'d_thr cm':>8s} {'cold s':>7s} {'cycles':>6s} {'warm s':>7s} "
          f"{'cycles':>6s} {'BMEP kPa':>9s} {'eta_v':>6s} conv")
    for r in rows:
        print(f"{r['point']:22s} {r['throttle_dia_cm']:8.3f} {r['median_s']:7.3f} "
              f"{r['cycles']:6d} {r['median_warm_s']:7.3f} {r['cycles_warm']:6d} "
              f"{r['bmep_kpa']:9.1f} {r['vol_eff']:6.3f} {r['converged']}")
    print(f"median per converged point (cold start): {overall:.3f} s (targets: <= 0.5 s, "
          f"issue 11; <= 0.2 s and >= 2.5x the code of 2026-12, issue 16); "
          f"peak memory {peak_mb:.0f} MB (target <= 500 MB)")
    if args.accuracy:
        print_accuracy(summary["accuracy"])


ACC_KEYS = ("bmep_kpa", "vol_eff", "map_kpa")
STARTS = {"ambient (default)": {}, "preset": {"preset_inlet_temperature": True}}


def accuracy(spec, rows) -> list[dict]:
    """Settled points of both cold starts against the periodic state (CPU time)."""
    ref_eng = Engine(spec, options=SimulationOptions(preset_inlet_temperature=True,
                                                     tolerance=2e-5, max_cycles=150))
    engines = {k: Engine(spec, options=SimulationOptions(**kw)) for k, kw in STARTS.items()}
    out = []
    for r, (name, kw) in zip(rows, POINTS, strict=True):
        op = OperatingPoint(**{**kw, "bmep_kpa": None, "throttle_dia_cm": r["throttle_dia_cm"]})
        ref = ref_eng.simulate(op).outputs
        row = {"point": name, "reference_cycles": ref["cycles"],
               "reference_converged": bool(ref["converged"])}
        for start, eng in engines.items():
            t0 = time.process_time()
            o = eng.simulate(op).outputs
            row[start] = {"cpu_s": time.process_time() - t0, "cycles": o["cycles"],
                          **{f"{k}_err_pct": 100.0 * (o[k] / ref[k] - 1.0) for k in ACC_KEYS}}
        out.append(row)
    return out


def print_accuracy(acc: list[dict]) -> None:
    print("settled point against the periodic state (run to 2e-5 per cycle), error [%]:")
    print(f"{'point':22s} {'ref cyc':>7s}  " + "  ".join(
        f"{s:>32s}" for s in STARTS))
    print(f"{'':22s} {'':7s}  " + "  ".join(
        f"{'cyc':>4s} {'CPU s':>6s} {'BMEP':>6s} {'eta_v':>6s} {'MAP':>6s}" for _ in STARTS))
    for r in acc:
        cells = []
        for s in STARTS:
            x = r[s]
            cells.append(f"{x['cycles']:4d} {x['cpu_s']:6.3f} {x['bmep_kpa_err_pct']:+6.2f} "
                         f"{x['vol_eff_err_pct']:+6.2f} {x['map_kpa_err_pct']:+6.2f}")
        print(f"{r['point']:22s} {r['reference_cycles']:7d}  " + "  ".join(
            f"{c:>32s}" for c in cells))


if __name__ == "__main__":
    main()
