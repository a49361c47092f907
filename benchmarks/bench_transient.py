"""Benchmark: the transient plants (issue 13) — COM step, high-fidelity cycle, 200-cycle runs.

Prints (or ``--json``):

* COM: compile/cache-load time of the compiled cycle map (first call in this process), then
  the median time per engine cycle over ``--com-cycles`` cycles (target ≤ 5 µs), and the time
  to build its CasADi form;
* high-fidelity transient engine at 2000 rpm: the start (converging the initial point, which
  includes the kernels' compile or cache load), then the median wall time per engine cycle
  (target ≤ 0.1 s);
* a 200-cycle scenario (throttle, cam and spark steps at 2000 rpm on the dynamometer) on each
  plant: total wall time;
* peak memory (max RSS) of the process.

    python benchmarks/bench_transient.py [--hifi-cycles 200] [--json]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

import numpy as np

from enginecal.control.scenario import Scenario

SCENARIO_200 = Scenario.model_validate({
    "name": "bench_200",
    "description": "200 cycles of throttle, cam and spark steps at 2000 rpm (benchmark)",
    "initial": {"rpm": 2000.0, "throttle_deg": 16.0, "spark_btdc": 30.0},
    "load": {"kind": "dynamometer"},
    "segment": [{"cycles": 40}, {"cycles": 40, "throttle_deg": 20.0},
                {"cycles": 40, "icl_atdc": 125.0}, {"cycles": 40, "spark_btdc": 24.0},
                {"cycles": 40, "throttle_deg": 14.0, "icl_atdc": 115.0, "spark_btdc": 30.0}],
})


def bench_com(n_cycles: int) -> dict:
    t0 = time.perf_counter()
    from enginecal.control.com import load_com

    com = load_com()
    t_import = time.perf_counter() - t0
    x = com.steady_state(2000.0, 16.0, 115.0, 111.0, 30.0, 0.0)
    u = np.array([20.0, 115.0, 111.0, 30.0, 0.0, 0.0, 2000.0])
    t0 = time.perf_counter()
    com.step(x, u)
    t_first = time.perf_counter() - t0
    per = []
    for _ in range(5):
        t0 = time.perf_counter()
        com.simulate(x, u, n_cycles)
        per.append((time.perf_counter() - t0) / n_cycles)
    t0 = time.perf_counter()
    com.casadi_function()
    t_casadi = time.perf_counter() - t0
    return {"import_and_load_s": t_import, "first_step_s": t_first,
            "step_median_us": statistics.median(per) * 1e6, "casadi_build_s": t_casadi,
            "com": com}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hifi-cycles", type=int, default=200)
    ap.add_argument("--com-cycles", type=int, default=100000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from enginecal.control.com_plant import ComPlant
    from enginecal.control.scenario import run_scenario
    from enginecal.engines.spec import load_engine
    from enginecal.sim.engine import Engine, SimulationOptions
    from enginecal.sim.transient import TransientEngine

    res = bench_com(args.com_cycles)
    com = res.pop("com")
    init = {"rpm": 2000.0, "throttle_deg": 16.0, "spark_btdc": 30.0}
    t0 = time.perf_counter()
    rows_c = run_scenario(SCENARIO_200, ComPlant(com, init))
    t_com_200 = time.perf_counter() - t0

    spec = load_engine()
    t0 = time.perf_counter()
    eng = Engine(spec, SimulationOptions(tolerance=1e-3, max_cycles=40))
    op = SCENARIO_200.initial.operating_point(spec)
    plant = TransientEngine(eng, op)
    t_start = time.perf_counter() - t0
    t0 = time.perf_counter()
    if args.hifi_cycles >= 200:
        rows_h = run_scenario(SCENARIO_200, plant)
    else:  # a shorter check: constant commands
        rows_h = [plant.step_cycle() for _ in range(args.hifi_cycles)]
    t_hifi = time.perf_counter() - t0
    per_cycle = statistics.median(r["wall_time_s"] for r in rows_h)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out = {
        "com": {**res, "scenario_200_cycles_s": t_com_200, "cycles": len(rows_c),
                "target_step_us": 5.0},
        "hifi": {"start_s": t_start, "start_cycles": plant.start_solution.outputs["cycles"],
                 "cycle_median_s": per_cycle, "cycles": len(rows_h), "run_s": t_hifi,
                 "target_cycle_s": 0.1, "n_cells": eng.n_cells},
        "peak_memory_mb": peak_mb,
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return
    c, h = out["com"], out["hifi"]
    print(f"COM: load {c['import_and_load_s']:.2f} s, first step (compile/cache) "
          f"{c['first_step_s'] * 1e3:.1f} ms, step {c['step_median_us']:.2f} us/cycle "
          f"(target <= 5), CasADi form {c['casadi_build_s']:.2f} s, 200-cycle scenario "
          f"{c['scenario_200_cycles_s'] * 1e3:.1f} ms")
    print(f"hi-fi: start {h['start_s']:.1f} s ({h['start_cycles']} cycles to converge, incl. "
          f"compile/cache), {h['cycle_median_s']:.3f} s/cycle at 2000 rpm (target <= 0.1), "
          f"{h['cycles']} cycles in {h['run_s']:.1f} s")
    print(f"peak memory {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
