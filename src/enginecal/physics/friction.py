"""Friction mean effective pressure: Chen–Flynn form (docs/physics.md §8.1).

    FMEP = A + B p_max + C S̄_p + D S̄_p²          [Pa], p_max in Pa, S̄_p in m/s

The engine spec stores the constants in kPa-based units (chen_flynn_a_kpa = 40,
chen_flynn_b = 0.005, chen_flynn_c_kpa_s_per_m = 9.0, chen_flynn_d_kpa_s2_per_m2 = 0.09, i.e.
0.4 bar, 0.005, 0.09 bar s/m, 0.0009 bar s²/m² of the "generic four-stroke prior" [S18], not traced
to the 1965 paper); the caller converts them to Pa (× 1000), e.g. with `chen_flynn_constants_pa`.
"""

from __future__ import annotations

from numba import njit

from enginecal.constants import PA_PER_KPA


@njit(cache=True)
def chen_flynn_constants_pa(a_kpa, b, c_kpa_s_per_m, d_kpa_s2_per_m2):
    """Convert Chen–Flynn constants from kPa-based units to the Pa-based units of the FMEP law.

    Parameters
    ----------
    a_kpa : float
        Constant term [kPa].
    b : float
        Coefficient on the peak cylinder pressure [-].
    c_kpa_s_per_m : float
        Coefficient on the mean piston speed [kPa·s/m].
    d_kpa_s2_per_m2 : float
        Coefficient on the mean piston speed squared [kPa·s²/m²].

    Returns
    -------
    tuple of float
        (a_pa [Pa], b [-], c_pa_s_per_m [Pa·s/m], d_pa_s2_per_m2 [Pa·s²/m²]).

    Checked against 1 kPa = 1000 Pa (the spec defaults map to 0.4 bar, 0.09 bar s/m,
    0.0009 bar s²/m²).

    Examples
    --------
    >>> chen_flynn_constants_pa(40.0, 0.005, 9.0, 0.09)
    (40000.0, 0.005, 9000.0, 90.0)
    """
    return a_kpa * PA_PER_KPA, b, c_kpa_s_per_m * PA_PER_KPA, d_kpa_s2_per_m2 * PA_PER_KPA


@njit(cache=True)
def chen_flynn_fmep_pa(p_max_pa, sp_m_per_s, a_pa, b, c_pa_s_per_m, d_pa_s2_per_m2):
    """Chen–Flynn friction mean effective pressure FMEP = A + B p_max + C S̄_p + D S̄_p².

    Parameters
    ----------
    p_max_pa : float
        Peak cylinder pressure [Pa].
    sp_m_per_s : float
        Mean piston speed [m/s].
    a_pa : float
        Constant term [Pa].
    b : float
        Coefficient on the peak pressure [-].
    c_pa_s_per_m : float
        Coefficient on the mean piston speed [Pa·s/m].
    d_pa_s2_per_m2 : float
        Coefficient on the mean piston speed squared [Pa·s²/m²].

    Returns
    -------
    float
        FMEP [Pa].

    Checked against the docs/physics.md §8.1 example p_max = 60 bar, S̄_p = 15 m/s with
    A = 0.4 bar, B = 0.005, C = 0.09 bar s/m, D = 0.0009 bar s²/m² → 2.25 bar.

    Examples
    --------
    >>> round(chen_flynn_fmep_pa(60e5, 15.0, 40e3, 0.005, 9e3, 90.0) / 1e5, 2)   # [bar]
    2.25
    """
    return a_pa + b * p_max_pa + c_pa_s_per_m * sp_m_per_s + d_pa_s2_per_m2 * sp_m_per_s**2
