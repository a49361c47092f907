"""The COM's one definition in two forms (compiled per-cycle step, CasADi symbolic)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from enginecal.control.com import N_U, N_X, N_Y, OUTPUTS, load_com
from enginecal.sim.transient import TorqueLoad

casadi = pytest.importorskip("casadi")


def _random_points(rng, n):
    xs, us = [], []
    for _ in range(n):
        x = [rng.uniform(25e3, 98e3), rng.uniform(5, 60), rng.uniform(95, 135),
             rng.uniform(91, 131), rng.choice([0.0, 0.4, 1.0]), rng.uniform(1000, 4000)]
        u = [rng.uniform(5, 60), rng.uniform(95, 135), rng.uniform(91, 131),
             rng.uniform(10, 45), rng.choice([0.0, 1.0]), rng.uniform(0, 80), x[5]]
        xs.append(x)
        us.append(u)
    return np.array(xs), np.array(us)


def test_numba_and_casadi_forms_agree_to_1e_9(com):
    f = com.casadi_function()
    rng = np.random.default_rng(1)
    for p in (com.p, com.parameters(TorqueLoad(50.0))):
        g = com.casadi_function(p)
        for x, u in zip(*_random_points(rng, 40), strict=True):
            xn, y = com.step(x, u, p)
            xc, yc = (g if p is not com.p else f)(x, u)
            xc, yc = np.array(xc).ravel(), np.array(yc).ravel()
            assert np.all(np.abs(xc - xn) <= 1e-9 * np.maximum(1.0, np.abs(xn)))
            assert np.all(np.abs(yc - y) <= 1e-9 * np.maximum(1.0, np.abs(y)))


def test_casadi_jacobians_are_exact(com):
    f = com.casadi_function(com.parameters(TorqueLoad(40.0)))
    x = casadi.SX.sym("x", N_X)
    u = casadi.SX.sym("u", N_U)
    xn, y = f(x, u)
    jac = casadi.Function("com_jacobians", [x, u], [casadi.jacobian(xn, x), casadi.jacobian(y, u)])
    x0 = np.array([55e3, 20.0, 115.0, 111.0, 0.0, 2000.0])
    u0 = np.array([22.0, 120.0, 105.0, 30.0, 0.0, 40.0, 2000.0])
    jx, ju = (np.array(a) for a in jac(x0, u0))
    assert jx.shape == (N_X, N_X) and ju.shape == (N_Y, N_U)
    p = com.parameters(TorqueLoad(40.0))
    for j in range(N_X):  # central differences of the compiled form, per state
        h = 1e-6 * max(1.0, abs(x0[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        fd = (com.step(xp, u0, p)[0] - com.step(xm, u0, p)[0]) / (2 * h)
        assert np.allclose(jx[:, j], fd, rtol=1e-4, atol=1e-6 * np.max(np.abs(fd)) + 1e-9), j
    for j in range(N_U):
        h = 1e-6 * max(1.0, abs(u0[j]))
        up, um = u0.copy(), u0.copy()
        up[j] += h
        um[j] -= h
        fd = (com.step(x0, up, p)[1] - com.step(x0, um, p)[1]) / (2 * h)
        assert np.allclose(ju[:, j], fd, rtol=1e-4, atol=1e-6 * np.max(np.abs(fd)) + 1e-9)


def test_steady_state_is_a_fixed_point_and_a_throttle_step_fills_the_manifold(com):
    x = com.steady_state(2000.0, 20.0, 115.0, 111.0, 30.0, 0.0)
    u = np.array([20.0, 115.0, 111.0, 30.0, 0.0, 0.0, 2000.0])
    xn, y = com.step(x, u)
    assert xn == pytest.approx(x, rel=1e-7)
    assert y[OUTPUTS.index("air_flow_kg_per_h")] == pytest.approx(
        y[OUTPUTS.index("throttle_flow_kg_per_h")], rel=1e-6)
    u[0] = 30.0
    xs, _ys = com.simulate(x, u, 40)
    pm = xs[:, 0]
    assert np.all(np.diff(pm) >= -1e-6) and pm[-1] > x[0] + 1e3  # monotone filling
    assert abs(pm[-1] - pm[-2]) < 1e-3 * pm[-1]  # and settled
    assert xs[-1, 1] == pytest.approx(30.0, abs=1e-6)  # the throttle reached its command


def test_rotational_dynamics_balance_the_energy(com):
    p = com.parameters(TorqueLoad(20.0))
    x = com.steady_state(2000.0, 25.0, 115.0, 111.0, 30.0, 0.0)
    u = np.array([25.0, 115.0, 111.0, 30.0, 0.0, 20.0, 0.0])
    xs, ys = com.simulate(x, u, 10, p)
    j = p[17]
    e = 0.5 * j * (xs[:, 5] * math.pi / 30.0) ** 2
    work = (ys[:, 0] - ys[:, 7]) * 4.0 * math.pi
    assert np.diff(e) == pytest.approx(work, rel=1e-9)


def test_bundled_com_loads_and_agrees_with_its_casadi_form():
    try:
        com = load_com()
    except ValueError:
        pytest.skip("no bundled COM yet")
    f = com.casadi_function()
    x = com.steady_state(1500.0, 12.0, 115.0, 111.0, 30.0, 0.0)
    u = np.array([18.0, 115.0, 111.0, 30.0, 0.0, 0.0, 1500.0])
    xn, y = com.step(x, u)
    xc, yc = (np.array(a).ravel() for a in f(x, u))
    assert np.abs(xc - xn).max() <= 1e-9 * np.abs(xn).max()
    assert np.abs(yc - y).max() <= 1e-9 * max(1.0, np.abs(y).max())


def test_wide_open_throttle_steps_stay_bounded_despite_the_stiff_manifold():
    """Near p_0 the orifice flow's slope grows without bound: the implicit (SDIRK) cycle map
    must neither overshoot ambient nor oscillate, and match a fine sub-stepping."""
    from enginecal.control.com import P_N_SUB

    try:
        com = load_com()
    except ValueError:
        pytest.skip("no bundled COM yet")
    for rpm, a0, a1 in ((1000.0, 40.0, 80.0), (1500.0, 10.0, 80.0), (1000.0, 80.0, 10.0)):
        x = com.steady_state(rpm, a0, 115.0, 111.0, 30.0, 0.0)
        u = np.array([a1, 115.0, 111.0, 30.0, 0.0, 0.0, rpm])
        xs, _ = com.simulate(x, u, 25)
        fine = com.p.copy()
        fine[P_N_SUB] = 32
        xf, _ = com.simulate(x, u, 25, fine)
        pm = xs[:, 0]
        # a 70° step inside one cycle may overshoot ambient by ~1 % in that cycle, no more
        assert np.all(pm <= 1.01 * com.scalars["p_amb_pa"])
        step = np.sign(a1 - a0)
        assert np.all(step * np.diff(pm[2:]) >= -50.0)  # then monotone (to 50 Pa): no ringing
        assert np.abs(pm - xf[:, 0]).max() < 2e3  # (explicit RK4 cycles were off by 90 kPa)
        assert abs(pm[-1] - xf[-1, 0]) < 100.0
