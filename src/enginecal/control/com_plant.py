"""The COM as a cycle-by-cycle plant with the interface of the high-fidelity transient engine.

:class:`ComPlant` wraps :class:`enginecal.control.com.ControlOrientedModel`'s compiled cycle
map: ``step_cycle(command, load_torque_nm, dyno_rpm)`` returns one row with the
:data:`enginecal.sim.transient.TRAJECTORY_COLUMNS`, so scenarios, the CLI and the validation
run either plant the same way.
"""

from __future__ import annotations

import math
import time

import numpy as np

from enginecal.control.com import N_U, N_X, N_Y, OUTPUTS, P_INERTIA, _step_many
from enginecal.errors import bad
from enginecal.sim.transient import Commands, Dynamometer, TorqueLoad, VehicleLoad

__all__ = ["ComPlant", "com_feedforward", "mismatched_com"]


class ComPlant:
    """The control-oriented model run cycle by cycle from a steady start.

    Parameters
    ----------
    com : ControlOrientedModel
    start : enginecal.control.scenario.InitialPoint or mapping
        rpm, throttle_deg or bmep_kpa, spark_btdc (a number), icl_atdc, ecl_btdc, cmv.
    load : Dynamometer | TorqueLoad | VehicleLoad, optional (default: dynamometer)
    sections : TransientSections, optional (vehicle and driveline data for a vehicle load)
    """

    def __init__(self, com, start, load=None, sections=None) -> None:
        from enginecal.engines.sections_transient import transient_sections

        self.com = com
        self.sections = sections if sections is not None else transient_sections()
        get = start.get if isinstance(start, dict) else (lambda k, d=None: getattr(start, k, d))
        rpm = float(get("rpm"))
        self.load = load if load is not None else Dynamometer(rpm)
        if isinstance(self.load, VehicleLoad):
            self.load.bind(self.sections)
        if isinstance(self.load, Dynamometer) and self.load.rpm is None:
            self.load.rpm = rpm
        s = com.scalars
        icl = get("icl_atdc") if get("icl_atdc") is not None else s["icl_default_atdc"]
        ecl = get("ecl_btdc") if get("ecl_btdc") is not None else s["ecl_default_btdc"]
        spark = get("spark_btdc", 30.0)
        if spark == "mbt":
            raise bad("spark_btdc", "mbt", "a number for the COM plant")
        cmv = get("cmv", "unblocked")
        cmv = 1.0 if cmv in ("blocked", 1, 1.0) else 0.0
        thr = get("throttle_deg")
        if thr is None:
            thr = self._throttle_for_bmep(rpm, float(get("bmep_kpa")), icl, ecl, spark, cmv)
        self.x = com.steady_state(rpm, float(thr), float(icl), float(ecl), float(spark), cmv)
        self.p = com.parameters(self.load, self.sections)
        self.actual = Commands(float(thr), float(icl), float(ecl), float(spark), cmv)
        self.command = self.actual
        self._x_buf = np.zeros((2, N_X))
        self._y_buf = np.zeros((1, N_Y))
        self._u = np.zeros(N_U)
        self.time_s = 0.0
        self.cycle = 0
        self.start_wall_time_s = 0.0
        # the start torque (balance load)
        _x, y = com.step(self.x, self._inputs(self.actual, 0.0, rpm))
        self.start_torque_nm = float(y[0])
        if isinstance(self.load, VehicleLoad):
            self._t0_nm = self._vehicle_t0()
        self.inertia_kg_m2 = float(self.p[P_INERTIA])

    def _throttle_for_bmep(self, rpm, bmep_kpa, icl, ecl, spark, cmv) -> float:
        from scipy.optimize import brentq

        vd = self.com.scalars["displacement_m3"]
        target = bmep_kpa * 1e3 * vd / (4.0 * math.pi)

        def f(thr):
            x = self.com.steady_state(rpm, thr, icl, ecl, spark, cmv)
            _x, y = self.com.step(x, [thr, icl, ecl, spark, cmv, 0.0, rpm])
            return y[0] - target

        lo, hi = 2.0, 80.0
        if f(lo) > 0 or f(hi) < 0:
            raise bad("bmep_kpa", bmep_kpa, f"reachable by the COM at {rpm:g} rpm")
        return float(brentq(f, lo, hi, xtol=1e-4))

    def _vehicle_t0(self) -> float:
        """Rolling + grade torque on the crank [N m] (aerodynamic part is c₂ω² in p)."""
        v = self.sections.vehicle
        d = self.sections.driveline
        i = d.overall_ratio(self.load.gear)
        f0 = v.road_force_n(0.0)
        return f0 * v.wheel_radius_m / (i * d.efficiency)

    def _inputs(self, cmd: Commands, t_load: float, dyno_rpm: float) -> np.ndarray:
        u = self._u
        u[:] = (cmd.throttle_deg, cmd.icl_atdc, cmd.ecl_btdc, cmd.spark_btdc, cmd.cmv, t_load,
                dyno_rpm)
        return u

    @property
    def rpm(self) -> float:
        """Engine speed now [rev/min]."""
        return float(self.x[5])

    @property
    def kinetic_energy_j(self) -> float:
        """½ I_eff ω² [J]."""
        w = self.rpm * math.pi / 30.0
        return 0.5 * self.inertia_kg_m2 * w * w

    def step_cycle(self, command: Commands | None = None, load_torque_nm: float | None = None,
                   dyno_rpm: float | None = None) -> dict[str, float]:
        """Advance one engine cycle; the row has the transient-plant columns."""
        wall0 = time.perf_counter()
        if command is not None:
            self.command = command
        if load_torque_nm is not None and isinstance(self.load, TorqueLoad):
            self.load.load_nm = float(load_torque_nm)
        if dyno_rpm is not None and isinstance(self.load, Dynamometer):
            self.load.rpm = float(dyno_rpm)
        if isinstance(self.load, TorqueLoad):
            t0 = self.load.load_nm
        elif isinstance(self.load, VehicleLoad):
            t0 = self._t0_nm
        else:
            t0 = 0.0
        n_dyno = self.load.rpm if isinstance(self.load, Dynamometer) else self.rpm
        u = self._inputs(self.command, t0, n_dyno)
        _step_many(self.p, self.x, u, 1, self._x_buf, self._y_buf)
        self.x = self._x_buf[1].copy()
        y = dict(zip(OUTPUTS, self._y_buf[0].tolist(), strict=True))
        self.time_s += y["cycle_time_s"]
        self.cycle += 1
        x = self.x
        self.actual = Commands(float(x[1]), float(x[2]), float(x[3]), self.command.spark_btdc,
                               float(x[4]))
        a, c = self.actual, self.command
        power_kw = y["torque_nm"] * y["rpm"] * math.pi / 30.0 / 1e3
        fuel_kg_per_h = y["fuel_mg_per_cyl"] * 1e-6 * self.com.scalars["n_cylinders"] \
            / y["cycle_time_s"] * 3600.0
        row = {
            "cycle": self.cycle, "time_s": self.time_s, "rpm": y["rpm"], "rpm_end": self.rpm,
            "torque_nm": y["torque_nm"], "load_torque_nm": y["load_torque_nm"],
            "map_kpa": y["map_kpa"], "residual_fraction": y["residual_fraction"],
            "air_mg_per_cyl": y["air_mg_per_cyl"], "fuel_mg_per_cyl": y["fuel_mg_per_cyl"],
            "nox_g_per_s": y["nox_g_per_s"], "fuel_flow_kg_per_h": fuel_kg_per_h,
            "bsfc_g_per_kwh": y["bsfc_g_per_kwh"] if power_kw > 0 else float("inf"),
            "throttle_deg": a.throttle_deg, "icl_atdc": a.icl_atdc, "ecl_btdc": a.ecl_btdc,
            "spark_btdc": a.spark_btdc, "cmv": a.cmv,
            "throttle_deg_cmd": c.throttle_deg, "icl_atdc_cmd": c.icl_atdc,
            "ecl_btdc_cmd": c.ecl_btdc, "spark_btdc_cmd": c.spark_btdc, "cmv_cmd": c.cmv,
            "air_flow_kg_per_h": y["air_flow_kg_per_h"],
            "throttle_flow_kg_per_h": y["throttle_flow_kg_per_h"],
            "crank_angle_deg": 720.0,
            "wall_time_s": time.perf_counter() - wall0,
        }
        if isinstance(self.load, VehicleLoad):
            row["vehicle_speed_kmh"] = self.load.vehicle_speed_m_per_s(self.rpm,
                                                                       self.sections) * 3.6
        return row


def com_feedforward(com, tol_deg: float = 1e-3):
    """Open-loop feed-forward for torque-demand segments: each cycle, the throttle angle at
    which the COM's steady torque at the plant's current speed, cam and spark commands equals
    the demand (bounded 2..80°; the nearest bound when the demand is out of reach).

    Returns ``controller(plant, demand_nm, segment) -> {"throttle_deg": angle}`` for
    :func:`enginecal.control.scenario.run_scenario` — the static inverse of the COM, not a
    feedback controller (chapter 7's NMPC is built on the same model).
    """
    from scipy.optimize import brentq

    def torque_at(rpm, thr, c):
        x = com.steady_state(rpm, thr, c.icl_atdc, c.ecl_btdc, c.spark_btdc, c.cmv)
        _x, y = com.step(x, [thr, c.icl_atdc, c.ecl_btdc, c.spark_btdc, c.cmv, 0.0, rpm])
        return float(y[0])

    def controller(plant, demand_nm, segment):
        rpm = min(max(plant.rpm, 1000.0), 4500.0)
        c = plant.command
        lo, hi = 2.0, 80.0
        t_lo, t_hi = torque_at(rpm, lo, c) - demand_nm, torque_at(rpm, hi, c) - demand_nm
        if t_lo >= 0.0:
            return {"throttle_deg": lo}
        if t_hi <= 0.0:
            return {"throttle_deg": hi}
        return {"throttle_deg": float(brentq(lambda a: torque_at(rpm, a, c) - demand_nm, lo, hi,
                                             xtol=tol_deg))}

    return controller


def mismatched_com(com, volume_factor: float = 1.1, torque_factor: float = 0.95):
    """A copy of the COM with model mismatch, for testing a controller designed on ``com``:
    the manifold volume times ``volume_factor`` (k_m = R T_m/V_m divided by it: the filling
    dynamics slower for > 1) and the torque network's output times ``torque_factor`` (its
    output scaling, so the steady torque at every state is exactly that share). Both factors
    within 0.5..2.

    Checked in tests/control/test_feedforward.py (steady torque scaled exactly, manifold time
    constant longer for the larger volume).
    """
    from enginecal.control.com import ControlOrientedModel

    for name, v in (("volume_factor", volume_factor), ("torque_factor", torque_factor)):
        if not (isinstance(v, int | float) and math.isfinite(v) and 0.5 <= v <= 2.0):
            raise bad(name, v, "a factor within 0.5..2")
    scalars = dict(com.scalars)
    scalars["k_m_pa_per_kg"] = com.scalars["k_m_pa_per_kg"] / volume_factor
    scalars["manifold_volume_m3"] = com.scalars["manifold_volume_m3"] * volume_factor
    nets = {k: v.copy() for k, v in com.networks.items()}
    tq = nets["torque"]
    n_in = int(tq[0])
    tq[3 + 2 * n_in] *= torque_factor  # y_lo
    tq[4 + 2 * n_in] *= torque_factor  # y_half_span
    info = {**com.info, "mismatch": {"volume_factor": volume_factor,
                                     "torque_factor": torque_factor}}
    return ControlOrientedModel(scalars, nets, info)
