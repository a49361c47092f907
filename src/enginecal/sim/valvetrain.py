"""Valve-train helpers on top of physics.valves: lift curves and flow areas of an EngineSpec's
valves at a given cam position (polynomial lobe or lift table, cam phasing = centreline shift).

Angles are crank angles [deg] with θ = 0 at firing TDC; the gas-exchange TDC is at ±360.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from enginecal.physics.valves import (
    valve_effective_area_m2,
    valve_lift_m,
    valve_lift_table_m,
    valve_zero_lift_half_duration_deg,
)


def lobe_centreline_deg(valve, centreline: float | None = None, kind: str = "intake") -> float:
    """Absolute lobe centreline [deg, in −720…0, firing TDC = 0] for a cam setting.

    Intake: θ_cl = ICL − 360 (ICL in deg ATDC gas exchange); exhaust: θ_cl = 360 − ECL − 720
    (ECL in deg BTDC gas exchange), i.e. the lobes of the cycle that ends at firing TDC.
    """
    c = valve.default_centreline if centreline is None else centreline
    return c - 360.0 if kind == "intake" else -360.0 - c


def lift_curve_m(valve, theta_deg, centreline_abs_deg: float) -> np.ndarray:
    """Valve lift [m] at crank angles θ [deg] for the valve's lift profile and a centreline."""
    th = np.atleast_1d(np.asarray(theta_deg, dtype=float))
    if valve.lift_profile == "table":
        deg = np.asarray(valve.lift_table_deg, dtype=float)
        lift = np.asarray(valve.lift_table_m, dtype=float)
        out = np.array([valve_lift_table_m(t, centreline_abs_deg, deg, lift) for t in th])
    else:
        out = np.array(
            [
                valve_lift_m(t, centreline_abs_deg, valve.event_duration_deg, valve.max_lift_m,
                             valve.event_lift_m)
                for t in th
            ]
        )
    return out


def opening_half_width_deg(valve) -> float:
    """Half of the zero-lift duration [deg CA] of the valve's lobe."""
    if valve.lift_profile == "table":
        deg = np.asarray(valve.lift_table_deg, dtype=float)
        return float(max(abs(deg[0]), abs(deg[-1])))
    return float(
        valve_zero_lift_half_duration_deg(valve.event_duration_deg, valve.max_lift_m,
                                          valve.event_lift_m)
    )


def effective_area_curve_m2(valve, lift_m: np.ndarray, direction: str = "in") -> np.ndarray:
    """Effective flow area C_D·A [m²] of all valves of this kind at the given lifts.

    direction "in" uses the into-cylinder flow coefficients, "out" the out-of-cylinder ones.
    """
    cd = np.asarray(valve.cd_in if direction == "in" else valve.cd_out, dtype=float)
    ld = np.asarray(valve.cd_lift_over_d, dtype=float)
    return np.array(
        [valve_effective_area_m2(x, valve.diameter_m, float(valve.count), ld, cd) for x in lift_m]
    )


@njit(cache=True)
def _area_tables_poly(theta_deg, centreline_abs_deg, duration_deg, max_lift_m, event_lift_m,
                      diameter_m, count, ld, cd_in, cd_out, out_in, out_out):
    for k in range(theta_deg.size):
        x = valve_lift_m(theta_deg[k], centreline_abs_deg, duration_deg, max_lift_m,
                         event_lift_m)
        out_in[k] = valve_effective_area_m2(x, diameter_m, count, ld, cd_in)
        out_out[k] = valve_effective_area_m2(x, diameter_m, count, ld, cd_out)


@njit(cache=True)
def _area_tables_table(theta_deg, centreline_abs_deg, table_deg, table_m, diameter_m, count, ld,
                       cd_in, cd_out, out_in, out_out):
    for k in range(theta_deg.size):
        x = valve_lift_table_m(theta_deg[k], centreline_abs_deg, table_deg, table_m)
        out_in[k] = valve_effective_area_m2(x, diameter_m, count, ld, cd_in)
        out_out[k] = valve_effective_area_m2(x, diameter_m, count, ld, cd_out)


def effective_area_tables_m2(valve, theta_deg, centreline_abs_deg: float,
                             out_in: np.ndarray | None = None,
                             out_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Effective flow areas C_D·A [m²] into and out of the cylinder at crank angles θ [deg].

    The same values as :func:`effective_area_curve_m2` of :func:`lift_curve_m` (the same scalar
    functions in the same order), compiled in one loop: a cam change during a transient rebuilds
    a cylinder's table in well under a millisecond. ``out_in`` / ``out_out`` (same size as θ)
    are filled in place when given.
    """
    th = np.ascontiguousarray(np.atleast_1d(np.asarray(theta_deg, dtype=float)))
    a_in = np.empty_like(th) if out_in is None else out_in
    a_out = np.empty_like(th) if out_out is None else out_out
    ld = np.asarray(valve.cd_lift_over_d, dtype=float)
    cd_in = np.asarray(valve.cd_in, dtype=float)
    cd_out = np.asarray(valve.cd_out, dtype=float)
    if valve.lift_profile == "table":
        _area_tables_table(th, float(centreline_abs_deg),
                           np.asarray(valve.lift_table_deg, dtype=float),
                           np.asarray(valve.lift_table_m, dtype=float), float(valve.diameter_m),
                           float(valve.count), ld, cd_in, cd_out, a_in, a_out)
    else:
        _area_tables_poly(th, float(centreline_abs_deg), float(valve.event_duration_deg),
                          float(valve.max_lift_m), float(valve.event_lift_m),
                          float(valve.diameter_m), float(valve.count), ld, cd_in, cd_out, a_in,
                          a_out)
    return a_in, a_out
