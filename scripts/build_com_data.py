"""Rebuild the bundled control-oriented model of the default engine (issue 13).

1. steady high-fidelity runs on a 240-point Latin hypercube (speed, throttle, cams, spark, CMV),
   a 100-point one over the scenarios' part-load region and a 300-point one over the same
   region settled to a tighter tolerance (:func:`enginecal.control.com_data.collect_com_dataset`)
   then a COM fitted to those and 200 points where the controllers run (the feed-forward's
   commands on the bundled maps, with spark retard and cam offsets:
   :func:`enginecal.control.com_data.feedforward_plan`)
   → ``src/enginecal/control/data/com_runs.parquet`` (``--reuse`` keeps an existing file and
   runs only the plans it lacks);
2. the COM fitted to them, its networks also to the reference-ambient runs of the bundled sensor
   and calibration campaigns at the same speeds
   (:func:`enginecal.control.com_data.sensor_campaign_runs`: ~1200 rows from the sensor
   campaigns alone; 340 COM runs left the torque network at 4–6 % held-out error)
   → ``src/enginecal/control/data/com_default.json``;
3. its validation against the high-fidelity transient engine on the chapter 6 step scenarios
   → ``src/enginecal/control/data/com_validation.json``.

    python scripts/build_com_data.py [--n 240] [--n-dense 100] [--n-fine 300] [--n-ff 200]
                                     [--seed 0] [--reuse]
                                     [--no-validate | --validate-only]

About 40–60 min on 2 shared cores (steps 1 and 3; step 2 takes about 5 min).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from enginecal.calibration.models import bundled_maps_path
from enginecal.control.com_data import (
    collect_com_dataset,
    concat_runs,
    sensor_campaign_runs,
    with_feedforward_plan,
)
from enginecal.control.com_fit import fit_com
from enginecal.control.com_validate import validate_com
from enginecal.engines.spec import load_engine
from enginecal.io import read_table, write_json, write_table

DATA = Path(__file__).resolve().parents[1] / "src" / "enginecal" / "control" / "data"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=240)
    ap.add_argument("--n-dense", type=int, default=100)
    ap.add_argument("--n-fine", type=int, default=300)
    ap.add_argument("--n-ff", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reuse", action="store_true", help="keep an existing com_runs.parquet")
    ap.add_argument("--no-validate", action="store_true")
    ap.add_argument("--validate-only", action="store_true",
                    help="only rerun step 3 on the bundled COM (after a change of the cycle map)")
    args = ap.parse_args()
    spec = load_engine()
    if args.validate_only:
        from enginecal.control.com import load_com

        _validate(load_com(), spec)
        return
    runs = DATA / "com_runs.parquet"
    t0 = time.perf_counter()

    def progress(i, n, row):
        if i % 20 == 0:
            print(f"  run {i + 1}/{n}  {time.perf_counter() - t0:.0f} s", flush=True)

    meta = {"plan": "com", "n": str(args.n), "n_dense": str(args.n_dense),
            "n_fine": str(args.n_fine), "seed": str(args.seed)}
    if args.reuse and runs.exists():
        cols = {k: np.asarray(v) for k, v in read_table(runs).items()}
        have = {int(p) for p in np.unique(cols["plan"])}
        todo = tuple(k for k, m in ((0, args.n), (1, args.n_dense), (2, args.n_fine))
                     if m > 0 and k not in have)
        if todo:
            new = collect_com_dataset(spec, n=args.n, n_dense=args.n_dense, n_fine=args.n_fine,
                                      seed=args.seed, progress=progress, parts=todo)
            cols = concat_runs([cols, {k: new[k] for k in cols}])
            write_table(runs, cols, metadata=meta)
    else:
        cols = collect_com_dataset(spec, n=args.n, n_dense=args.n_dense, n_fine=args.n_fine,
                                   seed=args.seed, progress=progress)
        write_table(runs, cols, metadata=meta)
    print(f"data: {len(cols['rpm'])} runs ({time.perf_counter() - t0:.0f} s)", flush=True)
    rpm = [float(v) for v in cols["rpm"]]
    extra = sensor_campaign_runs((0.95 * min(rpm), 1.05 * max(rpm)))
    print(f"extra: {len(extra['rpm'])} reference-ambient runs of the sensor and calibration "
          "campaigns", flush=True)
    with_ff = with_feedforward_plan(spec, cols, bundled_maps_path(), n=args.n_ff,
                                    seed=args.seed, extra=extra, progress=progress)
    if with_ff is not cols:
        cols = with_ff
        write_table(runs, cols, metadata={**meta, "n_ff": str(args.n_ff)})
        print(f"data: {len(cols['rpm'])} runs with the feed-forward plan", flush=True)
    com = fit_com(spec, cols, seed=args.seed, extra=extra)
    com.save(DATA / "com_default.json")
    print("networks:", {k: (v["structure"], round(v["holdout"]["rel_rms_above_20pct_of_max"], 4))
                        for k, v in com.info["networks"].items()},
          "throttle rel rms:", round(com.info["throttle_fit"]["rel_rms"], 4), flush=True)
    if args.no_validate:
        return
    _validate(com, spec)


def _validate(com, spec) -> None:
    rep = validate_com(com, spec, progress=lambda name, r: print(
        f"  {name}: steady torque errors "
        f"{[round(s['torque_error_pct'], 2) for s in r['steady']]} %, MAP response time "
        f"ratio {[round(x, 2) for x in r['map_response_time_ratio']]}", flush=True))
    write_json(DATA / "com_validation.json", rep, format="enginecal.control.com_validation",
               version=1)
    print(f"max steady torque error {rep['max_steady_torque_error_pct']:.2f} %, "
          f"max steady MAP error {rep['max_steady_map_error_pct']:.2f} %; "
          f"tau_MAP vs rpm {[round(t['tau_map_s'], 4) for t in rep['manifold_time_constant']]}")


if __name__ == "__main__":
    main()
