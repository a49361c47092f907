"""Synthetic single-cylinder pressure records with known answers (for tests, examples, demos).

Two generators, both for any :class:`~enginecal.analysis.pressure.CylinderGeometry`:

* :func:`ideal_otto_cycle` — throttled ideal cycle: polytropic compression from intake BDC,
  constant-volume heat addition at TDC, polytropic expansion, intake and exhaust at constant
  pressure. Its gross and net work are known in closed form, so IMEP can be checked against
  the analytic ∮ p dV.
* :func:`synthetic_record` — a continuous multi-cycle record of a fired (or motored) cylinder:
  single-zone compression and expansion with a Wiebe heat release (fourth-order Runge–Kutta),
  joined smoothly to intake and exhaust pressures, so the record is continuous across cycle
  boundaries as a measured one is. Cycle-to-cycle variation scales the heat release; the
  crank angle can be recorded with firing TDC at any angle (e.g. a 0…720 deg record whose firing
  TDC is at 360 deg).

>>> from enginecal.analysis.pressure import CylinderGeometry, analyze_cycles
>>> geo = CylinderGeometry(bore_m=0.0795, stroke_m=0.0955, conrod_m=0.159, compression_ratio=11)
>>> rec = synthetic_record(geo, cycles=3, seed=1)
>>> per, summary = analyze_cycles(**rec, geometry=geo)
>>> summary["cycles"], per[0]["combustion"]
(3, 'fired')
"""

from __future__ import annotations

import numpy as np

from enginecal.analysis.pressure import CylinderGeometry
from enginecal.errors import bad

__all__ = ["ideal_otto_cycle", "synthetic_record", "wiebe_mfb"]

WIEBE_A, WIEBE_M = 5.0, 2.0
"""Wiebe efficiency and form factors of :func:`wiebe_mfb`."""


def wiebe_mfb(theta_deg, start_deg: float, duration_deg: float) -> np.ndarray:
    """Wiebe mass fraction burned x(θ) = 1 − exp(−a u^(m+1)), u = (θ − start)/duration."""
    u = np.clip((np.asarray(theta_deg, dtype=float) - start_deg) / duration_deg, 0.0, None)
    return 1.0 - np.exp(-WIEBE_A * u ** (WIEBE_M + 1.0))


def ideal_otto_cycle(geometry: CylinderGeometry, theta_deg, *, p_intake_pa: float = 50e3,
                     p_exhaust_pa: float = 105e3, n: float = 1.3, jump_ratio: float = 3.0):
    """Ideal throttled cycle on the grid θ [deg, −360…360, 0 = firing TDC].

    Returns
    -------
    (p [Pa], gross work [J], net work [J])
        The exact works ∫ p dV over −180…180 deg and ∮ p dV over the cycle.
    """
    th = np.asarray(theta_deg, dtype=float)
    v = geometry.volume_m3(th)
    v1 = geometry.clearance_volume_m3 + geometry.displacement_m3
    v2 = geometry.clearance_volume_m3
    p2 = p_intake_pa * (v1 / v2) ** n
    p3 = p2 * jump_ratio
    p4 = p3 * (v2 / v1) ** n
    p = np.where(th < -180.0, p_intake_pa, p_exhaust_pa)
    comp = (th >= -180.0) & (th < 0.0)
    expa = (th >= 0.0) & (th <= 180.0)
    p = np.where(comp, p_intake_pa * (v1 / v) ** n, p)
    p = np.where(expa, p3 * (v2 / v) ** n, p)
    w_gross = (p2 * v2 - p_intake_pa * v1) / (1 - n) + (p4 * v1 - p3 * v2) / (1 - n)
    w_net = w_gross + (p_intake_pa - p_exhaust_pa) * geometry.displacement_m3
    return p, float(w_gross), float(w_net)


def _dxdtheta(th, start_deg, duration_deg):
    u = np.clip((th - start_deg) / duration_deg, 0.0, None)
    return WIEBE_A * (WIEBE_M + 1.0) / duration_deg * u**WIEBE_M * np.exp(
        -WIEBE_A * u ** (WIEBE_M + 1.0))


def _closed_part(geometry, theta, p_ivc, heat_j, gamma, start_deg, duration_deg,
                 substeps: int = 4):
    """Single-zone dp/dθ = ((γ−1) Q dx/dθ − γ p dV/dθ) / V from −180 to 180 deg, classical
    Runge–Kutta with ``substeps`` steps per grid step, for all heat releases ``heat_j``
    (array, one per cycle) at once. Returns p [Pa], shape (cycles, theta.size)."""
    q = np.atleast_1d(np.asarray(heat_j, dtype=float))
    step = float(theta[1] - theta[0])
    h = step / substeps
    fine = theta[0] + h * np.arange((theta.size - 1) * substeps + 1)
    mid = fine[:-1] + 0.5 * h
    v, dv, dx = (geometry.volume_m3(fine), geometry.dvdtheta_m3_per_deg(fine),
                 _dxdtheta(fine, start_deg, duration_deg))
    vm, dvm, dxm = (geometry.volume_m3(mid), geometry.dvdtheta_m3_per_deg(mid),
                    _dxdtheta(mid, start_deg, duration_deg))
    g1 = gamma - 1.0

    def f(pk, vv, dvv, dxx):
        return (g1 * q * dxx - gamma * pk * dvv) / vv

    out = np.empty((q.size, theta.size))
    pk = np.full(q.size, float(p_ivc))
    out[:, 0] = pk
    for i in range(fine.size - 1):
        k1 = f(pk, v[i], dv[i], dx[i])
        k2 = f(pk + 0.5 * h * k1, vm[i], dvm[i], dxm[i])
        k3 = f(pk + 0.5 * h * k2, vm[i], dvm[i], dxm[i])
        k4 = f(pk + h * k3, v[i + 1], dv[i + 1], dx[i + 1])
        pk = pk + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if (i + 1) % substeps == 0:
            out[:, (i + 1) // substeps] = pk
    return out


def _blend(th, a, b, pa, pb):
    """Cosine blend from pressure pa at θ = a to pb at θ = b."""
    w = 0.5 - 0.5 * np.cos(np.pi * np.clip((th - a) / (b - a), 0.0, 1.0))
    return pa + (pb - pa) * w


def synthetic_record(
    geometry: CylinderGeometry,
    cycles: int = 20,
    *,
    step_deg: float = 0.5,
    seed: int = 0,
    p_intake_pa: float = 60e3,
    p_exhaust_pa: float = 105e3,
    gamma: float = 1.32,
    heat_j: float | None = None,
    cov_heat: float = 0.03,
    burn_start_deg: float = -15.0,
    burn_duration_deg: float = 50.0,
    motored: bool = False,
    tdc_at_deg: float = 0.0,
    noise_pa: float = 0.0,
) -> dict:
    """A continuous record of ``cycles`` cycles in the long form of the pressure readers.

    Parameters
    ----------
    geometry : CylinderGeometry
        The cylinder.
    cycles : int
        Number of cycles (numbered from 1).
    step_deg : float
        Crank-angle step [deg].
    seed : int
        Seed of the cycle-to-cycle variation and the noise.
    p_intake_pa, p_exhaust_pa : float
        Intake (and compression start at −180 deg) and exhaust pressures [Pa].
    gamma : float
        Ratio of specific heats of the single-zone model [-].
    heat_j : float, optional
        Mean heat release per cycle [J]; default 22 · p_intake · V_d.
    cov_heat : float
        Relative standard deviation of the heat release from cycle to cycle [-].
    burn_start_deg, burn_duration_deg : float
        Wiebe start [deg ATDC] and duration [deg].
    motored : bool
        No heat release (a motored engine).
    tdc_at_deg : float
        Recorded crank angle of firing TDC [deg]: the record's angles are θ + ``tdc_at_deg``
        (360 gives a 0…720 record starting at gas-exchange TDC).
    noise_pa : float
        Standard deviation of white measurement noise [Pa].

    Returns
    -------
    dict
        ``cycle`` (int64), ``crank_deg`` [deg, as recorded], ``pressure_pa`` [Pa].
    """
    if not (isinstance(cycles, int) and 1 <= cycles <= 100_000):
        raise bad("cycles", f"{cycles!r}", "a whole number from 1 to 100000")
    if not (0.0 < step_deg <= 1.0 and (720.0 / step_deg) == round(720.0 / step_deg)):
        raise bad("step_deg", f"{step_deg:g}", "a divisor of 720 deg, at most 1 deg")
    rng = np.random.default_rng(seed)
    theta = -360.0 + step_deg * np.arange(round(720.0 / step_deg))
    closed = (theta >= -180.0) & (theta <= 180.0)
    q_mean = 22.0 * p_intake_pa * geometry.displacement_m3 if heat_j is None else heat_j
    scales = np.clip(rng.normal(1.0, cov_heat, cycles), 0.2, None)
    if motored:
        scales[:] = 0.0
    pc = _closed_part(geometry, theta[closed], p_intake_pa, q_mean * scales, gamma,
                      burn_start_deg, burn_duration_deg)
    out_p = np.empty((cycles, theta.size))
    out_p[:, closed] = pc
    intake = theta < -180.0
    out_p[:, intake] = _blend(theta[intake], -360.0, -320.0, p_exhaust_pa, p_intake_pa)
    exhaust = theta > 180.0
    out_p[:, exhaust] = _blend(theta[exhaust][None, :], 180.0, 240.0, pc[:, -1:],
                               p_exhaust_pa)
    if noise_pa > 0.0:
        out_p = out_p + rng.normal(0.0, noise_pa, out_p.shape)
    return {
        "cycle": np.repeat(np.arange(1, cycles + 1, dtype=np.int64), theta.size),
        "crank_deg": np.tile(theta + tdc_at_deg, cycles),
        "pressure_pa": out_p.ravel(),
    }
