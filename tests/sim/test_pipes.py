"""Pipe physics of enginecal.sim.gasdyn: acoustics, wall friction, wall heat, pipe joints."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.optimize import brentq

from enginecal.physics.turbulence import sutherland_viscosity_pa_s
from enginecal.sim import gasdyn as G

R_AIR, G_AIR = 287.05, 1.4
AIR = G.perfect_gas(R_AIR, G_AIR)
CP_AIR = G_AIR * R_AIR / (G_AIR - 1.0)


def _settle(net, st, t_end, n_fixed=1000):
    """Run to t_end, then n_fixed steps at one fixed Δt.

    MUSCL–Hancock's discrete steady state depends (weakly) on Δt, so steps at the varying CFL
    step leave a ~1e-5 jitter in steady flows; a fixed Δt lets them converge to round-off.
    """
    G.run_until(net, st, t_end)
    dt = G.time_step_s(net, st)
    for _ in range(n_fixed):
        G.step(net, st, dt)


# ---------------------------------------------------------------- acoustics
def test_open_closed_pipe_rings_at_quarter_wave_frequency():
    length, t_gas, p_amb = 1.0, 300.0, 101325.0
    b = G.NetworkBuilder(AIR)
    k = b.add_pipe(length, 100, 0.04, friction=0.0, t_k=t_gas, p_pa=p_amb)
    b.add_open_end(k, 0, p_amb_pa=p_amb, t_amb_k=t_gas)
    b.add_closed_end(k, 1)
    net, st = b.build()
    x = net.cell_x_m
    G.set_pipe_state(net, st, k, p_amb * (1.0 + 0.01 * np.sin(0.5 * math.pi * x / length)), t_gas)
    t, prim = G.run_recording(net, st, 0.15, [net.end_cell(k, 1)])
    p = prim[:, 0, 2] - p_amb
    i = np.flatnonzero(np.sign(p[:-1]) * np.sign(p[1:]) < 0.0)
    t_zero = t[i] - p[i] * (t[i + 1] - t[i]) / (p[i + 1] - p[i])
    f_measured = 1.0 / (2.0 * np.mean(np.diff(t_zero)))
    f_expected = math.sqrt(G_AIR * R_AIR * t_gas) / (4.0 * length)
    assert len(t_zero) >= 20
    assert f_measured == pytest.approx(f_expected, rel=0.02)


def test_unblocked_joint_is_a_plain_pipe_continuation():
    """Two pipes joined by connect_pipes with default (infinite) areas = one pipe."""
    def build(split):
        b = G.NetworkBuilder(AIR)
        if split:
            a = b.add_pipe(0.5, 50, 0.04, friction=0.0)
            c = b.add_pipe(0.5, 50, 0.04, friction=0.0)
            b.add_closed_end(a, 0)
            b.connect_pipes(a, 1, c, 0)
            b.add_closed_end(c, 1)
        else:
            a = b.add_pipe(1.0, 100, 0.04, friction=0.0)
            b.add_closed_end(a, 0)
            b.add_closed_end(a, 1)
        net, st = b.build()
        x = net.cell_x_m + np.where(np.arange(net.n_cells) >= 50, 0.5 if split else 0.0, 0.0)
        st.q[:] = G._conserved(net.gas, 1e5 * (1 + 0.05 * np.exp(-(((x - 0.25) / 0.03) ** 2))),
                               300.0, 0.0, 0.0)
        G.run_until(net, st, 0.5 / 347.0 * 1.5)  # the right-going half is well past x = 0.5
        return G.cell_primitives(net.gas, st.q)[:, 2]
    p_one, p_two = build(False), build(True)
    assert np.abs(p_two - p_one).max() < 0.02 * 0.05 * 1e5  # < 2 % of the pulse amplitude


# ---------------------------------------------------------------- wall friction
def _colebrook_fanning(re, rel):
    g = lambda lam: 1 / math.sqrt(lam) + 2 * math.log10(rel / 3.7 + 2.51 / (re * math.sqrt(lam)))  # noqa: E731
    return brentq(g, 1e-4, 1.0, xtol=1e-14) / 4.0


@pytest.mark.parametrize("rel", [0.0, 1e-4, 1e-3, 1e-2])
@pytest.mark.parametrize("re", [5e3, 1e4, 3e4, 2e5, 1e6, 1e8])
def test_fanning_factor_matches_colebrook_white(re, rel):
    tol = 0.015 if (re >= 3e4 and rel <= 1e-3) else 0.03
    assert G.fanning_friction_factor(re, rel) == pytest.approx(_colebrook_fanning(re, rel),
                                                               rel=tol)


def test_fanning_factor_laminar_is_hagen_poiseuille():
    mu, d, u, rho = 1.85e-5, 4e-3, 3.0, 1.2
    re = rho * u * d / mu
    assert re < G.RE_LAMINAR
    dpdx = 2.0 * G.fanning_friction_factor(re, 1e-3) * rho * u * u / d
    assert dpdx == pytest.approx(32.0 * mu * u / d**2, rel=1e-14)
    assert G.fanning_friction_factor(0.0, 0.0) == 0.0


def _steady_pipe(d, p_in, p_out, length=1.0, n=50, t_wall=None, heat="none", friction=1.0,
                 t_end=0.4):
    b = G.NetworkBuilder(AIR)
    v_in = b.add_volume(1.0, p_pa=p_in, t_k=300.0, fixed=True)
    v_out = b.add_volume(1.0, p_pa=p_out, t_k=300.0, fixed=True)
    k = b.add_pipe(length, n, d, friction=friction, heat=heat,
                   t_wall_k=300.0 if t_wall is None else t_wall, p_pa=0.5 * (p_in + p_out))
    b.connect_pipe_volume(k, 0, v_in)
    b.connect_pipe_volume(k, 1, v_out)
    net, st = b.build()
    _settle(net, st, t_end)
    return net, st, k


@pytest.mark.parametrize("d, dp, laminar", [(0.02, 5e3, False), (0.004, 150.0, True)])
def test_steady_pipe_flow_momentum_balance_matches_friction_factor(d, dp, laminar):
    net, st, k = _steady_pipe(d, 1e5 + dp, 1e5, t_end=0.3 if not laminar else 0.6)
    w = G.pipe_primitives(net, st, k)
    rho, u, p, t = w["rho_kg_per_m3"], w["u_m_per_s"], w["p_pa"], w["t_k"]
    dx = net.pipe_dx_m[k]
    mid = slice(10, 40)
    # steady momentum: d(p + ρu²)/dx = −2 f ρ u|u|/D (constant area)
    flux = p + rho * u * u
    grad = (flux[2:] - flux[:-2]) / (2.0 * dx)
    mu = np.array([sutherland_viscosity_pa_s(ti) for ti in t])
    re = rho * np.abs(u) * d / mu
    f = np.array([G.fanning_friction_factor(r_, 0.0) for r_ in re])
    expected = -2.0 * f * rho * u * np.abs(u) / d
    assert np.all(u > 0.0)
    assert (re < G.RE_LAMINAR).all() == laminar
    assert np.mean(grad[mid]) == pytest.approx(np.mean(expected[1:-1][mid]), rel=0.01)
    if laminar:  # Hagen–Poiseuille directly
        assert np.mean(grad[mid]) == pytest.approx(np.mean(-32.0 * mu * u / d**2), rel=0.01)
    # mass flow is uniform (steady) and equal at both connections
    m_in, m_out = st.bc_mdot[0], -st.bc_mdot[1]
    assert m_out == pytest.approx(m_in, rel=1e-5)


# ---------------------------------------------------------------- wall heat
def test_pipe_nusselt_correlations_by_hand():
    for re in (1e4, 1e5):
        assert G.pipe_nusselt(G.HEAT_INTAKE, re, 1.0) == pytest.approx(0.0694 * re**0.75,
                                                                         rel=1e-13)
        assert G.pipe_nusselt(G.HEAT_EXHAUST_PORT, re, 1.3) == pytest.approx(
            0.1 * re**0.8 * 0.709 * 1.3**0.14, rel=1e-13)
        assert G.pipe_nusselt(G.HEAT_EXHAUST_PIPE, re, 1.0) == pytest.approx(1.6 * re**0.4,
                                                                               rel=1e-13)
    assert G.pipe_nusselt(G.HEAT_NONE, 1e5, 1.0) == 0.0
    assert G.pipe_nusselt(G.HEAT_INTAKE, 0.0, 1.0) == 0.0


@pytest.mark.parametrize("heat, kind", [("intake", 1), ("exhaust_port", 2), ("exhaust_pipe", 3)])
def test_heated_pipe_steady_energy_balance(heat, kind):
    """Steady flow: energy flux gain = ∫ 4 h (T_w − T)/D dV with h = Nu k/D, k = μ c_p/Pr.

    (Friction on: it damps the start-up waves and does no work on the gas.)"""
    d, t_wall = 0.03, 450.0
    net, st, k = _steady_pipe(d, 1.05e5, 1e5, length=0.6, n=30, t_wall=t_wall, heat=heat,
                              t_end=0.2)
    w = G.pipe_primitives(net, st, k)
    rho, u, t = w["rho_kg_per_m3"], w["u_m_per_s"], w["t_k"]
    mu = np.array([sutherland_viscosity_pa_s(ti) for ti in t])
    re = rho * np.abs(u) * d / mu
    nu = np.array([G.pipe_nusselt(kind, r_, m_ / sutherland_viscosity_pa_s(t_wall))
                   for r_, m_ in zip(re, mu, strict=True)])
    h = nu * mu * CP_AIR / G.PRANDTL / d
    q_wall = float(np.sum(4.0 * h * (t_wall - t) / d * net.cell_vol_m3[net.pipe_cells(k)]))
    e_gain = st.face_flux[net.end_face(k, 1), 2] - st.face_flux[net.end_face(k, 0), 2]
    assert q_wall > 0.0 and t[-1] > t[0]
    assert e_gain == pytest.approx(q_wall, rel=1e-5)


def test_steady_heated_pipe_temperature_matches_the_kernel():
    """The exponential approach T_w − (T_w − T_in) e^(−x/λ) of the intake wall-heat law
    against the finite-volume kernel's steady state (the inlet-duct preset of a cold start).

    The kernel's gas cools by expansion along the pipe (friction pressure drop), which the
    closed form leaves out: compared on the temperature rise, within 3 % of it."""
    d, t_wall = 0.03, 350.0
    net, st, k = _steady_pipe(d, 1.02e5, 1e5, length=0.6, n=30, t_wall=t_wall, heat="intake",
                              t_end=0.3)
    w = G.pipe_primitives(net, st, k)
    t, rho, u = w["t_k"], w["rho_kg_per_m3"], w["u_m_per_s"]
    mdot = float(st.bc_mdot[0])
    dx = net.pipe_dx_m[k]
    x = (np.arange(t.size) + 0.5) * dx
    assert mdot > 0.0 and np.all(u > 0.0)
    # the reservoir's flow enters at its stagnation temperature; the first cell is the inlet
    t_pred = G.steady_heated_pipe_temperature_k(x - x[0], mdot, float(t[0]), t_wall, d)
    rise = t[-1] - t[0]
    assert rise > 5.0
    assert np.max(np.abs(t_pred - t)) < 0.03 * rise
    # scalar in, scalar out; no flow or no heat: the inlet temperature
    assert isinstance(G.steady_heated_pipe_temperature_k(0.3, mdot, 300.0, t_wall, d), float)
    assert G.steady_heated_pipe_temperature_k(0.3, 0.0, 300.0, t_wall, d) == 300.0
    assert G.steady_heated_pipe_temperature_k(0.3, mdot, 300.0, t_wall, d, 0.0) == 300.0
    assert float(np.mean(rho * u)) * 0.25 * math.pi * d * d == pytest.approx(mdot, rel=1e-3)


# ---------------------------------------------------------------- blocked joint (orifice)
def _nozzle(cda, p0, t0, p_down, g=G_AIR, r=R_AIR):
    """Compressible orifice flow from the Mach number at the throat (independent form)."""
    pr = max(p_down / p0, (2.0 / (g + 1.0)) ** (g / (g - 1.0)))
    mach = math.sqrt(2.0 / (g - 1.0) * (pr ** (-(g - 1.0) / g) - 1.0))
    return cda * p0 / math.sqrt(r * t0) * math.sqrt(g) * mach * (
        1.0 + 0.5 * (g - 1.0) * mach * mach) ** (-(g + 1.0) / (2.0 * (g - 1.0)))


@pytest.mark.parametrize("p_res", [1.1e5, 2.5e5])  # unchoked, choked orifice
def test_blocked_joint_steady_flow_matches_orifice_formula(p_res):
    d = 0.04
    area = 0.25 * math.pi * d * d
    b = G.NetworkBuilder(AIR)
    res = b.add_volume(1.0, p_pa=p_res, t_k=300.0, fixed=True)
    up = b.add_pipe(0.3, 30, d, friction=0.0)
    dn = b.add_pipe(0.3, 30, d, friction=0.0)
    b.connect_pipe_volume(up, 0, res)
    c = b.connect_pipes(up, 1, dn, 0, 0.2 * area, 0.2 * area)
    b.add_open_end(dn, 1, p_amb_pa=1e5, t_amb_k=300.0)
    net, st = b.build()
    _settle(net, st, 0.2)
    wu = G.pipe_primitives(net, st, up)
    wd = G.pipe_primitives(net, st, dn)
    u, p, t = (wu[key][-1] for key in ("u_m_per_s", "p_pa", "t_k"))
    t0 = t + 0.5 * u * u / CP_AIR
    p0 = p * (t0 / t) ** (G_AIR / (G_AIR - 1.0))
    m_formula = _nozzle(0.2 * area, p0, t0, wd["p_pa"][0])
    assert st.bc_mdot[c] == pytest.approx(m_formula, rel=0.01)
    assert st.bc_mdot[c] == pytest.approx(st.bc_mdot[0], rel=1e-4)  # steady: same ṁ upstream
    choked = wd["p_pa"][0] / p0 < (2.0 / (G_AIR + 1.0)) ** (G_AIR / (G_AIR - 1.0))
    assert choked == (p_res > 2e5)
    if choked:
        assert st.bc_u_jet[c] == pytest.approx(math.sqrt(2 * G_AIR * R_AIR * t0 / (G_AIR + 1)),
                                               rel=1e-6)


# ---------------------------------------------------------------- throughput (measurement)
@pytest.mark.slow
@pytest.mark.timing
def test_throughput_cell_updates_per_second():
    """Prints the measured speed; fails only far below the ≥ 1e7 cell-updates/s target."""
    b = G.NetworkBuilder()
    k = b.add_pipe(3.0, 300, 0.04, heat="intake", t_wall_k=350.0)
    b.add_closed_end(k, 0)
    b.add_closed_end(k, 1)
    net, st = b.build()
    x = net.cell_x_m
    G.set_pipe_state(net, st, k, 1e5 * (1 + 0.3 * np.sin(2 * np.pi * x / 3.0)), 300.0,
                     20 * np.cos(x))
    G.run_until(net, st, 1e-4)
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        n = G.run_until(net, st, st.t_s + 0.02)
        best = min(best, (time.perf_counter() - t0) / n)
    rate = net.n_cells / best
    print(f"\n300-cell pipe, friction + heat: {rate / 1e6:.1f} M cell-updates/s")
    assert rate > 3e6
