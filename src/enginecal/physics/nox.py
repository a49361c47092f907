"""Thermal NO: extended Zeldovich mechanism, Lavoie–Heywood–Keck rate (docs/physics.md §7).

Reactions and rate constants (docs/physics.md §7, first table; cm³/(mol s) there, m³/(mol s) here
after × 1e-6; T in K):

    (1) O + N2 ⇌ NO + N     k1+ = 7.6e13 exp(−38000/T)       k1− = 1.6e13
    (2) N + O2 ⇌ NO + O     k2+ = 6.4e9 T exp(−3150/T)       k2− = 1.5e9 T exp(−19500/T)
    (3) N + OH ⇌ NO + H     k3+ = 4.1e13                      k3− = 2.0e14 exp(−23650/T)

With O, OH, H, O2, N2 at equilibrium and N in steady state (Lavoie, Heywood & Keck 1970;
Heywood eq. 11.8):

    d[NO]/dt = 2 R1 (1 − α²)/(1 + α R1/(R2 + R3)),   α = [NO]/[NO]_e
    R1 = k1+ [O]_e [N2]_e,   R2 = k2− [NO]_e [O]_e,   R3 = k3− [NO]_e [H]_e

Concentrations [X] = x_X p/(R_u T) [mol/m³]. The rate is evaluated in the algebraically
equivalent form 2 R1 K ([NO]_e² − [NO]²)/([NO]_e² K + [NO] R1), K = k2−[O]_e + k3−[H]_e, which
has no division by [NO]_e (finite as [NO]_e → 0).
"""

from __future__ import annotations

import math

from numba import njit

from enginecal.constants import GAS_CONSTANT_J_PER_MOL_K

R_U_J_PER_MOL_K = GAS_CONSTANT_J_PER_MOL_K
"""Molar gas constant [J/(mol K)] (alias of ``enginecal.constants.GAS_CONSTANT_J_PER_MOL_K``)."""
M_NO2_KG_PER_MOL = 46.006e-3
_CM3_TO_M3 = 1e-6


@njit(cache=True)
def zeldovich_rate_constants_m3_per_mol_s(t_k):
    """Extended-Zeldovich rate constants of the three reactions.

    Parameters
    ----------
    t_k : float
        Temperature [K].

    Returns
    -------
    tuple of float
        (k1+, k1−, k2+, k2−, k3+, k3−) [m³/(mol s)].

    Checked against the table of docs/physics.md §7 evaluated by hand at T = 2000 K
    (e.g. k1+ = 7.6e13 e^−19 cm³/(mol s) = 0.42581 m³/(mol s)).

    Examples
    --------
    >>> round(zeldovich_rate_constants_m3_per_mol_s(2000.0)[0], 5)
    0.42581
    """
    k1f = 7.6e13 * math.exp(-38000.0 / t_k)
    k1r = 1.6e13
    k2f = 6.4e9 * t_k * math.exp(-3150.0 / t_k)
    k2r = 1.5e9 * t_k * math.exp(-19500.0 / t_k)
    k3f = 4.1e13
    k3r = 2.0e14 * math.exp(-23650.0 / t_k)
    return (
        k1f * _CM3_TO_M3,
        k1r * _CM3_TO_M3,
        k2f * _CM3_TO_M3,
        k2r * _CM3_TO_M3,
        k3f * _CM3_TO_M3,
        k3r * _CM3_TO_M3,
    )


@njit(cache=True)
def concentration_mol_per_m3(x, p_pa, t_k):
    """Ideal-gas molar concentration [X] = x p/(R_u T).

    Parameters
    ----------
    x : float
        Mole fraction [-].
    p_pa : float
        Pressure [Pa].
    t_k : float
        Temperature [K].

    Returns
    -------
    float
        [X] [mol/m³].

    Checked against the ideal-gas law (total concentration p/(R_u T) at x = 1).

    Examples
    --------
    >>> round(concentration_mol_per_m3(1.0, 101325.0, 298.15), 3)   # 1 atm, 25 °C
    40.874
    """
    return x * p_pa / (R_U_J_PER_MOL_K * t_k)


@njit(cache=True)
def no_equilibrium_rate_terms(t_k, p_pa, x_o, x_h, x_n2, x_no_e):
    """One-way equilibrium rates (R1, R2, R3) of the Zeldovich reactions.

    Parameters
    ----------
    t_k : float
        Temperature [K].
    p_pa : float
        Pressure [Pa].
    x_o, x_h, x_n2, x_no_e : float
        Equilibrium mole fractions of O, H, N2, NO [-].

    Returns
    -------
    tuple of float
        R1 = k1+ [O]_e [N2]_e, R2 = k2− [NO]_e [O]_e, R3 = k3− [NO]_e [H]_e [mol/(m³ s)].

    Checked against hand evaluation from the rate-constant table at T = 2600 K.

    Examples
    --------
    >>> r1, r2, r3 = no_equilibrium_rate_terms(2500.0, 5e6, 1e-3, 1e-4, 0.7, 4e-3)
    >>> round(r1)
    771
    """
    k1f, _k1r, _k2f, k2r, _k3f, k3r = zeldovich_rate_constants_m3_per_mol_s(t_k)
    c_o = concentration_mol_per_m3(x_o, p_pa, t_k)
    c_h = concentration_mol_per_m3(x_h, p_pa, t_k)
    c_n2 = concentration_mol_per_m3(x_n2, p_pa, t_k)
    c_no_e = concentration_mol_per_m3(x_no_e, p_pa, t_k)
    return k1f * c_o * c_n2, k2r * c_no_e * c_o, k3r * c_no_e * c_h


@njit(cache=True)
def no_equilibrium_concentration_mol_per_m3(t_k, p_pa, x_no_e):
    """Equilibrium NO concentration [NO]_e = x_NO,e p/(R_u T).

    Parameters
    ----------
    t_k : float
        Temperature [K].
    p_pa : float
        Pressure [Pa].
    x_no_e : float
        Equilibrium NO mole fraction [-].

    Returns
    -------
    float
        [NO]_e [mol/m³].

    Checked against the ideal-gas law and the fixed point of the Zeldovich rate
    (:func:`zeldovich_no_rate_mol_per_m3_s` is 0 at [NO] = [NO]_e).

    Examples
    --------
    >>> round(no_equilibrium_concentration_mol_per_m3(2500.0, 5e6, 4e-3), 4)
    0.9622
    """
    return concentration_mol_per_m3(x_no_e, p_pa, t_k)


@njit(cache=True)
def zeldovich_no_rate_mol_per_m3_s(t_k, p_pa, x_o, x_oh, x_h, x_n2, x_no_e, c_no_mol_per_m3):
    """Lavoie–Heywood–Keck NO formation rate d[NO]/dt.

    Parameters
    ----------
    t_k : float
        Burned-gas temperature [K].
    p_pa : float
        Pressure [Pa].
    x_o, x_oh, x_h, x_n2, x_no_e : float
        Equilibrium mole fractions of O, OH, H, N2, NO [-]. x_oh completes the equilibrium state
        callers pass but does not enter this form (reaction 3 appears through its reverse rate
        k3−[NO]_e[H]_e).
    c_no_mol_per_m3 : float
        Current NO concentration [mol/m³].

    Returns
    -------
    float
        d[NO]/dt [mol/(m³ s)]: positive = formation, negative = decomposition (α > 1);
        non-positive T or p give 0.

    Checked against rate = 0 at α = 1, rate = 2 R1 at α = 0 (hand-computed R1 at 2600 K),
    rate < 0 for α > 1, and the solution of the ODE from [NO] = 0 at constant T, p rising
    monotonically to [NO]_e.

    Examples
    --------
    >>> state = (2500.0, 5e6, 1e-3, 2e-3, 1e-4, 0.7, 4e-3)
    >>> r1 = no_equilibrium_rate_terms(2500.0, 5e6, 1e-3, 1e-4, 0.7, 4e-3)[0]
    >>> abs(zeldovich_no_rate_mol_per_m3_s(*state, 0.0) - 2 * r1) < 1e-9 * r1   # α = 0
    True
    >>> c_e = no_equilibrium_concentration_mol_per_m3(2500.0, 5e6, 4e-3)
    >>> zeldovich_no_rate_mol_per_m3_s(*state, c_e)                             # α = 1
    0.0
    """
    if t_k <= 0.0 or p_pa <= 0.0:
        return 0.0
    k1f, _k1r, _k2f, k2r, _k3f, k3r = zeldovich_rate_constants_m3_per_mol_s(t_k)
    c_o = concentration_mol_per_m3(x_o, p_pa, t_k)
    c_h = concentration_mol_per_m3(x_h, p_pa, t_k)
    c_n2 = concentration_mol_per_m3(x_n2, p_pa, t_k)
    c_e = concentration_mol_per_m3(x_no_e, p_pa, t_k)
    r1 = k1f * c_o * c_n2
    k_sum = k2r * c_o + k3r * c_h
    c = c_no_mol_per_m3 if c_no_mol_per_m3 > 0.0 else 0.0
    denom = c_e * c_e * k_sum + c * r1
    if denom <= 0.0:
        return 0.0
    return 2.0 * r1 * k_sum * (c_e * c_e - c * c) / denom


@njit(cache=True)
def emission_index_nox_g_per_kg(n_no_mol, m_fuel_kg):
    """Emission index EI_NOx = 1000 · n_NO · M_NO2 / m_fuel (NOx counted as NO2 mass).

    Parameters
    ----------
    n_no_mol : float
        Frozen NO amount [mol].
    m_fuel_kg : float
        Fuel mass [kg]; non-positive gives 0.

    Returns
    -------
    float
        EI_NOx [g NO2 per kg fuel], with M_NO2 = 46.006 g/mol.

    Checked against the definition of docs/physics.md §7 (1 mol NO per kg fuel → 46.006 g/kg).

    Examples
    --------
    >>> round(emission_index_nox_g_per_kg(1.0, 1.0), 3)
    46.006
    """
    if m_fuel_kg <= 0.0:
        return 0.0
    return 1000.0 * n_no_mol * M_NO2_KG_PER_MOL / m_fuel_kg
