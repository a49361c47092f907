"""Slider-crank kinematics of one cylinder (docs/physics.md §1.1).

Crank angle θ [rad] is 0 at TDC (firing TDC in the cycle convention of the project); the
crank radius is a = S/2, the connecting-rod length l, the bore B. No piston-pin offset.

    s(θ)  = a cosθ + sqrt(l² − a² sin²θ)            piston-pin distance from the crank axis [m]
    x(θ)  = l + a − s(θ)                             piston distance below its TDC position [m]
    V(θ)  = V_c + (π B²/4) x(θ),  V_c = V_d/(r_c − 1),  V_d = π B² S/4
    dV/dθ = (π B²/4) a sinθ [1 + a cosθ / sqrt(l² − a² sin²θ)]      (derived, docs/physics.md §1.1)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def piston_displacement_m(theta_rad, stroke_m, conrod_m):
    """Piston distance below its TDC position x(θ) = l + a − s(θ).

    Parameters
    ----------
    theta_rad : float
        Crank angle from TDC [rad].
    stroke_m : float
        Stroke S = 2a [m].
    conrod_m : float
        Connecting-rod length l [m] (l > S/2).

    Returns
    -------
    float
        x in [0, S] [m].

    Checked against the normalised exact form y/S = (1−cosθ)/2 + (1 − sqrt(1 − ε² sin²θ))/(2ε),
    ε = S/(2l), of crs196/chemical-oxen `VolumeandSuch.m` [S37], and x(0) = 0, x(π) = S.

    Examples
    --------
    >>> import math
    >>> piston_displacement_m(0.0, 0.101, 0.155)
    0.0
    >>> round(piston_displacement_m(math.pi, 0.101, 0.155), 12)
    0.101
    """
    a = 0.5 * stroke_m
    sin_t = math.sin(theta_rad)
    root = conrod_m * conrod_m - a * a * sin_t * sin_t
    if root < 0.0:
        root = 0.0
    s = a * math.cos(theta_rad) + math.sqrt(root)
    return conrod_m + a - s


@njit(cache=True)
def cylinder_volume_m3(theta_rad, bore_m, stroke_m, conrod_m, cr):
    """Cylinder volume V(θ) = V_c + (π B²/4) x(θ), V_c = V_d/(r_c − 1), V_d = π B² S/4.

    Parameters
    ----------
    theta_rad : float
        Crank angle from TDC [rad].
    bore_m, stroke_m, conrod_m : float
        Bore B, stroke S, rod length l [m].
    cr : float
        Geometric compression ratio r_c [-] (> 1).

    Returns
    -------
    float
        V [m³].

    Checked against the analytic end points of the slider crank, V(0) = V_c and
    V(π) = V_c + V_d.

    Examples
    --------
    >>> import math
    >>> round(cylinder_volume_m3(0.0, 0.0875, 0.101, 0.155, 9.4) * 1e6, 2)       # V_c [cm³]
    72.3
    >>> round(cylinder_volume_m3(math.pi, 0.0875, 0.101, 0.155, 9.4) * 1e6, 2)   # V_c + V_d [cm³]
    679.64
    """
    area = 0.25 * math.pi * bore_m * bore_m
    vd = area * stroke_m
    vc = vd / (cr - 1.0)
    return vc + area * piston_displacement_m(theta_rad, stroke_m, conrod_m)


@njit(cache=True)
def cylinder_dvdtheta_m3_per_rad(theta_rad, bore_m, stroke_m, conrod_m, cr=0.0):
    """Analytic dV/dθ = (π B²/4) a sinθ [1 + a cosθ / sqrt(l² − a² sin²θ)].

    Parameters
    ----------
    theta_rad : float
        Crank angle from TDC [rad].
    bore_m, stroke_m, conrod_m : float
        Bore B, stroke S, rod length l [m].
    cr : float
        Accepted only so that the argument list matches :func:`cylinder_volume_m3` [-]; the
        derivative does not depend on it (the clearance volume is a constant).

    Returns
    -------
    float
        dV/dθ [m³/rad].

    Checked against a central finite difference of :func:`cylinder_volume_m3`, the formula
    derived in docs/physics.md §1.1, and ∫₀^π dV/dθ dθ = V_d (fundamental theorem of calculus).

    Examples
    --------
    >>> import math
    >>> round(cylinder_dvdtheta_m3_per_rad(math.pi / 2, 0.0875, 0.101, 0.155) * 1e6, 2)  # = A·a
    303.67
    """
    a = 0.5 * stroke_m
    sin_t = math.sin(theta_rad)
    root = conrod_m * conrod_m - a * a * sin_t * sin_t
    if root <= 0.0:
        root = 1e-300
    area = 0.25 * math.pi * bore_m * bore_m
    return area * a * sin_t * (1.0 + a * math.cos(theta_rad) / math.sqrt(root))


@njit(cache=True)
def mean_piston_speed_m_per_s(stroke_m, rpm):
    """Mean piston speed S̄_p = 2 S N, with N = rpm/60.

    Parameters
    ----------
    stroke_m : float
        Stroke S [m].
    rpm : float
        Crank speed [rev/min].

    Returns
    -------
    float
        S̄_p [m/s].

    Checked against the definition S̄_p = 2 S N (docs/physics.md §1.1) as the mean of |dx/dt|
    over one revolution (numerical average of the instantaneous piston speed).

    Examples
    --------
    >>> round(mean_piston_speed_m_per_s(0.101, 3000.0), 6)
    10.1
    """
    return 2.0 * stroke_m * rpm / 60.0


@njit(cache=True)
def piston_speed_m_per_s(theta_rad, stroke_m, conrod_m, rpm):
    """Instantaneous piston speed dx/dt = a ω sinθ [1 + a cosθ / sqrt(l² − a² sin²θ)].

    Parameters
    ----------
    theta_rad : float
        Crank angle from TDC [rad].
    stroke_m, conrod_m : float
        Stroke S and rod length l [m].
    rpm : float
        Crank speed [rev/min]; ω = 2π rpm/60 [rad/s].

    Returns
    -------
    float
        Piston speed [m/s], positive while the piston moves away from TDC.

    Checked against a central finite difference of :func:`piston_displacement_m` times ω, and
    the normalised form u_p/S̄_p = (π/2) sinθ [1 + cosθ/sqrt(R² − sin²θ)], R = l/a
    (docs/physics.md §1.1).

    Examples
    --------
    >>> import math
    >>> round(piston_speed_m_per_s(math.pi / 2, 0.101, 0.155, 3000.0), 3)   # = a ω at 90 deg
    15.865
    """
    a = 0.5 * stroke_m
    omega = 2.0 * math.pi * rpm / 60.0
    sin_t = math.sin(theta_rad)
    root = conrod_m * conrod_m - a * a * sin_t * sin_t
    if root <= 0.0:
        root = 1e-300
    return a * omega * sin_t * (1.0 + a * math.cos(theta_rad) / math.sqrt(root))


def cylinder_volume_array_m3(theta_rad, bore_m, stroke_m, conrod_m, cr):
    """Vectorised numpy version of :func:`cylinder_volume_m3` for arrays of θ.

    Parameters
    ----------
    theta_rad : array_like
        Crank angles from TDC [rad].
    bore_m, stroke_m, conrod_m : float
        Bore B, stroke S, rod length l [m].
    cr : float
        Geometric compression ratio [-].

    Returns
    -------
    numpy.ndarray
        V [m³], same shape as ``theta_rad``.

    Checked against element-wise equality with the scalar :func:`cylinder_volume_m3`.

    Examples
    --------
    >>> import numpy as np
    >>> np.round(cylinder_volume_array_m3([0.0, np.pi], 0.0875, 0.101, 0.155, 9.4) * 1e6, 2)
    array([ 72.3 , 679.64])
    """
    theta = np.asarray(theta_rad, dtype=float)
    a = 0.5 * stroke_m
    area = 0.25 * np.pi * bore_m * bore_m
    vc = area * stroke_m / (cr - 1.0)
    s = a * np.cos(theta) + np.sqrt(np.maximum(conrod_m**2 - (a * np.sin(theta)) ** 2, 0.0))
    return vc + area * (conrod_m + a - s)
