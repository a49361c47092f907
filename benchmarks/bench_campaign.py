"""Benchmark: DoE campaign throughput on the local process pool, and the store overhead.

Prints the throughput (runs per second) of an N-run MAF plan (Table 3-2, MBT spark) with 1 and
2 local workers and the scaling factor (target ≥ 1.7× on 2 cores), the store's overhead per
recorded row (target ≤ 2 ms), the worker processes' CPU time per run (a figure that a busy
machine disturbs much less than the wall time), and the projected wall time of the
dissertation's 2000-run campaign at the 2-worker rate.

    python benchmarks/bench_campaign.py [--n 200] [--json]
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

from enginecal.doe.campaign import run_campaign
from enginecal.doe.plan import load_plan
from enginecal.doe.store import RunStore
from enginecal.engines.spec import load_engine


def _store_overhead_ms(tmp: Path, rows: int = 500) -> float:
    outputs = {f"out_{i}": float(i) for i in range(30)}
    with RunStore.open(tmp / "overhead.sqlite", spec_hash="s", plan_hash="p", plan_name="b",
                       code_version="0") as store:
        t0 = time.perf_counter()
        for k in range(rows):
            store.record(k, {"rpm": 1000.0 + k, "cmv": "unblocked"}, outputs, "finished",
                         wall_time_s=1.0, seed=0)
        return (time.perf_counter() - t0) / rows * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    spec = load_engine()
    plan = load_plan("maf").sample(args.n, seed=0)
    out = {"runs": args.n}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for workers in (1, 2):
            t0 = time.perf_counter()
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            status = run_campaign(plan, tmp / f"w{workers}.sqlite", spec, workers=workers,
                                  progress=False)
            wall = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
            out[f"worker_cpu_s_per_run_{workers}_workers"] = cpu / args.n
            out[f"runs_per_s_{workers}_workers"] = args.n / wall
            out[f"wall_s_{workers}_workers"] = wall
            out[f"failed_{workers}_workers"] = status["failed"]
        out["scaling_2_over_1"] = out["runs_per_s_2_workers"] / out["runs_per_s_1_workers"]
        out["store_overhead_ms_per_row"] = _store_overhead_ms(tmp)
    out["projected_2000_runs_h"] = 2000.0 / out["runs_per_s_2_workers"] / 3600.0
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"MAF plan, {args.n} runs (MBT spark), engine model built once per worker")
    for w in (1, 2):
        print(f"  {w} worker(s): {out[f'runs_per_s_{w}_workers']:.2f} runs/s "
              f"({out[f'wall_s_{w}_workers']:.1f} s, {out[f'failed_{w}_workers']} failed, "
              f"{out[f'worker_cpu_s_per_run_{w}_workers']:.2f} CPU s per run)")
    print(f"  scaling 2/1: {out['scaling_2_over_1']:.2f}x (target >= 1.7x on 2 cores)")
    print(f"store overhead: {out['store_overhead_ms_per_row']:.2f} ms per row (target <= 2 ms)")
    print(f"projected 2000-run campaign with 2 workers: {out['projected_2000_runs_h']:.2f} h")


if __name__ == "__main__":
    main()
