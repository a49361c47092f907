"""Valve lift, flow coefficients and quasi-steady compressible orifice flow (docs/physics.md §1).

Lift lobe ("polynomial" profile)
--------------------------------
With x = (θ − θ_cl)/h, h the zero-lift half duration [deg CA], the lobe is

    L(θ) = L_max f(x),   f(x) = (1 − x²)⁴ (1 + 3x²)   for |x| < 1,   0 otherwise.

f is an even degree-10 polynomial with f(0) = 1 (maximum at the centreline), f decreasing on
0 < x < 1 (f'(x) = −2x(1 − x²)³(1 + 15x²)), and f, f', f'', f''' all zero at x = ±1: the lobe
starts and ends with zero lift, velocity, acceleration and jerk (docs/physics.md §1.2: zero
jerk for "high fidelity"). Fullness (area / (L_max · 2h)) is ∫₀¹ f dx = 128/315 + 3·128/3465 =
0.517, between the harmonic lobe (0.5) and a fuller polydyne; the nose acceleration is
f''(0) = −2 (a rounded, not flat, nose). h is derived so that L = event_lift exactly at
θ_cl ± event_duration/2: with s = 1 − x², f = s⁴(4 − 3s) and s_e is the root of
s⁴(4 − 3s) = event_lift/max_lift on (0, 1] (safeguarded Newton), then
h = (duration/2)/sqrt(1 − s_e).
The lobe is 720°-periodic; cam phasing is a shift of θ_cl.

Orifice flow
------------
Isentropic nozzle with discharge coefficient, upstream stagnation state (p0, T0), downstream
static pressure p_d, pr = p_d/p0, pr* = (2/(γ+1))^(γ/(γ−1)):

    unchoked (pr > pr*): ṁ = C_D A p0/sqrt(R T0) sqrt(2γ/(γ−1) (pr^(2/γ) − pr^((γ+1)/γ)))
    choked  (pr ≤ pr*): ṁ = C_D A p0/sqrt(R T0) sqrt(γ) (2/(γ+1))^((γ+1)/(2(γ−1)))

The optional linearisation near pr → 1 (`orifice_mass_flow_linearised_kg_per_s`) is a
numerical device for stiff 0-D coupling ([S42]), not physics; the exact law is the default.
"""

from __future__ import annotations

import math

from numba import njit

# Lobe shape f(x) = (1 − x²)⁴ (1 + 3x²): fullness ∫₀¹ f dx [-] (documented, checked in tests).
LOBE_FULLNESS = 128.0 / 315.0 + 3.0 * 128.0 / 3465.0


@njit(cache=True)
def _lobe_shape(x):
    """Normalised lobe f(x) = (1 − x²)⁴ (1 + 3x²) for |x| < 1, else 0 [-]."""
    if x <= -1.0 or x >= 1.0:
        return 0.0
    s = 1.0 - x * x
    s2 = s * s
    return s2 * s2 * (1.0 + 3.0 * x * x)


@njit(cache=True)
def _wrap_deg(d):
    """Wrap an angle difference [deg] into [−360, 360) (720° cycle)."""
    return (d + 360.0) % 720.0 - 360.0


@njit(cache=True)
def valve_zero_lift_half_duration_deg(event_duration_deg, max_lift_m, event_lift_m):
    """Half duration h of the polynomial lobe between its zero-lift points.

    Derived so that the lobe lift equals ``event_lift_m`` at ±event_duration_deg/2 from the
    centreline: solves s⁴(4 − 3s) = event_lift/max_lift for s in (0, 1] by a safeguarded Newton
    iteration (bisection fallback), then h = (event_duration/2)/sqrt(1 − s).

    Parameters
    ----------
    event_duration_deg : float
        Duration between the points where lift = event_lift [deg CA].
    max_lift_m : float
        Peak lift [m].
    event_lift_m : float
        Lift at which the events are quoted [m].

    Returns
    -------
    float
        h [deg CA]; event_lift_m <= 0 gives event_duration/2; event_lift_m >= max_lift_m (no valid
        lobe) or max_lift_m <= 0 gives NaN.

    Checked against :func:`valve_lift_m` evaluated at the event angles (returns event_lift_m to
    1e-12 relative) and the closed-form limit h = event_duration/2 at zero event lift.

    Examples
    --------
    >>> round(valve_zero_lift_half_duration_deg(232.0, 8.25e-3, 0.5e-3), 2)
    147.52
    """
    half = 0.5 * event_duration_deg
    if max_lift_m <= 0.0 or event_lift_m >= max_lift_m:
        return math.nan
    if event_lift_m <= 0.0:
        return half
    r = event_lift_m / max_lift_m
    lo = 0.0
    hi = 1.0
    s = (r / 4.0) ** 0.25  # small-r asymptote s⁴·4 ≈ r
    if s > 1.0:
        s = 1.0
    for _ in range(200):
        g = s * s * s * s * (4.0 - 3.0 * s) - r
        if g > 0.0:
            hi = s
        else:
            lo = s
        dg = s * s * s * (16.0 - 15.0 * s)
        s_new = s - g / dg if dg > 0.0 else 0.5 * (lo + hi)
        if s_new <= lo or s_new >= hi:
            s_new = 0.5 * (lo + hi)
        if abs(s_new - s) <= 1e-15:
            s = s_new
            break
        s = s_new
    x_e = math.sqrt(1.0 - s)
    if x_e <= 0.0:
        return math.nan
    return half / x_e


@njit(cache=True)
def valve_lift_m(theta_deg, centreline_deg, event_duration_deg, max_lift_m, event_lift_m):
    """Polynomial valve lift L(θ) = L_max (1 − x²)⁴ (1 + 3x²), x = (θ − θ_cl)/h.

    Parameters
    ----------
    theta_deg : float
        Crank angle [deg CA] (any value; 720°-periodic).
    centreline_deg : float
        Lobe centreline [deg CA] (cam phasing = a shift of this value).
    event_duration_deg : float
        Duration between the points where lift = event_lift_m [deg CA].
    max_lift_m : float
        Peak lift at the centreline [m].
    event_lift_m : float
        Lift at which the timing events are quoted [m].

    Returns
    -------
    float
        L [m], zero outside the lobe; h from :func:`valve_zero_lift_half_duration_deg`.

    Checked against zero lift, velocity and acceleration at θ_cl ± h (finite differences),
    L = event_lift at θ_cl ± duration/2, L = max_lift at θ_cl, symmetry, 720° periodicity and
    the centreline shift of cam phasing.

    Examples
    --------
    >>> valve_lift_m(475.0, 475.0, 232.0, 8.25e-3, 0.5e-3)            # at the centreline [m]
    0.00825
    >>> round(valve_lift_m(475.0 + 116.0, 475.0, 232.0, 8.25e-3, 0.5e-3), 12)  # at IVC [m]
    0.0005
    """
    if max_lift_m <= 0.0:
        return 0.0
    h = valve_zero_lift_half_duration_deg(event_duration_deg, max_lift_m, event_lift_m)
    if not (h > 0.0):
        return 0.0
    d = _wrap_deg(theta_deg - centreline_deg)
    return max_lift_m * _lobe_shape(d / h)


@njit(cache=True)
def valve_lift_table_m(theta_deg, centreline_deg, table_deg, table_m):
    """Tabulated valve lift, linear interpolation in the angle from the centreline.

    Parameters
    ----------
    theta_deg : float
        Crank angle [deg CA] (720°-periodic).
    centreline_deg : float
        Lobe centreline [deg CA].
    table_deg : numpy.ndarray
        Strictly ascending angles from the centreline [deg CA] (1-D float array). If
        table_deg[0] >= 0 the table holds one flank of a symmetric lobe and is evaluated at
        |θ − θ_cl|.
    table_m : numpy.ndarray
        Lift at those angles [m].

    Returns
    -------
    float
        L [m], zero outside the table's angle range.

    Checked against exact table values at the nodes, linear interpolation between them, zero
    outside the range, 720° periodicity, the centreline shift, and the mirrored one-flank table
    reproducing the full symmetric table.

    Examples
    --------
    >>> import numpy as np
    >>> deg, lift = np.array([-60.0, 0.0, 60.0]), np.array([0.0, 8e-3, 0.0])
    >>> round(valve_lift_table_m(10.0, 0.0, deg, lift) * 1e3, 4)   # [mm]
    6.6667
    """
    n = table_deg.shape[0]
    if n == 0:
        return 0.0
    d = _wrap_deg(theta_deg - centreline_deg)
    if table_deg[0] >= 0.0:
        d = abs(d)
    if d < table_deg[0] or d > table_deg[n - 1]:
        return 0.0
    if n == 1:
        return table_m[0]
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if table_deg[mid] <= d:
            lo = mid
        else:
            hi = mid
    x0 = table_deg[lo]
    x1 = table_deg[hi]
    w = (d - x0) / (x1 - x0)
    lift = table_m[lo] + w * (table_m[hi] - table_m[lo])
    return lift if lift > 0.0 else 0.0


@njit(cache=True)
def valve_flow_coefficient(lift_m, diameter_m, ld_table, cd_table):
    """Flow coefficient C_D on the inner-seat area, linear in L/D, clipped at the table ends.

    Parameters
    ----------
    lift_m : float
        Valve lift L [m].
    diameter_m : float
        Inner-seat diameter D [m].
    ld_table : numpy.ndarray
        Ascending L/D abscissae [-] (1-D float array).
    cd_table : numpy.ndarray
        C_D at those points [-].

    Returns
    -------
    float
        C_D [-].

    Checked against exact values at the nodes, the linear interpolant between nodes, and the end
    values outside the table (clipping).

    Examples
    --------
    >>> import numpy as np
    >>> ld, cd = np.array([0.0, 0.1, 0.2, 0.3]), np.array([0.0, 0.26, 0.44, 0.52])
    >>> round(valve_flow_coefficient(5.1e-3, 0.034, ld, cd), 6)   # L/D = 0.15
    0.35
    """
    n = ld_table.shape[0]
    if n == 0:
        return 0.0
    ld = lift_m / diameter_m if diameter_m > 0.0 else 0.0
    if ld <= ld_table[0]:
        return cd_table[0]
    if ld >= ld_table[n - 1]:
        return cd_table[n - 1]
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ld_table[mid] <= ld:
            lo = mid
        else:
            hi = mid
    w = (ld - ld_table[lo]) / (ld_table[hi] - ld_table[lo])
    return cd_table[lo] + w * (cd_table[hi] - cd_table[lo])


@njit(cache=True)
def valve_effective_area_m2(lift_m, diameter_m, count, ld_table, cd_table):
    """Effective flow area C_D A = count · C_D(L/D) · π D²/4 (inner-seat reference area).

    Parameters
    ----------
    lift_m : float
        Valve lift [m].
    diameter_m : float
        Inner-seat diameter [m].
    count : int
        Valves of this kind per cylinder [-].
    ld_table, cd_table : numpy.ndarray
        As in :func:`valve_flow_coefficient` [-].

    Returns
    -------
    float
        C_D A [m²].

    Checked against count · C_D · π D²/4 computed by hand from the table.

    Examples
    --------
    >>> import numpy as np
    >>> ld, cd = np.array([0.0, 0.1, 0.2, 0.3]), np.array([0.0, 0.26, 0.44, 0.52])
    >>> round(valve_effective_area_m2(5.1e-3, 0.034, 2, ld, cd) * 1e4, 4)   # [cm²]
    6.3554
    """
    cd = valve_flow_coefficient(lift_m, diameter_m, ld_table, cd_table)
    return count * cd * 0.25 * math.pi * diameter_m * diameter_m


@njit(cache=True)
def critical_pressure_ratio(gamma):
    """Critical (choking) pressure ratio pr* = (2/(γ+1))^(γ/(γ−1)).

    Parameters
    ----------
    gamma : float
        Ratio of specific heats [-].

    Returns
    -------
    float
        pr* [-].

    Checked against the published value 0.5283 for γ = 1.4 (sonic throat, M = 1).

    Examples
    --------
    >>> round(critical_pressure_ratio(1.4), 4)
    0.5283
    """
    return (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))


@njit(cache=True)
def orifice_mass_flow_kg_per_s(cd_area_m2, p0_pa, t0_k, p_down_pa, gamma, r_j_per_kg_k):
    """Isentropic orifice mass flow from the stagnation side 0 to the downstream side.

    Choked for pr <= pr*, unchoked above; continuous at pr*.

    Parameters
    ----------
    cd_area_m2 : float
        Effective area C_D A [m²].
    p0_pa, t0_k : float
        Upstream stagnation pressure [Pa] and temperature [K].
    p_down_pa : float
        Downstream static pressure [Pa].
    gamma : float
        Ratio of specific heats [-].
    r_j_per_kg_k : float
        Gas constant of the upstream gas [J/(kg K)].

    Returns
    -------
    float
        ṁ >= 0 [kg/s]; 0 when p_down >= p0 (for reverse flow see
        :func:`orifice_mass_flow_two_way_kg_per_s`).

    Checked against the choked closed form C_D A p0/sqrt(R T0) sqrt(γ)(2/(γ+1))^((γ+1)/(2(γ−1))),
    the unchoked flow ρ u A from the isentropic Mach-number relations, continuity at pr* = 0.528
    (γ = 1.4), and monotone decrease with pressure ratio.

    Examples
    --------
    >>> choked = orifice_mass_flow_kg_per_s(1e-4, 2e5, 300.0, 0.5e5, 1.4, 287.0)
    >>> round(choked, 5), choked == orifice_mass_flow_kg_per_s(1e-4, 2e5, 300.0, 1e5, 1.4, 287.0)
    (0.04667, True)
    """
    if cd_area_m2 <= 0.0 or p0_pa <= 0.0 or t0_k <= 0.0 or p_down_pa >= p0_pa:
        return 0.0
    pr = p_down_pa / p0_pa
    if pr < 0.0:
        pr = 0.0
    scale = cd_area_m2 * p0_pa / math.sqrt(r_j_per_kg_k * t0_k)
    if pr <= critical_pressure_ratio(gamma):
        return (
            scale
            * math.sqrt(gamma)
            * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))
        )
    psi = pr ** (2.0 / gamma) - pr ** ((gamma + 1.0) / gamma)
    if psi < 0.0:
        psi = 0.0
    return scale * math.sqrt(2.0 * gamma / (gamma - 1.0) * psi)


@njit(cache=True)
def orifice_mass_flow_linearised_kg_per_s(
    cd_area_m2, p0_pa, t0_k, p_down_pa, gamma, r_j_per_kg_k, pr_linear
):
    """Orifice flow with a linear law above the pressure ratio ``pr_linear`` (option).

    NUMERICAL OPTION, NOT PHYSICS (docs/physics.md §1.3, [S42]): the exact law has an infinite
    slope dṁ/dpr at pr → 1, which makes explicit 0-D coupling stiff. For pr > pr_linear (e.g.
    0.99) this returns ṁ(pr_linear)·(1 − pr)/(1 − pr_linear), continuous at pr_linear and zero at
    pr = 1; for pr <= pr_linear it equals :func:`orifice_mass_flow_kg_per_s`.

    Parameters
    ----------
    cd_area_m2, p0_pa, t0_k, p_down_pa, gamma, r_j_per_kg_k
        As in :func:`orifice_mass_flow_kg_per_s` [m², Pa, K, Pa, -, J/(kg K)].
    pr_linear : float
        Pressure ratio above which the law is linear [-].

    Returns
    -------
    float
        ṁ >= 0 [kg/s].

    Checked against equality with the exact law below pr_linear, continuity at pr_linear and
    linearity in (1 − pr) above it.

    Examples
    --------
    >>> exact = orifice_mass_flow_kg_per_s(1e-4, 1e5, 300.0, 0.99e5, 1.4, 287.0)
    >>> half = orifice_mass_flow_linearised_kg_per_s(1e-4, 1e5, 300.0, 0.995e5, 1.4, 287.0, 0.99)
    >>> round(half / exact, 9)          # halfway between pr_linear and 1
    0.5
    """
    if cd_area_m2 <= 0.0 or p0_pa <= 0.0 or p_down_pa >= p0_pa:
        return 0.0
    pr = p_down_pa / p0_pa
    if pr_linear >= 1.0 or pr <= pr_linear:
        return orifice_mass_flow_kg_per_s(cd_area_m2, p0_pa, t0_k, p_down_pa, gamma, r_j_per_kg_k)
    m_lin = orifice_mass_flow_kg_per_s(
        cd_area_m2, p0_pa, t0_k, pr_linear * p0_pa, gamma, r_j_per_kg_k
    )
    return m_lin * (1.0 - pr) / (1.0 - pr_linear)


@njit(cache=True)
def orifice_mass_flow_two_way_kg_per_s(
    cd_area_in_m2,
    cd_area_out_m2,
    p_a_pa,
    t_a_k,
    gamma_a,
    r_a_j_per_kg_k,
    p_b_pa,
    t_b_k,
    gamma_b,
    r_b_j_per_kg_k,
):
    """Signed orifice mass flow between sides a and b, positive from a to b.

    The upstream side supplies the state and the effective area: for p_a > p_b the flow uses
    ``cd_area_in_m2`` with side a's state; for p_b > p_a it uses ``cd_area_out_m2`` with side b's
    state and returns a negative value. (For a valve with a = port and b = cylinder, "in" is
    inflow to the cylinder.)

    Parameters
    ----------
    cd_area_in_m2, cd_area_out_m2 : float
        Effective areas for flow a → b and b → a [m²].
    p_a_pa, t_a_k, gamma_a, r_a_j_per_kg_k : float
        State of side a: pressure [Pa], temperature [K], γ [-], R [J/(kg K)].
    p_b_pa, t_b_k, gamma_b, r_b_j_per_kg_k : float
        State of side b, same units.

    Returns
    -------
    float
        ṁ [kg/s], positive from a to b.

    Checked against the sign-reversal symmetry f(a, b) = −f(b, a) with the areas swapped, and
    equality with :func:`orifice_mass_flow_kg_per_s` for the upstream side.

    Examples
    --------
    >>> m = orifice_mass_flow_two_way_kg_per_s(1e-4, 2e-4, 0.9e5, 300.0, 1.4, 287.0,
    ...                                        1e5, 300.0, 1.4, 287.0)
    >>> round(m, 5)                     # b → a through the "out" area
    -0.0288
    """
    if p_a_pa >= p_b_pa:
        return orifice_mass_flow_kg_per_s(
            cd_area_in_m2, p_a_pa, t_a_k, p_b_pa, gamma_a, r_a_j_per_kg_k
        )
    return -orifice_mass_flow_kg_per_s(
        cd_area_out_m2, p_b_pa, t_b_k, p_a_pa, gamma_b, r_b_j_per_kg_k
    )


@njit(cache=True)
def orifice_mass_flow_two_way_linearised_kg_per_s(
    cd_area_in_m2,
    cd_area_out_m2,
    p_a_pa,
    t_a_k,
    gamma_a,
    r_a_j_per_kg_k,
    p_b_pa,
    t_b_k,
    gamma_b,
    r_b_j_per_kg_k,
    pr_linear,
):
    """Signed two-way orifice flow using the linearised law above ``pr_linear`` (option).

    Same as :func:`orifice_mass_flow_two_way_kg_per_s` but each direction uses
    :func:`orifice_mass_flow_linearised_kg_per_s` (a numerical option, not physics).

    Parameters
    ----------
    cd_area_in_m2, cd_area_out_m2 : float
        Effective areas for flow a → b and b → a [m²].
    p_a_pa, t_a_k, gamma_a, r_a_j_per_kg_k : float
        State of side a [Pa, K, -, J/(kg K)].
    p_b_pa, t_b_k, gamma_b, r_b_j_per_kg_k : float
        State of side b [Pa, K, -, J/(kg K)].
    pr_linear : float
        Pressure ratio above which the law is linear [-].

    Returns
    -------
    float
        ṁ [kg/s], positive from a to b.

    Checked against the sign-reversal symmetry and equality with the one-way linearised law.

    Examples
    --------
    >>> m = orifice_mass_flow_two_way_linearised_kg_per_s(1e-4, 2e-4, 0.9e5, 300.0, 1.4, 287.0,
    ...                                                   1e5, 300.0, 1.4, 287.0, 0.99)
    >>> round(m, 5)                     # pr = 0.9 < 0.99: the exact law
    -0.0288
    """
    if p_a_pa >= p_b_pa:
        return orifice_mass_flow_linearised_kg_per_s(
            cd_area_in_m2, p_a_pa, t_a_k, p_b_pa, gamma_a, r_a_j_per_kg_k, pr_linear
        )
    return -orifice_mass_flow_linearised_kg_per_s(
        cd_area_out_m2, p_b_pa, t_b_k, p_a_pa, gamma_b, r_b_j_per_kg_k, pr_linear
    )
