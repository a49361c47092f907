"""The high-fidelity engine in transient: cycle-by-cycle plant with moving actuators and speed.

:class:`TransientEngine` advances the full engine of :mod:`enginecal.sim.engine` (1-D gas path,
two-zone cylinders) one engine cycle (720° crank angle) at a time from its current state,
under actuator commands (:class:`Commands`):

* **actuators** — throttle plate angle, intake and exhaust cam phasers: first-order lags
  (dissertation eq. 6-12) with rate limits, advanced by their exact solution between cylinder
  events; CMV: travels between unblocked (0) and blocked (1) in its switching time (with a
  lag of 1 % of it at the end); spark acts at once. Time constants and limits from the engine's
  ``[actuators]`` section (:mod:`enginecal.engines.sections_transient`).
* **per-cylinder cams** — each cylinder latches the exhaust cam position current at its own
  IVC (its closed cycle then ends, and the cylinder re-opens, at the EVO of that position) and
  the intake cam position current at its own EVO (the intake event that follows, up to its IVC,
  uses that one lift curve). A cam change therefore never re-opens a cylinder at an EVO its
  closed cycle did not end at.
* **speed** — rotational dynamics (6-13) in energy form: over each stretch between two cylinder
  events (an eighth of a cycle in an I4) the crank receives the p dV work of every cylinder
  (open cylinders from the 1-D network, closed ones from their two-zone p–V trace, released
  where its crank angle falls), minus Chen–Flynn friction and the load's work, and
  ½ J ω² changes by exactly that. The load is a dynamometer (speed held), a load torque, or a
  vehicle (:class:`Dynamometer`, :class:`TorqueLoad`, :class:`VehicleLoad`). Inside one stretch
  the network runs at that stretch's speed.
* **fixed time step** — the step of the converged start point is kept for the whole run (it is
  not reset per cycle as separate ``Engine.simulate`` calls would).

Per-cycle outputs (:meth:`TransientEngine.step_cycle`): brake torque (mean and per cylinder),
IMEP, fresh air and fuel per cylinder, residual fraction, MAP, NOx, fuel flow, bsfc, speed,
actual actuator positions and their commands (``*_cmd``).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from enginecal.errors import bad
from enginecal.physics import thermo
from enginecal.physics.friction import chen_flynn_fmep_pa
from enginecal.physics.kinematics import mean_piston_speed_m_per_s
from enginecal.sim import _engine_kernel as EK
from enginecal.sim.cylinder import evo_deg, ivc_deg
from enginecal.sim.engine import Engine, EngineSolution, _pending_from, run_operating_point
from enginecal.sim.gasdyn import NetworkState
from enginecal.sim.operating_point import OperatingPoint

__all__ = [
    "TRAJECTORY_COLUMNS",
    "Commands",
    "Dynamometer",
    "TorqueLoad",
    "TransientEngine",
    "VehicleLoad",
    "lag_rate_step",
]

RPM_LIMITS = (400.0, 7500.0)
# The plant's speed changes at every cylinder event, so it steps on one fixed step (the
# converged point's smallest scheduled step, warm_start["dt_fixed_s"]), not on the
# crank-angle schedule of Engine.simulate: no bins
_NO_SCHEDULE = np.zeros(0)
"""Speeds the transient plant accepts [rev/min]; below: stall, above: over-speed (an error)."""

TRAJECTORY_COLUMNS: tuple[str, ...] = (
    "cycle", "time_s", "rpm", "torque_nm", "load_torque_nm", "map_kpa",
    "residual_fraction", "air_mg_per_cyl", "fuel_mg_per_cyl", "nox_g_per_s",
    "fuel_flow_kg_per_h", "bsfc_g_per_kwh", "throttle_deg", "icl_atdc", "ecl_btdc",
    "spark_btdc", "cmv", "throttle_deg_cmd", "icl_atdc_cmd", "ecl_btdc_cmd", "spark_btdc_cmd",
    "cmv_cmd",
)
"""Columns every per-cycle row of a transient plant carries (high-fidelity and COM)."""


@dataclass(frozen=True)
class Commands:
    """Actuator commands or positions.

    Parameters
    ----------
    throttle_deg : float
        Throttle plate angle [deg] (0 = closed, 80 = WOT).
    icl_atdc : float
        Intake lobe centreline [deg ATDC gas exchange].
    ecl_btdc : float
        Exhaust lobe centreline [deg BTDC gas exchange].
    spark_btdc : float
        Spark advance [deg BTDC firing].
    cmv : float
        Charge-motion valve: 0 = unblocked, 1 = blocked (positions in between while switching).
    """

    throttle_deg: float
    icl_atdc: float
    ecl_btdc: float
    spark_btdc: float
    cmv: float = 0.0

    def updated(self, **changes) -> Commands:
        """A copy with some values changed (``None`` values are ignored)."""
        return replace(self, **{k: float(v) for k, v in changes.items() if v is not None})

    def as_dict(self) -> dict[str, float]:
        """Plain mapping of the five values."""
        return asdict(self)


def lag_rate_step(x: float, command: float, dt_s: float, tau_s: float,
                  rate_per_s: float) -> float:
    """Exact solution over ``dt_s`` [s] of dx/dt = clip((x_cmd − x)/τ, −r, r) (6-12 with a
    rate limit): travel at the rate r while |x_cmd − x| > r τ, then the first-order lag.

    The control-oriented model uses the same solution (:mod:`enginecal.control.com`).
    """
    e0 = command - x
    a = max(abs(e0), 1e-12)
    t1 = max((a - rate_per_s * tau_s) / rate_per_s, 0.0)
    t_r = min(dt_s, t1)
    t_e = max(dt_s - t1, 0.0)
    return command - e0 * (1.0 - rate_per_s * t_r / a) * math.exp(-t_e / tau_s)


# ---------------------------------------------------------------------------------- loads
class Dynamometer:
    """Speed held by the dynamometer [rev/min]; it absorbs whatever torque the engine makes."""

    kind = "dynamometer"
    fixed_speed = True

    def __init__(self, rpm: float | None = None) -> None:
        self.rpm = rpm

    def inertia_kg_m2(self, sections) -> float:
        """Inertia on the crankshaft [kg m²] (the engine's; irrelevant at held speed)."""
        return sections.driveline.engine_inertia_kg_m2

    def torque_nm(self, rpm: float, engine_torque_nm: float) -> float:
        """Dynamometer torque [N m]: equal to the engine's (the speed is held)."""
        return engine_torque_nm


class TorqueLoad:
    """A load torque on the crankshaft [N m] (speed free), e.g. an eddy-current brake in torque
    mode; ``extra_inertia_kg_m2`` is added to the engine's inertia (driveline section)."""

    kind = "torque"
    fixed_speed = False

    def __init__(self, torque_nm: float, extra_inertia_kg_m2: float = 0.0) -> None:
        self.load_nm = float(torque_nm)
        self.extra_inertia_kg_m2 = float(extra_inertia_kg_m2)

    def inertia_kg_m2(self, sections) -> float:
        """Inertia on the crankshaft [kg m²]."""
        return sections.driveline.engine_inertia_kg_m2 + self.extra_inertia_kg_m2

    def torque_nm(self, rpm: float, engine_torque_nm: float) -> float:
        """Load torque [N m]."""
        return self.load_nm


class VehicleLoad:
    """The car of the ``[vehicle]`` and ``[driveline]`` sections in a fixed gear (clutch closed).

    Effective inertia on the crank: J_e + (m r_w² + J_w)/i², i = gear × final drive; external
    torque: road force (rolling, aerodynamic, grade) × r_w / (i η).
    """

    kind = "vehicle"
    fixed_speed = False

    def __init__(self, gear: int | None = None) -> None:
        self.gear = gear

    def _ratio(self, sections) -> float:
        return sections.driveline.overall_ratio(self.gear)

    def inertia_kg_m2(self, sections) -> float:
        """Effective inertia on the crankshaft [kg m²]."""
        d, v = sections.driveline, sections.vehicle
        i = self._ratio(sections)
        return d.engine_inertia_kg_m2 + (v.mass_kg * v.wheel_radius_m**2
                                         + d.wheel_inertia_kg_m2) / (i * i)

    def vehicle_speed_m_per_s(self, rpm: float, sections) -> float:
        """Vehicle speed [m/s] at an engine speed [rev/min]."""
        return rpm * math.pi / 30.0 / self._ratio(sections) * sections.vehicle.wheel_radius_m

    def torque_nm(self, rpm: float, engine_torque_nm: float, sections=None) -> float:
        """Road-load torque on the crankshaft [N m]."""
        s = sections if sections is not None else self._sections
        f = s.vehicle.road_force_n(self.vehicle_speed_m_per_s(rpm, s))
        return f * s.vehicle.wheel_radius_m / (self._ratio(s) * s.driveline.efficiency)

    def bind(self, sections) -> VehicleLoad:
        self._sections = sections
        return self


def _cumulative_work(res) -> tuple[np.ndarray, np.ndarray]:
    """Closed-cycle crank angle [deg, cylinder frame] and cumulative p dV work [J] (trapezoid,
    the same rule as the cycle's ``work_j``)."""
    th = res.traces["theta_deg"]
    p = res.traces["p_pa"]
    v = res.traces["v_m3"]
    w = np.concatenate(([0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(v))))
    return np.asarray(th, dtype=float), w


class TransientEngine:
    """The high-fidelity engine as a cycle-by-cycle transient plant.

    Parameters
    ----------
    engine : Engine
        The engine model (network and flame tables built once).
    start : OperatingPoint
        Initial point (fixed throttle or target BMEP, spark a number or "mbt"); it is converged
        with :func:`enginecal.sim.engine.run_operating_point` unless ``solution`` is given.
    load : Dynamometer | TorqueLoad | VehicleLoad, optional
        Default: a dynamometer holding the start speed.
    sections : TransientSections, optional
        Actuator, driveline and vehicle data; default: the spec's, else the sourced defaults.
    solution : EngineSolution, optional
        A converged solution of ``start`` to begin from (saves converging it again).

    Raises
    ------
    ValueError
        One line for cams of ``start`` outside the spec's phasing range (before converging),
        and the errors of :func:`~enginecal.sim.engine.run_operating_point`.

    :meth:`step_cycle` advances one 720° cycle under a :class:`Commands` (throttle [deg], cams
    [deg], spark [deg BTDC], CMV 0..1) and returns that cycle's row: the
    :data:`TRAJECTORY_COLUMNS` (``time_s`` [s], ``rpm`` [rev/min], ``torque_nm`` [N m],
    ``map_kpa`` [kPa], ``air_mg_per_cyl`` [mg], ``nox_g_per_s`` [g/s], ``bsfc_g_per_kwh``
    [g/kWh], actuator positions and commands, ...) plus per-cylinder torques.

    Checked in tests/sim/test_transient.py: constant commands stay at the converged steady
    state, a throttle step settles to the steady state at the new throttle, the energy of the
    rotating system balances the torque integral, the actuator lag is the exact first-order
    response, and bad commands are one-line errors (docs/design.md §6.7).

    Examples
    --------
    >>> import enginecal as ec
    >>> from enginecal.sim.transient import Commands
    >>> start = ec.OperatingPoint(rpm=2000, throttle_dia_cm=1.6, spark_btdc=25)
    >>> plant = ec.TransientEngine(ec.engine_for(), start)  # doctest: +SKIP
    >>> cmd = Commands(throttle_deg=30.0, icl_atdc=115.0, ecl_btdc=111.0, spark_btdc=25.0)
    >>> row = plant.step_cycle(cmd)  # doctest: +SKIP
    >>> row["rpm"]  # the dynamometer holds the speed  # doctest: +SKIP
    2000.0
    """

    def __init__(self, engine: Engine, start: OperatingPoint, load=None, sections=None,
                 solution: EngineSolution | None = None) -> None:
        from enginecal.engines.sections_transient import transient_sections

        self.engine = engine
        spec = self.spec = engine.spec
        self.sections = sections if sections is not None else transient_sections(spec)
        self.load = load if load is not None else Dynamometer(start.rpm)
        if isinstance(self.load, VehicleLoad):
            self.load.bind(self.sections)
        if isinstance(self.load, Dynamometer) and self.load.rpm is None:
            self.load.rpm = start.rpm
        start.check_against(spec)
        t0 = time.perf_counter()
        if solution is None:
            solution = run_operating_point(engine, start)
        self.start_solution = solution
        self.start_wall_time_s = time.perf_counter() - t0
        out = solution.outputs
        d_cm = start.throttle_dia_cm if start.throttle_dia_cm is not None \
            else out["throttle_dia_cm"]
        spark = float(start.spark_btdc) if start.spark_btdc != "mbt" else out["spark_btdc"]
        icl, ecl = start.cams(spec)
        self.phi = start.phi
        self.p_amb_kpa, self.t_amb_k = start.p_amb_kpa, start.t_amb_k
        self.actual = Commands(
            throttle_deg=spec.intake.throttle_angle_for_diameter_deg(d_cm * 1e-2),
            icl_atdc=icl, ecl_btdc=ecl, spark_btdc=spark,
            cmv=1.0 if start.cmv == "blocked" else 0.0)
        self.command = self.actual
        self._throttle_dia_cm0 = float(d_cm)
        ws = solution.warm_start
        g = spec.geometry
        n_c = self.n_c = g.n_cylinders
        self.state = NetworkState.from_arrays(ws["network"])
        self.kk = np.array(ws["kk"], dtype=float)
        self.pending = dict(ws["pending"])
        self.theta = float(ws["theta_deg"])
        self._cycle_end = round(self.theta / 720.0) * 720.0
        ivc720 = ivc_deg(spec, icl) + 720.0
        evo = evo_deg(spec, ecl)
        self.par = engine._kernel_params(start.rpm, ivc720, evo)
        self.par[EK.E_DT_FIXED] = float(ws.get("dt_fixed_s", 0.0))
        self.tdc = np.array(g.firing_tdc_deg, dtype=float)
        self.cyl_i = np.zeros((n_c, 3), dtype=np.int64)
        self.cyl_f = np.zeros((n_c, 4))
        for c in range(n_c):
            self.cyl_i[c] = (engine._cyl_vols[c], engine._c_int[c], engine._c_exh[c])
            self.cyl_f[c] = (self.tdc[c], ws["open"][c], ivc720, evo)
        self.th_tab, *tabs = engine._valve_tables(icl, ecl)
        self.tables = tuple(tabs)
        self.icl_latched = np.full(n_c, icl)
        self.ecl_latched = np.full(n_c, ecl)
        # closed cylinders: the p–V work of their running closed cycles, by engine crank angle
        self._closed_work: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._p_max_pa = np.zeros(n_c)
        for c, (_ivc_state, res, _m) in enumerate(solution.closed_cycles):
            self._p_max_pa[c] = res.summary["peak_pressure_bar"] * 1e5
            if c in self.pending:
                th_c = (self.theta - self.tdc[c]) % 720.0
                evo_abs = self.theta + (evo - th_c) % 720.0
                th_tr, w = _cumulative_work(res)
                self._closed_work[c] = (evo_abs - evo + th_tr, w)
        self.rpm = float(start.rpm)
        self.time_s = 0.0
        self.cycle = 0
        self.inertia_kg_m2 = self.load.inertia_kg_m2(self.sections)
        self._apply_actuators()

    # ------------------------------------------------------------------ actuators
    def _apply_actuators(self) -> None:
        """Throttle and CMV effective areas of the network from the actual positions."""
        spec = self.spec
        it = spec.intake
        st = self.state
        eng = self.engine
        d = it.throttle_equivalent_diameter_m(self.actual.throttle_deg)
        cda = it.throttle_cd * 0.25 * math.pi * d * d
        st.bc_cda_in[eng._c_throttle] = cda
        st.bc_cda_out[eng._c_throttle] = cda
        pos = min(max(self.actual.cmv, 0.0), 1.0)
        if pos <= 0.0:
            a = math.inf
        else:
            port_d_eq = spec.valves.intake.count**0.5 * it.port_diameter_m
            a_full = it.cmv_cd * 0.25 * math.pi * port_d_eq**2
            a_blk = a_full * it.cmv_blocked_area_fraction
            a = a_blk + (1.0 - pos) * (a_full - a_blk)
        for c in eng._c_cmv:
            st.bc_cda_in[c] = a
            st.bc_cda_out[c] = a
        p_amb = self.p_amb_kpa * 1e3
        for c in (eng._c_inlet, eng._c_outlet):
            st.bc_p_amb[c] = p_amb
            st.bc_t_amb[c] = self.t_amb_k
        st.bc_y_amb[eng._c_inlet] = 0.0
        st.bc_y_amb[eng._c_outlet] = 1.0

    def _advance_actuators(self, dt_s: float) -> None:
        a = self.sections.actuators
        x, u = self.actual, self.command
        cmv_rate = 1.0 / a.cmv_switching_time_s
        self.actual = Commands(
            throttle_deg=lag_rate_step(x.throttle_deg, u.throttle_deg, dt_s,
                                       a.throttle_time_constant_s,
                                       a.throttle_rate_limit_deg_per_s),
            icl_atdc=lag_rate_step(x.icl_atdc, u.icl_atdc, dt_s, a.icl_time_constant_s,
                                   a.icl_rate_limit_deg_per_s),
            ecl_btdc=lag_rate_step(x.ecl_btdc, u.ecl_btdc, dt_s, a.ecl_time_constant_s,
                                   a.ecl_rate_limit_deg_per_s),
            spark_btdc=u.spark_btdc,
            cmv=lag_rate_step(x.cmv, u.cmv, dt_s, 0.01 / cmv_rate, cmv_rate),
        )

    def _check_command(self, cmd: Commands) -> Commands:
        spec, a = self.spec, self.sections.actuators
        if not a.throttle_min_deg <= cmd.throttle_deg <= a.throttle_max_deg:
            raise bad("throttle_deg", cmd.throttle_deg,
                      f"{a.throttle_min_deg:g}..{a.throttle_max_deg:g} deg")
        for name, value, valve in (("icl_atdc", cmd.icl_atdc, spec.valves.intake),
                                   ("ecl_btdc", cmd.ecl_btdc, spec.valves.exhaust)):
            lo, hi = valve.centreline_limits_deg
            if not lo <= value <= hi:
                raise bad(name, value, f"the cam phasing range {lo:g}..{hi:g} deg")
        if not 0.0 <= cmd.spark_btdc <= 50.0:
            raise bad("spark_btdc", cmd.spark_btdc, "0..50 deg BTDC")
        if cmd.cmv not in (0.0, 1.0):
            raise bad("cmv", cmd.cmv, "0 (unblocked) or 1 (blocked)")
        return cmd

    # ------------------------------------------------------------------ one cycle
    def friction_torque_nm(self, rpm: float) -> float:
        """Chen–Flynn friction torque [N m] at a speed with the cylinders' latest peak pressures."""
        g, fr = self.spec.geometry, self.spec.friction
        sp = mean_piston_speed_m_per_s(g.stroke_m, rpm)
        fmep = chen_flynn_fmep_pa(float(np.mean(self._p_max_pa)), sp, fr.chen_flynn_a_pa,
                                  fr.chen_flynn_b, fr.chen_flynn_c_pa_s_per_m,
                                  fr.chen_flynn_d_pa_s2_per_m2)
        return fmep * g.displacement_m3 / (4.0 * math.pi)

    def step_cycle(self, command: Commands | None = None, load_torque_nm: float | None = None,
                   dyno_rpm: float | None = None) -> dict[str, float]:
        """Advance one engine cycle (720°) under ``command`` (held over the cycle).

        ``load_torque_nm`` changes a :class:`TorqueLoad`'s torque and ``dyno_rpm`` a
        :class:`Dynamometer`'s speed from this cycle on. Returns the cycle's outputs
        (:data:`TRAJECTORY_COLUMNS` and more: per-cylinder torque ``torque_cyl<k>_nm``,
        ``rpm_end``, ``vehicle_speed_kmh`` with a vehicle, ``wall_time_s``).

        Parameters
        ----------
        command : Commands, optional
            Throttle [deg], cams [deg], spark [deg BTDC] and CMV [0..1] commands, held over
            the cycle; None keeps the previous command.
        load_torque_nm : float, optional
            New torque of a :class:`TorqueLoad` [N m].
        dyno_rpm : float, optional
            New speed of a :class:`Dynamometer` [rev/min].

        Returns
        -------
        dict of str to float
            The cycle's row, units in the key names (``torque_nm`` [N m], ``map_kpa`` [kPa],
            ``time_s`` [s], ...).
        """
        wall0 = time.perf_counter()
        if command is not None:
            self.command = self._check_command(command)
        if load_torque_nm is not None and isinstance(self.load, TorqueLoad):
            self.load.load_nm = float(load_torque_nm)
        if dyno_rpm is not None and isinstance(self.load, Dynamometer):
            self.load.rpm = float(dyno_rpm)
        eng, spec = self.engine, self.spec
        n_c = self.n_c
        par, cyl_f, kk, st = self.par, self.cyl_f, self.kk, self.state
        net_args = eng.network.kernel_args()
        state_args = st.kernel_args()
        acc = np.zeros((n_c, EK.N_ACC))
        eacc = np.zeros(EK.N_GACC)
        rec_theta = np.zeros(1)
        rec_p = np.zeros((1, 4 * n_c + 1))
        rec_n = np.zeros(1, dtype=np.int64)
        ci_in, ci_out, ce_in, ce_out = self.tables
        self._cycle_end += 720.0
        theta_stop = self._cycle_end
        w_cyl = np.zeros(n_c)  # p dV work of each cylinder in this cycle [J]
        w_fric = w_load = 0.0
        dth_total = dt_total = 0.0
        closed_this: list[tuple[int, object, object, float]] = []
        theta0_cycle, rpm0 = self.theta, self.rpm
        w_open_prev = np.zeros(n_c)
        while True:
            if isinstance(self.load, Dynamometer):
                self.rpm = float(self.load.rpm)
            rpm = self.rpm
            par[EK.E_RPM] = rpm
            th0 = self.theta
            self.theta, ev = EK.run_to_event(
                net_args, state_args, par, self.cyl_i, cyl_f, kk, acc, eacc,
                self.th_tab, ci_in, ci_out, ce_in, ce_out, th0, theta_stop, rec_theta, rec_p,
                rec_n, 10**9, _NO_SCHEDULE, _NO_SCHEDULE)
            th1 = self.theta
            dth = th1 - th0
            dt = dth / (6.0 * rpm)
            # crank work of the stretch: open cylinders (network) + closed ones (p–V traces)
            dw = acc[:, EK.A_W_OPEN] - w_open_prev
            w_open_prev = acc[:, EK.A_W_OPEN].copy()
            for c, (th_abs, w) in self._closed_work.items():
                dw[c] += np.interp(th1, th_abs, w) - np.interp(th0, th_abs, w)
            w_cyl += dw
            dphi = math.radians(dth)
            t_f = self.friction_torque_nm(rpm)
            t_e = float(np.sum(dw)) / dphi - t_f if dphi > 0.0 else -t_f
            t_l = self.load.torque_nm(rpm, t_e)
            w_fric += t_f * dphi
            w_load += t_l * dphi
            if not self.load.fixed_speed:
                omega = rpm * math.pi / 30.0
                e_kin = 0.5 * self.inertia_kg_m2 * omega * omega + (t_e - t_l) * dphi
                omega_new = math.sqrt(max(2.0 * e_kin / self.inertia_kg_m2, 0.0))
                rpm_new = omega_new * 30.0 / math.pi
                if not RPM_LIMITS[0] <= rpm_new <= RPM_LIMITS[1]:
                    raise bad("rpm", round(rpm_new, 1),
                              f"the engine left {RPM_LIMITS[0]:g}..{RPM_LIMITS[1]:g} rpm "
                              f"(stalled or over-sped) at cycle {self.cycle + 1}")
                self.rpm = rpm_new
            self._advance_actuators(dt)
            self._apply_actuators()
            dth_total += dth
            dt_total += dt
            self.time_s += dt
            if ev < 0:
                break
            c, kind = divmod(ev, 2)
            if kind == 0:  # IVC: latch exhaust cam, spark, CMV; run the closed cycle
                ecl_c = self.actual.ecl_btdc
                self.ecl_latched[c] = ecl_c
                evo_c = evo_deg(spec, ecl_c)
                cyl_f[c, 3] = evo_c
                eng.set_cylinder_cams(self.tables, self.th_tab, c, ecl=ecl_c)
                cmv = "blocked" if self.actual.cmv >= 0.5 else "unblocked"
                ivc_c = cyl_f[c, 2]
                ivc_state, res, m = eng._close_cylinder(
                    st, kk, c, ivc_c, self.rpm, float(self.actual.spark_btdc), cmv, ecl_c,
                    self.phi)
                self.pending[c] = _pending_from(res, m, ivc_state.residual_fraction)
                cyl_f[c, 1] = 0.0
                th_tr, w = _cumulative_work(res)
                self._closed_work[c] = (th1 - (ivc_c - 720.0) + th_tr, w)
                self._p_max_pa[c] = res.summary["peak_pressure_bar"] * 1e5
                closed_this.append((c, ivc_state, res, m))
            else:  # EVO: re-open at the EVO the closed cycle ended at; latch the intake cam
                eng._reopen_cylinder(st, kk, c, self.pending.pop(c), cyl_f[c, 3])
                cyl_f[c, 1] = 1.0
                self._closed_work.pop(c, None)
                icl_c = self.actual.icl_atdc
                self.icl_latched[c] = icl_c
                cyl_f[c, 2] = ivc_deg(spec, icl_c) + 720.0
                eng.set_cylinder_cams(self.tables, self.th_tab, c, icl=icl_c)
        if par[EK.E_DT_FIXED] <= 0.0:
            par[EK.E_DT_FIXED] = eng.options.fixed_step_factor * eacc[EK.G_DT_MIN]
        self.cycle += 1
        return self._row(w_cyl, w_fric, w_load, dth_total, dt_total, closed_this, eacc,
                         theta0_cycle, rpm0, time.perf_counter() - wall0)

    def _row(self, w_cyl, w_fric, w_load, dth, dt, closed_this, eacc, theta0, rpm0, wall):
        spec = self.spec
        g = spec.geometry
        vd = g.displacement_per_cyl_m3
        dphi = math.radians(dth)
        t_fric = w_fric / dphi
        torque = (float(np.sum(w_cyl)) - w_fric) / dphi
        f = self.phi / thermo.stoich_afr()
        if closed_this:
            air = float(np.mean([m * (1.0 - s.residual_fraction) / (1.0 + f)
                                 for (_c, s, _r, m) in closed_this]))
            fuel = float(np.mean([r.summary["fuel_mass_mg"] for (_c, _s, r, _m) in closed_this]))
            xres = float(np.mean([s.residual_fraction for (_c, s, _r, _m) in closed_this]))
            nox_g = float(np.sum([r.summary["nox_ei_g_per_kg"] * r.summary["fuel_mass_mg"] * 1e-6
                                  for (_c, _s, r, _m) in closed_this]))
            fuel_tot_kg = float(np.sum([r.summary["fuel_mass_mg"] * 1e-6
                                        for (_c, _s, r, _m) in closed_this]))
        else:  # pragma: no cover - every cycle closes each cylinder once
            air = fuel = xres = nox_g = fuel_tot_kg = float("nan")
        fuel_kg_per_h = fuel_tot_kg / dt * 3600.0
        rpm_mean = dth / (6.0 * dt)
        power_kw = torque * rpm_mean * math.pi / 30.0 / 1e3
        a, u = self.actual, self.command
        row: dict[str, float] = {
            "cycle": self.cycle,
            "time_s": self.time_s,
            "rpm": rpm_mean,
            "rpm_end": self.rpm,
            "torque_nm": torque,
            "load_torque_nm": w_load / dphi,
            "friction_torque_nm": t_fric,
            "imep_net_kpa": float(np.mean(w_cyl)) / vd / 1e3,
            "bmep_kpa": torque * 4.0 * math.pi / g.displacement_m3 / 1e3,
            "map_kpa": eacc[EK.G_P_PLENUM] / max(eacc[EK.G_T], 1e-12) / 1e3,
            "residual_fraction": xres,
            "air_mg_per_cyl": air * 1e6,
            "fuel_mg_per_cyl": fuel,
            "nox_g_per_s": nox_g / dt,
            "fuel_flow_kg_per_h": fuel_kg_per_h,
            "bsfc_g_per_kwh": fuel_kg_per_h * 1e3 / power_kw if power_kw > 0 else float("inf"),
            "throttle_deg": a.throttle_deg,
            "icl_atdc": a.icl_atdc,
            "ecl_btdc": a.ecl_btdc,
            "spark_btdc": a.spark_btdc,
            "cmv": a.cmv,
            "throttle_deg_cmd": u.throttle_deg,
            "icl_atdc_cmd": u.icl_atdc,
            "ecl_btdc_cmd": u.ecl_btdc,
            "spark_btdc_cmd": u.spark_btdc,
            "cmv_cmd": u.cmv,
            "crank_angle_deg": dth,
            "wall_time_s": wall,
        }
        for c in range(self.n_c):
            row[f"torque_cyl{c + 1}_nm"] = (w_cyl[c] - w_fric / self.n_c) / dphi
        if isinstance(self.load, VehicleLoad):
            row["vehicle_speed_kmh"] = self.load.vehicle_speed_m_per_s(self.rpm,
                                                                       self.sections) * 3.6
        return row

    @property
    def kinetic_energy_j(self) -> float:
        """½ J ω² of the rotating system (with the vehicle reflected to the crank) [J]."""
        omega = self.rpm * math.pi / 30.0
        return 0.5 * self.inertia_kg_m2 * omega * omega
