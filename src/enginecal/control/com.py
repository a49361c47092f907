"""The control-oriented model (COM) of the dissertation's chapter 6: one definition, two forms.

Per engine cycle (δ = 120/N s) the COM advances

* the manifold pressure by isothermal filling and emptying (6-4),
  dP_m/dt = k_m (ṁ_thr − ṁ_cyl), k_m = R T_m / V_m;
* the throttle flow as a compressible orifice (6-5 … 6-7), ṁ_thr = A_e(α) p_0/√(R T_0) Ψ(P_m/p_0),
  with the effective area a cubic polynomial in the plate angle α fitted to the simulator;
* the cylinder air flow ṁ_cyl = F_cyl(N, P_m, ICL, ECL, CMV), a network (6-8);
* the actuators: throttle, intake and exhaust cam phasers as first-order lags with rate limits
  (6-12), the CMV travelling in its switching time — each by its exact solution over the
  cycle (no stiffness however fast the throttle);
* the speed by rotational dynamics (6-13) in energy form once per cycle,
  ½ I_eff ω² += (T_eng − T_ext)·4π, against a dynamometer (speed held), a load torque, or a
  vehicle (T_ext = T_0 + c₂ ω²);

and reports, from the networks for torque, residual fraction, bsfc and NOx (6-9 … 6-11, with
spark), evaluated at the cycle-mean state: brake torque, MAP, residual fraction, bsfc, NOx,
air and fuel per cylinder. Inside a cycle the manifold pressure is integrated with ``n_sub``
steps of Alexander's L-stable two-stage SDIRK method (second order; each stage solved by
three Newton steps on the exact orifice) at the cycle's speed, with the cylinders' air flow
taken linear in MAP over the cycle (the network and its exact derivative at the cycle's
start, forward mode): near wide-open throttle the filling is stiff (the orifice flow's slope
grows without bound as P_m → p_0), which explicit Runge–Kutta steps of a cycle cannot follow,
and a linearly implicit (Rosenbrock) step overshot ambient on a 10→80° step.

The cycle map is written once (:func:`_cycle_map`, scalar arithmetic and ``tanh``/``sqrt``/
``fmin``/``fmax`` only) and instantiated twice from the same code object: compiled by numba
(:meth:`ControlOrientedModel.step`, a few µs) and as a CasADi ``SX`` function of state and
input (:meth:`ControlOrientedModel.casadi_function`) whose Jacobians are exact (algorithmic
differentiation) — the form the NMPC uses. Both agree to rounding.

State x: [P_m [Pa], throttle [deg], ICL [deg], ECL [deg], CMV [0..1], N [rpm]];
input u: [throttle_cmd [deg], ICL_cmd, ECL_cmd, spark [deg BTDC], CMV_cmd, T_0 [N m],
N_dyno [rpm]]; output y: see :data:`OUTPUTS`.
"""

from __future__ import annotations

import math
import types
from pathlib import Path

import numpy as np
from numba import njit

from enginecal.errors import bad

__all__ = [
    "DEFAULT_COM_FILE",
    "INPUTS",
    "OUTPUTS",
    "STATES",
    "ControlOrientedModel",
    "load_com",
]

STATES = ("map_pa", "throttle_deg", "icl_atdc", "ecl_btdc", "cmv", "rpm")
INPUTS = ("throttle_deg_cmd", "icl_atdc_cmd", "ecl_btdc_cmd", "spark_btdc", "cmv_cmd",
          "load_torque_nm", "dyno_rpm")
OUTPUTS = ("torque_nm", "map_kpa", "residual_fraction", "bsfc_g_per_kwh", "nox_g_per_s",
           "air_mg_per_cyl", "fuel_mg_per_cyl", "load_torque_nm", "cycle_time_s", "rpm",
           "air_flow_kg_per_h", "throttle_flow_kg_per_h")
N_X, N_U, N_Y = len(STATES), len(INPUTS), len(OUTPUTS)
DEFAULT_COM_FILE = "com_default.json"

# ------------------------------------------------------------------ parameter-vector layout
(P_KM, P_P0, P_T0, P_R, P_GAMMA, P_THR_C0, P_THR_C1, P_THR_C2, P_THR_C3, P_THR_AMIN,
 P_TAU_THR, P_RATE_THR, P_TAU_ICL, P_RATE_ICL, P_TAU_ECL, P_RATE_ECL, P_CMV_RATE,
 P_INERTIA, P_LOAD_KIND, P_LOAD_C2, P_N_CYL, P_FUEL_AIR, P_N_SUB,
 P_NET_AIR, P_NET_TQ, P_NET_XRES, P_NET_BSFC, P_NET_NOX, P_PCR, P_HEAD) = range(30)
"""Scalars first; P_NET_* hold the offsets of the five networks' blocks in the vector."""
LOAD_DYNO, LOAD_FREE = 0.0, 1.0
SDIRK_GAMMA = 1.0 - 1.0 / math.sqrt(2.0)
PR_LIN = 0.98  # above this pressure ratio the throttle's Ψ is linear in (1 − P_m/p_0)
WORK_SIZE = 136  # scratch: layer 1 (h1 ≤ 64), 6 normalised inputs, layer 1 d/da1 (72..135)


# ------------------------------------------------------------------ the one definition
def _tanh_by_exp(s):
    """tanh s = 1 − 2/(e^{2s} + 1): the same function to rounding, about half the time of
    libm's tanh in the compiled form (exp is the cheaper primitive); both forms use it."""
    return 1.0 - 2.0 / (exp(2.0 * s) + 1.0)  # noqa: F821 - bound per form


def _net_head(p, off, a0, a1, a2, a3, a4, a5, work):
    """Layout of the network block at ``off`` and its normalised inputs (into ``work[64:]``).

    Block: [n_in, h1, h2, x_lo(n_in), x_gain(n_in), y_lo, y_half_span, W1, b1, W2, b2, w3, b3]
    (the weight layout of :mod:`enginecal.surrogate.network`). Returns the offsets
    (n_in, h1, h2, gs, w, b1, w2, b2, w3, b3) and (y_lo, y_half_span).
    """
    n_in = int(p[off])
    h1 = int(p[off + 1])
    h2 = int(p[off + 2])
    xs = off + 3
    gs = xs + n_in
    w = gs + n_in + 2
    b1 = w + h1 * n_in
    w2 = b1 + h1
    b2 = w2 + h2 * h1
    w3 = b2 + h2
    for k in range(n_in):
        if k == 0:
            a = a0
        elif k == 1:
            a = a1
        elif k == 2:
            a = a2
        elif k == 3:
            a = a3
        elif k == 4:
            a = a4
        else:
            a = a5
        work[64 + k] = (a - p[xs + k]) * p[gs + k] - 1.0
    return n_in, h1, h2, gs, w, b1, w2, b2, w3, w3 + h2, p[gs + n_in], p[gs + n_in + 1]


def _net(p, off, a0, a1, a2, a3, a4, a5, work):
    """A tanh–tanh–linear network block of ``p`` at offset ``off`` on up to six inputs
    (layout in :func:`_net_head`)."""
    n_in, h1, h2, _gs, w, b1, w2, b2, w3, b3, ylo, yhs = _net_head(p, off, a0, a1, a2, a3,
                                                                   a4, a5, work)
    for j in range(h1):
        s = p[b1 + j]
        for k in range(n_in):
            s = s + p[w + j * n_in + k] * work[64 + k]
        work[j] = tanh(s)  # noqa: F821 - bound per form
    y = p[b3]
    for j in range(h2):
        s = p[b2 + j]
        for k in range(h1):
            s = s + p[w2 + j * h1 + k] * work[k]
        y = y + p[w3 + j] * tanh(s)  # noqa: F821
    return (y + 1.0) * yhs + ylo


def _net_d1(p, off, a0, a1, a2, a3, a4, a5, work):
    """:func:`_net` and its derivative with respect to its second input ``a1``: (y, dy/da1).

    Forward-mode differentiation through the same layers (d tanh = 1 − tanh²): one pass with
    the tanh values of the value, against the two passes of a finite difference."""
    n_in, h1, h2, gs, w, b1, w2, b2, w3, b3, ylo, yhs = _net_head(p, off, a0, a1, a2, a3,
                                                                  a4, a5, work)
    g1 = p[gs + 1]  # d(normalised a1)/d(a1)
    for j in range(h1):
        s = p[b1 + j]
        for k in range(n_in):
            s = s + p[w + j * n_in + k] * work[64 + k]
        t = tanh(s)  # noqa: F821 - bound per form
        work[j] = t
        work[72 + j] = (1.0 - t * t) * p[w + j * n_in + 1] * g1
    y = p[b3]
    dy = 0.0
    for j in range(h2):
        s = p[b2 + j]
        ds = 0.0
        for k in range(h1):
            s = s + p[w2 + j * h1 + k] * work[k]
            ds = ds + p[w2 + j * h1 + k] * work[72 + k]
        t = tanh(s)  # noqa: F821
        y = y + p[w3 + j] * t
        dy = dy + p[w3 + j] * (1.0 - t * t) * ds
    return (y + 1.0) * yhs + ylo, dy * yhs


def _psi(pr, g):
    """Orifice function Ψ of a pressure ratio in (p_cr … PR_LIN] (isentropic, 6-6)."""
    lpr = log(pr)  # noqa: F821
    return sqrt(fmax(2.0 * g / (g - 1.0)  # noqa: F821
                     * (exp(2.0 / g * lpr) - exp((g + 1.0) / g * lpr)), 1e-14))  # noqa: F821


def _throttle_flow(p, thr, pm):
    """Compressible orifice flow [kg/s] at plate angle ``thr`` [deg], manifold ``pm`` [Pa].

    Choked below the critical pressure ratio; above ``PR_LIN`` (0.98) Ψ goes linearly to zero
    at P_m = p_0 (and negative beyond: back-flow), which keeps the slope finite — the isentropic
    Ψ has an infinite slope at p_0, an unbounded stiffness of the manifold near WOT.
    """
    area = p[P_THR_C0] + thr * (p[P_THR_C1] + thr * (p[P_THR_C2] + thr * p[P_THR_C3]))
    area = fmax(area, p[P_THR_AMIN])  # noqa: F821
    g = p[P_GAMMA]
    pr = pm / p[P_P0]
    pr_c = fmin(fmax(pr, p[P_PCR]), PR_LIN)  # noqa: F821 - choked below the critical ratio
    psi_lin = _psi(PR_LIN, g)
    psi = _psi(pr_c, g) - fmax(pr - PR_LIN, 0.0) * psi_lin / (1.0 - PR_LIN)  # noqa: F821
    return area * p[P_P0] / sqrt(p[P_R] * p[P_T0]) * psi  # noqa: F821


def _throttle_flow_d(p, thr, pm):
    """:func:`_throttle_flow` [kg/s] and its derivative with respect to ``pm`` [kg/(s Pa)],
    analytic: zero when choked, dΨ/dpr = (2γ/(γ−1))·((2/γ)·pr^(2/γ−1) − ((γ+1)/γ)·pr^(1/γ))
    / (2Ψ) between the critical ratio and ``PR_LIN``, the linear segment's slope above. (A
    difference quotient here carried its rounding into the linearly implicit step, visibly
    in finite-difference checks of the cycle map.)"""
    area = p[P_THR_C0] + thr * (p[P_THR_C1] + thr * (p[P_THR_C2] + thr * p[P_THR_C3]))
    area = fmax(area, p[P_THR_AMIN])  # noqa: F821
    g = p[P_GAMMA]
    pr = pm / p[P_P0]
    pr_c = fmin(fmax(pr, p[P_PCR]), PR_LIN)  # noqa: F821
    psi_lin = _psi(PR_LIN, g)
    psi_c = _psi(pr_c, g)
    psi = psi_c - fmax(pr - PR_LIN, 0.0) * psi_lin / (1.0 - PR_LIN)  # noqa: F821
    lpr = log(pr_c)  # noqa: F821
    dpsi_c = (2.0 * g / (g - 1.0)) * ((2.0 / g) * exp((2.0 / g - 1.0) * lpr)  # noqa: F821
                                      - ((g + 1.0) / g) * exp(lpr / g)) / (2.0 * psi_c)  # noqa: F821
    dpsi = dpsi_c * (pr > p[P_PCR]) * (pr < PR_LIN) - psi_lin / (1.0 - PR_LIN) * (pr > PR_LIN)
    k = area * p[P_P0] / sqrt(p[P_R] * p[P_T0])  # noqa: F821
    return k * psi, k * dpsi / p[P_P0]


def _actuator(x0, cmd, t, tau, rate):
    """Exact solution of dx/dt = clip((x_cmd − x)/τ, −r, r) from x0 after time t ≥ 0.

    Rate-limited travel while |x_cmd − x| > r τ, then the first-order lag (6-12).
    """
    e0 = cmd - x0
    a = fmax(fabs(e0), 1e-12)  # noqa: F821
    t1 = fmax((a - rate * tau) / rate, 0.0)  # noqa: F821 - end of the rate-limited travel
    t_r = fmin(t, t1)  # noqa: F821
    t_e = fmax(t - t1, 0.0)  # noqa: F821
    return cmd - e0 * (1.0 - rate * t_r / a) * exp(-t_e / tau)  # noqa: F821


def _actuators(p, x, u, t, act):
    """Throttle, ICL, ECL, CMV positions at time t of the cycle (from x at its start)."""
    act[0] = _actuator(x[1], u[0], t, p[P_TAU_THR], p[P_RATE_THR])
    act[1] = _actuator(x[2], u[1], t, p[P_TAU_ICL], p[P_RATE_ICL])
    act[2] = _actuator(x[3], u[2], t, p[P_TAU_ECL], p[P_RATE_ECL])
    act[3] = _actuator(x[4], u[4], t, 0.01 / p[P_CMV_RATE], p[P_CMV_RATE])


def _air_linear(p, pm, act, rpm, work):
    """The cylinders' air flow at ``pm`` [Pa] and its slope: (ṁ_cyl [kg/s], dṁ_cyl/dP_m
    [kg/(s Pa)]) from the air network (6-8) and its exact derivative (:func:`_net_d1`)."""
    mc, dmc = _net_d1(p, int(p[P_NET_AIR]), rpm, pm * 1e-3, act[1], act[2], act[3], 0.0, work)
    return mc / 3600.0, dmc * (1e-3 / 3600.0)


def _implicit_stage(p, base, hg, thr, pm0, mc0, dmc0):
    """Solve P = base + hg·f(P), f = k_m (ṁ_thr(P) − ṁ_cyl(P)) with the cylinders' flow
    linear in P about the cycle's start (ṁ_cyl = mc0 + dmc0 (P − pm0)) and the orifice
    exact; three Newton steps with the analytic slope. Returns (f(P), ṁ_cyl, ṁ_thr)."""
    km = p[P_KM]
    pm = base
    for _ in range(3):
        mt, dmt = _throttle_flow_d(p, thr, pm)
        res = pm - base - hg * km * (mt - mc0 - dmc0 * (pm - pm0))
        pm = pm - res / (1.0 - hg * km * (dmt - dmc0))
        pm = fmin(fmax(pm, 0.02 * p[P_P0]), 1.2 * p[P_P0])  # noqa: F821
    mt = _throttle_flow(p, thr, pm)
    mc = mc0 + dmc0 * (pm - pm0)
    return km * (mt - mc), mc, mt


def _cycle_map(p, x, u, x_next, y, act, mean, work):
    """One engine cycle of the COM: x → x_next, outputs y (see the module docstring).

    The actuators follow their exact solutions. The cylinders' air flow is the network at the
    cycle's start pressure and mid-cycle cam and CMV positions, linear in P_m through its exact
    derivative; with it, P_m and the cycle's air and throttle masses are integrated by
    ``n_sub`` steps of an L-stable two-stage SDIRK method at the cycle's speed, each stage
    solved by Newton steps on the exact orifice (cheap: no network in the iterations).
    """
    rpm = x[5]
    dt_cycle = 120.0 / rpm
    n_sub = int(p[P_N_SUB])
    h = dt_cycle / n_sub
    pm = x[0]
    m_air = 0.0
    m_thr = 0.0
    mean[0] = 0.5 * pm
    for i in range(4):
        mean[i + 1] = 0.5 * x[i + 1]
    # one network evaluation (with its MAP derivative) per cycle, against 14 per SDIRK step
    # with the network inside the Newton iterations: the air flow is close to linear in MAP
    # over a cycle (speed-density), and exact at every steady state (P_m = pm0 there)
    _actuators(p, x, u, 0.5 * dt_cycle, act)
    mc0, dmc0 = _air_linear(p, pm, act, rpm, work)
    t = 0.0
    g = SDIRK_GAMMA
    for _ in range(n_sub):
        # L-stable two-stage SDIRK (Alexander): the manifold is stiff near wide-open throttle
        # (the orifice flow's slope grows without bound as P_m → p_0)
        _actuators(p, x, u, t + g * h, act)
        k1, c1, q1 = _implicit_stage(p, pm, g * h, act[0], x[0], mc0, dmc0)
        _actuators(p, x, u, t + h, act)
        k2, c2, q2 = _implicit_stage(p, pm + (1.0 - g) * h * k1, g * h, act[0], x[0], mc0,
                                     dmc0)
        pm = pm + h * ((1.0 - g) * k1 + g * k2)
        m_air = m_air + h * ((1.0 - g) * c1 + g * c2)
        m_thr = m_thr + h * ((1.0 - g) * q1 + g * q2)
        t = t + h
        mean[0] = mean[0] + pm
        for i in range(4):
            mean[i + 1] = mean[i + 1] + act[i]
    mean[0] = (mean[0] - 0.5 * pm) / n_sub  # trapezoidal cycle means of the sub-step states
    x_next[0] = pm
    for i in range(4):
        mean[i + 1] = (mean[i + 1] - 0.5 * act[i]) / n_sub
        x_next[i + 1] = act[i]
    pm_kpa = mean[0] * 1e-3
    spark = u[3]
    # the charges burned in this cycle were inducted about half a cycle before its middle (four
    # cylinders, 180° apart; intake precedes the power stroke by 360–540°): their torque,
    # residual, bsfc and NOx follow the MAP, cams and CMV at the cycle's start, the spark of
    # this cycle (the high-fidelity engine's torque lags its cycle-mean MAP by 0.5–0.75 cycle
    # after a throttle step, docs/design.md §6.7)
    pc_kpa = x[0] * 1e-3
    torque = _net(p, int(p[P_NET_TQ]), rpm, pc_kpa, x[2], x[3], spark, x[4], work)
    xres = _net(p, int(p[P_NET_XRES]), rpm, pc_kpa, x[2], x[3], spark, x[4], work)
    bsfc = _net(p, int(p[P_NET_BSFC]), rpm, pc_kpa, x[2], x[3], spark, x[4], work)
    nox_ei = _net(p, int(p[P_NET_NOX]), rpm, pc_kpa, x[2], x[3], spark, x[4], work)
    air_kg = m_air  # over the cycle, all cylinders
    fuel_kg = air_kg * p[P_FUEL_AIR]
    omega = rpm * math.pi / 30.0
    if p[P_LOAD_KIND] == LOAD_DYNO:
        t_load = torque
        x_next[5] = u[6]
    else:
        t_load = u[5] + p[P_LOAD_C2] * omega * omega
        e_kin = 0.5 * p[P_INERTIA] * omega * omega + (torque - t_load) * 4.0 * math.pi
        omega_next = sqrt(fmax(2.0 * e_kin / p[P_INERTIA], 1.0))  # noqa: F821
        x_next[5] = omega_next * 30.0 / math.pi
    y[0] = torque
    y[1] = pm_kpa
    y[2] = xres
    y[3] = bsfc
    y[4] = nox_ei * fuel_kg / dt_cycle
    y[5] = air_kg / p[P_N_CYL] * 1e6
    y[6] = fuel_kg / p[P_N_CYL] * 1e6
    y[7] = t_load
    y[8] = dt_cycle
    y[9] = rpm
    y[10] = air_kg / dt_cycle * 3600.0
    y[11] = m_thr / dt_cycle * 3600.0


_DEFINITION = (_tanh_by_exp, _net_head, _net, _net_d1, _psi, _throttle_flow, _throttle_flow_d,
               _actuator, _actuators,
               _air_linear, _implicit_stage, _cycle_map)


def _instantiate(namespace: dict) -> dict:
    """The definition's functions rebuilt with ``namespace`` for the math primitives (and for
    each other), so that both forms run the same code objects."""
    g = {"math": math, "int": int, "range": range, **namespace}
    out = {}
    for f in _DEFINITION:
        out[f.__name__] = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__)
    g.update(out)
    g["tanh"] = out["_tanh_by_exp"]  # the networks' tanh, as in the compiled form
    return out


def _numba_forms():
    ns = {"tanh": None, "sqrt": math.sqrt, "fmin": min, "fmax": max, "exp": math.exp,
          "log": math.log, "fabs": abs}
    g = {"math": math, **ns, **{k: globals()[k] for k in (
        "P_KM", "P_P0", "P_T0", "P_R", "P_GAMMA", "P_THR_C0", "P_THR_C1", "P_THR_C2",
        "P_THR_C3", "P_THR_AMIN", "P_TAU_THR", "P_RATE_THR", "P_TAU_ICL", "P_RATE_ICL",
        "P_TAU_ECL", "P_RATE_ECL", "P_CMV_RATE", "P_INERTIA", "P_LOAD_KIND", "P_LOAD_C2",
        "P_N_CYL", "P_FUEL_AIR", "P_N_SUB", "P_NET_AIR", "P_NET_TQ", "P_NET_XRES",
        "P_NET_BSFC", "P_NET_NOX", "P_PCR", "LOAD_DYNO", "SDIRK_GAMMA", "PR_LIN")}}
    compiled = {}
    for f in _DEFINITION:  # in dependency order: each sees the compiled ones before it
        fn = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__)
        fn.__module__ = __name__
        fn.__qualname__ = f"_numba{f.__name__}"
        compiled[f.__name__] = njit(cache=True, error_model="numpy")(fn)
        g[f.__name__] = compiled[f.__name__]
        if f is _tanh_by_exp:
            g["tanh"] = compiled[f.__name__]
    return compiled


_NUMBA = _numba_forms()


@njit(cache=True, error_model="numpy")
def _step_many(p, x, u, n_cycles, xs, ys):
    """``n_cycles`` cycles from x with input u held: states (n+1, N_X) and outputs (n, N_Y)."""
    act = np.zeros(4)
    mean = np.zeros(5)
    work = np.zeros(WORK_SIZE)
    for i in range(x.size):
        xs[0, i] = x[i]
    for c in range(n_cycles):
        _cycle_map_nb(p, xs[c], u, xs[c + 1], ys[c], act, mean, work)
    return 0


_cycle_map_nb = _NUMBA["_cycle_map"]


# ------------------------------------------------------------------ the model object
def _net_block(model) -> np.ndarray:
    """Flat block of a fitted :class:`~enginecal.surrogate.MLPSurrogate` (layout of _net)."""
    if getattr(model, "output_transform", "identity") != "identity":
        raise bad("model", f"output_transform {model.output_transform!r}",
                  "the COM's compiled and CasADi forms take identity-output networks")
    h1, h2 = (int(h) for h in model.hidden)
    n_in = int(model.n_features_in_)
    span = model._x_span()
    gain = 2.0 / span
    y_half = (model.y_hi_ - model.y_lo_) / 2.0
    return np.concatenate(([n_in, h1, h2], model.x_lo_, gain, [model.y_lo_, y_half],
                           np.asarray(model.weights_, dtype=float)))


NETWORKS = {
    "air": ("air_flow_kg_per_h", ("rpm", "map_kpa", "icl_atdc", "ecl_btdc", "cmv")),
    "torque": ("torque_nm", ("rpm", "map_kpa", "icl_atdc", "ecl_btdc", "spark_btdc", "cmv")),
    "residual": ("residual_fraction",
                 ("rpm", "map_kpa", "icl_atdc", "ecl_btdc", "spark_btdc", "cmv")),
    "bsfc": ("bsfc_g_per_kwh", ("rpm", "map_kpa", "icl_atdc", "ecl_btdc", "spark_btdc", "cmv")),
    "nox": ("nox_ei_g_per_kg", ("rpm", "map_kpa", "icl_atdc", "ecl_btdc", "spark_btdc", "cmv")),
}
"""The COM networks: output column and input columns (6-8 … 6-11, NOx as emission index)."""


class ControlOrientedModel:
    """The fitted COM of one engine: parameters (scalars + five networks) and both forms.

    Build it with :func:`enginecal.control.com_fit.fit_com` or load a saved one with
    :func:`load_com`; :meth:`plant` gives a cycle-by-cycle plant with the interface of
    :class:`enginecal.sim.transient.TransientEngine`. Equations in the module docstring and
    docs/design.md §6.7.

    Parameters
    ----------
    scalars : dict of str to float
        Fitted and engine constants, units in their names: ``k_m_pa_per_kg`` (R T_m / V_m)
        [Pa/kg], ``p_amb_pa`` [Pa], ``t_amb_k`` [K], ``r_j_per_kg_k`` [J/(kg K)], ``gamma``
        [-], ``throttle_area_poly_m2`` (cubic in the plate angle) [m²],
        ``engine_inertia_kg_m2`` [kg m²], actuator time constants [s] and rate limits
        [deg/s], ``n_sub`` (SDIRK steps per cycle), ...
    networks : dict of str to array
        The five networks' weight blocks: ``air`` (cylinder air flow), ``torque``,
        ``residual``, ``bsfc``, ``nox``.
    info : dict, optional
        Fit provenance (engine, rows, seed, ...), saved with the model.

    Methods return: :meth:`step` ``(x_next, y)`` for state x = :data:`STATES` (``map_pa``
    [Pa], ``throttle_deg`` [deg], ``icl_atdc``, ``ecl_btdc`` [deg], ``cmv`` [0..1], ``rpm``
    [rev/min]) and input u = :data:`INPUTS` (commands [deg], spark [deg BTDC], load torque
    [N m], dynamometer speed [rev/min]); y = :data:`OUTPUTS` (``torque_nm`` [N m],
    ``map_kpa`` [kPa], ``residual_fraction`` [-], ``bsfc_g_per_kwh`` [g/kWh],
    ``nox_g_per_s`` [g/s], ...). :meth:`simulate` stacks states (n+1, 6) and outputs (n,
    len(OUTPUTS)); :meth:`steady_state` the equilibrium state; :meth:`casadi_function` the
    symbolic form.

    Checked in tests/control/test_com_forms.py (the numba and CasADi forms agree to 1e-9,
    CasADi Jacobians are exact, the steady state is a fixed point, rotational energy balances,
    wide-open-throttle steps stay bounded) and tests/control/test_com_validation.py (MAP
    response time and steady torque against the high-fidelity transient engine).

    Examples
    --------
    >>> import enginecal as ec
    >>> from enginecal.control.com import OUTPUTS
    >>> com = ec.load_com()
    >>> sorted(com.networks)
    ['air', 'bsfc', 'nox', 'residual', 'torque']
    >>> x = com.steady_state(2000, 20.0, 115.0, 111.0, 25.0)  # doctest: +SKIP
    >>> x_next, y = com.step(x, [20.0, 115.0, 111.0, 25.0, 0.0, 0.0, 2000.0])  # doctest: +SKIP
    >>> round(float(y[OUTPUTS.index("map_kpa")]))  # [kPa]  # doctest: +SKIP
    75
    """

    def __init__(self, scalars: dict[str, float], networks: dict[str, np.ndarray],
                 info: dict | None = None) -> None:
        self.scalars = dict(scalars)
        self.networks = {k: np.asarray(v, dtype=float) for k, v in networks.items()}
        self.info = dict(info or {})
        self.p = self._pack(LOAD_DYNO, 0.0, self.scalars["engine_inertia_kg_m2"])

    def _pack(self, load_kind: float, load_c2: float, inertia: float) -> np.ndarray:
        s = self.scalars
        head = np.zeros(P_HEAD)
        head[P_KM] = s["k_m_pa_per_kg"]
        head[P_P0] = s["p_amb_pa"]
        head[P_T0] = s["t_amb_k"]
        head[P_R] = s["r_j_per_kg_k"]
        head[P_GAMMA] = s["gamma"]
        head[P_PCR] = (2.0 / (s["gamma"] + 1.0)) ** (s["gamma"] / (s["gamma"] - 1.0))
        head[P_THR_C0:P_THR_C3 + 1] = s["throttle_area_poly_m2"]
        head[P_THR_AMIN] = s["throttle_area_min_m2"]
        head[P_TAU_THR] = s["throttle_time_constant_s"]
        head[P_RATE_THR] = s["throttle_rate_limit_deg_per_s"]
        head[P_TAU_ICL] = s["icl_time_constant_s"]
        head[P_RATE_ICL] = s["icl_rate_limit_deg_per_s"]
        head[P_TAU_ECL] = s["ecl_time_constant_s"]
        head[P_RATE_ECL] = s["ecl_rate_limit_deg_per_s"]
        head[P_CMV_RATE] = 1.0 / s["cmv_switching_time_s"]
        head[P_INERTIA] = inertia
        head[P_LOAD_KIND] = load_kind
        head[P_LOAD_C2] = load_c2
        head[P_N_CYL] = s["n_cylinders"]
        head[P_FUEL_AIR] = s["fuel_air_ratio"]
        head[P_N_SUB] = s.get("n_sub", 2)
        blocks = []
        off = P_HEAD
        for key, idx in (("air", P_NET_AIR), ("torque", P_NET_TQ), ("residual", P_NET_XRES),
                         ("bsfc", P_NET_BSFC), ("nox", P_NET_NOX)):
            head[idx] = off
            blocks.append(self.networks[key])
            off += self.networks[key].size
            h = self.networks[key][1:3]
            if h[0] > 64 or self.networks[key][0] > 6:
                raise bad("networks", f"{key} {int(h[0])}-{int(h[1])}",
                          "at most 6 inputs and 64 neurons in the first hidden layer")
        return np.concatenate([head, *blocks])

    def parameters(self, load=None, sections=None) -> np.ndarray:
        """The parameter vector for a load (default: dynamometer)."""
        from enginecal.sim.transient import Dynamometer, TorqueLoad, VehicleLoad

        inertia = self.scalars["engine_inertia_kg_m2"]
        if load is None or isinstance(load, Dynamometer):
            return self._pack(LOAD_DYNO, 0.0, inertia)
        if isinstance(load, TorqueLoad):
            return self._pack(LOAD_FREE, 0.0, inertia + load.extra_inertia_kg_m2)
        if isinstance(load, VehicleLoad):
            v = sections.vehicle
            d = sections.driveline
            i = d.overall_ratio(load.gear)
            rw = v.wheel_radius_m
            c2 = (0.5 * v.air_density_kg_per_m3 * v.drag_coefficient * v.frontal_area_m2
                  * (rw / i) ** 2 * rw / (i * d.efficiency))
            return self._pack(LOAD_FREE, c2, load.inertia_kg_m2(sections))
        raise bad("load", type(load).__name__, "Dynamometer, TorqueLoad or VehicleLoad")

    # ---------------------------------------------------------------- numeric form
    def step(self, x, u, p: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One cycle with the compiled form: (x_next, y)."""
        xs = np.zeros((2, N_X))
        ys = np.zeros((1, N_Y))
        _step_many(self.p if p is None else p, np.asarray(x, dtype=float),
                   np.asarray(u, dtype=float), 1, xs, ys)
        return xs[1], ys[0]

    def simulate(self, x0, u, n_cycles: int, p: np.ndarray | None = None):
        """``n_cycles`` cycles with u held: states (n+1, N_X), outputs (n, N_Y)."""
        xs = np.zeros((n_cycles + 1, N_X))
        ys = np.zeros((n_cycles, N_Y))
        _step_many(self.p if p is None else p, np.asarray(x0, dtype=float),
                   np.asarray(u, dtype=float), int(n_cycles), xs, ys)
        return xs, ys

    def steady_state(self, rpm: float, throttle_deg: float, icl_atdc: float, ecl_btdc: float,
                     spark_btdc: float, cmv: float = 0.0) -> np.ndarray:
        """The state at which the manifold is in equilibrium (ṁ_thr = ṁ_cyl), dynamometer."""
        from scipy.optimize import brentq

        p = self.p
        work = np.zeros(WORK_SIZE)
        f = _NUMBA["_throttle_flow"]
        net = _NUMBA["_net"]

        def balance(pm):
            mc = net(p, int(p[P_NET_AIR]), rpm, pm * 1e-3, icl_atdc, ecl_btdc, cmv, 0.0,
                     work) / 3600.0
            return f(p, throttle_deg, pm) - mc

        p0 = self.scalars["p_amb_pa"]
        lo, hi = 0.1 * p0, 0.9999 * p0
        b_lo, b_hi = balance(lo), balance(hi)
        if b_lo <= 0.0:  # the cylinders draw more than the throttle passes even at 10 % p_0
            pm = lo
        elif b_hi >= 0.0:  # the throttle passes more than the cylinders draw at p_0
            pm = hi
        else:
            pm = brentq(balance, lo, hi, xtol=1e-6)
        return np.array([pm, throttle_deg, icl_atdc, ecl_btdc, cmv, rpm])

    # ---------------------------------------------------------------- symbolic form
    def casadi_function(self, p: np.ndarray | None = None):
        """``casadi.Function('com_cycle', [x, u], [x_next, y])`` of the same cycle map (SX)."""
        import casadi as ca

        ns = {"tanh": ca.tanh, "sqrt": ca.sqrt, "fmin": ca.fmin, "fmax": ca.fmax, "exp": ca.exp,
              "log": ca.log, "fabs": ca.fabs,
              **{k: v for k, v in globals().items()
                 if k.startswith("P_") or k in ("LOAD_DYNO", "SDIRK_GAMMA", "PR_LIN")}}
        forms = _instantiate(ns)
        x = ca.SX.sym("x", N_X)
        u = ca.SX.sym("u", N_U)
        x_next = ca.SX.zeros(N_X)
        y = ca.SX.zeros(N_Y)
        scratch = [ca.SX.zeros(n) for n in (4, 5, WORK_SIZE)]
        forms["_cycle_map"](self.p if p is None else p, x, u, x_next, y, *scratch)
        return ca.Function("com_cycle", [x, u], [x_next, y], ["x", "u"], ["x_next", "y"])

    # ---------------------------------------------------------------- files
    def to_dict(self) -> dict:
        """JSON-ready content (scalars, network blocks, fit info)."""
        return {"scalars": self.scalars,
                "networks": {k: v.tolist() for k, v in self.networks.items()},
                "info": self.info}

    def save(self, path) -> Path:
        """Write the COM as a JSON artifact (atomic)."""
        from enginecal.io import json_safe, write_json

        return write_json(path, json_safe(self.to_dict()), format="enginecal.control.com",
                          version=1)

    def plant(self, start, load=None, sections=None):
        """A cycle-by-cycle plant (:class:`enginecal.control.com_plant.ComPlant`)."""
        from enginecal.control.com_plant import ComPlant

        return ComPlant(self, start, load, sections)


def load_com(path=None) -> ControlOrientedModel:
    """A saved COM (default: the bundled one of the default engine).

    Parameters
    ----------
    path : path-like, optional
        A JSON file written by :meth:`ControlOrientedModel.save` (header ``format =
        "enginecal.control.com"``); None for the bundled COM of the 2.4 L I4.

    Returns
    -------
    ControlOrientedModel
        The model, ready to :meth:`~ControlOrientedModel.step`.

    Raises
    ------
    EnginecalError
        One line (field ``com``): a missing, unreadable or foreign file, a wrong header, an
        incomplete COM.

    The bundled COM is checked in tests/control/test_com_forms.py (it loads and agrees with
    its CasADi form) and tests/control/test_com_validation.py (against the high-fidelity
    transient engine, docs/design.md §6.7).

    Examples
    --------
    >>> import enginecal as ec
    >>> com = ec.load_com()
    >>> int(com.scalars["n_cylinders"]), round(com.scalars["p_amb_pa"])
    (4, 101325)
    >>> try:
    ...     ec.load_com("no_such_com.json")
    ... except ec.EnginecalError as err:
    ...     print(err.field)
    com
    """
    from enginecal.io import read_json

    if path is None:
        from importlib import resources

        path = Path(str(resources.files("enginecal.control") / "data" / DEFAULT_COM_FILE))
        if not path.exists():
            raise bad("com", str(path), "the bundled COM is missing: run "
                      "scripts/build_com_data.py (or 'enginecal com build')")
    d = read_json(path, "com", format="enginecal.control.com")
    try:
        return ControlOrientedModel(d["scalars"], d["networks"], d.get("info"))
    except (KeyError, TypeError, ValueError) as exc:
        raise bad("com", str(path), f"not a complete COM file ({exc})") from None
