"""Laminar burning velocity: Metghalchi & Keck (1982) with residual dilution (docs/physics.md §3.1).

    S_L = S_L0 (T_u/T_0)^α (p/p_0)^β · D(x_dil)
    S_L0 = B_m + B_φ (φ − φ_m)²,  α = α0 + α1 (φ − 1),  β = β0 + β1 (φ − 1)
    T_0 = T_U_REF_K = 298 K,  p_0 = P_U_REF_PA = 1 atm = 101325 Pa
    D(x_dil) = max(0, 1 − dil_coeff · x_dil^dil_exp)

Dilution options (choose by parameters):
* engine-code form 1 − 2.06 x^0.77 (dil_coeff = 2.06, dil_exp = 0.77; "calcFlameSpeedHeywood"
  UDF [S3], usually attributed to Rhodes & Keck 1985, attribution unsourced), the default of the
  engine spec;
* the linear form 1 − 2.1 f of the Metghalchi–Keck abstract [S2] (dil_coeff = 2.1, dil_exp = 1.0).
x_dil is the mass fraction of burned-gas diluent (residual + EGR). The fit range is
p 0.4–50 atm, T_u 298–700 K, φ 0.8–1.5; values outside are extrapolations.

``T_U_REF_K`` = 298 K is the reference temperature *of the correlation* (the unburned-gas
temperature at which S_L0 was fitted), not the 298.15 K thermochemical / ambient reference
``enginecal.constants.T_STANDARD_K``; the two are kept apart on purpose.
"""

from __future__ import annotations

from numba import njit

from enginecal.constants import P_STANDARD_PA

T_U_REF_K = 298.0
"""Reference unburned-gas temperature of the Metghalchi–Keck fit [K] (not 298.15 K)."""
P_U_REF_PA = P_STANDARD_PA
"""Reference pressure of the Metghalchi–Keck fit, 1 atm [Pa]."""

# Metghalchi–Keck coefficients (φ_m [-], B_m [m/s], B_φ [m/s]) from OpenFOAM `Sl.H` [S1].
MK_ISO_OCTANE = (1.13, 0.2632, -0.8472)
MK_PROPANE = (1.08, 0.3422, -1.3865)
MK_METHANOL = (1.11, 0.3692, -1.4051)
# Temperature / pressure exponent coefficients (α0, α1, β0, β1) [-] [S1].
MK_EXPONENTS = (2.18, -0.8, -0.16, 0.22)
# Dilution options (dil_coeff, dil_exp) [-].
DILUTION_ENGINE_CODE = (2.06, 0.77)
DILUTION_MK_LINEAR = (2.1, 1.0)


@njit(cache=True)
def dilution_factor(x_dil, dil_coeff, dil_exp):
    """Dilution factor D = max(0, 1 − dil_coeff · x_dil^dil_exp) of the laminar flame speed.

    Parameters
    ----------
    x_dil : float
        Burned-gas diluent (residual + EGR) mass fraction [-]; values <= 0 give 1.
    dil_coeff, dil_exp : float
        Coefficient and exponent [-]: (2.06, 0.77) engine-code form, (2.1, 1.0) the linear
        Metghalchi–Keck form.

    Returns
    -------
    float
        D in [0, 1] [-].

    Checked against D(0.10) = 0.650 for (2.06, 0.77) (the value computed in docs/physics.md
    §3.1), 1 − 2.1 f for the linear Metghalchi–Keck form [S2], and the clipping at 0.

    Examples
    --------
    >>> round(dilution_factor(0.10, 2.06, 0.77), 3)
    0.65
    >>> dilution_factor(0.9, 2.1, 1.0)
    0.0
    """
    if x_dil <= 0.0:
        return 1.0
    d = 1.0 - dil_coeff * x_dil**dil_exp
    return d if d > 0.0 else 0.0


@njit(cache=True)
def laminar_flame_speed_m_per_s(
    t_u_k, p_pa, phi, x_dil, bm, bphi, phi_m, alpha0, alpha1, beta0, beta1, dil_coeff, dil_exp
):
    """Metghalchi–Keck laminar burning velocity with residual dilution.

    Parameters
    ----------
    t_u_k : float
        Unburned-gas temperature [K].
    p_pa : float
        Pressure [Pa].
    phi : float
        Fuel/air equivalence ratio [-].
    x_dil : float
        Burned-gas diluent mass fraction [-].
    bm, bphi : float
        B_m and B_φ of S_L0 = B_m + B_φ (φ − φ_m)² [m/s].
    phi_m : float
        Equivalence ratio of the peak flame speed [-].
    alpha0, alpha1, beta0, beta1 : float
        Temperature and pressure exponents α = α0 + α1 (φ − 1), β = β0 + β1 (φ − 1) [-].
    dil_coeff, dil_exp : float
        Dilution law, see :func:`dilution_factor` [-].

    Returns
    -------
    float
        S_L [m/s]; S_L0 is clipped at >= 0 and non-positive T or p return 0.

    Checked against the values computed in docs/physics.md §3.1 for iso-octane at φ = 1:
    24.9 cm/s (298 K, 1 atm), 59.4 cm/s (500 K, 5 atm), 99.2 cm/s (700 K, 20 atm),
    118.7 cm/s (800 K, 40 atm), and the factor 0.650 at x_dil = 0.10.

    Examples
    --------
    >>> phi_m, bm, bphi = MK_ISO_OCTANE
    >>> a0, a1, b0, b1 = MK_EXPONENTS
    >>> s = laminar_flame_speed_m_per_s(500.0, 5 * 101325.0, 1.0, 0.0, bm, bphi, phi_m,
    ...                                 a0, a1, b0, b1, *DILUTION_ENGINE_CODE)
    >>> round(s * 100, 1)   # [cm/s]
    59.4
    """
    if t_u_k <= 0.0 or p_pa <= 0.0:
        return 0.0
    dphi = phi - phi_m
    s0 = bm + bphi * dphi * dphi
    if s0 <= 0.0:
        return 0.0
    alpha = alpha0 + alpha1 * (phi - 1.0)
    beta = beta0 + beta1 * (phi - 1.0)
    s = s0 * (t_u_k / T_U_REF_K) ** alpha * (p_pa / P_U_REF_PA) ** beta
    return s * dilution_factor(x_dil, dil_coeff, dil_exp)
