"""Turbulence length scales and gas viscosity for the entrainment model (docs/physics.md §2.1–§2.2).

μ(T) = 1.4615e-6 T^1.5/(T + 110.4)       Sutherland fit for air-like gas, OpenWAM `TTubo.cpp` [S7]
λ = L sqrt(15/Re_t),  Re_t = u' L/ν      Taylor microscale (= sqrt(15 ν/ε) u' with ε = u'³/L) [S24]
L = min(V/(π B²/4), B/2)                 integral scale, dissertation eq. (2-10)
"""

from __future__ import annotations

import math

from numba import njit

SUTHERLAND_C1_PA_S_PER_SQRT_K = 1.4615e-6
SUTHERLAND_S_K = 110.4


@njit(cache=True)
def sutherland_viscosity_pa_s(t_k):
    """Dynamic viscosity of air-like gas μ = 1.4615e-6 T^1.5/(T + 110.4) (Sutherland).

    Parameters
    ----------
    t_k : float
        Gas temperature [K]; non-positive gives 0.

    Returns
    -------
    float
        μ [Pa s].

    Checked against the published value for air μ(300 K) = 1.846e-5 Pa s (Incropera & DeWitt
    property table) within 1 %, and the reference form μ_ref (T/T_ref)^1.5 (T_ref + S)/(T + S)
    with μ_ref = 1.716e-5 Pa s at 273.15 K.

    Examples
    --------
    >>> round(sutherland_viscosity_pa_s(300.0) * 1e5, 3)   # [1e-5 Pa s]
    1.85
    """
    if t_k <= 0.0:
        return 0.0
    return SUTHERLAND_C1_PA_S_PER_SQRT_K * t_k**1.5 / (t_k + SUTHERLAND_S_K)


@njit(cache=True)
def taylor_microscale_m(L_m, u_prime_m_per_s, nu_m2_per_s):
    """Taylor microscale λ = L sqrt(15/Re_t), Re_t = u' L/ν.

    Parameters
    ----------
    L_m : float
        Integral length scale [m].
    u_prime_m_per_s : float
        Turbulence intensity u' [m/s].
    nu_m2_per_s : float
        Kinematic viscosity ν [m²/s].

    Returns
    -------
    float
        λ [m]; +inf for u' <= 0 or L <= 0 (no turbulence: the microscale is unbounded) and 0 for
        ν <= 0.

    Checked against the definition λ = sqrt(15 ν/ε) u' with ε = u'³/L (docs/physics.md §2.1,
    [S24]).

    Examples
    --------
    >>> round(taylor_microscale_m(0.01, 2.0, 1.5e-5) * 1e3, 4)   # [mm]
    1.0607
    """
    if u_prime_m_per_s <= 0.0 or L_m <= 0.0:
        return math.inf
    if nu_m2_per_s <= 0.0:
        return 0.0
    re_t = u_prime_m_per_s * L_m / nu_m2_per_s
    return L_m * math.sqrt(15.0 / re_t)


@njit(cache=True)
def integral_scale_m(v_m3, bore_m):
    """Integral length scale L = min(V/(π B²/4), B/2) (dissertation eq. 2-10).

    Parameters
    ----------
    v_m3 : float
        Instantaneous chamber volume [m³].
    bore_m : float
        Bore B [m].

    Returns
    -------
    float
        L [m]; V/(π B²/4) is the equivalent clearance height.

    Checked against the two branches of eq. (2-10): the equivalent height for a disc-shaped
    volume below B/2 and the cap B/2 above it.

    Examples
    --------
    >>> round(integral_scale_m(1e-4, 0.0875) * 1e3, 2), integral_scale_m(1e-3, 0.0875)   # [mm], [m]
    (16.63, 0.04375)
    """
    h = v_m3 / (0.25 * math.pi * bore_m * bore_m)
    half_b = 0.5 * bore_m
    return h if h < half_b else half_b
