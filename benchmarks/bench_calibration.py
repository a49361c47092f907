"""Benchmark: the whole calibration map on stand-in networks of the dissertation's sizes.

STAND-INS, NOT THE ENGINE: the networks here are trained on the smooth analytic engine-like
function of :mod:`enginecal.calibration.synthetic` (fuel flow, MAP and burn duration over
rpm, BMEP, ICL, ECL, spark, CMV), because the default engine's calibration campaign and its
inverse networks do not exist yet. The figures measure the optimiser and the smoothing, not
the engine; the maps produced are not the engine's calibration.

Prints (``--json`` for one JSON object)
* the training time and held-out accuracy (share within ±5 %) of the stand-in networks:
  fuel 6-12-12-1, MAP 6-24-24-1, burn 6-12-12-1, each on 2000 Sobol samples,
* the whole map — ≥ 21 speeds × 17 loads (default 1000:6000:250 × 50:850:50), both
  objectives (fuel; fuel + stability with the auto weight ratio), rate-limit smoothing —
  against the target of ≤ 60 s on 2 cores; time and SQP iterations per cell problem; network
  evaluations (rows) per second; smoothing time and iterations,
* the global-optimum check: at ``--check-cells`` cells the two-step optimum against a dense
  grid search over the same networks (share within 0.5 %),
* the latency of one compiled evaluation with its input gradient (6-24-24-1).

    python benchmarks/bench_calibration.py [--json] [--out DIR] [--check-cells 10]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from enginecal.calibration import Bounds, CalibrationModels, calibrate
from enginecal.calibration.maps import parse_axis
from enginecal.calibration.optimize import grid_search_cell, optimise_cell
from enginecal.calibration.synthetic import (
    full_load_bmep_kpa,
    synthetic_cov,
    train_standin_networks,
    training_table,
)
from enginecal.io import json_safe

TARGET_S = 60.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rpm", default="1000:6000:250")
    ap.add_argument("--bmep-kpa", default="50:850:50")
    ap.add_argument("--n-train", type=int, default=2000)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--check-cells", type=int, default=10)
    ap.add_argument("--out", default=None, help="write maps.parquet and figures here")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    rep: dict = {"note": "stand-in networks trained on an analytic engine-like function; "
                         "not the engine's calibration", "cores": os.cpu_count()}
    t0 = time.perf_counter()
    nets = train_standin_networks(n=args.n_train, seed=0, max_epochs=args.epochs)
    rep["train_s"] = time.perf_counter() - t0
    test = training_table(512, seed=11)
    outputs = {"fuel": "fuel_flow_kg_per_h", "map": "map_kpa", "burn": "burn_10_90_deg"}
    rep["networks"] = {}
    for role, net in nets.items():
        p = net.predict(test)
        y = test[outputs[role]]
        rep["networks"][role] = {"structure": net.structure_,
                                 "within_5pct": float(np.mean(np.abs(p / y - 1) < 0.05)),
                                 "rel_rmse": float(np.sqrt(np.mean((p / y - 1) ** 2)))}
    models = CalibrationModels(fuel=nets["fuel"], map=nets["map"], burn=nets["burn"],
                               cov=synthetic_cov(), displacement_m3=2.4e-3)
    bounds = Bounds(ecl_btdc=(91.0, 126.0))
    x = np.array([1500.0, 200.0, 112.0, 108.0, 25.0, 0.0])
    nets["map"].value_and_gradient(x)  # compile / load the kernel
    n = 20000
    t = time.perf_counter()
    for _ in range(n):
        nets["map"].value_and_gradient(x)
    rep["value_and_gradient_us"] = (time.perf_counter() - t) / n * 1e6

    rpm = parse_axis(args.rpm)
    bmep = parse_axis(args.bmep_kpa, "--bmep-kpa")
    t = time.perf_counter()
    res = calibrate(models, rpm, bmep, bounds=bounds, objective="both", w_ratio="auto",
                    full_load=full_load_bmep_kpa)
    wall = time.perf_counter() - t
    s = res.summary()
    rep["map"] = {
        "grid": f"{rpm.size} speeds x {bmep.size} loads", "cells": s["cells"],
        "cells_above_full_load": s["cells_above_full_load"],
        "cell_problems": s["cell_problems"], "seconds": wall, "target_s": TARGET_S,
        "within_target": wall <= TARGET_S,
        "seconds_per_cell_problem": s["seconds_per_cell_problem"],
        "sqp_iterations_per_cell_problem": s["sqp_iterations_per_cell_problem"],
        "network_evaluations": s["network_evaluations"],
        "network_evaluations_per_s": s["network_evaluations_per_s"],
        "w_ratio_g_per_kwh_per_pct": s["w_ratio_g_per_kwh_per_pct"],
        "smoothing": s["smoothing"], "objectives": s["objectives"]}
    if args.out:
        res.write(args.out)

    rng = np.random.default_rng(5)
    checks, within, skipped = [], 0, 0
    while len(checks) < args.check_cells and skipped < 10 * args.check_cells:
        r = float(rng.choice(rpm))
        b = float(rng.uniform(bmep.min(), min(bmep.max(), full_load_bmep_kpa(r) - 60)))
        g = grid_search_cell(models, r, b, "unblocked", bounds, points=(31, 36, 51))
        if not g.found:  # no point of the dense grid inside the networks' domain: no optimum
            skipped += 1
            continue
        c = optimise_cell(models, r, b, "unblocked", bounds)
        ok = c.found and c.bsfc_g_per_kwh <= g.bsfc_g_per_kwh * 1.005
        within += bool(ok)
        checks.append({"rpm": r, "bmep_kpa": b, "two_step": c.bsfc_g_per_kwh,
                       "grid": g.bsfc_g_per_kwh,
                       "diff_pct": 100 * (c.bsfc_g_per_kwh / g.bsfc_g_per_kwh - 1)})
    rep["global_optimum_check"] = {"cells": len(checks), "within_0.5pct": within,
                                   "cells_outside_domain_skipped": skipped,
                                   "cells_detail": checks}
    if args.json:
        print(json.dumps(json_safe(rep), indent=2))
        return
    print(rep["note"])
    print(f"stand-in training: {rep['train_s']:.1f} s; " + ", ".join(
        f"{k} {v['structure']} {100 * v['within_5pct']:.1f} % within 5 %"
        for k, v in rep["networks"].items()))
    m = rep["map"]
    print(f"whole map {m['grid']} ({m['cells']} cells, {m['cell_problems']} cell problems, "
          f"both objectives, smoothed): {m['seconds']:.1f} s (target <= {TARGET_S:.0f} s)")
    print(f"  per cell problem {1e3 * m['seconds_per_cell_problem']:.1f} ms, "
          f"{m['sqp_iterations_per_cell_problem']:.1f} SQP iterations; "
          f"{m['network_evaluations_per_s']:.0f} network evaluations/s; "
          f"w2/w1 = {m['w_ratio_g_per_kwh_per_pct']:.3g} (g/kWh)/%")
    for obj, sm in m["smoothing"].items():
        print(f"  smoothing {obj}: {sm['seconds']:.1f} s, {sm['iterations']} iterations, "
              f"violation {sm['violation_before_deg']:.3g} -> {sm['violation_after_deg']:.3g}"
              " deg")
    for obj, o in m["objectives"].items():
        print(f"  {obj}: {o['cells_with_set_point']}/{o['cells']} cells with an in-domain set "
              f"point, {o['blocked_cells']} blocked, max smoothing cost "
              f"{o['smoothing_cost_pct_max']:.2f} %")
    print(f"one value+gradient (6-24-24-1): {rep['value_and_gradient_us']:.1f} us")
    gc = rep["global_optimum_check"]
    print(f"global optimum: {gc['within_0.5pct']}/{gc['cells']} cells within 0.5 % of a dense "
          f"grid ({gc['cells_outside_domain_skipped']} drawn cells outside the domain skipped)")


if __name__ == "__main__":
    main()
