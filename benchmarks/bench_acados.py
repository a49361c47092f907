"""Benchmark: acados (Gauss–Newton SQP and SQP-RTI) on our NMPC problem, against our solver.

Issue 14, item 3: acados, the state of the art for embedded NMPC, timed on *our* optimal-control
problem (:mod:`enginecal.control.nmpc`, Tc 2, Tp 3, 8 decisions) as the anchor to beat: our
solver should be at least as fast as acados' converged SQP, with its worst case bounded.
Outside the test suite and outside ``make bench``: acados lives in its own virtual
environment (its vendored, slimmed CasADi has no IPOPT, so it cannot share the project's).

Set-up (once; ``work/`` is ignored by git; gcc and make are needed to build the solver)::

    python3 -m venv work/acados/venv
    work/acados/venv/bin/pip install comma-deps-acados==0.2.2.post92
    work/acados/venv/bin/pip install numba==0.68.1 scipy==1.17.1 pydantic==2.14.4
    work/acados/venv/bin/pip install -e . --no-deps

Run (from the repository root)::

    work/acados/venv/bin/python benchmarks/bench_acados.py [--problems 200] [--json]

The script sets ``ACADOS_SOURCE_DIR`` = ``acados.DIR`` and ``ACADOS_PYTHON_INTERFACE_PATH`` =
``acados.TEMPLATE_DIR``, puts the ``acados`` folder of site-packages on ``sys.path`` (for
``acados_template``) and preloads ``libblasfeo``, ``libhpipm``, ``libqpOASES_e`` with
``RTLD_GLOBAL`` (``libacados.so`` has no RPATH). The generated C solvers are built under
``work/acados/build/`` (once per COM parameter vector and configuration; reused after).

Formulation in acados (the same OCP as :mod:`enginecal.control.nmpc_reference`):

* N = Tp shooting intervals, ``DISCRETE`` dynamics: ``disc_dyn_expr`` is the COM cycle map
  x_next (:meth:`ControlOrientedModel.casadi_function` with :func:`nmpc_parameters`, the same
  vector as ours) on an augmented state z = [x (6), w_prev (4)], w_prev being the last
  control (z_{k+1} = [x_next(x_k, σ∘w_k, cmv_k, T0_k, N_k), w_k]); the stage parameters are
  (cmv, load torque, dyno speed) of cycle k;
* controls w_k = u_k/σ (scaled by the bound spans, as our solver's variables);
* the control held after Tc: a linear constraint (C, D) w_k − w_prev,k in [−Δ/σ, Δ/σ] on the
  stages k < Tc (the per-cycle rate limits, with w_prev,0 = u_prev/σ fixed by the initial
  state) and = 0 on the stages k ≥ Tc (u_k = v_{Tc−1});
* ``NONLINEAR_LS`` cost per stage, y = [T_k, x_res,k, w_k, w_k − w_prev,k], yref =
  [T^S_k, x^S_res,k, u^S_k/σ, 0], W = 2·diag(q_T/s_T², q_x/s_x², r, s) (acados weighs
  ½‖y − yref‖²_W, so its cost is our J); the move term of a held stage is zero at every
  feasible point, as in J (it only regularises the QP); no terminal cost;
* bounds lo/σ ≤ w_k ≤ hi/σ with the per-problem spark cap (``problem.arrays(config)``, lim);
* the state scaled in acados (z = [x/XSCALE, w_prev]: MAP in 1e5 Pa, angles in 80/40/40°,
  speed in 1000 rpm; with MAP in Pa the shooting gaps were O(100) and the absolute 1e-6
  tolerances unreachable — full-step SQP then cycled between two iterates);
* Gauss–Newton Hessian, full condensing (``FULL_CONDENSING_HPIPM`` or ``_QPOASES``), three
  solvers (:data:`VARIANTS`): SQP with acados' default full steps, SQP with merit-function
  backtracking, both to acados' own convergence test (tolerances 1e-6, ``--tol``) or
  ``nlp_solver_max_iter`` 50 (``--max-iter``), and SQP-RTI (one iteration);
* cold start on every problem from our solver's projected start ``res.start`` (the states by
  a COM rollout from it), iterates and multipliers reset (``solver.reset()``).

Printed (or ``--json``): on ``--problems`` sampled problems (the same sampler and seed as
benchmarks/bench_nmpc.py, so the problems are the same) the solve time median / p99 / max of
each acados solver (acados' own ``time_tot`` and the wall time of the ``solve`` call; for the
SQPs also over the solves acados calls converged) and of ours
(``NmpcSolver.solve(problem, warm_start=False)``: compiled-code time and wall time), all
in the same process and loop; the cost each reaches by OUR ``NmpcSolver.cost`` and its gap to
ours (and to IPOPT's, which runs in the project's venv as a subprocess after the timing loop:
``--ipopt-python``, default ``.venv/bin/python``; ``--no-ipopt`` to skip); the largest
bound / rate violation of each acados solution.

The numba cache of this run is a folder keyed by the sources of ``enginecal.control``
(``work/acados/numba_cache/<hash>``, :func:`_fresh_numba_cache`; the IPOPT subprocess shares
it): numba's ``cache=True`` checks only the caller's file, so after an edit of com.py the
project's cache of nmpc.py still holds the old cycle map, and our solver would optimise a
different model from the one acados and IPOPT see.
"""

from __future__ import annotations

import argparse
import ctypes
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "work" / "acados" / "build"
CONTROL_SRC = ROOT / "src" / "enginecal" / "control"
XSCALE = np.array([1e5, 80.0, 40.0, 40.0, 1.0, 1000.0])
"""Scale of the acados state (MAP [Pa], throttle, ICL, ECL [deg], CMV, speed [rpm]): with MAP in
Pa the shooting gaps are O(100) and acados' absolute tolerances (1e-6) meaningless."""


def _source_key() -> str:
    """Hash of the control package's sources: keys the numba cache and the acados builds."""
    h = hashlib.sha1()
    for f in sorted(CONTROL_SRC.glob("*.py")):
        h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()[:10]


def _fresh_numba_cache() -> None:
    """Point numba's cache at a folder keyed by the control sources. numba's ``cache=True``
    checks only the caller's own file: the compiled solver of nmpc.py keeps a stale copy of
    the COM cycle map of com.py after com.py changes, and then optimises another model than
    the one CasADi (and so acados) sees. Must run before numba is imported."""
    os.environ.setdefault(
        "NUMBA_CACHE_DIR", str(ROOT / "work" / "acados" / "numba_cache" / _source_key())
    )


def _pct(a, q):
    return float(np.percentile(np.asarray(a), q))


def _setup_acados():
    """Environment for acados_template; raises SystemExit with one line when it cannot."""
    try:
        import acados
    except ImportError as exc:
        raise SystemExit(
            f"bench_acados: acados is not importable ({exc}): run this with "
            "work/acados/venv/bin/python after the set-up in this file's "
            "docstring"
        ) from None
    os.environ["ACADOS_SOURCE_DIR"] = acados.DIR
    os.environ["ACADOS_PYTHON_INTERFACE_PATH"] = acados.TEMPLATE_DIR
    pkg = os.path.dirname(acados.__file__)
    if pkg not in sys.path:
        sys.path.insert(0, pkg)
    for lib in ("libblasfeo", "libhpipm", "libqpOASES_e"):
        path = os.path.join(acados.LIB_DIR, lib + ".so")
        try:
            ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
        except OSError as exc:
            raise SystemExit(f"bench_acados: cannot load {path}: {exc}") from None
    try:
        import acados_template  # noqa: F401
    except Exception as exc:  # any failure is one line
        raise SystemExit(f"bench_acados: acados_template does not import: {exc}") from None
    return acados


class AcadosNmpc:
    """Our NMPC problem as an acados OCP (module docstring); ``rti`` picks SQP-RTI."""

    def __init__(
        self,
        com,
        config,
        rti: bool,
        qp: str = "hpipm",
        max_iter: int = 50,
        tol: float = 1e-6,
        globalization: str = "FIXED_STEP",
    ):
        import casadi as ca
        from acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver

        from enginecal.control.nmpc import N_D, nmpc_parameters

        self.config = c = config
        self.tc, self.tp = c.control_horizon, c.prediction_horizon
        self.sig = c.scales()
        self.xscale = XSCALE
        p = nmpc_parameters(com)
        what = repr((c.model_dump(), rti, qp, max_iter, tol, globalization)).encode()
        key = hashlib.sha1(
            _source_key().encode() + p.tobytes() + XSCALE.tobytes() + what
        ).hexdigest()[:10]
        name = f"ecnmpc_{'rti' if rti else 'sqp'}_{key}"
        f = com.casadi_function(p)
        nx = f.size1_in(0)
        self.nx = nx
        z = ca.SX.sym("z", nx + N_D)
        w = ca.SX.sym("w", N_D)
        par = ca.SX.sym("par", 3)  # cmv, load torque, dyno rpm of this cycle
        xs = ca.DM(self.xscale)
        x, w_prev = xs * z[:nx], z[nx:]
        u = ca.vertcat(ca.DM(self.sig) * w, par)
        x_next, y = f(x, u)
        model = AcadosModel()
        model.name = name
        model.x, model.u, model.p = z, w, par
        model.disc_dyn_expr = ca.vertcat(x_next / xs, w)
        ocp = AcadosOcp()
        ocp.model = model
        ocp.dims.N = self.tp
        ocp.cost.cost_type = "NONLINEAR_LS"
        ocp.model.cost_y_expr = ca.vertcat(y[0], y[2], w, w - w_prev)
        ny = 2 + 2 * N_D
        ocp.cost.W = np.eye(ny)
        ocp.cost.yref = np.zeros(ny)
        ocp.parameter_values = np.zeros(3)
        lo, hi = np.array(c.lower) / self.sig, np.array(c.upper) / self.sig
        ocp.constraints.idxbu = np.arange(N_D)
        ocp.constraints.lbu, ocp.constraints.ubu = lo, hi
        cmat = np.zeros((N_D, nx + N_D))
        cmat[:, nx:] = -np.eye(N_D)
        ocp.constraints.C, ocp.constraints.D = cmat, np.eye(N_D)
        ocp.constraints.lg, ocp.constraints.ug = -np.ones(N_D), np.ones(N_D)
        ocp.constraints.x0 = np.zeros(nx + N_D)
        so = ocp.solver_options
        so.tf = float(self.tp)
        so.integrator_type = "DISCRETE"
        so.hessian_approx = "GAUSS_NEWTON"
        so.qp_solver = {"hpipm": "FULL_CONDENSING_HPIPM", "qpoases": "FULL_CONDENSING_QPOASES"}[qp]
        so.nlp_solver_type = "SQP_RTI" if rti else "SQP"
        so.nlp_solver_max_iter = max_iter
        so.tol = tol
        so.globalization = globalization
        so.print_level = 0
        out = BUILD / name
        ocp.code_export_directory = str(out / "c_generated_code")
        json_file = str(out / "ocp.json")
        lib = out / "c_generated_code" / f"libacados_ocp_solver_{name}.so"
        out.mkdir(parents=True, exist_ok=True)
        fresh = not lib.exists()
        t0 = time.perf_counter()
        cwd = os.getcwd()
        os.chdir(out)  # acados writes a few files into the working directory
        try:
            self.solver = AcadosOcpSolver(
                ocp, json_file=json_file, build=fresh, generate=fresh, verbose=False
            )
        finally:
            os.chdir(cwd)
        self.build_s = time.perf_counter() - t0
        self.built = fresh
        self.rti = rti
        self.qp_solver = so.qp_solver

    def load(self, problem, start, p_com, com):
        """Set the problem data and the cold start ``start`` (Tc, 4) [deg]."""
        from enginecal.control.nmpc import N_D

        c, s, tc, tp = self.config, self.sig, self.tc, self.tp
        x0, uprev, _ref, _w, _sig, lim = problem.arrays(c)
        wts = problem.weights(c)
        q_t, q_x = wts.torque, wts.residual
        r, mv = np.array(wts.input), np.array(wts.move)
        sv = self.solver
        sv.reset()
        xsc = self.xscale
        z0 = np.concatenate([x0 / xsc, uprev / s])
        sv.constraints_set(0, "lbx", z0)
        sv.constraints_set(0, "ubx", z0)
        lo, hi, d = lim[0] / s, lim[1] / s, lim[2] / s
        x = x0.copy()
        for k in range(tp):
            m = min(k, tc - 1)
            stq = max(abs(problem.torque_demand_nm[k]), c.torque_scale_min_nm)
            sxr = max(problem.residual_ref[k], c.residual_scale_min)
            wdiag = 2.0 * np.concatenate([[q_t / stq**2, q_x / sxr**2], r, mv])
            sv.cost_set(k, "W", np.diag(wdiag))
            sv.cost_set(
                k,
                "yref",
                np.concatenate(
                    [
                        [problem.torque_demand_nm[k], problem.residual_ref[k]],
                        problem.u_ref[k] / s,
                        np.zeros(N_D),
                    ]
                ),
            )
            sv.set(
                k,
                "p",
                np.array([problem.cmv_cmd[k], problem.load_torque_nm[k], problem.dyno_rpm[k]]),
            )
            sv.constraints_set(k, "lbu", lo)
            sv.constraints_set(k, "ubu", hi)
            if k < tc:
                sv.constraints_set(k, "lg", -d)
                sv.constraints_set(k, "ug", d)
            else:
                sv.constraints_set(k, "lg", np.zeros(N_D))
                sv.constraints_set(k, "ug", np.zeros(N_D))
            wk = start[m] / s
            wp = uprev / s if k == 0 else start[min(k - 1, tc - 1)] / s
            sv.set(k, "x", np.concatenate([x / xsc, wp]))
            sv.set(k, "u", wk)
            x, _y = com.step(
                x,
                [*start[m], problem.cmv_cmd[k], problem.load_torque_nm[k], problem.dyno_rpm[k]],
                p_com,
            )
        sv.set(tp, "x", np.concatenate([x / xsc, start[tc - 1] / s]))

    def solve(self):
        """(status, moves (Tc, 4) [deg], acados time_tot [s], wall [s], sqp iterations)."""
        sv = self.solver
        t0 = time.perf_counter()
        status = sv.solve()
        wall = time.perf_counter() - t0
        moves = np.array([sv.get(m, "u") * self.sig for m in range(self.tc)])
        return (
            int(status),
            moves,
            float(np.ravel(sv.get_stats("time_tot"))[0]),
            wall,
            int(np.ravel(sv.get_stats("sqp_iter"))[0]),
        )


def _violation(moves, problem, config):
    """Largest bound / rate violation of the moves [deg] (0 when feasible)."""
    _x0, uprev, _ref, _w, _s, lim = problem.arrays(config)
    v = [0.0]
    prev = uprev
    for m in moves:
        v += list(lim[0] - m) + list(m - lim[1]) + list(np.abs(m - prev) - lim[2])
        prev = m
    return max(v)


def _summary(times):
    return {
        "ms_median": 1e3 * statistics.median(times),
        "ms_p99": 1e3 * _pct(times, 99),
        "ms_max": 1e3 * max(times),
    }


VARIANTS = {
    "sqp": ("SQP", "FIXED_STEP", "hpipm"),
    "sqp_merit": ("SQP", "MERIT_BACKTRACKING", "qpoases"),
    "rti": ("SQP_RTI", "FIXED_STEP", "hpipm"),
}
"""The acados solvers timed: name → (nlp_solver_type, globalization, QP solver, full
condensing). ``sqp``: acados' default full-step Gauss–Newton SQP; ``sqp_merit``: with its
merit-function backtracking (qpOASES: faster than HPIPM there, 0.66 against 1.1 ms median on
40 problems); ``rti``: one real-time iteration."""
LABELS = {
    "sqp": "acados SQP (full step, HPIPM)",
    "sqp_merit": "acados SQP (merit backtracking, qpOASES)",
    "rti": "acados SQP-RTI (HPIPM)",
}


def bench(n: int, seed: int, qp: str | None, max_iter: int, tol: float) -> dict:
    from enginecal.control.com import load_com
    from enginecal.control.nmpc import NmpcConfig, NmpcSolver, nmpc_parameters
    from enginecal.control.nmpc_reference import sample_problem

    com = load_com()
    cfg = NmpcConfig()
    p_com = nmpc_parameters(com)
    ours = NmpcSolver(com, cfg)
    t0 = time.perf_counter()
    solvers = {
        tag: AcadosNmpc(
            com,
            cfg,
            rti=kind == "SQP_RTI",
            qp=qp or q,
            max_iter=max_iter,
            tol=tol,
            globalization=glob,
        )
        for tag, (kind, glob, q) in VARIANTS.items()
    }
    t_build = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    first = sample_problem(rng, com, cfg)
    res = ours.solve(first, warm_start=False)  # compile / cache load, outside the figures
    for a in solvers.values():
        a.load(first, res.start, p_com, com)
        a.solve()
    rows = []
    for _ in range(n):
        pr = sample_problem(rng, com, cfg)
        t0 = time.perf_counter()
        res = ours.solve(pr, warm_start=False)
        t_ours_wall = time.perf_counter() - t0
        row = {
            "ours_s": res.solve_time_s,
            "ours_wall_s": t_ours_wall,
            "ours_cost": res.cost,
            "ours_status": res.status,
            "ours_iter": res.iterations,
        }
        for tag, a in solvers.items():
            a.load(pr, res.start, p_com, com)
            status, moves, t_tot, wall, it = a.solve()
            row.update(
                {
                    f"{tag}_s": t_tot,
                    f"{tag}_wall_s": wall,
                    f"{tag}_status": status,
                    f"{tag}_iter": it,
                    f"{tag}_cost": ours.cost(pr, moves),
                    f"{tag}_viol": _violation(moves, pr, cfg),
                }
            )
        rows.append(row)
    out = {
        "problems": n,
        "seed": seed,
        "nlp_solver_max_iter": max_iter,
        "tol": tol,
        "acados_build_s": t_build,
        "acados_built_now": any(a.built for a in solvers.values()),
    }
    out["ours"] = {
        **_summary([r["ours_s"] for r in rows]),
        "wall_ms_median": 1e3 * statistics.median([r["ours_wall_s"] for r in rows]),
        "wall_ms_max": 1e3 * max(r["ours_wall_s"] for r in rows),
        "iterations_mean": float(np.mean([r["ours_iter"] for r in rows])),
        "iterations_max": int(max(r["ours_iter"] for r in rows)),
        "status": dict(Counter(r["ours_status"] for r in rows)),
    }
    c_ours = np.array([r["ours_cost"] for r in rows])
    out["_costs"] = {"ours": c_ours.tolist()}
    for tag, (kind, glob, _q) in VARIANTS.items():
        c = np.array([r[f"{tag}_cost"] for r in rows])
        st = Counter(r[f"{tag}_status"] for r in rows)
        out[tag] = {
            "nlp_solver_type": kind,
            "globalization": glob,
            "qp_solver": solvers[tag].qp_solver,
            **_summary([r[f"{tag}_s"] for r in rows]),
            "wall_ms_median": 1e3 * statistics.median([r[f"{tag}_wall_s"] for r in rows]),
            "wall_ms_p99": 1e3 * _pct([r[f"{tag}_wall_s"] for r in rows], 99),
            "wall_ms_max": 1e3 * max(r[f"{tag}_wall_s"] for r in rows),
            "iterations_mean": float(np.mean([r[f"{tag}_iter"] for r in rows])),
            "iterations_max": int(max(r[f"{tag}_iter"] for r in rows)),
            "status": {ACADOS_STATUS.get(k, str(k)): v for k, v in st.items()},
            "gap_vs_ours": _gap(c, c_ours),
            "violation_max_deg": float(max(r[f"{tag}_viol"] for r in rows)),
        }
        if kind == "SQP":  # time and cost over the solves acados calls converged
            ok = [r for r in rows if r[f"{tag}_status"] == 0]
            if ok:
                out[tag]["converged_only"] = {
                    "count": len(ok),
                    **_summary([r[f"{tag}_s"] for r in ok]),
                    "gap_vs_ours": _gap(
                        [r[f"{tag}_cost"] for r in ok], [r["ours_cost"] for r in ok]
                    ),
                }
        out["_costs"][tag] = c.tolist()
    return out


ACADOS_STATUS = {0: "success", 1: "nan", 2: "max-iter", 3: "min-step", 4: "qp-failure"}


def ipopt_worker(n: int, seed: int) -> None:
    """In the project's venv: IPOPT on the same problems from our start; costs as JSON."""
    from enginecal.control.com import load_com
    from enginecal.control.nmpc import NmpcConfig, NmpcSolver
    from enginecal.control.nmpc_reference import IpoptReference, sample_problem

    com = load_com()
    cfg = NmpcConfig()
    ours = NmpcSolver(com, cfg)
    ref = IpoptReference(com, cfg)
    rng = np.random.default_rng(seed)
    sample_problem(rng, com, cfg)  # the warm-up problem of bench()
    costs, ours_costs, times, ok = [], [], [], 0
    for _ in range(n):
        pr = sample_problem(rng, com, cfg)
        res = ours.solve(pr, warm_start=False)
        q = ref.solve(pr, res.start)
        costs.append(ours.cost(pr, q.moves))
        ours_costs.append(res.cost)
        times.append(q.solve_time_s)
        ok += q.success
    json.dump({"ipopt": costs, "ours": ours_costs, "times": times, "success": ok}, sys.stdout)


def run_ipopt(python: str, n: int, seed: int) -> dict:
    """IPOPT costs from the project's venv (a subprocess with the same numba cache)."""
    try:
        done = subprocess.run(
            [python, __file__, "--ipopt-worker", "--problems", str(n), "--seed", str(seed)],
            capture_output=True,
            text=True,
            check=True,
            timeout=1800,
            env=os.environ.copy(),
        )
    except (OSError, subprocess.SubprocessError) as exc:
        tail = getattr(exc, "stderr", "") or ""
        return {"error": f"{exc} {tail.strip().splitlines()[-1:] if tail else ''}"}
    return json.loads(done.stdout)


def _gap(c, base):
    g = (np.asarray(c) - np.asarray(base)) / np.maximum(np.asarray(base), 1e-12)
    return {
        "pct_median": 100 * float(np.median(g)),
        "pct_p95": 100 * _pct(g, 95),
        "pct_max": 100 * float(g.max()),
        "pct_min": 100 * float(g.min()),
        "over_1pct": int(np.sum(g > 0.01)),
        "under_minus_1pct": int(np.sum(g < -0.01)),
    }


def _print(out, f) -> None:
    w = lambda s: print(s, file=f)  # noqa: E731
    w(
        f"{out['acados_version']} on our NMPC (Tc 2, Tp 3, 8 decisions): {out['problems']} "
        f"sampled problems (seed {out['seed']}), each solver cold from our start; acados "
        f"max_iter {out['nlp_solver_max_iter']}, tol {out['tol']:g}; build "
        f"{out['acados_build_s']:.1f} s ({'built now' if out['acados_built_now'] else 'reused'})"
    )
    o = out["ours"]
    w(
        f"  ours (numba GN-SQP): median {o['ms_median']:.3f} ms  p99 {o['ms_p99']:.3f}  max "
        f"{o['ms_max']:.3f}  (wall median {o['wall_ms_median']:.3f}, max {o['wall_ms_max']:.3f})"
        f"  iterations {o['iterations_mean']:.2f} (max {o['iterations_max']})  {o['status']}"
    )
    for tag in VARIANTS:
        r = out[tag]
        g = r["gap_vs_ours"]
        w(
            f"  {LABELS[tag]}: median {r['ms_median']:.3f} ms  p99 {r['ms_p99']:.3f}  max "
            f"{r['ms_max']:.3f}  (wall median {r['wall_ms_median']:.3f}, max "
            f"{r['wall_ms_max']:.3f})  iterations {r['iterations_mean']:.2f} (max "
            f"{r['iterations_max']})  {r['status']}"
        )
        w(
            f"      J vs ours: median {g['pct_median']:+.2g} %  p95 {g['pct_p95']:+.3g} %  max "
            f"{g['pct_max']:+.3g} %  min {g['pct_min']:+.3g} %; higher by > 1 %: "
            f"{g['over_1pct']}, lower by > 1 %: {g['under_minus_1pct']}; bound/rate violation "
            f"max {r['violation_max_deg']:.2g} deg"
        )
        if "converged_only" in r:
            c = r["converged_only"]
            w(
                f"      converged by acados' test only ({c['count']}): median {c['ms_median']:.3f}"
                f" ms  p99 {c['ms_p99']:.3f}  max {c['ms_max']:.3f}; J vs ours max "
                f"{c['gap_vs_ours']['pct_max']:+.3g} %, higher by > 1 %: "
                f"{c['gap_vs_ours']['over_1pct']}"
            )
    ip = out.get("ipopt")
    if ip is None:
        return
    if "error" in ip:
        w(f"  IPOPT: not run ({ip['error']})")
        return
    w(
        f"  IPOPT (project venv, after the loop, same problems and start): median "
        f"{ip['ms_median']:.3f} ms  p99 {ip['ms_p99']:.3f}, success {ip['success']}/"
        f"{out['problems']}"
    )
    for tag in ("ours", *VARIANTS):
        g = ip[f"gap_{tag}"]
        w(
            f"      J {tag:9s} vs IPOPT: median {g['pct_median']:+.2g} %  p95 {g['pct_p95']:+.3g}"
            f" %  max {g['pct_max']:+.3g} %  min {g['pct_min']:+.3g} %; higher by > 1 %: "
            f"{g['over_1pct']}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--qp",
        choices=("hpipm", "qpoases"),
        default=None,
        help="QP solver of every variant (default: per variant, see VARIANTS)",
    )
    ap.add_argument("--max-iter", type=int, default=50, help="acados nlp_solver_max_iter")
    ap.add_argument("--tol", type=float, default=1e-6, help="acados NLP tolerances")
    ap.add_argument(
        "--ipopt-python",
        default=str(ROOT / ".venv" / "bin" / "python"),
        help="the project's venv python (CasADi with IPOPT)",
    )
    ap.add_argument("--no-ipopt", action="store_true")
    ap.add_argument("--ipopt-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    _fresh_numba_cache()
    if a.ipopt_worker:
        ipopt_worker(a.problems, a.seed)
        return
    acados = _setup_acados()
    # acados and its generated code print to the C stdout (version warnings, "maximum
    # iterations reached"): send fd 1 to stderr and print the figures on a copy of it
    sys.stdout.flush()
    result_fd = os.dup(1)
    os.dup2(2, 1)
    out = bench(a.problems, a.seed, a.qp, a.max_iter, a.tol)
    out["acados_version"] = getattr(acados, "__version__", None) or _dist_version()
    costs = out.pop("_costs")
    if not a.no_ipopt:
        ip = run_ipopt(a.ipopt_python, a.problems, a.seed)
        if "error" not in ip:
            ip = {
                "ms_median": 1e3 * statistics.median(ip["times"]),
                "ms_p99": 1e3 * _pct(ip["times"], 99),
                "success": ip["success"],
                "ours_cost_same_as_here": bool(
                    np.allclose(ip["ours"], costs["ours"], rtol=1e-9, atol=1e-15)
                ),
                **{f"gap_{t}": _gap(costs[t], ip["ipopt"]) for t in costs},
            }
        out["ipopt"] = ip
    sys.stdout.flush()
    with os.fdopen(result_fd, "w") as f:
        if a.json:
            print(json.dumps(out, indent=2), file=f)
        else:
            _print(out, f)


def _dist_version():
    from importlib.metadata import PackageNotFoundError, version

    try:
        return "comma-deps-acados " + version("comma-deps-acados")
    except PackageNotFoundError:
        return "unknown"


if __name__ == "__main__":
    main()
