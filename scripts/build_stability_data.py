"""Regenerate the default engine's stability collection and its bundled COV model.

1. runs (or resumes) the stability collection of dissertation §4.4 on the bundled engine:
   60 points per CMV position (≤ 3000 rpm, ≤ 400 kPa, MBT spark), 84 consecutive cycles each,
   seed 0, into ``work/stability/stability.sqlite`` — kill it at any time, the next call
   resumes — and writes the table to ``src/enginecal/sensors/data/stability_runs.parquet``;
2. fits the COV-of-IMEP law per CMV position (OLS of ln COV, Box–Cox check, backward
   elimination at α = 0.05: :class:`enginecal.sensors.cov.CovEstimator`) and saves it to
   ``src/enginecal/calibration/data/cov_model.json``, the COV model ``enginecal calibrate``
   uses by default (with the spec's default cams as the overlap reference).

    python scripts/build_stability_data.py [--workers 2] [--skip-collection]

The collection takes about 20 s per point and worker on this kind of machine (about 45 min
for the 120 points on 2 cores); the fit a second.
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SENSOR_DATA = ROOT / "src/enginecal/sensors/data"
CAL_DATA = ROOT / "src/enginecal/calibration/data"
WORK = ROOT / "work/stability"
N_PER_CMV, CYCLES, SEED = 60, 84, 0


def main() -> None:
    from enginecal.engines.spec import load_engine
    from enginecal.sensors.cov import CovEstimator
    from enginecal.sensors.stability import (
        collect_stability_data,
        read_stability_table,
        stability_plan,
        stability_table_from_store,
        write_stability_table,
    )

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--skip-collection", action="store_true",
                    help="only export the existing store and refit")
    args = ap.parse_args()
    spec = load_engine()
    WORK.mkdir(parents=True, exist_ok=True)
    store = WORK / "stability.sqlite"
    table_path = SENSOR_DATA / "stability_runs.parquet"
    if args.skip_collection:
        plan = stability_plan(spec, N_PER_CMV, SEED, cycles=CYCLES)
        write_stability_table(stability_table_from_store(store, spec, plan), table_path)
    else:
        collect_stability_data(spec, n_per_cmv=N_PER_CMV, cycles=CYCLES, seed=SEED,
                               progress=True, out=table_path, store=store,
                               workers=args.workers)
    table = read_stability_table(table_path)
    ok = table["ok"].astype(bool)
    print(f"stability points: {int(ok.sum())} of {len(table)} ok", flush=True)
    est = CovEstimator(meta={"data": "enginecal/sensors/data/stability_runs.parquet",
                             "n_per_cmv": N_PER_CMV, "cycles": CYCLES, "seed": SEED},
                       cam_reference=CovEstimator.cam_reference_from_spec(spec)).fit(table)
    est.save(CAL_DATA / "cov_model.json")
    for cmv in est.equations_:
        print(f"{cmv}: {est.equation_text(cmv)}", flush=True)


if __name__ == "__main__":
    main()
