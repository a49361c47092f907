"""Numba kernel of the closed-valve two-zone quasi-dimensional cylinder (IVC → EVO).

This module holds only the compiled inner loop; the user-facing API, the documentation of the
model and its validation live in :mod:`enginecal.sim.cylinder`. It is hand-written (rather than
calling a library ODE solver) because one cycle needs ~5000 right-hand-side evaluations with an
algebraic two-zone state solve inside each, and scipy's solve_ivp costs ~50 µs per call in
Python overhead alone; the compiled fixed-step RK4 here does a whole cycle in a few milliseconds.

State vector ``y`` (SI):

====  =====================================================================
0     U    total internal energy of the cylinder charge, absolute datum [J]
1     s_u  specific entropy of the unburned zone, s0(T_u) − R_u ln(p/p_ref) [J/(kg K)]
2     m_b  burned mass [kg]
3     m_e  mass entrained into the flame envelope [kg]
4     K    mean-flow kinetic energy (2-6) [J]
5     k    turbulent kinetic energy (2-7) [J]
6     n_NO moles of NO in the burned zone [mol]
7     W    work done by the gas on the piston, ∫ p dV [J]
8     Q    heat lost to the walls, ∫ Q̇ dt [J]
====  =====================================================================
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from enginecal.physics.flame_geometry import flame_radius_area
from enginecal.physics.flame_speed import laminar_flame_speed_m_per_s
from enginecal.physics.heat_transfer import (
    woschni_coefficient_w_per_m2_k,
    woschni_velocity_m_per_s,
)
from enginecal.physics.kinematics import (
    cylinder_dvdtheta_m3_per_rad,
    cylinder_volume_m3,
    piston_displacement_m,
)
from enginecal.physics.nox import zeldovich_no_rate_mol_per_m3_s
from enginecal.physics.thermo import (
    ILNX_H,
    ILNX_NO,
    ILNX_O,
    ILNX_OH,
    IX_N2,
    burned_props,
    burned_u_r,
    nasa7_cp_mass,
    nasa7_s0_mass,
    nasa7_t_from_u,
    nasa7_u_mass,
)
from enginecal.physics.turbulence import (
    integral_scale_m,
    sutherland_viscosity_pa_s,
    taylor_microscale_m,
)

#: Sources (relative to the enginecal package) whose numba functions and constants this
#: module's compiled kernels (run_kernel) inline. numba's ``cache=True`` keys a cached kernel
#: on its own file's contents only: after an edit of one of these alone it would load the
#: stale kernel. ``NUMBA_DEPENDENCY_SHA256`` is their hash
#: (`enginecal.cache.numba_dependency_hash`); tests/sim/test_kernel_caches.py fails until it
#: is updated (``python scripts/update_numba_hashes.py``), and updating it (an edit of this
#: file) makes numba compile afresh.
NUMBA_DEPENDENCIES = ("constants.py", "physics/flame_geometry.py", "physics/flame_speed.py",
                       "physics/heat_transfer.py", "physics/kinematics.py", "physics/nox.py",
                       "physics/thermo.py", "physics/turbulence.py")
NUMBA_DEPENDENCY_SHA256 = "ee65f4bc8df0b77ec018361cda7c41ecb5b5e02323816f0935b6716e67e84751"

N_STATE = 9
IY_U, IY_SU, IY_MB, IY_ME, IY_KM, IY_KT, IY_NO, IY_W, IY_Q = range(N_STATE)

# Scalar parameters, packed into one float64 array (see cylinder.py::_pack_parameters).
(
    P_BORE,
    P_STROKE,
    P_ROD,
    P_CR,
    P_RPM,
    P_THETA0,
    P_STEP,
    P_NSTEPS,
    P_THETA_SPARK,
    P_COMBUSTION,
    P_HEAT,
    P_FIXED_VOLUME,
    P_MASS,
    P_XRES,
    P_PHI,
    P_R_U,
    P_TMID_U,
    P_PREF,
    P_CBETA,
    P_CM,
    P_KERNEL_R,
    P_SL_BM,
    P_SL_BPHI,
    P_SL_PHIM,
    P_SL_A0,
    P_SL_A1,
    P_SL_B0,
    P_SL_B1,
    P_SL_DC,
    P_SL_DE,
    P_WO_C1,
    P_WO_TEXP,
    P_WO_C2,
    P_WO_C3,
    P_WO_NMOT,
    P_TW_HEAD,
    P_TW_LINER,
    P_TW_PISTON,
    P_A_HEAD,
    P_A_PISTON,
    P_DECK,
    P_P_REF0,
    P_T_REF0,
    P_V_REF0,
    P_NO_FREEZE_T,
    P_UPRIME_FACTOR,
) = range(46)
N_PAR = 46

# Recorded traces, one row per output angle.
(
    O_THETA,
    O_P,
    O_V,
    O_TU,
    O_TB,
    O_XB,
    O_XE,
    O_UPRIME,
    O_RF,
    O_AF,
    O_SL,
    O_Q,
    O_W,
    O_NO,
    O_U,
    O_TAYLOR,
) = range(16)
N_OUT = 16

# Scratch "algebraic state" kept between calls (warm start) and diagnostics of the last call.
A_P, A_TB, A_TU, A_RB, A_SPARKED, A_UP0, A_L0, A_RHOU0, A_RF, A_AF, A_SL, A_UPRIME, A_LT = range(13)
N_ALG = 13


@njit(cache=True, _nrt=False)
def _solve_state(y, vol, par, ucoef, bdata, bgrid, alg):
    """Algebraic two-zone state: given U, s_u, m_b and V find p, T_u, T_b [Pa, K, K].

    Newton on (volume constraint, energy) with the isentropic T_u(p; s_u); ∂/∂p of the burned
    properties is neglected in the Jacobian only (a quasi-Newton step; the residuals are exact).
    Single-zone (m_b == 0): T from U, p = m R T / V.
    """
    m = par[P_MASS]
    r_u = par[P_R_U]
    tmid = par[P_TMID_U]
    pref = par[P_PREF]
    m_b = y[IY_MB]
    u_tot = y[IY_U]
    if m_b <= 0.0:
        t = nasa7_t_from_u(ucoef, tmid, r_u, u_tot / m, alg[A_TU])
        alg[A_TU] = t
        alg[A_P] = m * r_u * t / vol
        alg[A_RB] = r_u
        return
    m_u = m - m_b
    s_u = y[IY_SU]
    p = alg[A_P]
    t_b = alg[A_TB]
    t_u = alg[A_TU]
    t0 = bgrid[0]
    dt = bgrid[1]
    nt = int(bgrid[2])
    lnp0 = bgrid[3]
    dlnp = bgrid[4]
    npp = int(bgrid[5])
    r_b = r_u
    # Newton on x = (p, T_u, T_b), x ← x − δ with J δ = F: F1 volume, F2 energy, F3 unburned
    # entropy. F3's linearisation gives δT_u = (T_u/c_p,u)(F3 + R_u δp/p), leaving a 2×2 system.
    for _ in range(30):
        u_u = nasa7_u_mass(ucoef, tmid, r_u, t_u)
        cp_u = nasa7_cp_mass(ucoef, tmid, r_u, t_u)
        s0_u = nasa7_s0_mass(ucoef, tmid, r_u, t_u)
        u_b, r_b, dub, drb = burned_u_r(bdata, t0, dt, nt, lnp0, dlnp, npp, t_b, p)
        f1 = m_u * r_u * t_u + m_b * r_b * t_b - p * vol
        f2 = m_u * u_u + m_b * u_b - u_tot
        f3 = s0_u - r_u * math.log(p / pref) - s_u
        a = t_u / cp_u  # δT_u = a (R_u δp / p − f3)
        cv_u = cp_u - r_u
        j11 = m_u * r_u * a * r_u / p - vol
        j12 = m_b * (r_b + t_b * drb)
        j21 = m_u * cv_u * a * r_u / p
        j22 = m_b * dub
        g1 = f1 - m_u * r_u * a * f3
        g2 = f2 - m_u * cv_u * a * f3
        det = j11 * j22 - j12 * j21
        dp = (g1 * j22 - j12 * g2) / det
        dtb = (j11 * g2 - j21 * g1) / det
        # Damped step keeps p and T_b positive on the first iterations after ignition.
        if dp > 0.5 * p:
            dp = 0.5 * p
        elif dp < -0.5 * p:
            dp = -0.5 * p
        if dtb > 500.0:
            dtb = 500.0
        elif dtb < -500.0:
            dtb = -500.0
        dtu = a * (f3 + r_u * dp / p)
        p -= dp
        t_b -= dtb
        t_u -= dtu
        if abs(dp) < 1e-11 * p and abs(dtb) < 1e-8 * t_b and abs(dtu) < 1e-8 * t_u:
            break
    alg[A_P] = p
    alg[A_TB] = t_b
    alg[A_TU] = t_u
    alg[A_RB] = r_b


@njit(cache=True, _nrt=False)
def _volume(theta_deg, par):
    if par[P_FIXED_VOLUME] > 0.5:
        theta_deg = par[P_THETA0]
    th = math.radians(theta_deg)
    return cylinder_volume_m3(th, par[P_BORE], par[P_STROKE], par[P_ROD], par[P_CR])


@njit(cache=True, _nrt=False)
def _rhs(theta_deg, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg, props, dy):
    """Derivatives of the state per degree crank angle [unit/deg CA]."""
    bore = par[P_BORE]
    stroke = par[P_STROKE]
    rod = par[P_ROD]
    th = math.radians(theta_deg)
    fixed = par[P_FIXED_VOLUME] > 0.5
    if fixed:
        th = math.radians(par[P_THETA0])
    vol = cylinder_volume_m3(th, bore, stroke, rod, par[P_CR])
    dv_dth = 0.0 if fixed else cylinder_dvdtheta_m3_per_rad(th, bore, stroke, rod, par[P_CR])
    x_p = piston_displacement_m(th, stroke, rod)
    omega = par[P_RPM] * 2.0 * math.pi / 60.0  # [rad/s]
    dt_dth = math.pi / 180.0 / omega  # [s/deg]
    dv_dt = dv_dth * omega  # [m3/s]

    _solve_state(y, vol, par, ucoef, bdata, bgrid, alg)
    p = alg[A_P]
    t_u = alg[A_TU]
    m = par[P_MASS]
    m_b = y[IY_MB]
    m_u = m - m_b
    r_u = par[P_R_U]
    sparked = alg[A_SPARKED] > 0.5
    two_zone = m_b > 0.0
    t_b = alg[A_TB] if two_zone else t_u
    r_b = alg[A_RB]
    v_b = m_b * r_b * t_b / p if two_zone else 0.0
    rho_u = p / (r_u * t_u)

    # --- turbulence: K–k cascade (2-4)–(2-10) before spark, rapid distortion (2-11, 2-12) after
    k_mean = max(y[IY_KM], 0.0)
    k_turb = max(y[IY_KT], 1e-300)
    if sparked:
        ratio = (rho_u / alg[A_RHOU0]) ** (1.0 / 3.0)
        u_prime = par[P_CM] * alg[A_UP0] * ratio
        l_int = alg[A_L0] / ratio
        dk_mean = 0.0
        dk_turb = 0.0
    else:
        l_int = integral_scale_m(vol, bore)
        u_prime = math.sqrt(2.0 * k_turb / (3.0 * m))
        prod = 0.3307 * par[P_CBETA] * (k_mean / l_int) * math.sqrt(k_turb / m)
        eps = u_prime**3 / l_int
        dk_mean = -prod
        dk_turb = prod - m * eps
    alg[A_UPRIME] = u_prime
    alg[A_LT] = l_int

    # --- heat transfer, Woschni, split between the zones by volume fraction
    q_u = 0.0
    q_b = 0.0
    if par[P_HEAT] > 0.5:
        sp = 2.0 * stroke * par[P_RPM] / 60.0
        p_mot = par[P_P_REF0] * (par[P_V_REF0] / vol) ** par[P_WO_NMOT]
        c3 = par[P_WO_C3] if two_zone else 0.0
        vd = math.pi * 0.25 * bore * bore * stroke
        w = woschni_velocity_m_per_s(
            sp, par[P_WO_C2], c3, vd, par[P_T_REF0], par[P_P_REF0], par[P_V_REF0], p, p_mot
        )
        t_mean = p * vol / (m_u * r_u + m_b * r_b)
        h = woschni_coefficient_w_per_m2_k(p, t_mean, bore, w, par[P_WO_C1], par[P_WO_TEXP])
        a_liner = math.pi * bore * (par[P_DECK] + x_p)
        a_h = par[P_A_HEAD]
        a_p = par[P_A_PISTON]
        fb = v_b / vol
        if two_zone:
            q_b = h * fb * (
                a_h * (t_b - par[P_TW_HEAD])
                + a_liner * (t_b - par[P_TW_LINER])
                + a_p * (t_b - par[P_TW_PISTON])
            )
        q_u = h * (1.0 - fb) * (
            a_h * (t_u - par[P_TW_HEAD])
            + a_liner * (t_u - par[P_TW_LINER])
            + a_p * (t_u - par[P_TW_PISTON])
        )

    # --- entrainment and burn-up (2-1)–(2-3)
    dm_e = 0.0
    dm_b = 0.0
    dn_no = 0.0
    if two_zone:
        s_l = laminar_flame_speed_m_per_s(
            t_u,
            p,
            par[P_PHI],
            par[P_XRES],
            par[P_SL_BM],
            par[P_SL_BPHI],
            par[P_SL_PHIM],
            par[P_SL_A0],
            par[P_SL_A1],
            par[P_SL_B0],
            par[P_SL_B1],
            par[P_SL_DC],
            par[P_SL_DE],
        )
        s_l = max(s_l, 1e-4)
        m_e = y[IY_ME]
        v_f = v_b + max(m_e - m_b, 0.0) / rho_u
        # Normalise to the table's own chamber volume so that V_f = V maps exactly to a fully
        # enflamed chamber (the plug body and the quadrature make the two differ by << 1 %).
        j = (x_p - fgrid[3]) / fgrid[4]
        n_xp = int(fgrid[5])
        j0 = min(max(int(j), 0), n_xp - 2)
        wj = min(max(j - j0, 0.0), 1.0)
        n_r = int(fgrid[2])
        v_tab = (1.0 - wj) * ftab_v[n_r - 1, j0] + wj * ftab_v[n_r - 1, j0 + 1]
        r_f, a_f = flame_radius_area(
            fgrid[0], fgrid[1], n_r, fgrid[3], fgrid[4], n_xp, ftab_v, ftab_a, x_p,
            v_f / vol * v_tab,
        )
        if m_e < m:
            dm_e = rho_u * a_f * (u_prime + s_l)
        nu = sutherland_viscosity_pa_s(t_u) / rho_u
        lam = taylor_microscale_m(l_int, u_prime, nu)
        tau_b = lam / s_l
        dm_b = max(m_e - m_b, 0.0) / tau_b
        alg[A_RF] = r_f
        alg[A_AF] = a_f
        alg[A_SL] = s_l
        # --- NO in the burned zone, extended Zeldovich with equilibrium O, OH, H, N2
        if t_b > par[P_NO_FREEZE_T]:
            burned_props(
                bdata, bgrid[0], bgrid[1], int(bgrid[2]), bgrid[3], bgrid[4], int(bgrid[5]),
                t_b, p, props,
            )
            c_no = max(y[IY_NO], 0.0) / v_b
            rate = zeldovich_no_rate_mol_per_m3_s(
                t_b, p, props[ILNX_O], props[ILNX_OH], props[ILNX_H], props[IX_N2],
                props[ILNX_NO], c_no,
            )
            dn_no = rate * v_b

    q_tot = q_u + q_b
    dy[IY_U] = (-p * dv_dt - q_tot) * dt_dth
    dy[IY_SU] = (-q_u / (m_u * t_u)) * dt_dth if m_u > 1e-12 * m else 0.0
    dy[IY_MB] = dm_b * dt_dth
    dy[IY_ME] = dm_e * dt_dth
    dy[IY_KM] = dk_mean * dt_dth
    dy[IY_KT] = dk_turb * dt_dth
    dy[IY_NO] = dn_no * dt_dth
    dy[IY_W] = p * dv_dt * dt_dth
    dy[IY_Q] = q_tot * dt_dth


@njit(cache=True, _nrt=False)
def _rk4_step(theta, h, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg, props, k1, k2,
              k3, k4, ytmp):
    """Classical RK4 step of size h [deg]; k1 must hold the derivative at (theta, y) on entry."""
    n = y.shape[0]
    for i in range(n):
        ytmp[i] = y[i] + 0.5 * h * k1[i]
    _rhs(theta + 0.5 * h, ytmp, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg, props, k2)
    for i in range(n):
        ytmp[i] = y[i] + 0.5 * h * k2[i]
    _rhs(theta + 0.5 * h, ytmp, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg, props, k3)
    for i in range(n):
        ytmp[i] = y[i] + h * k3[i]
    _rhs(theta + h, ytmp, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg, props, k4)
    for i in range(n):
        y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    if y[IY_MB] > par[P_MASS]:
        y[IY_MB] = par[P_MASS]


@njit(cache=True, _nrt=False)
def _ignite(theta, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg):
    """Spark: freeze u', L, ρ_u for rapid distortion and create a burned kernel of radius r_k.

    The kernel is burned gas at the constant-pressure adiabatic flame temperature of the
    unburned charge, filling the enflamed volume V_f(r_k) of the flame table; its mass moves from
    the unburned to the burned zone at constant total U, so energy is conserved exactly.
    """
    vol = _volume(theta, par)
    _solve_state(y, vol, par, ucoef, bdata, bgrid, alg)
    p = alg[A_P]
    t_u = alg[A_TU]
    m = par[P_MASS]
    r_u = par[P_R_U]
    tmid = par[P_TMID_U]
    k_turb = max(y[IY_KT], 1e-300)
    alg[A_UP0] = par[P_UPRIME_FACTOR] * math.sqrt(2.0 * k_turb / (3.0 * m))
    alg[A_L0] = integral_scale_m(vol, par[P_BORE])
    alg[A_RHOU0] = p / (r_u * t_u)
    # s_u restarts from the exact current state (before spark it is carried only for continuity)
    y[IY_SU] = nasa7_s0_mass(ucoef, tmid, r_u, t_u) - r_u * math.log(p / par[P_PREF])
    # HP adiabatic flame temperature: h_b(T_b, p) = h_u(T_u)
    h_u = nasa7_u_mass(ucoef, tmid, r_u, t_u) + r_u * t_u
    t_b = 2300.0
    r_b = r_u
    for _ in range(50):
        u_b, r_b, dub, drb = burned_u_r(
            bdata, bgrid[0], bgrid[1], int(bgrid[2]), bgrid[3], bgrid[4], int(bgrid[5]), t_b, p
        )
        f = u_b + r_b * t_b - h_u
        dfdt = dub + r_b + t_b * drb
        step = f / dfdt
        t_b -= step
        if abs(step) < 1e-9 * t_b:
            break
    th = math.radians(par[P_THETA0] if par[P_FIXED_VOLUME] > 0.5 else theta)
    x_p = piston_displacement_m(th, par[P_STROKE], par[P_ROD])
    # enflamed volume of the kernel sphere, truncated by the chamber (table, at r = r_k)
    n_r = int(fgrid[2])
    n_xp = int(fgrid[5])
    v_k = _table_volume_at_radius(par[P_KERNEL_R], x_p, fgrid, ftab_v, n_r, n_xp)
    m_b0 = p * v_k / (r_b * t_b)
    y[IY_MB] = m_b0
    y[IY_ME] = m_b0
    alg[A_TB] = t_b
    alg[A_SPARKED] = 1.0


@njit(cache=True, _nrt=False)
def _table_volume_at_radius(r, x_p, fgrid, ftab_v, n_r, n_xp):
    i = (r - fgrid[0]) / fgrid[1]
    i0 = min(max(int(i), 0), n_r - 2)
    wi = min(max(i - i0, 0.0), 1.0)
    j = (x_p - fgrid[3]) / fgrid[4]
    j0 = min(max(int(j), 0), n_xp - 2)
    wj = min(max(j - j0, 0.0), 1.0)
    v0 = (1.0 - wi) * ftab_v[i0, j0] + wi * ftab_v[i0 + 1, j0]
    v1 = (1.0 - wi) * ftab_v[i0, j0 + 1] + wi * ftab_v[i0 + 1, j0 + 1]
    return (1.0 - wj) * v0 + wj * v1


@njit(cache=True, _nrt=False)
def _record(out, row, theta, y, par, alg):
    m = par[P_MASS]
    out[row, O_THETA] = theta
    out[row, O_P] = alg[A_P]
    out[row, O_V] = _volume(theta, par)
    out[row, O_TU] = alg[A_TU]
    out[row, O_TB] = alg[A_TB] if y[IY_MB] > 0.0 else np.nan
    out[row, O_XB] = y[IY_MB] / m
    out[row, O_XE] = y[IY_ME] / m
    out[row, O_UPRIME] = alg[A_UPRIME]
    out[row, O_RF] = alg[A_RF]
    out[row, O_AF] = alg[A_AF]
    out[row, O_SL] = alg[A_SL]
    out[row, O_Q] = y[IY_Q]
    out[row, O_W] = y[IY_W]
    out[row, O_NO] = y[IY_NO]
    out[row, O_U] = y[IY_U]
    out[row, O_TAYLOR] = alg[A_LT]


@njit(cache=True)
def run_kernel(y0, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, t_guess):
    """Integrate from θ0 over n steps of fixed size (RK4); the spark splits its step exactly.

    Returns (trace array [n+1, N_OUT], final state y).
    """
    n = int(par[P_NSTEPS])
    h = par[P_STEP]
    theta = par[P_THETA0]
    y = y0.copy()
    alg = np.zeros(N_ALG)
    alg[A_TU] = t_guess
    alg[A_TB] = 2000.0
    alg[A_P] = 1e5
    props = np.zeros(16)
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    ytmp = np.empty(N_STATE)
    out = np.empty((n + 1, N_OUT))
    combustion = par[P_COMBUSTION] > 0.5
    theta_s = par[P_THETA_SPARK]
    _rhs(theta, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg, props, k1)
    _record(out, 0, theta, y, par, alg)
    for i in range(n):
        th_end = par[P_THETA0] + (i + 1) * h
        if combustion and alg[A_SPARKED] < 0.5 and theta <= theta_s < th_end:
            h1 = theta_s - theta
            if h1 > 1e-12:
                _rk4_step(theta, h1, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg,
                          props, k1, k2, k3, k4, ytmp)
            _ignite(theta_s, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg)
            _rhs(theta_s, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg, props, k1)
            h2 = th_end - theta_s
            if h2 > 1e-12:
                _rk4_step(theta_s, h2, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg,
                          props, k1, k2, k3, k4, ytmp)
        else:
            _rk4_step(theta, h, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg, props,
                      k1, k2, k3, k4, ytmp)
        theta = th_end
        # The derivative at the step's end is both the trace's diagnostics and the next k1.
        _rhs(theta, y, par, ucoef, bdata, bgrid, ftab_v, ftab_a, fgrid, alg, props, k1)
        _record(out, i + 1, theta, y, par, alg)
    return out, y


@njit(cache=True)
def _induction_rates(theta_deg, kk, par_i, th_tab, a_tab, out):
    """K–k rates (2-4), (2-5) during induction, per degree; see `induction_turbulence`."""
    bore = par_i[0]
    stroke = par_i[1]
    rod = par_i[2]
    cr = par_i[3]
    omega = par_i[4] * 2.0 * math.pi / 60.0
    rho = par_i[5]
    c_sound = par_i[6]
    th = math.radians(theta_deg)
    vol = cylinder_volume_m3(th, bore, stroke, rod, cr)
    dv_dt = cylinder_dvdtheta_m3_per_rad(th, bore, stroke, rod, cr) * omega
    m = rho * vol
    a_eff = np.interp(theta_deg, th_tab, a_tab)
    m_in = rho * dv_dt if dv_dt > 0.0 else 0.0
    m_out = -rho * dv_dt if dv_dt < 0.0 else 0.0
    v_in = c_sound
    if a_eff > 0.0:
        v_in = min(dv_dt / a_eff, c_sound) if dv_dt > 0.0 else 0.0
    k_mean = max(kk[0], 0.0)
    k_turb = max(kk[1], 1e-300)
    l_int = integral_scale_m(vol, bore)
    u_prime = math.sqrt(2.0 * k_turb / (3.0 * m))
    prod = 0.3307 * par_i[7] * (k_mean / l_int) * math.sqrt(k_turb / m)
    eps = u_prime**3 / l_int
    dt_dth = math.pi / 180.0 / omega
    out[0] = (0.5 * m_in * v_in * v_in - prod - k_mean * m_out / m) * dt_dth
    out[1] = (prod - m * eps - k_turb * m_out / m) * dt_dth


@njit(cache=True)
def induction_turbulence(theta_open, theta_close, step, par_i, th_tab, a_tab):
    """Mean-flow and turbulent kinetic energy at IVC from the K–k cascade over induction.

    Integrates (2-4), (2-5) from intake opening to IVC (RK2, fixed step [deg]) with the valve
    jet as the only source: quasi-steady, constant-density induction, ṁ_in = ρ dV/dt while the
    piston descends (backflow ṁ_out = ρ|dV/dt| after BDC removes K and k in proportion), jet
    velocity v_in = (dV/dt)/A_eff(L(θ)) capped at the speed of sound. Returns (U, u') at IVC
    [m/s], with K = m U²/2 and k = 3 m u'²/2.

    par_i = [bore, stroke, rod, cr, rpm, rho, c_sound, c_beta]; (th_tab, a_tab) = the intake
    valves' effective flow area C_D·A [m²] against crank angle [deg] (linear interpolation).
    """
    kk = np.zeros(2)
    kk[1] = 1e-9 * par_i[5] * cylinder_volume_m3(0.0, par_i[0], par_i[1], par_i[2], par_i[3])
    k1 = np.empty(2)
    k2 = np.empty(2)
    tmp = np.empty(2)
    n = int(math.ceil((theta_close - theta_open) / step))  # noqa: RUF046 (numba typing)
    h = (theta_close - theta_open) / n
    th = theta_open
    for _ in range(n):
        _induction_rates(th, kk, par_i, th_tab, a_tab, k1)
        tmp[0] = kk[0] + 0.5 * h * k1[0]
        tmp[1] = kk[1] + 0.5 * h * k1[1]
        _induction_rates(th + 0.5 * h, tmp, par_i, th_tab, a_tab, k2)
        kk[0] += h * k2[0]
        kk[1] += h * k2[1]
        th += h
    m = par_i[5] * cylinder_volume_m3(math.radians(theta_close), par_i[0], par_i[1], par_i[2],
                                      par_i[3])
    return math.sqrt(2.0 * max(kk[0], 0.0) / m), math.sqrt(2.0 * max(kk[1], 0.0) / (3.0 * m))
