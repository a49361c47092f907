"""Tests of enginecal.physics.nox (extended Zeldovich, Lavoie–Heywood–Keck rate,
docs/physics.md §7)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from enginecal.physics.nox import (
    concentration_mol_per_m3,
    emission_index_nox_g_per_kg,
    no_equilibrium_concentration_mol_per_m3,
    no_equilibrium_rate_terms,
    zeldovich_no_rate_mol_per_m3_s,
    zeldovich_rate_constants_m3_per_mol_s,
)

# Equilibrium burned gas of stoichiometric C8H18-air at 2600 K, 50 bar (mole fractions computed
# once with Cantera 3.2 gri30 equilibrate('TP'); only used as a realistic state here).
T, P = 2600.0, 50e5
X_O, X_OH, X_H, X_N2, X_NO = 2.3610e-4, 3.3733e-3, 2.7633e-4, 7.2558e-01, 4.0788e-03
STATE = (T, P, X_O, X_OH, X_H, X_N2, X_NO)


def rate(c):
    return zeldovich_no_rate_mol_per_m3_s(*STATE, c)


def test_rate_constants_at_2000k_against_table():
    k1f, k1r, k2f, k2r, k3f, k3r = zeldovich_rate_constants_m3_per_mol_s(2000.0)
    # table values (cm³/mol/s) × 1e-6, evaluated by hand at 2000 K
    assert k1f == pytest.approx(7.6e13 * math.exp(-19.0) * 1e-6, rel=1e-14)
    assert k1f == pytest.approx(0.42581, rel=1e-4)
    assert k1r == pytest.approx(1.6e7, rel=1e-14)
    assert k2f == pytest.approx(2.6497e6, rel=1e-4)
    assert k2r == pytest.approx(174.88, rel=1e-4)
    assert k3f == pytest.approx(4.1e7, rel=1e-14)
    assert k3r == pytest.approx(1463.9, rel=1e-4)


def test_concentrations_ideal_gas():
    c_tot = concentration_mol_per_m3(1.0, P, T)
    assert c_tot == pytest.approx(231.293, rel=1e-5)
    assert no_equilibrium_concentration_mol_per_m3(T, P, X_NO) == pytest.approx(
        X_NO * c_tot, rel=1e-14
    )


def test_rate_terms_hand_computed():
    r1, r2, r3 = no_equilibrium_rate_terms(T, P, X_O, X_H, X_N2, X_NO)
    c = P / (8.31446261815324 * T)
    k1f = 7.6e13 * math.exp(-38000.0 / T) * 1e-6
    k2r = 1.5e9 * T * math.exp(-19500.0 / T) * 1e-6
    k3r = 2.0e14 * math.exp(-23650.0 / T) * 1e-6
    assert r1 == pytest.approx(k1f * X_O * c * X_N2 * c, rel=1e-13)
    assert r1 == pytest.approx(312.996, rel=1e-5)
    assert r2 == pytest.approx(k2r * X_NO * c * X_O * c, rel=1e-13)
    assert r3 == pytest.approx(k3r * X_NO * c * X_H * c, rel=1e-13)


def test_rate_vanishes_at_equilibrium():
    c_e = no_equilibrium_concentration_mol_per_m3(T, P, X_NO)
    assert rate(c_e) == pytest.approx(0.0, abs=1e-12 * 312.996)


def test_rate_at_alpha_zero_is_2r1():
    assert rate(0.0) == pytest.approx(2.0 * 312.996, rel=1e-5)


def test_rate_matches_lhk_form_and_is_negative_above_equilibrium():
    r1, r2, r3 = no_equilibrium_rate_terms(T, P, X_O, X_H, X_N2, X_NO)
    c_e = no_equilibrium_concentration_mol_per_m3(T, P, X_NO)
    for alpha in (0.1, 0.5, 0.9, 1.5, 3.0):
        ref = 2 * r1 * (1 - alpha**2) / (1 + alpha * r1 / (r2 + r3))
        assert rate(alpha * c_e) == pytest.approx(ref, rel=1e-12)
    assert rate(1.2 * c_e) < 0.0
    assert rate(3.0 * c_e) < rate(1.2 * c_e)


def test_integrated_no_approaches_equilibrium_monotonically():
    c_e = no_equilibrium_concentration_mol_per_m3(T, P, X_NO)
    t_end = 0.05  # s, ≈ 30 characteristic times [NO]_e/(2 R1)
    sol = solve_ivp(
        lambda t, y: [rate(y[0])],
        (0.0, t_end),
        [0.0],
        method="LSODA",
        rtol=1e-10,
        atol=1e-14,
        dense_output=True,
    )
    assert sol.success
    ts = np.linspace(0.0, t_end, 2001)
    y = sol.sol(ts)[0]
    assert np.all(np.diff(y) >= -1e-12 * c_e)
    assert np.all(y <= c_e * (1.0 + 1e-9))
    assert y[-1] == pytest.approx(c_e, rel=1e-6)
    # after 1 ms it is still well below equilibrium (kinetically limited)
    assert sol.sol(1e-3)[0] < 0.7 * c_e
    # decomposition from above also relaxes to [NO]_e
    sol2 = solve_ivp(
        lambda t, y: [rate(y[0])], (0.0, t_end), [2.0 * c_e], method="LSODA", rtol=1e-10, atol=1e-14
    )
    assert np.all(np.diff(sol2.y[0]) <= 1e-12 * c_e)
    assert sol2.y[0][-1] == pytest.approx(c_e, rel=1e-5)


def test_strong_temperature_dependence():
    # same mole fractions, 200 K lower: R1 falls by
    # exp(−38000/2400 + 38000/2600) ≈ 0.296, times (2600/2400)² from [O][N2] ∝ 1/T²
    r_hot = zeldovich_no_rate_mol_per_m3_s(2600.0, P, X_O, X_OH, X_H, X_N2, X_NO, 0.0)
    r_cold = zeldovich_no_rate_mol_per_m3_s(2400.0, P, X_O, X_OH, X_H, X_N2, X_NO, 0.0)
    assert r_cold / r_hot == pytest.approx(
        math.exp(-38000 / 2400 + 38000 / 2600) * (2600 / 2400) ** 2, rel=1e-12
    )


def test_emission_index_as_no2():
    assert emission_index_nox_g_per_kg(1.0, 1.0) == pytest.approx(46.006, rel=1e-14)
    # 2e-5 mol NO for 30 mg fuel → 30.67 g/kg
    assert emission_index_nox_g_per_kg(2e-5, 30e-6) == pytest.approx(30.6707, rel=1e-5)
    assert emission_index_nox_g_per_kg(1e-5, 0.0) == 0.0
