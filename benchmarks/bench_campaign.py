"""Benchmark: DoE campaign throughput on the local process pool, and the store overhead.

Prints the throughput (runs per second) of an N-run MAF plan (Table 3-2, MBT spark) with 1 and
2 local workers and the scaling factor (target ≥ 1.7× on 2 cores), the store's overhead per
recorded row (target ≤ 2 ms), the worker processes' CPU time per run (a figure that a busy
machine disturbs much less than the wall time), and the projected wall time of the
dissertation's 2000-run campaign at the 2-worker rate.

Issue 16 adds, from the same runs: the per-run wall time of the MAF points (cold start, spark
at MBT, one worker) as median and p90 (target: MBT median ≤ 1 s); the stability collection
(``--stability K``: K points per CMV position of the bundled 84-cycle plan on 2 workers,
projected to its 60 + 60 points; target ≤ 10 min); and with ``--baseline REV`` (default the
code of 2026-12-20, d878402, as in bench_sim.py; ``none`` skips it) the same figures of that
commit's code, run right after in a subprocess (its ``src/`` extracted from git), with the
speed-ups. Target of the 2000-run MAF campaign: ≤ 10 min on 2 cores.

    python benchmarks/bench_campaign.py [--n 200] [--stability 3] [--baseline REV] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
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
    ap.add_argument("--stability", type=int, default=3,
                    help="stability-collection points per CMV position to time (0: skip)")
    ap.add_argument("--baseline", default=None,
                    help="git revision (or src folder) to measure too ('none' to skip; "
                         "default: bench_sim.BASELINE_REV)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = measure(args.n, args.stability)
    base = None
    if args.baseline != "none":
        base = baseline(args.baseline, args.n, args.stability)
        out["baseline"] = base
    if args.json:
        print(json.dumps(out, indent=2))
        return
    report(out, "this code")
    if base is not None:
        if "error" in base:
            print(f"baseline: {base['error']}")
        else:
            report(base, f"baseline {base['rev']} (run right after, same machine)")
            ups = [f"MAF campaign (2 workers) "
                   f"{out['runs_per_s_2_workers'] / base['runs_per_s_2_workers']:.2f}x",
                   f"MBT point median "
                   f"{base['mbt_point_median_s'] / out['mbt_point_median_s']:.2f}x"]
            if out.get("stability_s_per_point") and base.get("stability_s_per_point"):
                ups.append(f"stability point "
                           f"{base['stability_s_per_point'] / out['stability_s_per_point']:.2f}x")
            print("speed-up over the baseline: " + ", ".join(ups))


def baseline(rev: str, n: int, stability: int) -> dict:
    """This benchmark's figures on the code of git revision rev (a subprocess on its src/)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_sim import BASELINE_REV, _baseline_src

    rev = rev or BASELINE_REV
    try:
        src = _baseline_src(rev)
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        return {"rev": rev, "error": f"no baseline: {exc}"}
    env = {**os.environ, "PYTHONPATH": str(src)}
    res = subprocess.run([sys.executable, __file__, "--n", str(n), "--stability", str(stability),
                          "--baseline", "none", "--json"], env=env, check=True,
                         capture_output=True, text=True)
    return {"rev": rev, **json.loads(res.stdout)}


def measure(n: int, stability: int) -> dict:
    spec = load_engine()
    plan = load_plan("maf").sample(n, seed=0)
    out = {"runs": n}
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
            out[f"worker_cpu_s_per_run_{workers}_workers"] = cpu / n
            out[f"runs_per_s_{workers}_workers"] = n / wall
            out[f"wall_s_{workers}_workers"] = wall
            out[f"failed_{workers}_workers"] = status["failed"]
            if workers == 1:  # one worker: the per-run wall time is the MBT point's own
                with RunStore.open_read(tmp / "w1.sqlite") as store:
                    t = sorted(r["wall_time_s"] for r in store.rows("finished"))
                out["mbt_point_median_s"] = statistics.median(t)
                out["mbt_point_p90_s"] = t[min(len(t) - 1, int(0.9 * len(t)))]
        out["scaling_2_over_1"] = out["runs_per_s_2_workers"] / out["runs_per_s_1_workers"]
        out["store_overhead_ms_per_row"] = _store_overhead_ms(tmp)
        if stability > 0:
            from enginecal.sensors.stability import collect_stability_data

            t0 = time.perf_counter()
            collect_stability_data(spec, n_per_cmv=stability, workers=2,
                                   store=tmp / "stability.sqlite")
            wall = time.perf_counter() - t0
            out["stability_points"] = 2 * stability
            out["stability_s_per_point"] = wall / (2 * stability)  # on 2 workers
            out["projected_stability_collection_min"] = 120 * wall / (2 * stability) / 60.0
    out["projected_2000_runs_h"] = 2000.0 / out["runs_per_s_2_workers"] / 3600.0
    out["projected_2000_runs_min"] = 60.0 * out["projected_2000_runs_h"]
    return out


def report(out: dict, label: str) -> None:
    n = out["runs"]
    print(f"== {label}")
    print(f"MAF plan, {n} runs (MBT spark), engine model built once per worker")
    for w in (1, 2):
        print(f"  {w} worker(s): {out[f'runs_per_s_{w}_workers']:.2f} runs/s "
              f"({out[f'wall_s_{w}_workers']:.1f} s, {out[f'failed_{w}_workers']} failed, "
              f"{out[f'worker_cpu_s_per_run_{w}_workers']:.2f} CPU s per run)")
    print(f"  scaling 2/1: {out['scaling_2_over_1']:.2f}x (target >= 1.7x on 2 cores)")
    print(f"store overhead: {out['store_overhead_ms_per_row']:.2f} ms per row (target <= 2 ms)")
    print(f"projected 2000-run campaign with 2 workers: {out['projected_2000_runs_h']:.2f} h "
          f"= {out['projected_2000_runs_min']:.1f} min (issue 16 target <= 10 min)")
    print(f"MBT point (one worker, cold start): median {out['mbt_point_median_s']:.2f} s, "
          f"p90 {out['mbt_point_p90_s']:.2f} s (issue 16 target: median <= 1 s)")
    if "stability_s_per_point" in out:
        print(f"stability collection: {out['stability_points']} points of 84 cycles on 2 "
              f"workers, {out['stability_s_per_point']:.1f} s per point -> 120 points "
              f"{out['projected_stability_collection_min']:.1f} min (issue 16 target <= 10 min)")


if __name__ == "__main__":
    main()
