"""Benchmark: the whole calibration map of the default engine on its bundled networks.

By default the bundled inverse networks of the default engine (fuel flow, MAP, burn duration:
src/enginecal/calibration/data, from its calibration campaign) and its bundled COV model (from
its stability collection) are used, with the engine's full-load curve at default cams and MBT
spark (run once, timed apart). ``--synthetic`` runs the same on stand-in networks of the
dissertation's sizes trained on the analytic engine-like function of
:mod:`enginecal.calibration.synthetic` (the optimiser's speed without the engine's data).

Prints (``--json`` for one JSON object)
* the networks used (structure, held-out share within ±5 %),
* the whole map — ≥ 21 speeds × 17 loads (default 1000:6000:250 × 50:850:50), both
  objectives (fuel; fuel + stability with the auto weight ratio), rate-limit smoothing —
  against the target of ≤ 60 s on 2 cores; time and SQP iterations per cell problem; network
  evaluations (rows) per second; smoothing time and iterations,
* the global-optimum check: at ``--check-cells`` cells the two-step optimum against a dense
  grid search over the same networks (share within 0.5 %),
* the latency of one compiled evaluation with its input gradient (the MAP network).

    python benchmarks/bench_calibration.py [--json] [--out DIR] [--check-cells 10] [--synthetic]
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
    ap.add_argument("--synthetic", action="store_true",
                    help="stand-in networks on the analytic function instead of the engine's")
    args = ap.parse_args()
    rpm = parse_axis(args.rpm)
    bmep = parse_axis(args.bmep_kpa, "--bmep-kpa")

    rep: dict = {"cores": os.cpu_count()}
    if args.synthetic:
        models, bounds, full_load, fixed = _synthetic(args, rep)
    else:
        models, bounds, full_load, fixed = _bundled(rpm, rep)
    nets = {"fuel": models.fuel, "map": models.map, "burn": models.burn}
    x = np.array([1500.0, 200.0, 112.0, 108.0, 25.0, 0.0])
    nets["map"].value_and_gradient(x)  # compile / load the kernel
    n = 20000
    t = time.perf_counter()
    for _ in range(n):
        nets["map"].value_and_gradient(x)
    rep["value_and_gradient_us"] = (time.perf_counter() - t) / n * 1e6

    t = time.perf_counter()
    res = calibrate(models, rpm, bmep, bounds=bounds, objective="both", w_ratio="auto",
                    full_load=full_load, fixed_cams=fixed)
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
        b = float(rng.uniform(bmep.min(), min(bmep.max(), _full_load_at(full_load, r) - 60)))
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
    if "full_load_s" in rep:
        print(f"full-load curve (engine at WOT, MBT, default cams, {rpm.size} speeds): "
              f"{rep['full_load_s']:.1f} s (not part of the map's time)")
    print("networks: " + ", ".join(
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
    print(f"one value+gradient (MAP network {nets['map'].structure_}): "
          f"{rep['value_and_gradient_us']:.1f} us")
    gc = rep["global_optimum_check"]
    print(f"global optimum: {gc['within_0.5pct']}/{gc['cells']} cells within 0.5 % of a dense "
          f"grid ({gc['cells_outside_domain_skipped']} drawn cells outside the domain skipped)")


def _full_load_at(full_load, rpm: float) -> float:
    if callable(full_load):
        return float(full_load(rpm))
    return float(np.interp(rpm, *full_load))


def _synthetic(args, rep: dict):
    rep["note"] = ("stand-in networks trained on an analytic engine-like function; not the "
                   "engine's calibration")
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
    return models, Bounds(ecl_btdc=(91.0, 126.0)), full_load_bmep_kpa, (115.0, 111.0)


def _bundled(rpm: np.ndarray, rep: dict):
    from enginecal.calibration.models import bundled_model_path, load_cov_model
    from enginecal.engines.spec import load_engine
    from enginecal.sim.engine import full_load_curve
    from enginecal.surrogate.store import load_model

    rep["note"] = ("the default engine's bundled inverse networks and COV model; full load "
                   "from the engine at WOT")
    spec = load_engine()
    nets = {r: load_model(bundled_model_path(r)) for r in ("fuel", "map", "burn")}
    rep["networks"] = {}
    for role, net in nets.items():
        h = net.extra_["report"]["holdout"]
        rep["networks"][role] = {"structure": net.structure_, "within_5pct": h["within"],
                                 "rel_rmse": h["rel_rmse"], "held_out_runs": h["n"]}
    models = CalibrationModels.from_spec(spec, **nets,
                                         cov=load_cov_model(bundled_model_path("cov")))
    t0 = time.perf_counter()
    pts = full_load_curve(spec, rpm)
    rep["full_load_s"] = time.perf_counter() - t0
    full_load = (np.array([p["rpm"] for p in pts]), np.array([p["bmep_kpa"] for p in pts]))
    fixed = (float(spec.valves.intake.default_centreline),
             float(spec.valves.exhaust.default_centreline))
    return models, Bounds.from_spec(spec), full_load, fixed


if __name__ == "__main__":
    main()
