"""Benchmark: our compiled NMPC solver against CasADi + IPOPT on the same problems (issue 14).

Prints (or ``--json``):

* the first call of our solver in this process (numba compile, or cache load) separately;
* sampled problems (``--problems``, default 200; :func:`enginecal.control.nmpc_reference.
  sample_problem`, 1500–3300 rpm, cold start from the feed-forward): our solve time median /
  p99 / max, iterations, status counts; IPOPT's median / p99 from the same start; the cost
  gap (ours − IPOPT) / IPOPT: median, p95, max, the count within 1 % and the misses (IPOPT
  lower by more than 1e-6 relative, and by more than 1 %);
* closed loop on the COM (dynamometer, torque steps at 1500 and 3000 rpm, warm start from
  the shifted last solution, feed-forward from the COM's steady inverse): our solve time
  median / p99 / max, fallbacks, closed-loop runs (cycles of plant + solve) per second, and
  IPOPT on the same problems from the same starts (cost gap relative to max(J_IPOPT, 1e-6)).

    python benchmarks/bench_nmpc.py [--problems 200] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import Counter

import numpy as np

GAP_FLOOR = 1e-6
"""Cost floor of the closed-loop gap ratio (J of a 0.1 % torque error)."""


def _pct(a, q):
    return float(np.percentile(np.asarray(a), q))


def bench_sampled(com, n: int, seed: int) -> dict:
    from enginecal.control.nmpc import NmpcConfig, NmpcSolver
    from enginecal.control.nmpc_reference import IpoptReference, sample_problem

    cfg = NmpcConfig()
    solver = NmpcSolver(com, cfg)
    rng = np.random.default_rng(seed)
    first = sample_problem(rng, com, cfg)
    t0 = time.perf_counter()
    solver.solve(first, warm_start=False)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = IpoptReference(com, cfg)
    t_build = time.perf_counter() - t0
    ours, ipo, gaps, iters, status = [], [], [], [], Counter()
    ipo_status = Counter()
    for _ in range(n):
        pr = sample_problem(rng, com, cfg)
        res = solver.solve(pr, warm_start=False)
        q = ref.solve(pr, res.start)
        ours.append(res.solve_time_s)
        ipo.append(q.solve_time_s)
        iters.append(res.iterations)
        status[res.status] += 1
        ipo_status[q.status] += 1
        gaps.append((res.cost - q.cost) / q.cost)
    gaps = np.array(gaps)
    return {
        "problems": n, "first_call_s": t_first, "ipopt_build_s": t_build,
        "ours_ms_median": 1e3 * statistics.median(ours), "ours_ms_p99": 1e3 * _pct(ours, 99),
        "ours_ms_max": 1e3 * max(ours),
        "ipopt_ms_median": 1e3 * statistics.median(ipo), "ipopt_ms_p99": 1e3 * _pct(ipo, 99),
        "speedup_median": statistics.median(ipo) / statistics.median(ours),
        "iterations_mean": float(np.mean(iters)), "iterations_max": int(max(iters)),
        "status": dict(status), "ipopt_status": dict(ipo_status),
        "gap_pct_median": 100 * float(np.median(gaps)), "gap_pct_p95": 100 * _pct(gaps, 95),
        "gap_pct_max": 100 * float(gaps.max()), "gap_pct_min": 100 * float(gaps.min()),
        "within_1pct": int(np.sum(gaps <= 0.01)), "misses": int(np.sum(gaps > 1e-6)),
        "misses_over_1pct": int(np.sum(gaps > 0.01)),
    }


def _ff_table(com, rpm, demands, icl=115.0, ecl=111.0, spark=30.0):
    """Feed-forward for the benchmark: throttle from the COM's steady inverse at fixed cams
    and spark; residual reference its steady value."""
    from scipy.optimize import brentq

    def steady(a):
        x = com.steady_state(rpm, a, icl, ecl, spark, 0.0)
        return com.step(x, [a, icl, ecl, spark, 0.0, 0.0, rpm])[1]

    out = {}
    for dem in set(demands):
        a = float(brentq(lambda a, d=dem: steady(a)[0] - d, 2.0, 80.0, xtol=1e-4))
        out[dem] = (np.array([a, icl, ecl, spark]), float(steady(a)[2]))
    return out


def bench_closed_loop(com, with_ipopt: bool = True) -> dict:
    from enginecal.control.nmpc import NmpcConfig, NmpcProblem, NmpcSolver
    from enginecal.control.nmpc_reference import IpoptReference

    cfg = NmpcConfig()
    ref = IpoptReference(com, cfg) if with_ipopt else None
    results = {}
    for rpm, levels in ((1500.0, (50.0, 100.0, 40.0, 120.0)), (3000.0, (60.0, 120.0, 60.0,
                                                                          150.0, 40.0))):
        demands = [levels[0]] * 10 + [d for d in levels[1:] for _ in range(30)]
        ff = _ff_table(com, rpm, demands)
        solver = NmpcSolver(com, cfg)
        uref, _xr = ff[demands[0]]
        x = com.steady_state(rpm, uref[0], uref[1], uref[2], uref[3], 0.0)
        uprev = uref.copy()
        prev = demands[0]
        times, ipo, gaps, fallbacks, iters = [], [], [], 0, []
        t0 = time.perf_counter()
        for dem in demands:
            uref, xr = ff[dem]
            pr = NmpcProblem.build(cfg, x, uprev, dem, xr, uref, dyno_rpm=rpm,
                                   demand_change_nm=dem - prev)
            prev = dem
            res = solver.solve(pr)
            times.append(res.solve_time_s)
            iters.append(res.iterations)
            u = res.u if res.usable else uref
            fallbacks += not res.usable
            x, _y = com.step(x, [*u, 0.0, 0.0, rpm])
            uprev = u
            if ref is not None:
                t_pause = time.perf_counter()
                q = ref.solve(pr, res.start)
                ipo.append(q.solve_time_s)
                # relative to IPOPT's cost, floored at 1e-6 (a 0.1 % torque error): at
                # steady state both costs are ~1e-12 and their ratio means nothing
                gaps.append((res.cost - q.cost) / max(q.cost, GAP_FLOOR))
                t0 += time.perf_counter() - t_pause  # IPOPT outside the loop's wall time
        wall = time.perf_counter() - t0
        row = {"cycles": len(demands), "ours_ms_median": 1e3 * statistics.median(times),
               "ours_ms_p99": 1e3 * _pct(times, 99), "ours_ms_max": 1e3 * max(times),
               "iterations_mean": float(np.mean(iters)), "fallbacks": fallbacks,
               "cycles_per_s": len(demands) / wall}
        if ipo:
            g = np.array(gaps)
            row.update({"ipopt_ms_median": 1e3 * statistics.median(ipo),
                        "ipopt_ms_p99": 1e3 * _pct(ipo, 99),
                        "speedup_median": statistics.median(ipo) / statistics.median(times),
                        "gap_pct_max": 100 * float(g.max()),
                        "misses_over_1pct": int(np.sum(g > 0.01))})
        results[f"{int(rpm)}rpm"] = row
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    from enginecal.control.com import load_com

    com = load_com()
    out = {"sampled": bench_sampled(com, a.problems, a.seed),
           "closed_loop": bench_closed_loop(com)}
    if a.json:
        print(json.dumps(out, indent=2))
        return
    s = out["sampled"]
    print(f"NMPC (Tc 2, Tp 3, 8 variables), our solver: first call {s['first_call_s']:.2f} s "
          f"(compile or cache load); IPOPT NLP build {s['ipopt_build_s']:.2f} s")
    print(f"sampled problems: {s['problems']}, cold start from the feed-forward")
    print(f"  ours : median {s['ours_ms_median']:.3f} ms  p99 {s['ours_ms_p99']:.3f} ms  "
          f"max {s['ours_ms_max']:.3f} ms  iterations mean {s['iterations_mean']:.2f} "
          f"max {s['iterations_max']}  {s['status']}")
    print(f"  IPOPT: median {s['ipopt_ms_median']:.3f} ms  p99 {s['ipopt_ms_p99']:.3f} ms  "
          f"(×{s['speedup_median']:.1f} ours)  {s['ipopt_status']}")
    print(f"  cost gap (ours − IPOPT)/IPOPT: median {s['gap_pct_median']:.2e} %  p95 "
          f"{s['gap_pct_p95']:.2e} %  max {s['gap_pct_max']:.3g} %  min "
          f"{s['gap_pct_min']:.3g} %")
    print(f"  within 1 %: {s['within_1pct']}/{s['problems']}; IPOPT lower (> 1e-6): "
          f"{s['misses']}, by more than 1 %: {s['misses_over_1pct']}")
    for name, r in out["closed_loop"].items():
        line = (f"closed loop {name} ({r['cycles']} cycles, warm start): ours median "
                f"{r['ours_ms_median']:.3f} ms  p99 {r['ours_ms_p99']:.3f}  max "
                f"{r['ours_ms_max']:.3f}  iterations {r['iterations_mean']:.2f}  fallbacks "
                f"{r['fallbacks']}  {r['cycles_per_s']:.0f} cycles/s")
        if "ipopt_ms_median" in r:
            line += (f" | IPOPT median {r['ipopt_ms_median']:.2f} ms p99 "
                     f"{r['ipopt_ms_p99']:.2f} (×{r['speedup_median']:.1f}); cost gap max "
                     f"{r['gap_pct_max']:.2g} %, misses > 1 %: {r['misses_over_1pct']}")
        print(line)


if __name__ == "__main__":
    main()
