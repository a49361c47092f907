"""Profile: where a converged operating point of the full engine (1-D + two-zone) spends its time.

Over the fixed-spark points of ``benchmarks/bench_sim.py`` (its ``POINTS``, in its order; the
BMEP points are first solved for their throttle as there, not timed; ``--points N`` takes the
first N) it prints, per point:

1. **cycles to converge** (cold start, the criterion of ``Engine.simulate``: IMEP net, residual
   fraction and η_v each moving by < ``tolerance`` relative over the last two cycle pairs, at
   least ``min_cycles``; the first cycle after a cold start is never recorded), the largest
   relative change per cycle, and the time per cycle;
2. **the split of one converged point**: ``Engine.simulate`` with the numba dispatchers it calls
   from Python wrapped by timers (monkeypatched in this process only: ``run_to_event`` = the
   whole 1-D network + gas-exchange cylinders between two cylinder events,
   ``ClosedCylinder.run`` = one two-zone closed cycle, of which ``_cylinder_kernel.run_kernel``
   is the compiled RK4); the rest is Python (set-up before the first kernel call, the event
   loop, outputs). The compile / cache-load of the first call in the process is reported
   separately; a cProfile of one whole cold call (``sort_stats("cumulative")``) shows the
   Python side, with the kernels appearing as the ``numba_*`` wrappers;
3. **inside the kernel** (numba cannot be profiled from Python): the building blocks of one
   step of ``run_to_event`` (``_cylinder_updates``, ``max_time_step_s``, and ``advance``'s
   ``_reconstruct``, ``_internal_fluxes``, ``_connections``, ``_update_cells``,
   ``_update_volumes``) are called directly, each in a compiled loop of n calls, on the
   engine's real arrays at states sampled every ``--block-deg`` over the last cycle of a run
   warm-started from the converged point (so valve openings, flow directions and face-solver
   warm starts are those of the converged cycle; the face solvers' warm starts are restored
   before every call, and the in-place updates get Δt = 0, which does the same arithmetic).
   The mean per-step cost times the steps per converged cycle gives ms per cycle; the
   connections are also timed by group (valves, junction, others) by masking the rest.
   The remainder of the measured kernel time (loop, accumulators, event landing, calls) is an
   **estimate by difference**, labelled so;
4. time steps per cycle (counted exactly from the per-step trace records of an untimed cold
   re-run), the step size against the CFL step sampled every ``--sample-deg`` over the
   converged cycle, cells per pipe and in total, and the time per cell-step (to compare with
   OpenWAM: ~0.37 s per converged point of a comparable 4-cylinder network with a single-zone
   Wiebe cylinder).

A final table gives ``part | ms per cycle | share of cycle`` per point. All times are process
CPU time (``time.process_time``: robust to the other jobs on a shared machine) unless marked
wall; the CPU/wall ratio of the runs is printed as the load indicator. ~1–2 min on a loaded
2-core machine with the defaults.

    python benchmarks/bench_profile.py [--points 4] [--repeat 2] [--block-deg 30]

What the profile says
---------------------
(CPU time, one run on the 2-core machine at load ~1.5, idle / 2000 rpm 200 kPa; shares move by
a few points from run to run.) A converged cycle costs 100 / 38 ms (before issue 16's speed
work: 249 / 106) for its 5447 / 1995 scheduled steps (6224 / 2344 fixed steps before): the
kernel is 90–95 % of it at 74–81 ns per cell-step (209 cells, 15.5–17 µs per step; 156–172 ns
before). Inside a step the pipes take ~40–47 % (MUSCL–Hancock 2.4 µs, HLLC 3.2 µs, cell update
with the cached wall terms 3.0 µs), the boundaries ~17–19 % (3.8 µs: 7 pipe–volume ends
1.5 µs, 8 valves 1.3 µs), the CFL scan 1.1 µs, the loop, accumulators and events ~2.8 µs
(estimated by difference). The closed cycles are ~1.9–2.2 ms each (of which the RK4 at 0.4°
1.2 ms; Python set-up and summary the rest), ~8 ms per cycle. Python outside the closed
cycles is ~1 ms per cycle plus ~10 ms per point, with no work per step and no recompiles. The
cycle count multiplies all of this: 18 / 5 / 9 / 6 cycles from cold for the four bench points
(4 at least), 3–4 warm. What is left (docs/physics.md §16.5): the cycle count at the
throttled points (idle 18, 3000 rpm 9: the manifold filling and the exhaust side's warm-up;
an Aitken jump of the MAP made the settling test stop early), the HLLC's divisions, the CFL
scan (its primitives could come from the reconstruction's), and the closed cycle's Python.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib
import inspect
import io
import itertools
import math
import os
import pstats
import statistics
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from numba import njit
from numba.core.registry import CPUDispatcher as Dispatcher

from enginecal.engines.spec import load_engine
from enginecal.physics import kinematics
from enginecal.sim import _cylinder_kernel as CK
from enginecal.sim import _engine_kernel as EK
from enginecal.sim import gasdyn as G
from enginecal.sim.engine import _SETTLE_FLOOR, Engine, run_operating_point
from enginecal.sim.operating_point import OperatingPoint

sys.path.insert(0, str(Path(__file__).resolve().parent))
POINTS = importlib.import_module("bench_sim").POINTS  # the same points as bench_sim

WARMUP_OP = dict(rpm=2000.0, throttle_dia_cm=2.0, spark_btdc=25.0)  # bench_sim's compile point
OPENWAM_S = 0.37  # converged point, comparable 4-cylinder network, single-zone Wiebe cylinder


def cpu() -> float:
    return time.process_time()


# ------------------------------------------------------------------ compiled timing loops
# Not cache=True: numba would not notice edits to the kernels they call (its cache checks only
# this file), and loops taking a kernel as argument cannot be cached anyway.
@njit
def _repeat(fn, n, args):
    for _ in range(n):
        fn(*args)
    return n


@njit
def _repeat_sum(fn, n, args):
    """For a function whose result is its only output (else the compiler may drop the work)."""
    s = 0.0
    for _ in range(n):
        s += fn(*args)
    return s


@njit
def _repeat_restoring(fn, n, args, dst1, src1, dst2, src2, dst3, src3):
    """n calls of fn, each after restoring dst1..dst3 (the face solvers' warm starts)."""
    for _ in range(n):
        dst1[:] = src1
        dst2[:] = src2
        dst3[:] = src3
        fn(*args)
    return n


@njit
def _noop(*args):
    return 0


# ------------------------------------------------------------------ instrumentation
class Recorder:
    """Per-cycle CPU time of the kernels called from Python during one ``simulate``."""

    def __init__(self, max_cycles: int):
        self.n = max_cycles + 2
        self.kernel = np.zeros(self.n)  # run_to_event
        self.kernel_calls = np.zeros(self.n, dtype=int)
        self.closed = np.zeros(self.n)  # ClosedCylinder.run (Python + numba)
        self.closed_numba = np.zeros(self.n)  # _cylinder_kernel.run_kernel
        self.closed_calls = np.zeros(self.n, dtype=int)
        self.setup_closed = 0.0  # guessed closed cycles of a cold start (before the loop)
        self.setup_closed_numba = 0.0
        self.cycle = 0
        self.t_first = None
        self.t_last = None
        self.steps: list[int] = []  # per-cycle steps (only with record_traces)
        self.split = None  # optional replacement of the kernel call (sampling run)
        self.last_args = None


_RTE_PARAMS = list(inspect.signature(EK.run_to_event.py_func).parameters)


@contextmanager
def instrumented(eng: Engine, rec: Recorder):
    orig_rte = EK.run_to_event
    orig_run = type(eng.cylinder).run
    orig_rk = CK.run_kernel
    cyl = eng.cylinder

    def numba_run_to_event(*a):
        t0 = cpu()
        if rec.t_first is None:
            rec.t_first = t0
        r = orig_rte(*a) if rec.split is None else rec.split(orig_rte, a)
        t1 = cpu()
        rec.kernel[rec.cycle] += t1 - t0
        rec.kernel_calls[rec.cycle] += 1
        rec.t_last = t1
        rec.last_args = a
        if r[1] < 0:
            rec.steps.append(int(a[_RTE_PARAMS.index("rec_n")][0]))
            rec.cycle = min(rec.cycle + 1, rec.n - 1)
        return r

    def numba_run_kernel(*a):
        t0 = cpu()
        r = orig_rk(*a)
        dt = cpu() - t0
        if rec.t_first is None:
            rec.setup_closed_numba += dt
        else:
            rec.closed_numba[rec.cycle] += dt
        return r

    def closed_cylinder_run(*a, **k):
        t0 = cpu()
        r = orig_run(cyl, *a, **k)
        dt = cpu() - t0
        if rec.t_first is None:
            rec.setup_closed += dt
        else:
            rec.closed[rec.cycle] += dt
            rec.closed_calls[rec.cycle] += 1
        return r

    EK.run_to_event = numba_run_to_event
    CK.run_kernel = numba_run_kernel
    cyl.run = closed_cylinder_run
    try:
        yield rec
    finally:
        EK.run_to_event = orig_rte
        CK.run_kernel = orig_rk
        del cyl.run


def timed_simulate(eng, op, warm=None, record_traces=False, split=None):
    """One ``simulate`` with the kernels timed; (solution, recorder, CPU s, wall s)."""
    rec = Recorder(eng.options.max_cycles)
    rec.split = split
    with instrumented(eng, rec):
        w0, c0 = time.perf_counter(), cpu()
        sol = eng.simulate(op, warm, record_traces=record_traces)
        c1, w1 = cpu(), time.perf_counter()
    rec.t_start, rec.t_end = c0, c1
    return sol, rec, c1 - c0, w1 - w0


def split_at_samples(step_deg: float, on_sample):
    """Kernel-call replacement that also stops at every multiple of step_deg (untimed runs)."""
    i_th, i_stop = _RTE_PARAMS.index("theta_deg"), _RTE_PARAMS.index("theta_stop_deg")

    def split(orig, a):
        a = list(a)
        theta, stop = a[i_th], a[i_stop]
        while True:
            nxt = (math.floor(theta / step_deg + 1e-6) + 1) * step_deg
            if nxt >= stop - 1e-9:
                a[i_th], a[i_stop] = theta, stop
                return orig(*a)
            a[i_th], a[i_stop] = theta, nxt
            theta, ev = orig(*a)
            if ev >= 0:
                return theta, ev
            on_sample(theta, a)

    return split


# ------------------------------------------------------------------ convergence
def rel_changes(history) -> list[float]:
    """Largest relative change (the settling test's quantity) from each cycle to the next."""
    out = []
    for a, b in itertools.pairwise(history):
        out.append(max(abs(getattr(b, k) - getattr(a, k)) / max(abs(getattr(b, k)), fl)
                       for k, fl in _SETTLE_FLOOR.items()))
    return out


# ------------------------------------------------------------------ building blocks
def fill(fn, env: dict) -> tuple:
    """fn's arguments by parameter name from env (the kernels' own names)."""
    names = list(inspect.signature(fn.py_func).parameters)
    missing = [p for p in names if p not in env]
    if missing:
        raise KeyError(f"{fn.py_func.__name__}: no value for {missing}: not separately callable")
    return tuple(env[p] for p in names)


def time_loop(run, target_s=1.5e-3, reps=3) -> float:
    """Least CPU seconds per call of run(n) (which makes n calls), n sized to ~target_s."""
    t0 = cpu()
    run(5)
    est = max((cpu() - t0) / 5, 1e-8)
    n = int(min(max(target_s / est, 5), 5000))
    ts = []
    for _ in range(reps):
        t0 = cpu()
        run(n)
        ts.append((cpu() - t0) / n)
    return min(ts)


CONNECTION_KINDS = {G.BC_PIPE_VOLUME_ORIFICE: "valves", G.BC_JUNCTION: "junction",
                    G.BC_PIPE_VOLUME: "pipe-volume", G.BC_PIPE_PIPE: "CMV pipe-pipe",
                    G.BC_VOLUME_VOLUME: "throttle volume-volume", G.BC_OPEN: "open ends",
                    G.BC_CLOSED: "closed ends"}


def connection_groups(eng: Engine) -> dict[str, np.ndarray]:
    """Connection indices per kind (the junction is selected through the jn_* arrays)."""
    t = eng.network.bc_type
    groups: dict[str, list[int]] = {}
    for c in range(t.shape[0]):
        groups.setdefault(CONNECTION_KINDS.get(int(t[c]), f"type {int(t[c])}"), []).append(c)
    return {k: np.array(v, dtype=np.int64) for k, v in groups.items()}


BLOCKS = (
    # (label, group, kernel function, restores warm starts)
    ("cylinder gas exchange (_cylinder_updates)", "cylinder", EK._cylinder_updates, False),
    ("time step: CFL scan (max_time_step_s)", "time step", G.max_time_step_s, False),
    ("pipes: primitives + MUSCL-Hancock (_reconstruct)", "pipes", G._reconstruct, False),
    ("pipes: HLLC, internal faces (_internal_fluxes)", "pipes", G._internal_fluxes, False),
    ("pipes: cell update + friction + heat (_update_cells)", "pipes", G._update_cells, False),
    ("boundaries: all connections (_connections)", "boundaries", G._connections, True),
    ("boundaries: volumes (_update_volumes)", "boundaries", G._update_volumes, False),
)


_MUTABLE = ("state_args", "par", "cyl_f", "kk", "acc", "eacc")


def copy_arg(key, v):
    """Copy of a run_to_event argument that the kernel changes (others are shared)."""
    if key == "state_args":
        return tuple(x.copy() for x in v)
    return v.copy() if key in _MUTABLE else v


def time_full_step(snap: dict, dispatch_s: float, n_steps: int = 40, reps: int = 3) -> float:
    """CPU s per step of the real run_to_event from a sampled state (fresh copies each time)."""
    a0 = snap["args"]
    par = a0["par"]
    dt = par[EK.E_DT_FIXED] if par[EK.E_DT_FIXED] > 0.0 else snap["dt_cfl"]
    span = n_steps * dt * 6.0 * par[EK.E_RPM]
    ts = []
    for _ in range(reps):
        a = {k: copy_arg(k, v) for k, v in a0.items()}
        th0 = a["theta_deg"]
        a["theta_stop_deg"] = th0 + span  # no recording (rec_stride as in the runs)
        args = tuple(a[k] for k in _RTE_PARAMS)
        t0 = cpu()
        th1, _ev = EK.run_to_event(*args)
        t = cpu() - t0
        # steps of the fixed Δt (the CFL step stays above it: see the samples), the last one
        # possibly shortened onto an event
        n = math.ceil((th1 - th0) / (6.0 * par[EK.E_RPM] * dt) - 1e-6)
        ts.append((t - dispatch_s) / max(n, 1))
    return min(ts)


def block_env(eng: Engine, snap: dict) -> dict:
    """Every kernel argument by name at a sampled state, prepared as step k + 1 sees it."""
    a = snap["args"]
    env = dict(zip(G.NET_KERNEL_ARGS, a["net_args"], strict=True))
    env.update(zip(G.STATE_KERNEL_ARGS, a["state_args"], strict=True))
    env.update({k: v for k, v in a.items() if k not in ("net_args", "state_args")})
    par = env["par"]
    env.update(theta_deg=snap["theta"], dt_s=0.0)
    EK._cylinder_updates(*fill(EK._cylinder_updates, env))
    cfl_dt = G.max_time_step_s(*fill(G.max_time_step_s, {**env, "cfl": par[EK.E_CFL]}))
    dt = cfl_dt
    if 0.0 < par[EK.E_DT_FIXED] < dt:
        dt = par[EK.E_DT_FIXED]
    env.update(cfl=par[EK.E_CFL], dt=dt)
    G._reconstruct(*fill(G._reconstruct, env))
    G._internal_fluxes(*fill(G._internal_fluxes, env))
    # face-solver warm starts as the step after the sample sees them (restored before each call)
    env["_p_face0"] = env["bc_p_face"].copy()
    env["_slope0"] = env["bc_slope"].copy()
    env["_p_prev0"] = env["bc_p_prev"].copy()
    G._connections(*fill(G._connections, env))
    env["bc_p_face"][:] = env["_p_face0"]
    env["bc_slope"][:] = env["_slope0"]
    env["bc_p_prev"][:] = env["_p_prev0"]
    return env


def time_blocks(eng: Engine, snaps: list[dict], groups: dict,
                dispatch_s: float) -> dict[str, float]:
    """Mean CPU seconds per call of each building block over the sampled states."""
    res: dict[str, list[float]] = {}
    net = eng.network
    no_wall = {"pipe_friction_mult": np.zeros_like(net.pipe_friction_mult),
               "pipe_heat_mult": np.zeros_like(net.pipe_heat_mult)}
    empty = np.zeros(0, dtype=np.int64)

    def add(key, t):
        res.setdefault(key, []).append(t)

    for snap in snaps:
        add("full step (run_to_event)", time_full_step(snap, dispatch_s))
        env = block_env(eng, snap)
        pf, pf0, sl, sl0 = env["bc_p_face"], env["_p_face0"], env["bc_slope"], env["_slope0"]
        pp, pp0 = env["bc_p_prev"], env["_p_prev0"]
        restore = time_loop(lambda n, pf=pf, pf0=pf0, sl=sl, sl0=sl0, pp=pp, pp0=pp0:
                            _repeat_restoring(_noop, n, (0,), pf, pf0, sl, sl0, pp, pp0))
        for label, _g, fn, restoring in BLOCKS:
            e = {**env, "dt_s": 0.0} if fn is EK._cylinder_updates else env
            if fn in (G._update_cells, G._update_volumes):
                e = {**env, "dt": 0.0}  # same arithmetic, state left as sampled
            args = fill(fn, e)
            if restoring:
                t = time_loop(lambda n, fn=fn, args=args, r=(pf, pf0, sl, sl0, pp, pp0):
                              _repeat_restoring(fn, n, args, *r)) - restore
            else:
                loop = _repeat_sum if fn is G.max_time_step_s else _repeat
                t = time_loop(lambda n, fn=fn, args=args, loop=loop: loop(fn, n, args))
            add(label, t)
        args = fill(G._update_cells, {**env, **no_wall, "dt": 0.0})
        add("_update_cells without wall terms", time_loop(
            lambda n, args=args: _repeat(G._update_cells, n, args)))
        # each kind alone (the others masked as skipped junction branches, the junction loop
        # emptied unless it is the kind), less the cost of a call with every kind masked
        base = None
        for gname, idx in {"none": np.zeros(0, dtype=np.int64), **groups}.items():
            bt = np.full_like(net.bc_type, G.BC_JUNCTION)
            bt[idx] = net.bc_type[idx]
            e = {**env, "bc_type": bt}
            if gname != "junction":
                e["jn_first"] = empty
            args = fill(G._connections, e)
            t = time_loop(lambda n, args=args, r=(pf, pf0, sl, sl0, pp, pp0):
                          _repeat_restoring(G._connections, n, args, *r)) - restore
            if base is None:
                base = t
                add("connections: fixed cost of a call", t)
            else:
                add(f"connections: {gname}", t - base)
    return {k: float(np.mean(v)) for k, v in res.items()}


# ------------------------------------------------------------------ one point
def profile_point(eng: Engine, name: str, op: OperatingPoint, repeat: int, sample_deg: float,
                  block_deg: float) -> dict:
    runs = []
    for _ in range(repeat):
        sol, rec, t_cpu, t_wall = timed_simulate(eng, op)
        runs.append((t_cpu, t_wall, sol, rec))
    runs.sort(key=lambda r: r[0])
    t_cpu, t_wall, sol, rec = runs[len(runs) // 2]  # the median run (CPU time)
    cycles = int(sol.outputs["cycles"])
    # exact steps per cycle: the same cold run with per-step records (read-only, untimed)
    sol_t, rec_t, *_ = timed_simulate(eng, op, record_traces=True)
    steps = rec_t.steps
    same = int(sol_t.outputs["cycles"]) == cycles
    # states of the converged cycle: warm-started run, sampled every sample_deg (untimed)
    samples: list[dict] = []
    every = max(1, round(block_deg / sample_deg))

    def on_sample(theta, a):
        d = dict(zip(_RTE_PARAMS, a, strict=True))
        dt_cfl = G.max_time_step_packed(d["net_args"], d["state_args"], d["par"][EK.E_CFL])
        k = round(theta / sample_deg)
        snap = {"theta": theta, "dt_cfl": dt_cfl, "k": k}
        if k % every == 0:
            snap["args"] = {key: copy_arg(key, v) for key, v in d.items()}
        samples.append(snap)

    sol_w, rec_w, *_ = timed_simulate(eng, op, sol.warm_start,
                                      split=split_at_samples(sample_deg, on_sample))
    th_end = float(sol_w.warm_start["theta_deg"])
    last = [s for s in samples if th_end - 720.0 - 1e-6 < s["theta"] < th_end]  # last cycle
    snaps = [s for s in last if "args" in s]
    # dispatch cost of one run_to_event call from Python (returns at once: θ ≥ θ_stop)
    a = list(rec_w.last_args)
    a[_RTE_PARAMS.index("theta_stop_deg")] = a[_RTE_PARAMS.index("theta_deg")] = 0.0
    t0 = cpu()
    for _ in range(300):
        EK.run_to_event(*a)
    dispatch = (cpu() - t0) / 300
    # the cold start presets the intake to estimate_map_pa (η_v = 0.7 assumed); the same cold
    # start with the converged MAP instead (untimed): how many cycles a better guess saves
    map_guess = eng.estimate_map_pa(op) / 1e3
    map_conv = float(sol.outputs["map_kpa"])
    eng.estimate_map_pa = lambda _op, vol_eff=0.7: map_conv * 1e3
    try:
        cyc_map = int(eng.simulate(op).outputs["cycles"])
    finally:
        del eng.estimate_map_pa
    return {"map_guess": map_guess, "map_conv": map_conv, "cycles_map_preset": cyc_map,
            "name": name, "op": op, "sol": sol, "rec": rec, "cpu": t_cpu, "wall": t_wall,
            "cpus": [r[0] for r in runs], "cycles": cycles, "steps": steps,
            "steps_same_run": same, "samples": last, "snaps": snaps, "dispatch": dispatch,
            "warm_cycles": int(sol_w.outputs["cycles"]),
            "warm_dt_fixed": float(sol_w.warm_start["dt_fixed_s"]),
            "t_warm_cpu": rec_w.t_end - rec_w.t_start}


def analyse(eng: Engine, p: dict, blocks: dict) -> dict:
    """ms per converged cycle of every part, and the per-point diagnostics."""
    rec, cycles = p["rec"], p["cycles"]
    n = cycles
    conv = list(range(1, n))  # cycles after the first (fixed step), the converged regime
    k_cyc = rec.kernel[:n]
    kernel_ms = 1e3 * float(np.mean(k_cyc[conv])) if conv else 1e3 * float(k_cyc[0])
    steps = p["steps"][:n]
    steps_conv = float(np.mean([steps[i] for i in conv])) if conv else float(steps[0])
    closed_ms = 1e3 * float(np.mean(rec.closed[1:n])) if n > 1 else 0.0
    closed_numba_ms = 1e3 * float(np.mean(rec.closed_numba[1:n])) if n > 1 else 0.0
    setup = rec.t_first - rec.t_start
    finish = rec.t_end - rec.t_last
    loop = rec.t_last - rec.t_first
    py_loop = loop - rec.kernel.sum() - rec.closed.sum()
    py_ms = 1e3 * py_loop / n
    # kernel parts: their share of a stand-alone step times the kernel time measured in the
    # run (the stand-alone and in-run timings are taken minutes apart on a shared machine)
    full = blocks["full step (run_to_event)"]
    full_ms = 1e3 * full * steps_conv
    parts = {lab: kernel_ms * blocks[lab] / full for lab, *_ in BLOCKS}
    conn_total = parts["boundaries: all connections (_connections)"]
    valves = kernel_ms * blocks.get("connections: valves", 0.0) / full
    junction = kernel_ms * blocks.get("connections: junction", 0.0) / full
    pipe_vol = kernel_ms * blocks.get("connections: pipe-volume", 0.0) / full
    rest_kernel = kernel_ms - sum(parts.values())
    table = {
        "pipes: primitives + MUSCL-Hancock": parts[BLOCKS[2][0]],
        "pipes: HLLC internal fluxes": parts[BLOCKS[3][0]],
        "pipes: cell update + friction/heat": parts[BLOCKS[4][0]],
        "time step: CFL scan": parts[BLOCKS[1][0]],
        "boundaries: valves (orifices)": valves,
        "boundaries: junction (4-into-1)": junction,
        "boundaries: pipe-volume (direct)": pipe_vol,
        "boundaries: other connections [diff]": conn_total - valves - junction - pipe_vol,
        "boundaries: volume update": parts[BLOCKS[6][0]],
        "cylinder: gas exchange, per step": parts[BLOCKS[0][0]],
        "kernel rest: loop/accum/events [diff]": rest_kernel,
        "cylinder: closed cycles, numba RK4": closed_numba_ms,
        "cylinder: closed cycles, Python": closed_ms - closed_numba_ms,
        "Python: simulate loop, per cycle": py_ms,
    }
    total = sum(table.values())
    return {"table": table, "total_ms": total, "kernel_ms": kernel_ms, "steps_conv": steps_conv,
            "full_ms": full_ms,
            "setup_s": setup - rec.setup_closed, "setup_closed_s": rec.setup_closed,
            "finish_s": finish, "py_ms": py_ms, "closed_ms": closed_ms,
            "closed_numba_ms": closed_numba_ms, "conn_total_ms": conn_total}


# ------------------------------------------------------------------ printing
def print_network(eng: Engine) -> None:
    net = eng.network
    names = net.pipe_names
    groups: dict[str, list[int]] = {}
    for k, nm in enumerate(names):
        groups.setdefault(nm.rstrip("0123456789"), []).append(int(net.pipe_ncell[k]))
    desc = ", ".join(f"{g} {v[0]}" + (f" x{len(v)}" if len(v) > 1 else "")
                     for g, v in groups.items())
    kinds = {G.BC_OPEN: "open end", G.BC_PIPE_VOLUME: "pipe-volume",
             G.BC_PIPE_VOLUME_ORIFICE: "orifice (valve)", G.BC_VOLUME_VOLUME: "volume-volume",
             G.BC_PIPE_PIPE: "pipe-pipe (CMV)", G.BC_JUNCTION: "junction branch",
             G.BC_CLOSED: "closed end"}
    cnt: dict[str, int] = {}
    for t in net.bc_type:
        cnt[kinds[int(t)]] = cnt.get(kinds[int(t)], 0) + 1
    opt = eng.options
    print(f"network: {net.n_cells} cells in {net.n_pipes} pipes (cells per pipe: {desc}), "
          f"{net.n_faces} faces, {net.n_conn} connections "
          f"({', '.join(f'{v} {k}' for k, v in cnt.items())}), {len(net.vol_names)} volumes "
          f"({', '.join(net.vol_names)})")
    step = (f"cold start: cycles 1-2 on the CFL step, then each {opt.step_bin_deg:g}-deg bin in "
            f"equal steps <= {opt.fixed_step_factor} x its smallest CFL step (the schedule)"
            if opt.step_bin_deg > 0 else
            f"cycle 1 on the CFL step, then a fixed step = {opt.fixed_step_factor} x the "
            f"smallest CFL step of cycle 1")
    print(f"numerics: target dx {opt.cell_length_m} m, CFL {opt.cfl}; {step}; "
          f"closed cycle RK4 at {opt.step_deg} deg")
    print(f"convergence: net IMEP (floor {_SETTLE_FLOOR['imep_net_kpa']:g} kPa), residual "
          f"fraction and vol. eff. each change by < {opt.tolerance:g} (relative) over the last "
          f"two cycle pairs; >= {max(opt.min_cycles, 3)} recorded cycles, <= {opt.max_cycles} "
          f"cycles; a cold start's first cycle is not recorded")


def print_point(eng: Engine, p: dict, a: dict, blocks: dict, groups: dict) -> None:
    net = eng.network
    op, rec, sol = p["op"], p["rec"], p["sol"]
    n = p["cycles"]
    rpm = op.rpm
    print(f"\n== {p['name']}  (throttle {op.throttle_dia_cm:.3f} cm, spark {op.spark_btdc:g}, "
          f"BMEP {sol.outputs['bmep_kpa']:.1f} kPa, converged {sol.outputs['converged']})")
    cpus = ", ".join(f"{t:.3f}" for t in p["cpus"])
    print(f"cold point: CPU {p['cpu']:.3f} s (median of [{cpus}]), wall {p['wall']:.3f} s "
          f"(CPU/wall {p['cpu'] / p['wall']:.2f}); {n} cycles -> {1e3 * p['cpu'] / n:.0f} ms "
          f"per cycle overall; warm-started from its own solution: {p['warm_cycles']} cycles")
    ch = rel_changes(sol.history)
    seq = " ".join(f"{100 * c:.2g}" for c in ch)
    ratios = [b / a_ for a_, b in itertools.pairwise(ch) if a_ > 0]
    rtxt = f"; successive ratio median {statistics.median(ratios):.2f}" if ratios else ""
    print(f"  largest rel. change per recorded cycle [%]: {seq}  (tolerance "
          f"{100 * eng.options.tolerance:g} %){rtxt}")
    print(f"  cold-start intake preset: estimated MAP {p['map_guess']:.1f} kPa (eta_v 0.7 "
          f"assumed) vs converged {p['map_conv']:.1f} kPa (eta_v {sol.outputs['vol_eff']:.3f}); "
          f"preset at the converged MAP: {p['cycles_map_preset']} cycles instead of {n}")
    steps = p["steps"]
    dt_fixed = float(sol.warm_start["dt_fixed_s"])
    deg = 6.0 * rpm * dt_fixed
    note = "" if p["steps_same_run"] else " (re-run converged in other cycles)"
    print(f"  steps per cycle: {steps}{note}; smallest step {1e6 * dt_fixed:.2f} us = "
          f"{deg:.3f} deg (a warm-started run re-derives its steps from its own first cycle: "
          f"smallest {1e6 * p['warm_dt_fixed']:.2f} us)")
    dts = np.array([s["dt_cfl"] for s in p["samples"]])
    sched = float(np.sum(720.0 / len(dts) / (6.0 * rpm * dts)))
    print(f"  CFL step over the converged cycle ({len(dts)} samples): min {1e6 * dts.min():.2f},"
          f" median {1e6 * np.median(dts):.2f}, max {1e6 * dts.max():.2f} us; below the "
          f"smallest step at {np.sum(dts < dt_fixed)} samples; steps at exactly the local CFL "
          f"step ~{sched:.0f} ({100 * (1 - sched / a['steps_conv']):.0f} % fewer than now)")
    k_ms = a["kernel_ms"]
    cell_ns = 1e9 * k_ms / 1e3 / (a["steps_conv"] * net.n_cells)
    print(f"  kernel per converged cycle: {k_ms:.1f} ms = {1e3 * k_ms / a['steps_conv']:.1f} us"
          f" per step = {cell_ns:.0f} ns per cell-step; first (CFL) cycle "
          f"{1e3 * rec.kernel[0]:.1f} ms; run_to_event calls per cycle "
          f"{int(np.median(rec.kernel_calls[1:n])) if n > 1 else rec.kernel_calls[0]}, dispatch "
          f"{1e6 * p['dispatch']:.0f} us each")
    nc = int(np.median(rec.closed_calls[1:n])) if n > 1 else 0
    print(f"  closed cycles per cycle: {nc}, {a['closed_ms'] / max(nc, 1):.2f} ms each "
          f"({a['closed_numba_ms'] / max(nc, 1):.2f} ms numba RK4); set-up before the first "
          f"kernel call {1e3 * a['setup_s']:.0f} ms Python + {1e3 * a['setup_closed_s']:.0f} ms "
          f"guessed closed cycles; outputs {1e3 * a['finish_s']:.1f} ms")
    print(f"  one step, building blocks at {len(p['snaps'])} states of the converged cycle "
          f"[us per call]:")
    for lab, *_ in BLOCKS:
        print(f"    {lab:55s} {1e6 * blocks[lab]:7.2f}")
    wall_terms = blocks[BLOCKS[4][0]] - blocks["_update_cells without wall terms"]
    lab = "of which wall friction + heat in _update_cells [diff]"
    print(f"      {lab:53s} {1e6 * wall_terms:7.2f}")
    for g, idx in groups.items():
        lab = f"connections: {g} ({len(idx)})"
        print(f"      {lab:53s} {1e6 * blocks['connections: ' + g]:7.2f}")
    lab = "connections: fixed cost of a call (all masked)"
    print(f"      {lab:53s} {1e6 * blocks['connections: fixed cost of a call']:7.2f}")
    s = sum(blocks[lab] for lab, *_ in BLOCKS)
    full = blocks["full step (run_to_event)"]
    per_step = 1e-3 * k_ms / a["steps_conv"]
    print(f"    {'sum of the blocks above':55s} {1e6 * s:7.2f}")
    print(f"    {'whole step: run_to_event from the same states':55s} {1e6 * full:7.2f}  -> loop,"
          f" accumulators, events [diff] {1e6 * (full - s):.2f}")
    print(f"    {'whole step: in the timed runs (converged cycles)':55s} {1e6 * per_step:7.2f}  "
          f"(in-run / stand-alone {per_step / full:.2f}: the table scales the blocks by it)")


def print_table(results: list[tuple[dict, dict]]) -> None:
    print("\n== per converged cycle: part | ms per cycle | share of cycle (CPU time)")
    heads = [p["name"] for p, _ in results]
    w = 18
    print(f"{'part':40s}" + "".join(f" | {h[:w]:>{w}s}" for h in heads))
    rows = list(results[0][1]["table"])
    for r in rows:
        cells = []
        for _p, a in results:
            v = a["table"][r]
            cells.append(f"{v:7.1f} {100 * v / a['total_ms']:5.1f} %")
        print(f"{r:40s}" + "".join(f" | {c:>{w}s}" for c in cells))
    groups = {"= pipes": ("pipes",), "= boundaries": ("boundaries",),
              "= cylinder (gas exch. + closed cycles)": ("cylinder",),
              "= time step + kernel rest": ("time step", "kernel"),
              "= Python simulate loop": ("Python",),
              "  (numba: all but the two Python rows)": ("pipes", "boundaries", "time step",
                                                         "kernel", "cylinder: gas",
                                                         "cylinder: closed cycles, numba"),
              "  (Python: loop + closed-cycle set-up)": ("Python",
                                                         "cylinder: closed cycles, Python")}
    for gname, prefixes in groups.items():
        cells = []
        for _p, a in results:
            v = sum(x for k, x in a["table"].items() if k.startswith(prefixes))
            cells.append(f"{v:7.1f} {100 * v / a['total_ms']:5.1f} %")
        print(f"{gname:40s}" + "".join(f" | {c:>{w}s}" for c in cells))
    cells = [f"{a['total_ms']:7.1f} 100.0 %" for _p, a in results]
    print(f"{'total per converged cycle':40s}" + "".join(f" | {c:>{w}s}" for c in cells))
    cells = [f"{p['cycles']:>7d} cycles" for p, _a in results]
    print(f"{'cycles to converge (cold start)':40s}" + "".join(f" | {c:>{w}s}" for c in cells))
    cells = [f"{a['setup_s'] * 1e3 + a['setup_closed_s'] * 1e3:7.0f} ms" for _p, a in results]
    print(f"{'set-up per point (once)':40s}" + "".join(f" | {c:>{w}s}" for c in cells))
    cells = [f"{p['cpu']:7.3f} s" for p, _a in results]
    print(f"{'point CPU s (measured)':40s}" + "".join(f" | {c:>{w}s}" for c in cells))


def print_cprofile(eng: Engine, name: str, op: OperatingPoint, top: int) -> None:
    rec = Recorder(eng.options.max_cycles)
    pr = cProfile.Profile()
    with instrumented(eng, rec):
        pr.enable()
        eng.simulate(op)
        pr.disable()
    st = pstats.Stats(pr)
    total = st.total_tt
    cum = {}
    for (_f, _l, fn), (_cc, _nc, _tt, ct, _callers) in st.stats.items():
        if fn.startswith(("numba_", "closed_cylinder_run")):
            cum[fn] = cum.get(fn, 0.0) + ct
    k = cum.get("numba_run_to_event", 0.0)
    rk = cum.get("numba_run_kernel", 0.0)
    cr = cum.get("closed_cylinder_run", 0.0)
    print(f"\n== cProfile of one cold simulate(), {name} (profiler overhead inflates Python): "
          f"total {total:.3f} s; in numba run_to_event {100 * k / total:.1f} %, in numba "
          f"run_kernel (closed cycles) {100 * rk / total:.1f} %, closed-cycle Python "
          f"{100 * (cr - rk) / total:.1f} %, other Python {100 * (total - k - cr) / total:.1f} %")
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).strip_dirs().sort_stats("cumulative").print_stats(top)
    lines = buf.getvalue().splitlines()
    i = next(j for j, ln in enumerate(lines) if ln.strip().startswith("ncalls"))
    print("\n".join(ln for ln in lines[i:] if ln.strip()))


# ------------------------------------------------------------------ main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=len(POINTS), help="first N of bench_sim's")
    ap.add_argument("--repeat", type=int, default=2, help="timed cold runs per point")
    ap.add_argument("--sample-deg", type=float, default=2.0, help="CFL-step samples [deg]")
    ap.add_argument("--block-deg", type=float, default=30.0, help="building-block states [deg]")
    ap.add_argument("--profile-point", type=int, default=1, help="index of the cProfiled point")
    ap.add_argument("--top", type=int, default=15, help="cProfile entries")
    args = ap.parse_args()
    t_all = time.perf_counter()
    load = os.getloadavg()
    print(f"bench_profile: {args.points} of bench_sim's {len(POINTS)} points, repeat "
          f"{args.repeat}; {os.cpu_count()} cores, load average {load[0]:.2f} at start")

    c0 = cpu()
    eng = Engine(load_engine())
    t_build = cpu() - c0
    op0 = OperatingPoint(**WARMUP_OP)
    c0 = cpu()
    eng.simulate(op0)
    t_first = cpu() - c0
    c0 = cpu()
    eng.simulate(op0)
    t_second = cpu() - c0
    rte, rk = EK.run_to_event, CK.run_kernel
    print(f"start-up (CPU): engine build {t_build:.2f} s; first simulate() in the process "
          f"{t_first:.2f} s, the same again {t_second:.2f} s -> compile/cache-load + first-call "
          f"imports {t_first - t_second:.2f} s; numba cache: run_to_event "
          f"{sum(rte.stats.cache_hits.values())} hit(s) / "
          f"{sum(rte.stats.cache_misses.values())} miss(es), run_kernel "
          f"{sum(rk.stats.cache_hits.values())} / {sum(rk.stats.cache_misses.values())}")
    print_network(eng)

    pts = []
    for name, kw in POINTS[: args.points]:
        op = OperatingPoint(**kw)
        if op.bmep_kpa is not None:
            sol = run_operating_point(eng, op)  # throttle for the BMEP target (not timed)
            op = op.model_copy(update={"bmep_kpa": None,
                                       "throttle_dia_cm": sol.outputs["throttle_dia_cm"]})
        pts.append((name, op))

    groups = connection_groups(eng)
    results = []
    harness_compile = None
    for name, op in pts:
        p = profile_point(eng, name, op, args.repeat, args.sample_deg, args.block_deg)
        if harness_compile is None:
            c1 = cpu()
            time_blocks(eng, p["snaps"][:1], groups, p["dispatch"])  # compiles the loops
            harness_compile = cpu() - c1
        blocks = time_blocks(eng, p["snaps"], groups, p["dispatch"])
        a = analyse(eng, p, blocks)
        print_point(eng, p, a, blocks, groups)
        results.append((p, a))
    print(f"\n(timing loops compiled in {harness_compile:.2f} s CPU, not in any number above)")
    if results:
        k = min(max(args.profile_point, 0), len(pts) - 1)
        print_cprofile(eng, pts[k][0], pts[k][1], args.top)
        print_table(results)
        med = statistics.median(p["cpu"] for p, _ in results)
        cells = statistics.median(
            1e9 * a["kernel_ms"] / 1e3 / (a["steps_conv"] * eng.network.n_cells)
            for _p, a in results)
        print(f"median point {med:.3f} s CPU ({med / OPENWAM_S:.1f} x OpenWAM's ~{OPENWAM_S} s "
              f"per converged point, single-zone Wiebe); median kernel time per cell-step "
              f"{cells:.0f} ns")
    multi = sorted(f"{m.__name__.rsplit('.', 1)[-1]}.{k}" for m in (EK, CK, G, kinematics)
                   for k, v in vars(m).items()
                   if isinstance(v, Dispatcher) and len(v.signatures) > 1)
    print(f"compiled signatures: run_to_event {len(rte.signatures)}, run_kernel "
          f"{len(rk.signatures)}; kernels with more than one (recompiled for other types): "
          f"{', '.join(multi) or 'none'}; "
          f"total wall {time.perf_counter() - t_all:.0f} s, load average now "
          f"{os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
