"""Map-based feed-forward control (dissertation §7.5, Fig. 7-5's FF path).

From a torque demand T_d [N m] at the engine's speed N [rev/min]:

1. BMEP = 4π T_d / V_d [kPa] (four-stroke; brake torque and BMEP are the same quantity);
2. CMV, ICL, ECL and spark from the calibrated set-point maps of chapter 5 (``enginecal
   calibrate``'s ``maps.parquet``, one objective), interpolated bilinearly in (N, BMEP) —
   bilinear interpolation of maps that satisfy rate limits between neighbouring cells
   (|Δcam/ΔN| ≤ C1, |Δcam/ΔBMEP| ≤ C2, the same for spark) satisfies them everywhere between
   the cells, so the feed-forward commands keep the maps' limits; cells without a set point
   (above full load, outside the networks' domain) take the value of the nearest calibrated
   cell at the same speed (held, never extrapolated); the CMV is the nearest cell's position
   (a switch is not interpolated), blocked only where the maps allow it;
3. throttle from the COM's inverse (6-4 … 6-9 at steady state): the MAP at which the COM's
   torque network gives T_d at those actuator positions (bisection-safe Brent on
   [MAP_MIN_KPA, p_0·PR_MAX]), then the plate angle at which the throttle's orifice flow at that
   MAP equals the cylinders' air flow (the manifold's equilibrium ṁ_thr = ṁ_cyl, Brent on the
   plate angle). A demand out of reach gives the nearest bound (closed or wide open) and is
   flagged ``saturated``.

The reference also carries the residual-gas fraction the COM predicts at the feed-forward point
(the NMPC's residual reference, 7-17) and the MAP.

Checked in tests/control/test_feedforward.py: on the bundled COM the throttle found gives the
demanded torque at steady state (COM steady state + one cycle) to 0.1 %; map interpolation is
exact at the cells and stays within the rate limits between them; held (not extrapolated)
beyond the last calibrated cell; bad input is a one-line error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from enginecal.errors import bad

__all__ = ["FeedForward", "FeedForwardReference", "MapSchedule"]

MAP_MIN_KPA = 15.0
"""Lowest MAP [kPa] the inverse searches (below the COM's training data)."""
PR_MAX = 0.995
"""Highest manifold/ambient pressure ratio the inverse searches (wide-open throttle)."""
THROTTLE_RANGE_DEG = (2.0, 80.0)
"""Plate-angle range [deg] of the inverse (the COM plant's bounds)."""


@dataclass(frozen=True)
class FeedForwardReference:
    """One feed-forward command and what the COM predicts there.

    Angles [deg] (ICL ATDC, ECL BTDC gas exchange, spark BTDC firing), ``cmv`` 0 = unblocked /
    1 = blocked, ``bmep_kpa`` [kPa] of the demand, ``map_kpa`` [kPa] the MAP giving the demand,
    ``residual_fraction`` [-] the COM's residual there, ``saturated`` True when the demand is
    out of the throttle's reach (the nearest bound is commanded)."""

    throttle_deg: float
    icl_atdc: float
    ecl_btdc: float
    spark_btdc: float
    cmv: float
    bmep_kpa: float
    map_kpa: float
    residual_fraction: float
    saturated: bool

    def commands(self) -> dict[str, float]:
        """The actuator commands as a dict of :class:`enginecal.sim.transient.Commands`
        fields."""
        return {"throttle_deg": self.throttle_deg, "icl_atdc": self.icl_atdc,
                "ecl_btdc": self.ecl_btdc, "spark_btdc": self.spark_btdc, "cmv": self.cmv}


class MapSchedule:
    """The calibrated set-point maps of one objective as functions of (rpm, BMEP).

    Parameters
    ----------
    maps : str, path or dict of arrays
        ``maps.parquet`` of ``enginecal calibrate`` (long form) or its table.
    objective : str, optional
        ``fuel`` or ``fuel+stability`` (default: ``fuel+stability`` when present).
    """

    COLUMNS = ("icl_atdc", "ecl_btdc", "spark_btdc")

    def __init__(self, maps: Any, objective: str | None = None) -> None:
        from enginecal.calibration.export import _pick_objective
        from enginecal.calibration.maps import read_maps

        t = maps if isinstance(maps, dict) else read_maps(maps)
        self.objective = _pick_objective(t, objective)
        m = np.asarray(t["objective"]).astype(str) == self.objective
        rpm = np.asarray(t["rpm"], float)[m]
        bmep = np.asarray(t["bmep_kpa"], float)[m]
        ok = np.asarray(t["in_domain"], bool)[m]
        if not ok.any():
            raise bad("maps", f"objective {self.objective!r}", "has no calibrated cell")
        self.rpm_axis = np.unique(rpm)
        self.bmep_axis = np.unique(bmep)
        i = np.searchsorted(self.rpm_axis, rpm)
        j = np.searchsorted(self.bmep_axis, bmep)
        shape = (self.rpm_axis.size, self.bmep_axis.size)
        valid = np.zeros(shape, bool)
        valid[i[ok], j[ok]] = True
        if not valid.any(axis=1).all():
            k = int(np.flatnonzero(~valid.any(axis=1))[0])
            raise bad("maps", f"{self.rpm_axis[k]:g} rpm", "no calibrated cell at this speed")
        self.valid = valid
        self.grids: dict[str, np.ndarray] = {}
        cols = {c: np.asarray(t[c], float)[m] for c in self.COLUMNS}
        cols["cmv"] = (np.asarray(t["cmv"]).astype(str)[m] == "blocked").astype(float)
        for c, v in cols.items():
            g = np.full(shape, np.nan)
            g[i[ok], j[ok]] = v[ok]
            self.grids[c] = _hold_nearest_in_bmep(g, valid)

    def __call__(self, rpm: float, bmep_kpa: float) -> dict[str, float]:
        """ICL, ECL, spark [deg] (bilinear) and CMV (nearest cell) at one point; speed and
        BMEP are held at the map's edges."""
        r = float(np.clip(rpm, self.rpm_axis[0], self.rpm_axis[-1]))
        b = float(np.clip(bmep_kpa, self.bmep_axis[0], self.bmep_axis[-1]))
        i, fr = _bracket(self.rpm_axis, r)
        j, fb = _bracket(self.bmep_axis, b)
        out = {}
        for c in self.COLUMNS:
            g = self.grids[c]
            out[c] = float((1 - fr) * ((1 - fb) * g[i, j] + fb * g[i, j + 1])
                           + fr * ((1 - fb) * g[i + 1, j] + fb * g[i + 1, j + 1]))
        ii = i + (1 if fr > 0.5 else 0)
        jj = j + (1 if fb > 0.5 else 0)
        out["cmv"] = float(self.grids["cmv"][ii, jj])
        return out


def _bracket(axis: np.ndarray, v: float) -> tuple[int, float]:
    """Index i and fraction f with v = (1−f)·axis[i] + f·axis[i+1] (a one-point axis: 0, 0)."""
    if axis.size == 1:
        return 0, 0.0
    i = int(np.clip(np.searchsorted(axis, v, side="right") - 1, 0, axis.size - 2))
    return i, float((v - axis[i]) / (axis[i + 1] - axis[i]))


def _hold_nearest_in_bmep(g: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Each row's (speed's) cells without a set point take the nearest calibrated cell's value
    along BMEP (a one-point axis is padded so that bilinear interpolation needs no branch)."""
    out = g.copy()
    for i in range(g.shape[0]):
        ok = np.flatnonzero(valid[i])
        miss = np.flatnonzero(~valid[i])
        if miss.size:
            near = ok[np.argmin(np.abs(miss[:, None] - ok[None, :]), axis=1)]
            out[i, miss] = g[i, near]
    if out.shape[0] == 1:
        out = np.vstack([out, out])
    if out.shape[1] == 1:
        out = np.hstack([out, out])
    return out


class FeedForward:
    """The map-based feed-forward controller: torque demand → actuator commands.

    Parameters
    ----------
    com : ControlOrientedModel
        The control-oriented model (its torque, air and residual networks and throttle).
    maps : MapSchedule, path or table
        The calibrated set-point maps (see :class:`MapSchedule`).
    displacement_m3 : float, optional
        Engine displacement [m³] (default: the COM's).
    objective : str, optional
        Which objective's maps (with a path or table).

    :meth:`reference` returns a :class:`FeedForwardReference`; :meth:`controller` the
    ``controller(plant, demand_nm, segment)`` callable of
    :func:`enginecal.control.scenario.run_scenario`.
    """

    def __init__(self, com, maps: Any, displacement_m3: float | None = None,
                 objective: str | None = None) -> None:
        self.com = com
        self.maps = maps if isinstance(maps, MapSchedule) else MapSchedule(maps, objective)
        self.displacement_m3 = float(displacement_m3 if displacement_m3 is not None
                                     else com.scalars["displacement_m3"])
        if not (math.isfinite(self.displacement_m3) and self.displacement_m3 > 0):
            raise bad("displacement_m3", self.displacement_m3, "a positive volume [m³]")

    def bmep_kpa(self, torque_nm: float) -> float:
        """BMEP [kPa] of a brake torque [N m]: 4π T / V_d."""
        return 4.0 * math.pi * float(torque_nm) / self.displacement_m3 / 1e3

    def reference(self, rpm: float, torque_demand_nm: float) -> FeedForwardReference:
        """The feed-forward command for a torque demand [N m] at a speed [rev/min]."""
        from scipy.optimize import brentq

        from enginecal.control.com import _NUMBA, P_NET_AIR, P_NET_TQ, P_NET_XRES, WORK_SIZE

        for name, v in (("rpm", rpm), ("torque_demand_nm", torque_demand_nm)):
            if not math.isfinite(float(v)):
                raise bad(name, v, "a finite number")
        if not 300.0 <= rpm <= 8000.0:
            raise bad("rpm", rpm, "300..8000 rev/min")
        bmep = self.bmep_kpa(torque_demand_nm)
        s = self.maps(rpm, bmep)
        p = self.com.p
        work = np.zeros(WORK_SIZE)
        net, flow = _NUMBA["_net"], _NUMBA["_throttle_flow"]
        args = (s["icl_atdc"], s["ecl_btdc"], s["spark_btdc"], s["cmv"])

        def torque(map_kpa: float) -> float:
            return net(p, int(p[P_NET_TQ]), rpm, map_kpa, *args, work)

        p0_kpa = float(self.com.scalars["p_amb_pa"]) / 1e3
        lo, hi = MAP_MIN_KPA, PR_MAX * p0_kpa
        t_lo, t_hi = torque(lo) - torque_demand_nm, torque(hi) - torque_demand_nm
        saturated = False
        if t_lo >= 0.0:
            map_kpa, saturated = lo, True
        elif t_hi <= 0.0:
            map_kpa, saturated = hi, True
        else:
            map_kpa = float(brentq(lambda m: torque(m) - torque_demand_nm, lo, hi, xtol=1e-6))
        pm = map_kpa * 1e3
        m_cyl = net(p, int(p[P_NET_AIR]), rpm, map_kpa, s["icl_atdc"], s["ecl_btdc"], s["cmv"],
                    0.0, work) / 3600.0

        def balance(a: float) -> float:
            return flow(p, a, pm) - m_cyl

        a_lo, a_hi = THROTTLE_RANGE_DEG
        if balance(a_lo) >= 0.0:
            thr, saturated = a_lo, True
        elif balance(a_hi) <= 0.0:
            thr, saturated = a_hi, True
        else:
            thr = float(brentq(balance, a_lo, a_hi, xtol=1e-6))
        xres = net(p, int(p[P_NET_XRES]), rpm, map_kpa, *args, work)
        return FeedForwardReference(thr, s["icl_atdc"], s["ecl_btdc"], s["spark_btdc"],
                                    s["cmv"], bmep, map_kpa, float(xres), saturated)

    def controller(self):
        """``controller(plant, demand_nm, segment) -> commands`` for
        :func:`enginecal.control.scenario.run_scenario`: the feed-forward at the plant's
        current speed, every cycle."""
        def ff(plant, demand_nm, segment):
            return self.reference(float(plant.rpm), float(demand_nm)).commands()
        return ff
