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

``--baseline REV`` (default: the code of 2026-12-20, before issue 16's speed work; ``none``
skips it) also times the same points on that commit's code, in the same run: its ``src/`` is
extracted from git into a cache folder and both codes run as worker processes (each with its
own numba cache, compiled before any timing) that take the points in turn (new, old, new, old,
...), so a machine whose speed drifts or that another job loads sees both alike. It prints
both times per point, the speed-up and the output change (the issue-16 yardstick: converged
outputs within 0.5 % of the old code's, idle apart), for wall and CPU time.

    python benchmarks/bench_sim.py [--repeat 3] [--json] [--accuracy] [--baseline REV]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import statistics
import subprocess
import sys
import tarfile
import time
from pathlib import Path

from enginecal.engines.spec import load_engine
from enginecal.sim.engine import Engine, SimulationOptions, run_operating_point
from enginecal.sim.operating_point import OperatingPoint

#: The code the speed-up of issue 16 is measured against (2026-12-20, before its speed work)
BASELINE_REV = "d878402"
#: Outputs compared between the new and the baseline code
COMPARE_KEYS = ("bmep_kpa", "vol_eff", "map_kpa", "residual_fraction", "bsfc_g_per_kwh",
                "mfb50_deg", "peak_pressure_bar", "nox_ei_g_per_kg", "exhaust_temp_k")
REPO = Path(__file__).resolve().parents[1]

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
    ap.add_argument("--baseline", default=BASELINE_REV,
                    help="git revision (or a folder holding an enginecal package) to time "
                         "against in the same run ('none' to skip)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker()
        return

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
    if args.baseline != "none":
        summary["baseline"] = compare_with_baseline(args.baseline, rows, args.repeat)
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
    if "baseline" in summary:
        print_baseline(summary["baseline"])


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


# ------------------------------------------------------------------ same-run baseline


def worker() -> None:
    """Serve timed cold-start points over stdin/stdout (one JSON object per line).

    Uses only the API both codes share (Engine, simulate, run_operating_point), so the same
    worker runs the baseline commit's package. Compiles (or loads the numba cache) first.
    """
    spec = load_engine()
    eng = Engine(spec)
    run_operating_point(eng, OperatingPoint(rpm=2000.0, throttle_dia_cm=2.0, spark_btdc=25.0))
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        op = OperatingPoint(**json.loads(line))
        t0, c0 = time.perf_counter(), time.process_time()
        o = eng.simulate(op).outputs
        print(json.dumps({"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                          "cycles": int(o["cycles"]),
                          **{k: float(o[k]) for k in COMPARE_KEYS}}), flush=True)


def _baseline_src(rev: str) -> Path:
    """The ``src/`` of git revision rev, extracted once into a cache folder (or rev itself when
    it is a folder holding the enginecal package, e.g. a copy of ``src/`` before a change)."""
    if (Path(rev) / "enginecal" / "__init__.py").is_file():
        return Path(rev).resolve()
    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short=12", rev], check=True,
                         capture_output=True, text=True).stdout.strip()
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    root = cache / "enginecal" / "bench_baseline" / sha
    if not (root / "src" / "enginecal" / "__init__.py").exists():
        tar = subprocess.run(["git", "-C", str(REPO), "archive", sha, "src"], check=True,
                             capture_output=True).stdout
        root.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
            tf.extractall(root, filter="data")
    return root / "src"


class _Worker:
    def __init__(self, src: Path):
        env = {**os.environ, "PYTHONPATH": str(src)}
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker"], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self._read()  # compiled and ready

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("benchmark worker died (see its stderr above)")
        return json.loads(line)

    def run(self, op: dict) -> dict:
        self.proc.stdin.write(json.dumps(op) + "\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


def compare_with_baseline(rev: str, rows, repeat: int) -> dict:
    """Both codes' cold-start points, alternately, in worker processes (wall and CPU time)."""
    try:
        base_src = _baseline_src(rev)
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        return {"rev": rev, "error": f"no baseline: {exc}"}
    workers = {"new": _Worker(REPO / "src"), "baseline": _Worker(base_src)}
    res: dict[str, list[list[dict]]] = {k: [[] for _ in rows] for k in workers}
    try:
        for _ in range(repeat):
            for i, (r, (_name, kw)) in enumerate(zip(rows, POINTS, strict=True)):
                op = {**kw, "bmep_kpa": None, "throttle_dia_cm": r["throttle_dia_cm"]}
                for k, w in workers.items():
                    res[k][i].append(w.run(op))
    finally:
        for w in workers.values():
            w.close()
    out = {"rev": rev, "points": []}
    for i, (name, _kw) in enumerate(POINTS):
        row = {"point": name}
        for k in workers:
            runs = res[k][i]
            row[k] = {"wall_s": statistics.median(x["wall_s"] for x in runs),
                      "cpu_s": statistics.median(x["cpu_s"] for x in runs),
                      "cycles": runs[-1]["cycles"],
                      **{key: runs[-1][key] for key in COMPARE_KEYS}}
        # relative [%], but angles (mfb50 [deg]) as a difference [deg]
        row["change_pct"] = {
            key: (row["new"][key] - row["baseline"][key]) if key.endswith("_deg") else
            100.0 * (row["new"][key] / row["baseline"][key] - 1.0)
            for key in COMPARE_KEYS if row["baseline"][key] != 0.0}
        out["points"].append(row)
    for t in ("wall_s", "cpu_s"):
        new = statistics.median(p["new"][t] for p in out["points"])
        base = statistics.median(p["baseline"][t] for p in out["points"])
        out[f"median_{t}"] = {"new": new, "baseline": base, "speedup": base / new}
    return out


def print_baseline(b: dict) -> None:
    if "error" in b:
        print(f"baseline {b['rev']}: {b['error']}")
        return
    print(f"same run, alternating worker processes: this code against {b['rev']} "
          "(cold start, median of the repeats)")
    print(f"{'point':22s} {'new s':>7s} {'cyc':>4s} {'old s':>7s} {'cyc':>4s} {'x wall':>6s} "
          f"{'x CPU':>6s}  output change [%] (new / old - 1; mfb50: new - old [deg])")
    for p in b["points"]:
        n, o = p["new"], p["baseline"]
        ch = " ".join(f"{k.split('_')[0]} {v:+.2f}" for k, v in p["change_pct"].items())
        print(f"{p['point']:22s} {n['wall_s']:7.3f} {n['cycles']:4d} {o['wall_s']:7.3f} "
              f"{o['cycles']:4d} {o['wall_s'] / n['wall_s']:6.2f} {o['cpu_s'] / n['cpu_s']:6.2f}  "
              f"{ch}")
    w, c = b["median_wall_s"], b["median_cpu_s"]
    print(f"median per converged point: {w['new']:.3f} s against {w['baseline']:.3f} s wall "
          f"({w['speedup']:.2f}x), {c['new']:.3f} s against {c['baseline']:.3f} s CPU "
          f"({c['speedup']:.2f}x); issue 16 targets <= 0.2 s and >= 2.5x")


if __name__ == "__main__":
    main()
