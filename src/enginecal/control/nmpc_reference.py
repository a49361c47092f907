"""The NMPC problem of :mod:`enginecal.control.nmpc` in CasADi, solved by IPOPT: the reference.

Exactly the same optimal-control problem as our solver's: the same COM cycle map (its CasADi
``SX`` form, :meth:`ControlOrientedModel.casadi_function`, with the same parameter vector
:func:`enginecal.control.nmpc.nmpc_parameters`), the same residual-form cost J = Σ r², the
same bounds (the first move's intersected with its rate window about u_prev) and the same
rate constraints between moves, as linear constraints ``g``. IPOPT (interior point, exact
Hessian of the Lagrangian by CasADi's algorithmic differentiation) solves it from the same
start point to a tight tolerance (``tol`` 1e-10). The problem data enter as one parameter
vector, so the NLP is built once per configuration and load.

:func:`sample_problem` draws the random problems of the comparison (tests/control/
test_nmpc.py, benchmarks/bench_nmpc.py): steady points of the COM at 1500–3300 rpm, a
perturbed state, a torque demand step of −40 … +50 %, the feed-forward reference from the
COM's steady inverse and the residual reference its map value.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from enginecal.control.com import N_X
from enginecal.control.nmpc import (
    N_D,
    N_REF,
    NmpcConfig,
    NmpcProblem,
    nmpc_parameters,
)
from enginecal.errors import bad

__all__ = ["IpoptReference", "ReferenceResult", "sample_problem"]


@dataclass(frozen=True)
class ReferenceResult:
    """An IPOPT solve: ``moves`` (Tc, 4) [deg], ``cost`` J, ``status`` (IPOPT's return
    status, e.g. ``Solve_Succeeded``), ``success``, ``iterations``, ``solve_time_s``
    (wall time of the ``nlpsol`` call) [s]."""

    moves: np.ndarray
    cost: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float


class IpoptReference:
    """CasADi + IPOPT solver of the NMPC problem (module docstring).

    Parameters
    ----------
    com : ControlOrientedModel
    config : NmpcConfig, optional
    load, sections :
        The prediction model's load (as :class:`enginecal.control.nmpc.NmpcSolver`).
    ipopt_options : dict, optional
        Extra IPOPT options (``{"tol": 1e-8}``), merged over the defaults.
    """

    def __init__(self, com, config: NmpcConfig | None = None, load=None, sections=None,
                 ipopt_options: dict | None = None):
        import casadi as ca

        if not ca.has_nlpsol("ipopt"):
            raise bad("casadi", ca.__version__, "a CasADi build with the IPOPT plugin")
        self.config = config if config is not None else NmpcConfig()
        c = self.config
        tc, tp = c.control_horizon, c.prediction_horizon
        self.p = nmpc_parameters(com, load, sections)
        f = com.casadi_function(self.p)
        n = tc * N_D
        v = ca.SX.sym("v", n)
        # parameters: x0 (6), u_prev (4), ref (Tp × 11, row-major), w (10), sigma (4)
        n_par = N_X + N_D + tp * N_REF + 10 + N_D
        par = ca.SX.sym("par", n_par)
        x = par[0:N_X]
        uprev = par[N_X:N_X + N_D]
        o = N_X + N_D

        def ref(k, col):
            return par[o + k * N_REF + col]

        w = par[o + tp * N_REF:o + tp * N_REF + 10]
        sig = par[o + tp * N_REF + 10:o + tp * N_REF + 14]
        res = []
        r_t, r_x = [], []
        for k in range(tp):
            m = min(k, tc - 1)
            u = ca.vertcat(v[4 * m:4 * m + 4], ref(k, 6), ref(k, 7), ref(k, 8))
            x, y = f(x, u)
            r_t.append(ca.sqrt(w[0]) * (y[0] - ref(k, 0)) / ref(k, 9))
            r_x.append(ca.sqrt(w[1]) * (y[2] - ref(k, 1)) / ref(k, 10))
        res += r_t + r_x
        for k in range(tp):
            m = min(k, tc - 1)
            for j in range(N_D):
                res.append(ca.sqrt(w[2 + j]) * (v[4 * m + j] - ref(k, 2 + j)) / sig[j])
        for m in range(tc):
            for j in range(N_D):
                prev = uprev[j] if m == 0 else v[4 * (m - 1) + j]
                res.append(ca.sqrt(w[6 + j]) * (v[4 * m + j] - prev) / sig[j])
        rvec = ca.vertcat(*res)
        cost = ca.dot(rvec, rvec)
        g = ca.vertcat(*[v[4 * m + j] - v[4 * (m - 1) + j]
                         for m in range(1, tc) for j in range(N_D)]) if tc > 1 else ca.SX(0, 1)
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-8, "ipopt.max_iter": 300}
        for k, val in (ipopt_options or {}).items():
            opts[f"ipopt.{k}"] = val
        self._solver = ca.nlpsol("nmpc_ipopt", "ipopt", {"x": v, "p": par, "f": cost, "g": g},
                                 opts)
        self._cost = ca.Function("nmpc_cost", [v, par], [cost])
        self._n = n

    def _par(self, problem: NmpcProblem):
        x0, uprev, ref, w, sig, lim = problem.arrays(self.config)
        return np.concatenate([x0, uprev, ref.ravel(), w, sig]), uprev, lim

    def _bounds(self, uprev, lim):
        tc = self.config.control_horizon
        lbx = np.tile(lim[0], tc)
        ubx = np.tile(lim[1], tc)
        lbx[:N_D] = np.maximum(lim[0], uprev - lim[2])
        ubx[:N_D] = np.minimum(lim[1], uprev + lim[2])
        dmax = np.tile(lim[2], tc - 1)
        return lbx, ubx, -dmax, dmax

    def cost(self, problem: NmpcProblem, moves) -> float:
        """J at the moves (Tc, 4) by the CasADi form (to compare with the solver's)."""
        par, _u, _l = self._par(problem)
        return float(self._cost(np.asarray(moves, dtype=float).ravel(), par))

    def solve(self, problem: NmpcProblem, initial) -> ReferenceResult:
        """IPOPT from ``initial`` (Tc, 4) (clipped into the bounds)."""
        par, uprev, lim = self._par(problem)
        lbx, ubx, lbg, ubg = self._bounds(uprev, lim)
        x0 = np.clip(np.asarray(initial, dtype=float).ravel(), lbx, ubx)
        t0 = time.perf_counter()
        sol = self._solver(x0=x0, p=par, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        dt = time.perf_counter() - t0
        st = self._solver.stats()
        moves = np.array(sol["x"]).ravel().reshape(self.config.control_horizon, N_D)
        return ReferenceResult(moves=moves, cost=float(sol["f"]),
                               status=str(st.get("return_status", "")),
                               success=bool(st.get("success", False)),
                               iterations=int(st.get("iter_count", -1)), solve_time_s=dt)


def sample_problem(rng: np.random.Generator, com, config: NmpcConfig,
                   rpm_range=(1500.0, 3300.0)) -> NmpcProblem:
    """A random NMPC problem about a steady point of the COM (dynamometer).

    Steady point: speed uniform in ``rpm_range`` [rev/min], throttle 8–35°, ICL 105–125°
    ATDC, ECL 101–121° BTDC, spark 20–38° BTDC, CMV open or blocked; state: MAP ×(0.92–1.08)
    and the throttle and cam positions ±2° off the steady state (a transient in progress);
    u_prev: the steady commands. Torque demand: the steady torque × (0.6–1.5) (at least
    15 N m); the feed-forward reference: the throttle at which the COM's steady torque meets
    the demand at the reference cams and spark (these ±3° about the start, spark clipped to
    0–50), 2–80°; the residual reference: the COM's steady residual fraction there.
    """
    from scipy.optimize import brentq

    rpm = float(rng.uniform(*rpm_range))
    thr = float(rng.uniform(8.0, 35.0))
    icl = float(rng.uniform(105.0, 125.0))
    ecl = float(rng.uniform(101.0, 121.0))
    spark = float(rng.uniform(20.0, 38.0))
    cmv = float(rng.choice([0.0, 1.0]))
    xs = com.steady_state(rpm, thr, icl, ecl, spark, cmv)
    _x, y = com.step(xs, [thr, icl, ecl, spark, cmv, 0.0, rpm])
    t_start = float(y[0])
    x0 = xs.copy()
    x0[0] = min(xs[0] * rng.uniform(0.92, 1.08), 0.99 * com.scalars["p_amb_pa"])
    x0[1] = max(xs[1] + rng.uniform(-2.0, 2.0), 1.0)
    x0[2] += rng.uniform(-2.0, 2.0)
    x0[3] += rng.uniform(-2.0, 2.0)
    demand = max(t_start * rng.uniform(0.6, 1.5), 15.0)
    icl_r = float(np.clip(icl + rng.uniform(-3.0, 3.0), config.lower[1], config.upper[1]))
    ecl_r = float(np.clip(ecl + rng.uniform(-3.0, 3.0), config.lower[2], config.upper[2]))
    spk_r = float(np.clip(spark + rng.uniform(-3.0, 3.0), config.lower[3], config.upper[3]))

    def steady(a):
        x = com.steady_state(rpm, a, icl_r, ecl_r, spk_r, cmv)
        return com.step(x, [a, icl_r, ecl_r, spk_r, cmv, 0.0, rpm])[1]

    lo, hi = 2.0, 80.0
    f_lo, f_hi = steady(lo)[0] - demand, steady(hi)[0] - demand
    if f_lo >= 0.0:
        thr_r = lo
    elif f_hi <= 0.0:
        thr_r = hi
    else:
        thr_r = float(brentq(lambda a: steady(a)[0] - demand, lo, hi, xtol=1e-3))
    x_res = float(steady(thr_r)[2])
    if not math.isfinite(x_res):
        raise bad("sample", "non-finite residual fraction", "a COM with finite outputs")
    return NmpcProblem.build(config, x0, [thr, icl, ecl, spark], torque_demand_nm=demand,
                             residual_ref=x_res, u_ref=[thr_r, icl_r, ecl_r, spk_r],
                             cmv_cmd=cmv, dyno_rpm=rpm, demand_change_nm=demand - t_start)
