"""In-cylinder convective heat transfer: Woschni correlation (docs/physics.md §6.1, [S14]).

    h = C1 (p/1000)^0.8 T^t_exp B^−0.2 w^0.8              [W/(m² K)], p in Pa → kPa, B in m
    w = C2 S̄_p + C3 (V_d T_r/(p_r V_r)) (p − p_mot)        [m/s]
    p_mot = p_r (V_r/V)^n                                 motored pressure from the reference state

Defaults of the engine spec: C1 = 3.26, t_exp = −0.53 ([S14]; Heywood quotes −0.55, unsourced
here), C2 = 2.28 (closed valves) / 6.18 (gas exchange), C3 = 3.24e-3 m/(s K) during combustion,
n = 1.32. The exponent −0.53 is the one that reproduces the docs/physics.md §6.1 example
(40 bar, 1800 K, B = 88 mm, w = 22.8 m/s → ≈ 930 W/(m² K); −0.55 would give ≈ 800).
"""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def woschni_coefficient_w_per_m2_k(p_pa, t_k, bore_m, w_m_per_s, c1, t_exponent):
    """Woschni heat-transfer coefficient h = C1 (p/1000)^0.8 T^t_exp B^−0.2 w^0.8.

    Parameters
    ----------
    p_pa : float
        Cylinder pressure [Pa] (converted to kPa inside).
    t_k : float
        Gas temperature [K].
    bore_m : float
        Bore [m].
    w_m_per_s : float
        Characteristic gas velocity [m/s] (:func:`woschni_velocity_m_per_s`).
    c1 : float
        C1 [-] (3.26 in the kPa form).
    t_exponent : float
        Exponent on the gas temperature [-] (−0.53 [S14]).

    Returns
    -------
    float
        h [W/(m² K)]; non-positive inputs give 0.

    Checked against the example computed in docs/physics.md §6.1: p = 40 bar, T = 1800 K,
    B = 88 mm, w = 22.8 m/s → h ≈ 930 W/(m² K) with t_exponent = −0.53.

    Examples
    --------
    >>> round(woschni_coefficient_w_per_m2_k(40e5, 1800.0, 0.088, 22.8, 3.26, -0.53))
    927
    """
    if p_pa <= 0.0 or t_k <= 0.0 or bore_m <= 0.0 or w_m_per_s <= 0.0:
        return 0.0
    return c1 * (p_pa / 1000.0) ** 0.8 * t_k**t_exponent * bore_m**-0.2 * w_m_per_s**0.8


@njit(cache=True)
def woschni_velocity_m_per_s(
    sp_m_per_s, c2, c3_m_per_s_k, vd_m3, t_r_k, p_r_pa, v_r_m3, p_pa, p_mot_pa
):
    """Woschni characteristic velocity w = C2 S̄_p + C3 (V_d T_r/(p_r V_r)) (p − p_mot).

    Parameters
    ----------
    sp_m_per_s : float
        Mean piston speed [m/s].
    c2 : float
        C2 [-] (2.28 closed valves, 6.18 gas exchange).
    c3_m_per_s_k : float
        C3 [m/(s K)] (3.24e-3 during combustion, 0 otherwise).
    vd_m3 : float
        Displaced volume of the cylinder [m³].
    t_r_k, p_r_pa, v_r_m3 : float
        Reference state (IVC or closed-valve start): temperature [K], pressure [Pa],
        volume [m³].
    p_pa : float
        Cylinder pressure [Pa].
    p_mot_pa : float
        Motored pressure at the same angle [Pa] (:func:`woschni_motored_pressure_pa`).

    Returns
    -------
    float
        w [m/s]; the combustion term is clipped at >= 0 (p below the motored curve adds no
        velocity).

    Checked against the motored case p = p_mot, where w reduces to C2 S̄_p exactly, and the
    hand-evaluated combustion term.

    Examples
    --------
    >>> round(woschni_velocity_m_per_s(10.0, 2.28, 3.24e-3, 6e-4, 330.0, 5e4, 6.5e-4, 1e6, 1e6), 9)
    22.8
    >>> round(woschni_velocity_m_per_s(10.0, 2.28, 3.24e-3, 6e-4, 330.0, 5e4, 6.5e-4, 3e6, 1e6), 2)
    62.28
    """
    w = c2 * sp_m_per_s
    if p_r_pa > 0.0 and v_r_m3 > 0.0:
        dw = c3_m_per_s_k * vd_m3 * t_r_k / (p_r_pa * v_r_m3) * (p_pa - p_mot_pa)
        if dw > 0.0:
            w += dw
    return w


@njit(cache=True)
def woschni_motored_pressure_pa(p_r_pa, v_r_m3, v_m3, n_polytropic):
    """Motored (polytropic) pressure p_mot = p_r (V_r/V)^n.

    Parameters
    ----------
    p_r_pa : float
        Reference pressure [Pa].
    v_r_m3 : float
        Reference volume [m³].
    v_m3 : float
        Current volume [m³]; non-positive gives 0.
    n_polytropic : float
        Polytropic exponent [-] (1.32 [S14]).

    Returns
    -------
    float
        p_mot [Pa].

    Checked against the polytropic invariant p V^n = const between two volumes.

    Examples
    --------
    >>> round(woschni_motored_pressure_pa(1e5, 6.5e-4, 6.5e-5, 1.32) / 1e5, 2)   # [bar], CR 10
    20.89
    """
    if v_m3 <= 0.0:
        return 0.0
    return p_r_pa * (v_r_m3 / v_m3) ** n_polytropic
