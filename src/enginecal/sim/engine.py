"""The full four-cylinder engine: 1-D gas path + two-zone cylinders, converged operating points.

Network (built once per EngineSpec from its [intake], [exhaust] and [valves] sections)::

    ambient ─ inlet duct ─ air box ═ throttle ═ plenum ─┬─ runner 1 ─ CMV ─ port 1 ═ IV ═ cyl 1
                                                        ├─ …                              …
    ambient ─ tail pipe ─ down pipe ─ 4-into-1 junction ┴─ exhaust runner+port 1 ═ EV ═ cyl 1

(─ pipe or direct connection, ═ orifice). The throttle is an orifice of the equivalent diameter
between the air-box and plenum volumes; the CMV is an orifice between the runner and the last
``cmv_distance_from_valve_mm`` of the port when blocked and a plain pipe continuation when
unblocked; the valves are orifices of C_D·A(lift) between the port end and the cylinder. With
its valves open a cylinder is a 0-D volume of the network (volume from the slider crank, wall
heat by Woschni with the gas-exchange constant, K–k turbulence fed by the valve jets); at IVC
its trapped state starts the two-zone closed-cycle model (:mod:`enginecal.sim.cylinder`), whose
EVO state re-opens it. Fuel is premixed with the fresh charge (port injection, fully vaporised;
the fresh charge in the pipes is the fuel–air mixture at φ), a simplification that puts the
fuel mass on the air path from the air box on.

Outputs: the docs/design.md §6.1 keys (:data:`enginecal.sim.operating_point.OUTPUT_KEYS`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from enginecal.engines.spec import EngineSpec
from enginecal.physics import thermo
from enginecal.physics.friction import chen_flynn_fmep_pa
from enginecal.physics.kinematics import cylinder_volume_m3, mean_piston_speed_m_per_s
from enginecal.sim import _engine_kernel as EK
from enginecal.sim.cylinder import (
    ClosedCycleOptions,
    ClosedCylinder,
    IVCState,
    evo_deg,
    ivc_deg,
)
from enginecal.sim.gasdyn import NetworkBuilder, NetworkState, _r_cv
from enginecal.sim.operating_point import OperatingPoint
from enginecal.sim.valvetrain import effective_area_tables_m2

R_AIR_J_PER_KG_K = 287.05  # dry air (M = 28.965 g/mol) for the volumetric-efficiency reference


@dataclass(frozen=True)
class SimulationOptions:
    """Numerical settings of the engine simulation."""

    cell_length_m: float = 0.03  # target Δx of the pipes [m]
    cfl: float = 0.8
    fixed_step_factor: float = 0.9  # the step after the first cycle(s): factor × the CFL step
    step_bin_deg: float = 8.0
    """Crank-angle bin of the step schedule [deg, engine cycle; 720/step_bin_deg an integer].
    From the first recorded cycle on, each bin is crossed in the same number of equal steps
    every cycle, fixed_step_factor × the smallest CFL step seen in the bin (raised, never
    lowered, when a later cycle's CFL step is smaller), so the discrete map does not move with
    the state (`_engine_kernel.run_to_event`). 0: one fixed step for the whole cycle,
    fixed_step_factor × the first cycle's smallest CFL step (the scheme before issue 16;
    ~25 % more steps, since the CFL step moves by ±8 % over a cycle and the cold first cycle's
    is ~11 % below the settled cycle's, docs/physics.md §16.5)."""
    tolerance: float = 0.005  # relative change of IMEP, residual and η_v between cycles
    min_cycles: int = 3
    max_cycles: int = 25
    step_deg: float = 0.4
    """Closed-cycle RK4 step [deg CA]. 0.4 moves the settled outputs by ≤ 0.03 % against 0.2
    (13 of 14 sample points; docs/physics.md §16.5) at half the closed-cycle cost; the
    stand-alone closed cycle (ClosedCycleOptions) keeps 0.2."""
    preset_inlet_temperature: bool = False
    """Cold start with the inlet duct and air box at their steady heated temperatures
    (`Engine._preset_inlet_temperatures`) instead of ambient. Off: the start the bundled data
    were made with. On, the air box's slow thermal mode no longer biases a settled point
    (docs/physics.md §16.4: BMEP 0.5–1.9 % high at part load from ambient, 0.02–0.27 % at most
    points preset); the default follows the bundled data's rebuild (issue 16 item 6)."""

    @property
    def n_step_bins(self) -> int:
        """Crank-angle bins of the step schedule per engine cycle (0: one fixed step)."""
        return round(720.0 / self.step_bin_deg) if self.step_bin_deg > 0.0 else 0

    def __post_init__(self) -> None:
        n_bins = 720.0 / self.step_bin_deg if self.step_bin_deg > 0.0 else 0.0
        if self.step_bin_deg < 0.0 or abs(n_bins - round(n_bins)) > 1e-9:
            raise ValueError(f"step_bin_deg: {self.step_bin_deg}: must be 0 or divide 720 deg "
                             "into a whole number of bins (e.g. 4, 6, 8, 10, 12)")
        if not 0.0 < self.fixed_step_factor <= 1.0:
            raise ValueError(f"fixed_step_factor: {self.fixed_step_factor}: must be within "
                             "(0, 1] (a fraction of the CFL step)")


@dataclass
class CycleRecord:
    """Per-cycle engine quantities (means over the cylinders)."""

    imep_net_kpa: float
    imep_gross_kpa: float
    residual_fraction: float
    vol_eff: float


@dataclass
class EngineSolution:
    """A converged (or last) operating point: outputs, per-cycle history and a warm start.

    Returned by :meth:`Engine.simulate`, :func:`run_operating_point`, :func:`solve_mbt`,
    :func:`solve_bmep` and :func:`enginecal.simulate`; not built by users.

    Parameters
    ----------
    outputs : dict of str to float, bool or int
        The docs/design.md §6.1 keys (:data:`enginecal.sim.operating_point.OUTPUT_KEYS`,
        units in their suffixes: ``bmep_kpa`` [kPa], ``bsfc_g_per_kwh`` [g/kWh],
        ``mfb50_deg`` [deg ATDC firing], ``exhaust_temp_k`` [K], ``residual_fraction`` [-],
        ``converged``, ``cycles``, ``wall_time_s`` [s]); the solvers add ``spark_btdc``
        [deg BTDC] and ``throttle_dia_cm`` [cm].
    history : list of CycleRecord
        Per-cycle means over the cylinders (``imep_net_kpa``, ``imep_gross_kpa`` [kPa],
        ``residual_fraction``, ``vol_eff`` [-]), the convergence history.
    warm_start : dict
        Network and cylinder state at the end of the last cycle; pass it to the next run of a
        neighbouring point to converge in fewer cycles.
    closed_cycles : list
        Per-cylinder (IVC state, closed-cycle result, trapped mass) of the last cycle (used
        by the MBT search).
    network_traces : (crank angle, pressures) arrays or None
        Crank-angle traces of the last cycle when ``record_traces`` was asked.

    Convergence and the outputs' ranges are checked in tests/sim/test_engine.py (against the
    textbook ranges of docs/physics.md §12.2).

    Examples
    --------
    >>> import enginecal as ec
    >>> sol = ec.simulate(rpm=2000, throttle_dia_cm=1.6, spark_btdc=25)  # doctest: +SKIP
    >>> sol.outputs["converged"], len(sol.history) >= 3  # doctest: +SKIP
    (True, True)
    """

    outputs: dict[str, float | bool | int]
    history: list[CycleRecord]
    warm_start: dict = field(repr=False)
    closed_cycles: list = field(repr=False, default_factory=list)
    network_traces: tuple | None = field(repr=False, default=None)


class Engine:
    """The high-fidelity engine model of one EngineSpec (network and flame tables built once).

    The 1-D gas-exchange network of the module docstring plus one
    :class:`~enginecal.sim.cylinder.ClosedCylinder` shared by the cylinders (docs/design.md
    §6.1, equations in docs/physics.md §1–§9). Building it takes seconds (flame tables, numba
    kernels); build once and run many points with :func:`run_operating_point`, or use
    :func:`enginecal.engine_for` which caches one engine per spec.

    Parameters
    ----------
    spec : EngineSpec
        The engine (geometry, valves, intake/exhaust pipes, combustion, friction).
    options : SimulationOptions, optional
        Numerical settings: pipe cell length [m] (default 0.03), CFL number, cycle
        convergence tolerance (relative change of IMEP, residual and η_v, default 0.005),
        3 to 25 cycles, closed-cycle step [deg CA] (default 0.2).
    cylinder : ClosedCylinder, optional
        A closed-cycle model already built for ``spec`` (saves building its flame tables).

    Attributes
    ----------
    spec, options, cylinder
        As given (``cylinder`` built when omitted).

    Its outputs are checked in tests/sim/test_engine.py against textbook ranges
    (docs/physics.md §12.2: idle, part load, full-load volumetric efficiency and wave tuning,
    CMV and overlap trends, one-line errors), its pipes in tests/sim/test_gasdyn.py and
    tests/sim/test_pipes.py against the analytic shock-tube solution and mass conservation.

    Examples
    --------
    >>> import enginecal as ec
    >>> eng = ec.Engine(ec.load_engine())  # doctest: +SKIP
    >>> op = ec.OperatingPoint(rpm=2500, throttle_dia_cm=2.0, spark_btdc=25)
    >>> sol = ec.run_operating_point(eng, op)  # doctest: +SKIP
    >>> 0.0 < sol.outputs["vol_eff"] < 1.2  # doctest: +SKIP
    True
    """

    def __init__(self, spec: EngineSpec, options: SimulationOptions | None = None,
                 cylinder: ClosedCylinder | None = None) -> None:
        self.spec = spec
        self.options = options or SimulationOptions()
        self.cylinder = cylinder if cylinder is not None else ClosedCylinder(spec)
        self._build_network(phi=spec.fuel.default_phi)

    # ------------------------------------------------------------------ network
    def _gas(self, phi: float) -> np.ndarray:
        fresh = thermo.UnburnedMixture(phi, 0.0)
        burned = thermo.GasMixture.from_mole_fractions(thermo.frozen_residual_mole_fractions(phi))
        r_f = fresh.r_j_per_kg_k
        r_b = burned.r_j_per_kg_k
        cv_f = float(fresh.cp(320.0)) - r_f  # fresh charge at intake temperatures
        cv_b = float(burned.cp(900.0)) - r_b  # burned gas at exhaust temperatures
        return np.array([r_f, cv_f, r_b, cv_b])

    def _n(self, length_m: float) -> int:
        return max(2, round(length_m / self.options.cell_length_m))

    def _build_network(self, phi: float) -> None:
        spec = self.spec
        it, ex = spec.intake, spec.exhaust
        iv, ev = spec.valves.intake, spec.valves.exhaust
        g = spec.geometry
        b = NetworkBuilder(self._gas(phi))
        p0, t0 = 101325.0, 298.15
        t_exh = 800.0
        duct = b.add_pipe(it.inlet_duct_length_m, self._n(it.inlet_duct_length_m),
                          it.inlet_duct_diameter_m, t_wall_k=it.wall_temperature_k,
                          heat="intake", p_pa=p0, t_k=t0, name="inlet_duct")
        airbox = b.add_volume(it.air_box_volume_m3, p_pa=p0, t_k=t0, name="air_box")
        plenum = b.add_volume(it.plenum_volume_m3, p_pa=p0, t_k=t0, name="plenum")
        self._c_inlet = b.add_open_end(duct, 0, p_amb_pa=p0, t_amb_k=t0, name="inlet")
        b.connect_pipe_volume(duct, 1, airbox, name="duct_airbox")
        self._c_throttle = b.connect_volumes(airbox, plenum, 1e-4, 1e-4, name="throttle")
        # per-cylinder port area: count ports merging into the runner
        port_d_eq = iv.count**0.5 * it.port_diameter_m
        cmv_dist = it.cmv_distance_from_valve_m
        up_len = it.runner_length_m + max(it.port_length_m - cmv_dist, 0.0)
        dn_len = max(min(cmv_dist, it.port_length_m), 0.01)
        exh_d_eq = ev.count**0.5 * ex.port_diameter_m
        exh_len = ex.port_length_m + ex.runner_length_m
        self._cyl_vols, self._c_int, self._c_exh, self._c_cmv = [], [], [], []
        self._port_pipes, runners_exh = [], []
        v_tdc = g.clearance_volume_m3
        for c in range(g.n_cylinders):
            runner = b.add_pipe(up_len, self._n(up_len), it.runner_diameter_m, port_d_eq,
                                t_wall_k=it.wall_temperature_k, heat="intake", p_pa=p0,
                                t_k=t0, name=f"runner{c + 1}")
            port = b.add_pipe(dn_len, self._n(dn_len), port_d_eq, t_wall_k=it.wall_temperature_k,
                              heat="intake", p_pa=p0, t_k=t0, name=f"port{c + 1}")
            cyl = b.add_volume(v_tdc * 4.0, p_pa=p0, t_k=400.0, y=0.1, name=f"cyl{c + 1}")
            erun = b.add_pipe(exh_len, self._n(exh_len), exh_d_eq, ex.runner_diameter_m,
                              t_wall_k=ex.wall_temperature_k, heat="exhaust_port", p_pa=p0,
                              t_k=t_exh, y=1.0, name=f"exhaust_runner{c + 1}")
            b.connect_pipe_volume(runner, 0, plenum, name=f"plenum_runner{c + 1}")
            self._c_cmv.append(b.connect_pipes(runner, 1, port, 0, name=f"cmv{c + 1}"))
            self._c_int.append(
                b.connect_pipe_volume_orifice(port, 1, cyl, 0.0, 0.0, name=f"intake_valve{c + 1}")
            )
            self._c_exh.append(
                b.connect_pipe_volume_orifice(erun, 0, cyl, 0.0, 0.0,
                                              name=f"exhaust_valve{c + 1}")
            )
            self._cyl_vols.append(cyl)
            self._port_pipes.append(port)
            runners_exh.append(erun)
        down = b.add_pipe(ex.downpipe_length_m, self._n(ex.downpipe_length_m),
                          ex.downpipe_diameter_m, t_wall_k=ex.wall_temperature_k,
                          heat="exhaust_pipe", p_pa=p0, t_k=t_exh, y=1.0, name="downpipe")
        tail = b.add_pipe(ex.tailpipe_length_m, self._n(ex.tailpipe_length_m),
                          ex.tailpipe_diameter_m, t_wall_k=ex.wall_temperature_k,
                          heat="exhaust_pipe", p_pa=p0, t_k=t_exh, y=1.0, name="tailpipe")
        b.add_junction([(r, 1) for r in runners_exh] + [(down, 0)], name="collector")
        cat = b.add_volume(ex.catalyst_volume_m3, p_pa=p0, t_k=t_exh, y=1.0, name="catalyst")
        b.connect_pipe_volume(down, 1, cat, name="down_catalyst")
        b.connect_pipe_volume(tail, 0, cat, name="catalyst_tail")
        self._c_outlet = b.add_open_end(tail, 1, p_amb_pa=p0, t_amb_k=t0, y_amb=1.0,
                                        name="outlet")
        self.network, self._initial_state = b.build()
        self._plenum = plenum
        self._airbox, self._duct, self._t_build_k = airbox, duct, t0
        self._downpipe = down
        net = self.network
        self._cmv_cell = net.end_cell(self._port_pipes[0], 0)
        self._exh_face = net.end_face(down, 0)

    @property
    def n_cells(self) -> int:
        """Number of finite-volume cells of the gas path."""
        return int(self.network.n_cells)

    # ------------------------------------------------------------------ set-up of a point
    VALVE_TABLE_POINTS = 3601
    """Points of the per-cylinder valve-area tables over 0..720° (0.2° apart)."""

    def _valve_tables(self, icl: float, ecl: float):
        """θ table [deg] and the (n_c, n) C_D·A tables [m²] (intake in/out, exhaust in/out),
        every cylinder at the same cams."""
        th = np.linspace(0.0, 720.0, self.VALVE_TABLE_POINTS)
        n_c = self.spec.geometry.n_cylinders
        tabs = tuple(np.empty((n_c, th.size)) for _ in range(4))
        for c in range(n_c):
            self.set_cylinder_cams(tabs, th, c, icl=icl, ecl=ecl)
        return (th, *tabs)

    def set_cylinder_cams(self, tables, th_tab: np.ndarray, c: int, icl: float | None = None,
                          ecl: float | None = None) -> None:
        """Rewrite cylinder ``c``'s rows of the valve-area ``tables`` (intake in/out, exhaust
        in/out) for an intake (``icl`` [deg ATDC]) and/or exhaust (``ecl`` [deg BTDC]) cam
        position, in place."""
        iv, ev = self.spec.valves.intake, self.spec.valves.exhaust
        if icl is not None:
            effective_area_tables_m2(iv, th_tab, 360.0 + icl, tables[0][c], tables[1][c])
        if ecl is not None:
            effective_area_tables_m2(ev, th_tab, 360.0 - ecl, tables[2][c], tables[3][c])

    def _apply_point(self, state: NetworkState, op: OperatingPoint) -> None:
        it = self.spec.intake
        d = op.throttle_dia_cm * 1e-2
        cda = it.throttle_cd * 0.25 * math.pi * d * d
        state.bc_cda_in[self._c_throttle] = cda
        state.bc_cda_out[self._c_throttle] = cda
        for c in self._c_cmv:
            if op.cmv == "blocked":
                port_d_eq = self.spec.valves.intake.count**0.5 * it.port_diameter_m
                a = it.cmv_cd * it.cmv_blocked_area_fraction * 0.25 * math.pi * port_d_eq**2
            else:
                a = math.inf
            state.bc_cda_in[c] = a
            state.bc_cda_out[c] = a
        p_amb = op.p_amb_kpa * 1e3
        for c in (self._c_inlet, self._c_outlet):
            state.bc_p_amb[c] = p_amb
            state.bc_t_amb[c] = op.t_amb_k
        state.bc_y_amb[self._c_inlet] = 0.0
        state.bc_y_amb[self._c_outlet] = 1.0

    COLD_START_VOL_EFF = 0.7
    """η_v assumed by the cold start's MAP estimate (`estimate_map_pa`) [-]."""
    COLD_START_MAP_FLOOR = 0.15
    """Floor of the cold start's intake pressure, as a fraction of p_amb [-]. At light load
    the η_v = 0.7 guess puts the intake far below its periodic pressure (the manifold η_v
    there is ~0.4: 7.9 kPa guessed against ~15 kPa settled at 3650 rpm, 0.57 cm, blocked
    CMV), and the first valve overlap's backflow into that near-vacuum blew the explicit 1-D
    solution up (NaN) at some such points (0.57, 0.65 and 0.70 cm there, any spark; the code
    before issue 16 too). Floored at 0.12 p_amb the 0.70 cm point still failed; at 0.15 none
    does, and the 14 sample points of docs/physics.md §16.4 start as before (a floor of 0.2
    would lift the 4958 rpm / 0.92 cm start above its periodic 19.3 kPa and take it from 6
    to 15 cycles). tests/sim/test_engine.py."""

    def estimate_map_pa(self, op: OperatingPoint, vol_eff: float = COLD_START_VOL_EFF) -> float:
        """Steady manifold pressure [Pa] where the throttle flow equals the engine's demand.

        Throttle: compressible orifice from ambient stagnation; engine: η_v ρ_MAP V_d N/2 with
        an assumed η_v (the cold-start guess of the intake pressures, which shortens the
        approach to the periodic state; the converged point does not depend on it).
        """
        from enginecal.physics.valves import orifice_mass_flow_kg_per_s
        from enginecal.sim._roots import brentq  # scipy's brentq, without its 0.17 s import

        gas = self.network.gas
        r, gamma = gas[0], 1.0 + gas[0] / gas[1]
        p_amb, t_amb = op.p_amb_kpa * 1e3, op.t_amb_k
        d = op.throttle_dia_cm * 1e-2
        cda = self.spec.intake.throttle_cd * 0.25 * math.pi * d * d
        demand = self._demand_kg_per_s_per_pa(op, vol_eff)

        def balance(p: float) -> float:
            return orifice_mass_flow_kg_per_s(cda, p_amb, t_amb, p, gamma, r) - demand * p

        lo = 0.02 * p_amb
        if balance(p_amb * 0.999) >= 0.0:
            return p_amb
        return float(brentq(balance, lo, p_amb * 0.999, xtol=10.0))

    def _demand_kg_per_s_per_pa(self, op: OperatingPoint, vol_eff: float) -> float:
        """The engine's fresh-mixture flow per pascal of MAP at η_v = ``vol_eff`` and ambient
        temperature, η_v V_d N/2 / (R T_amb) [kg/(s Pa)]."""
        r = self.network.gas[0]
        return vol_eff * self.spec.geometry.displacement_m3 * op.rpm / 120.0 / (r * op.t_amb_k)

    def _preset_intake_pressure(self, state: NetworkState, op: OperatingPoint) -> None:
        """Cold start: plenum, runners, ports and open cylinders at the estimated MAP (at least
        ``COLD_START_MAP_FLOOR`` × p_amb).

        The inlet duct and the air box: at ambient temperature, or with
        ``SimulationOptions.preset_inlet_temperature`` at their steady heated temperatures
        (`_preset_inlet_temperatures`), and the plenum, runners and ports then at the air
        box's.
        """
        p = max(self.estimate_map_pa(op), self.COLD_START_MAP_FLOOR * op.p_amb_kpa * 1e3)
        gas = self.network.gas
        r, cv = gas[0], gas[1]
        preset = self.options.preset_inlet_temperature
        t = self._preset_inlet_temperatures(state, op, p) if preset else op.t_amb_k
        rho = p / (r * t)
        for name in ("runner", "port"):
            for c in range(self.spec.geometry.n_cylinders):
                sl = self.network.pipe_cells(self.network.pipe_index(f"{name}{c + 1}"))
                state.q[sl, 0] = rho
                state.q[sl, 1] = 0.0
                state.q[sl, 2] = rho * cv * t
                state.q[sl, 3] = 0.0
        v = state.vol_v[self._plenum]
        state.vol[self._plenum] = (rho * v, rho * v * cv * t, 0.0)
        y, t_cyl = 0.1, 330.0  # open cylinders: a typical residual fraction and charge T
        r_m, cv_m = _r_cv(gas, y)
        for j in self._cyl_vols:
            m = p * state.vol_v[j] / (r_m * t_cyl)
            state.vol[j] = (m, m * cv_m * t_cyl, m * y)
        if preset:
            return
        # The inlet duct and the air box at the ambient temperature, their pressure kept (at
        # rest and fixed pressure the energy density p/(γ−1) is unchanged; only the density
        # scales). They hold the intake's slowest thermal mode: the 8 L air box turns its gas
        # over in about 8 cycles at 1500 rpm, longer than the settling test waits, so started
        # at the network's 298.15 K they carried it into every off-ambient run (at 268 K
        # ambient the air box was still at 291 K when the run was declared settled) and the
        # air flow's inlet-temperature exponent at fixed MAP came out 0.125 instead of ~0.3.
        # At 298.15 K nothing changes, bit for bit (checked in tests/sim/test_engine.py).
        if op.t_amb_k != self._t_build_k:
            f = self._t_build_k / op.t_amb_k
            sl = self.network.pipe_cells(self._duct)
            state.q[sl, 0] *= f
            state.q[sl, 1] *= f
            state.q[sl, 3] *= f
            m, u, mb = state.vol[self._airbox]
            state.vol[self._airbox] = (m * f, u, mb * f)

    def _preset_inlet_temperatures(self, state: NetworkState, op: OperatingPoint,
                                   map_pa: float) -> float:
        """Inlet duct and air box at their steady temperatures; returns the air box's [K].

        They hold the intake's slowest thermal mode: the 8 L air box turns its gas over in
        about 8 cycles at 1500 rpm (~14 at 2000 rpm and 200 kPa BMEP), longer than the settling
        test waits. Started at ambient, the air box was still ~4 K below its periodic ~303 K
        when a 2000 rpm part-load point was declared settled, its BMEP 1.9 % high
        (docs/physics.md §16.4). Here the duct cells get the steady heated-pipe profile of the
        flow that `estimate_map_pa` implies (the kernel's own wall-heat law; λ ∝ ṁ^0.25, so a
        10 % flow error moves the temperature rise by ~2.5 %) and the air box the duct's
        outlet temperature. Pressures are kept: at rest and fixed pressure the energy density
        p/(γ−1) is unchanged, only the density follows 1/T.
        """
        from enginecal.sim.gasdyn import steady_heated_pipe_temperature_k

        net = self.network
        cv = net.gas[1]
        it = self.spec.intake
        mdot = self._demand_kg_per_s_per_pa(op, self.COLD_START_VOL_EFF) * map_pa
        sl = net.pipe_cells(self._duct)
        x = (np.arange(sl.stop - sl.start) + 0.5) * net.pipe_dx_m[self._duct]  # cell centres
        t = steady_heated_pipe_temperature_k(
            np.append(x, it.inlet_duct_length_m), mdot, op.t_amb_k, it.wall_temperature_k,
            it.inlet_duct_diameter_m, float(net.pipe_heat_mult[self._duct]))
        t_cells, t_box = t[:-1], float(t[-1])
        rho_new = state.q[sl, 2] / (cv * t_cells)  # at rest: E = ρ c_v T
        state.q[sl, 3] *= rho_new / state.q[sl, 0]
        state.q[sl, 0] = rho_new
        state.q[sl, 1] = 0.0
        m, u, mb = state.vol[self._airbox]
        m_new = u / (cv * t_box)
        state.vol[self._airbox] = (m_new, u, mb * m_new / m)
        return t_box

    def _kernel_params(self, rpm: float, ivc720: float, evo720: float) -> np.ndarray:
        """Engine scalars of the numba kernel (``_engine_kernel.E_*``) at a speed [rev/min] and
        default IVC / EVO [deg, cylinder frame 0..720]; the fixed step is unset (0)."""
        spec = self.spec
        g = spec.geometry
        opt = self.options
        ht = spec.heat_transfer
        heads, _l, piston = self.cylinder.tdc_areas_m2
        par = np.zeros(EK.N_EP)
        par[EK.E_BORE] = g.bore_m
        par[EK.E_STROKE] = g.stroke_m
        par[EK.E_ROD] = g.conrod_m
        par[EK.E_CR] = g.compression_ratio
        par[EK.E_RPM] = rpm
        par[EK.E_WO_C1] = ht.woschni_c1
        par[EK.E_WO_TEXP] = ht.woschni_t_exponent
        par[EK.E_WO_C2GE] = ht.woschni_c2_exchange
        par[EK.E_T_WALL] = (heads * ht.wall_temperature_head_k
                            + piston * ht.wall_temperature_piston_k) / (heads + piston)
        par[EK.E_A_HEAD] = heads
        par[EK.E_A_PISTON] = piston
        par[EK.E_DECK] = self.cylinder.chamber.deck_clearance_m
        par[EK.E_CBETA] = spec.combustion.c_beta
        par[EK.E_IVC720] = ivc720
        par[EK.E_EVO720] = evo720
        par[EK.E_DTH_TAB] = 720.0 / (self.VALVE_TABLE_POINTS - 1)
        par[EK.E_N_TAB] = self.VALVE_TABLE_POINTS
        par[EK.E_CFL] = opt.cfl
        par[EK.E_PLENUM_VOL] = self._plenum
        par[EK.E_CMV_PIPE_CELL] = self._cmv_cell
        par[EK.E_EXH_FACE] = self._exh_face
        return par

    def _close_cylinder(self, state: NetworkState, kk: np.ndarray, c: int, ivc720: float,
                        rpm: float, spark_btdc: float, cmv: str, ecl_btdc: float, phi: float):
        """IVC of cylinder ``c``: its trapped state starts the two-zone closed cycle (to the EVO
        of ``ecl_btdc``); the cylinder leaves the network. Returns (IVCState, result, mass)."""
        gas = self.network.gas
        j = self._cyl_vols[c]
        m, u_int, m_b = state.vol[j]
        y = m_b / m
        r, cv = _r_cv(gas, y)
        t_k = u_int / (m * cv)
        p = m * r * t_k / state.vol_v[j]
        x_res = float(min(max(y, 0.0), 0.59))
        if not (math.isfinite(p) and math.isfinite(t_k) and m > 0.0
                and math.isfinite(kk[c, 0]) and math.isfinite(kk[c, 1])):
            raise FloatingPointError(
                f"simulate: the 1-D solution became non-finite before cylinder {c + 1}'s IVC "
                f"(rpm {rpm:g}, trapped p {p:g} Pa, T {t_k:g} K): a numerical failure of the "
                "gas dynamics at this point, not an input error")
        ivc_state = IVCState(
            p_pa=p, t_k=t_k, residual_fraction=x_res, phi=phi,
            mean_flow_velocity_m_per_s=math.sqrt(2.0 * max(kk[c, 0], 0.0) / m),
            turbulence_intensity_m_per_s=math.sqrt(2.0 * kk[c, 1] / (3.0 * m)),
            theta_deg=ivc720 - 720.0,
        )
        res = self.cylinder.run(ivc_state, rpm, spark_btdc, cmv, ecl_btdc,
                                self.closed_cycle_options)
        state.vol_active[j] = False
        return ivc_state, res, m

    def _reopen_cylinder(self, state: NetworkState, kk: np.ndarray, c: int, pending_c: tuple,
                         evo_deg_c: float) -> None:
        """EVO of cylinder ``c``: it re-enters the network with its closed cycle's end state
        (``pending_c`` from :func:`_pending_from`) at the EVO angle that cycle ended at."""
        g = self.spec.geometry
        j = self._cyl_vols[c]
        m, p_end, y_end, up_end = pending_c
        v = cylinder_volume_m3(math.radians(evo_deg_c), g.bore_m, g.stroke_m, g.conrod_m,
                               g.compression_ratio)
        r, cv = _r_cv(self.network.gas, y_end)
        t_k = p_end * v / (m * r)
        state.vol[j] = (m, m * cv * t_k, m * y_end)
        state.vol_v[j] = v
        state.vol_active[j] = True
        kk[c] = (0.0, 1.5 * m * up_end**2)

    # ------------------------------------------------------------------ simulation
    def simulate(self, op: OperatingPoint, warm_start: dict | None = None,
                 record_traces: bool = False) -> EngineSolution:
        """Run cycles until IMEP, residual fraction and η_v settle (SimulationOptions).

        Parameters
        ----------
        op : OperatingPoint
            A fixed throttle (``throttle_dia_cm`` [cm], 0.3..4.2) and a numeric spark
            (``spark_btdc`` [deg BTDC], 0..50); target BMEP and "mbt" go through
            :func:`run_operating_point`.
        warm_start : dict, optional
            ``EngineSolution.warm_start`` of a neighbouring point.
        record_traces : bool
            Keep the last cycle's crank-angle traces in ``network_traces``.

        Returns
        -------
        EngineSolution
            The docs/design.md §6.1 outputs of the last cycle (``converged`` False when
            ``max_cycles`` was reached first).

        Raises
        ------
        ValueError
            One line: no throttle, spark "mbt", or cams outside the spec's phasing range.
        """
        if op.throttle_dia_cm is None:
            raise ValueError("throttle_dia_cm: None: simulate() needs a throttle diameter; "
                             "use solve_bmep() for a target BMEP")
        if op.spark_btdc == "mbt":
            raise ValueError("spark_btdc: 'mbt': simulate() needs a number; use solve_mbt()")
        spec = self.spec
        op.check_against(spec)
        opt = self.options
        t_wall0 = time.perf_counter()
        icl, ecl = op.cams(spec)
        g = spec.geometry
        th_tab, ci_in, ci_out, ce_in, ce_out = self._valve_tables(icl, ecl)
        ivc = ivc_deg(spec, icl) + 720.0  # cylinder frame 0..720
        evo = evo_deg(spec, ecl)
        par = self._kernel_params(op.rpm, ivc, evo)

        n_c = g.n_cylinders
        tdc = np.array(g.firing_tdc_deg, dtype=float)
        cyl_i = np.zeros((n_c, 3), dtype=np.int64)
        cyl_f = np.zeros((n_c, 4))
        for c in range(n_c):
            cyl_i[c] = (self._cyl_vols[c], self._c_int[c], self._c_exh[c])
            cyl_f[c, 0] = tdc[c]
            cyl_f[c, 2] = ivc
            cyl_f[c, 3] = evo

        if warm_start is not None:
            state = NetworkState.from_arrays(warm_start["network"])
            cyl_f[:, 1] = warm_start["open"]
            kk = np.array(warm_start["kk"], dtype=float)
            pending = dict(warm_start["pending"])
            theta = float(warm_start["theta_deg"])
        else:
            state = self._initial_state.copy()
            self._preset_intake_pressure(state, op)
            kk = np.zeros((n_c, 2))
            pending = {}
            theta = 0.0
        self._apply_point(state, op)
        state.wall_age[0] = 0  # the pipes were set by hand: refresh the wall-term cache
        # cylinders closed at the start need an EVO state: run a guessed closed cycle
        for c in range(n_c):
            th_c = (theta - tdc[c]) % 720.0
            closed = th_c >= ivc or th_c < evo
            if warm_start is None:
                cyl_f[c, 1] = 0.0 if closed else 1.0
                j = self._cyl_vols[c]
                v = cylinder_volume_m3(math.radians(th_c), g.bore_m, g.stroke_m, g.conrod_m,
                                       g.compression_ratio)
                state.vol_v[j] = v
                if closed:
                    state.vol_active[j] = False
                    guess = IVCState.from_induction(
                        spec, op.rpm, 0.8 * op.p_amb_kpa * 1e3, 330.0, 0.1, op.phi, icl
                    )
                    m = guess.p_pa * cylinder_volume_m3(
                        math.radians(ivc), g.bore_m, g.stroke_m, g.conrod_m, g.compression_ratio
                    ) / (thermo.UnburnedMixture(op.phi, 0.1).r_j_per_kg_k * guess.t_k)
                    res = self.cylinder.run(guess, op.rpm, float(op.spark_btdc), op.cmv, ecl,
                                            self.closed_cycle_options)
                    pending[c] = _pending_from(res, m, 0.1)

        net_args = self.network.kernel_args()
        history: list[CycleRecord] = []
        rec_theta = np.zeros(1)
        rec_p = np.zeros((1, 4 * n_c + 1))
        rec_n = np.zeros(1, dtype=np.int64)
        stride = 10**9
        converged = False
        cycles = 0
        last_closed: dict[int, tuple] = {}
        cfl_capped = 0
        cycle_start = math.floor(theta / 720.0 + 1e-9) * 720.0
        n_bins = opt.n_step_bins
        sched = _StepSchedule(n_bins, op.rpm, opt.fixed_step_factor)
        for n in range(opt.max_cycles):
            acc = np.zeros((n_c, EK.N_ACC))
            eacc = np.zeros(EK.N_GACC)
            sched.bin_min_dt[:] = 0.0
            closed_this: dict[int, tuple] = {}
            theta_stop = cycle_start + 720.0 * (n + 1)
            final = n == opt.max_cycles - 1
            if record_traces:  # the last cycle's traces are kept
                rec_theta = np.zeros(60000)
                rec_p = np.zeros((60000, 4 * n_c + 1))
                rec_n[0] = 0
                stride = 1
            state_args = state.kernel_args()
            while True:
                theta, ev = EK.run_to_event(
                    net_args, state_args, par, cyl_i, cyl_f, kk, acc, eacc, th_tab, ci_in,
                    ci_out, ce_in, ce_out, theta, theta_stop, rec_theta, rec_p, rec_n, stride,
                    sched.dt_s, sched.bin_min_dt
                )
                if ev < 0:
                    break
                c, kind = divmod(ev, 2)
                if kind == 0:  # IVC: trapped state → closed cycle
                    closed_this[c] = self._close_cylinder(
                        state, kk, c, ivc, op.rpm, float(op.spark_btdc), op.cmv, ecl, op.phi)
                    ivc_state, res, m = closed_this[c]
                    pending[c] = _pending_from(res, m, ivc_state.residual_fraction)
                    cyl_f[c, 1] = 0.0
                else:  # EVO: re-open with the closed cycle's end state
                    self._reopen_cylinder(state, kk, c, pending.pop(c), evo)
                    cyl_f[c, 1] = 1.0
            cycles = n + 1
            if n_bins == 0 and par[EK.E_DT_FIXED] <= 0.0:
                # from now on a fixed step: 90 % of the smallest CFL step of this first cycle
                par[EK.E_DT_FIXED] = opt.fixed_step_factor * eacc[EK.G_DT_MIN]
            cfl_capped += int(eacc[EK.G_N_CFL_CAP])
            # the schedule from the first recorded cycle on (a cold start's first cycle runs
            # on the CFL step and its waves are not yet the engine's: its smallest CFL step is
            # ~11 % below the settled cycle's), then only ever refined
            if n_bins and (n >= 1 or warm_start is not None):
                sched.update()
            if len(closed_this) < n_c:  # first partial cycle after a cold start
                last_closed.update(closed_this)
                continue
            last_closed = closed_this
            rec = self._cycle_record(op, acc, closed_this)
            history.append(rec)
            if len(history) >= max(opt.min_cycles, 2) and _settled(history, opt.tolerance):
                converged = True
                break
            if final:
                break
        outputs = self._outputs(op, acc, eacc, last_closed, history, converged, cycles,
                                time.perf_counter() - t_wall0)
        warm = {
            "network": state.to_arrays(),
            "open": cyl_f[:, 1].copy(),
            "kk": kk.copy(),
            "pending": dict(pending),
            "theta_deg": theta,
            # the fixed step the last cycles ran on (the schedule's smallest step), which the
            # transient plant (enginecal.sim.transient) goes on with
            "dt_fixed_s": float(par[EK.E_DT_FIXED]) if n_bins == 0 else sched.min_dt_s,
            "step_schedule_n": sched.n_steps.copy(),  # steps per crank-angle bin
            "steps_cfl_capped": cfl_capped,  # scheduled steps the CFL step cut short
            "acc": acc.copy(),  # per-cylinder accumulators of the last cycle (EK.A_*)
        }
        sol = EngineSolution(outputs=outputs, history=history, warm_start=warm,
                             closed_cycles=[last_closed[c] for c in sorted(last_closed)])
        if record_traces:
            sol.network_traces = (rec_theta[: rec_n[0]].copy(), rec_p[: rec_n[0]].copy())
        return sol

    @property
    def closed_cycle_options(self) -> ClosedCycleOptions:
        """Options of the two-zone closed-cycle runs (RK4 step from SimulationOptions)."""
        return ClosedCycleOptions(step_deg=self.options.step_deg)

    # ------------------------------------------------------------------ results
    def _cycle_record(self, op, acc, closed) -> CycleRecord:
        spec = self.spec
        vd = spec.geometry.displacement_per_cyl_m3
        imep_n, imep_g, xres, m_fresh = [], [], [], []
        for c, (ivc_state, res, m) in closed.items():
            w_closed = res.summary["work_j"]
            imep_n.append((w_closed + acc[c, EK.A_W_OPEN]) / vd)
            imep_g.append((w_closed + acc[c, EK.A_W_GROSS_OPEN]) / vd)
            xres.append(ivc_state.residual_fraction)
            m_fresh.append(m * (1.0 - ivc_state.residual_fraction))
        f = op.phi / thermo.stoich_afr()
        rho_ref = op.p_amb_kpa * 1e3 / (R_AIR_J_PER_KG_K * op.t_amb_k)
        vol_eff = float(np.mean(m_fresh)) / (1.0 + f) / (rho_ref * vd)
        return CycleRecord(
            imep_net_kpa=float(np.mean(imep_n)) / 1e3,
            imep_gross_kpa=float(np.mean(imep_g)) / 1e3,
            residual_fraction=float(np.mean(xres)),
            vol_eff=vol_eff,
        )

    def _outputs(self, op, acc, eacc, closed, history, converged, cycles, wall):
        spec = self.spec
        g = spec.geometry
        n_c = g.n_cylinders
        vd_tot = g.displacement_m3
        rec = history[-1]
        sums = [res.summary for (_s, res, _m) in closed.values()]

        def mean(key: str) -> float:
            return float(np.mean([s[key] for s in sums]))

        p_max = mean("peak_pressure_bar") * 1e5
        sp = mean_piston_speed_m_per_s(g.stroke_m, op.rpm)
        fr = spec.friction
        fmep = chen_flynn_fmep_pa(p_max, sp, fr.chen_flynn_a_pa, fr.chen_flynn_b,
                                  fr.chen_flynn_c_pa_s_per_m, fr.chen_flynn_d_pa_s2_per_m2)
        imep_net = rec.imep_net_kpa * 1e3
        bmep = imep_net - fmep
        torque = bmep * vd_tot / (4.0 * math.pi)
        power = torque * op.rpm * math.pi / 30.0
        cycles_per_s = op.rpm / 120.0
        m_fuel = float(np.mean([s["fuel_mass_mg"] for s in sums])) * 1e-6
        fuel_kg_per_h = m_fuel * n_c * cycles_per_s * 3600.0
        f = op.phi / thermo.stoich_afr()
        air_kg_per_h = (
            float(np.mean([m * (1.0 - st.residual_fraction) for (st, _r, m) in closed.values()]))
            / (1.0 + f) * n_c * cycles_per_s * 3600.0
        )
        bsfc = fuel_kg_per_h * 1e3 / (power / 1e3) if power > 0.0 else float("inf")
        t_cycle = max(eacc[EK.G_T], 1e-12)
        gas = self.network.gas
        cp_b = gas[2] + gas[3]
        exh_t = eacc[EK.G_H_EXH] / (eacc[EK.G_M_EXH] * cp_b) if eacc[EK.G_M_EXH] > 0 else 0.0
        return {
            "bmep_kpa": bmep / 1e3,
            "imep_gross_kpa": rec.imep_gross_kpa,
            "imep_net_kpa": rec.imep_net_kpa,
            "pmep_kpa": rec.imep_gross_kpa - rec.imep_net_kpa,
            "fmep_kpa": fmep / 1e3,
            "torque_nm": torque,
            "power_kw": power / 1e3,
            "bsfc_g_per_kwh": bsfc,
            "fuel_flow_kg_per_h": fuel_kg_per_h,
            "air_flow_kg_per_h": air_kg_per_h,
            "vol_eff": rec.vol_eff,
            "residual_fraction": rec.residual_fraction,
            "map_kpa": eacc[EK.G_P_PLENUM] / t_cycle / 1e3,
            "p_behind_cmv_kpa": eacc[EK.G_P_CMV] / t_cycle / 1e3,
            "mfb10_deg": mean("mfb10_deg"),
            "mfb50_deg": mean("mfb50_deg"),
            "mfb90_deg": mean("mfb90_deg"),
            "burn_0_10_deg": mean("burn_0_10_deg"),
            "burn_10_90_deg": mean("burn_10_90_deg"),
            "peak_pressure_bar": mean("peak_pressure_bar"),
            "peak_pressure_deg": mean("peak_pressure_deg"),
            "dpdtheta_max_bar_per_deg": mean("dpdtheta_max_bar_per_deg"),
            "nox_ei_g_per_kg": mean("nox_ei_g_per_kg"),
            "exhaust_temp_k": float(exh_t),
            "converged": bool(converged),
            "cycles": int(cycles),
            "wall_time_s": float(wall),
        }


class _StepSchedule:
    """The crank-angle time-step schedule of `Engine.simulate` (see `SimulationOptions`).

    ``dt_s[b]`` [s] is the step of bin b (0: not built yet, the kernel takes the CFL step);
    ``bin_min_dt[b]`` [s] the smallest CFL step the kernel saw in bin b over the cycle just
    run. `update` turns those into ``n_steps[b]`` equal steps per bin, each at most
    ``factor`` × that CFL step, and keeps the larger of the old and the new count, so the
    schedule stops changing once the cycle has settled (a count that could also fall would let
    the state and the step feed back on each other). Bins the cycle did not reach keep the
    smallest step of those it did.
    """

    def __init__(self, n_bins: int, rpm: float, factor: float):
        self.n_bins = n_bins
        self.bin_s = 720.0 / n_bins / (6.0 * rpm) if n_bins else 0.0  # time to cross a bin
        self.factor = factor
        self.dt_s = np.zeros(n_bins)
        self.bin_min_dt = np.zeros(n_bins)
        self.n_steps = np.zeros(n_bins, dtype=np.int64)

    @property
    def built(self) -> bool:
        return bool(self.n_bins) and bool(self.n_steps[0] > 0)

    @property
    def min_dt_s(self) -> float:
        return float(self.dt_s.min()) if self.built else 0.0

    def update(self) -> None:
        seen = self.bin_min_dt > 0.0
        if not seen.any():
            return
        cfl = np.where(seen, self.bin_min_dt, self.bin_min_dt[seen].min())
        need = np.ceil(self.bin_s / (self.factor * cfl) - 1e-9).astype(np.int64)
        self.n_steps = np.maximum(self.n_steps, np.maximum(need, 1))
        self.dt_s = self.bin_s / self.n_steps


def _pending_from(res, m: float, x_res: float) -> tuple[float, float, float, float]:
    """(trapped mass [kg], EVO pressure [Pa], burned fraction at EVO [-], u' at EVO [m/s])."""
    x_b = float(res.traces["mfb"][-1])
    y_end = 1.0 - (1.0 - x_b) * (1.0 - x_res)
    return (m, float(res.traces["p_pa"][-1]), y_end, float(res.traces["u_prime_m_per_s"][-1]))


_SETTLE_FLOOR = {"imep_net_kpa": 100.0, "residual_fraction": 1e-9, "vol_eff": 1e-9}
"""Scale floor of the relative settling test: net IMEP passes below 100 kPa when it moves by
less than tol × 100 kPa (0.5 kPa at the default tol). Net IMEP crosses zero near closed
throttle, where a purely relative test can never be met and the run spent all max_cycles."""


def _settled(history: list[CycleRecord], tol: float) -> bool:
    """IMEP, residual fraction and η_v changed by less than tol over the last two cycles."""
    if len(history) < 3:
        return False
    for a, b in ((history[-3], history[-2]), (history[-2], history[-1])):
        for key, floor in _SETTLE_FLOOR.items():
            x0, x1 = getattr(a, key), getattr(b, key)
            if abs(x1 - x0) > tol * max(abs(x1), floor):
                return False
    return True


# ---------------------------------------------------------------------- operating modes
def mbt_spark_for_states(engine: Engine, op: OperatingPoint, closed: list,
                         bounds: tuple[float, float] = (0.0, 50.0)) -> float:
    """Spark advance [deg BTDC] of most brake torque for the trapped states of a solution.

    Maximises the cylinders' mean closed-cycle work minus the p_max-dependent Chen–Flynn
    friction term, W − B·p_max·V_d, over spark within ``bounds`` with the two-zone model
    at the converged IVC states (the gas exchange is held), by bounded Brent search.
    """
    from scipy.optimize import minimize_scalar

    spec = engine.spec
    _icl, ecl = op.cams(spec)
    vd = spec.geometry.displacement_per_cyl_m3
    b = spec.friction.chen_flynn_b
    opts = engine.closed_cycle_options

    def neg_brake_work(spark: float) -> float:
        tot = 0.0
        for ivc_state, _res, _m in closed:
            s = engine.cylinder.run(ivc_state, op.rpm, float(spark), op.cmv, ecl, opts).summary
            tot += s["work_j"] - b * s["peak_pressure_bar"] * 1e5 * vd
        return -tot / len(closed)

    r = minimize_scalar(neg_brake_work, bounds=bounds, method="bounded",
                        options={"xatol": 0.25})
    return float(r.x)


def solve_mbt(engine: Engine, op: OperatingPoint, warm_start: dict | None = None,
              spark_guess: float = 25.0, max_iter: int = 4,
              record_traces: bool = False) -> EngineSolution:
    """Converged point at MBT spark (0–50° BTDC): alternate a closed-cycle spark search on the
    trapped states with re-converging the engine at the new spark, until the spark moves less
    than 0.5°.

    MBT is the spark of maximum brake work: closed-cycle work minus the peak-pressure term of
    Chen–Flynn friction (docs/physics.md §8.1), by bounded Brent search on the converged IVC
    states (:func:`mbt_spark_for_states`).

    Parameters
    ----------
    engine : Engine
        The built engine.
    op : OperatingPoint
        A fixed-throttle point (``throttle_dia_cm`` [cm]); its ``spark_btdc`` is the first
        guess when it is a number.
    warm_start : dict, optional
        ``EngineSolution.warm_start`` of a neighbouring point.
    spark_guess : float
        First spark [deg BTDC] when ``op.spark_btdc`` is "mbt" (default 25).
    max_iter : int
        Most spark searches (default 4).
    record_traces : bool
        Keep the crank-angle traces of the settled run.

    Returns
    -------
    EngineSolution
        The converged point at MBT; ``outputs["spark_btdc"]`` [deg BTDC] is the MBT spark.

    Checked in tests/sim/test_engine.py (the full-load curve at MBT within the textbook ranges
    of docs/physics.md §12.2).

    Examples
    --------
    >>> import enginecal as ec
    >>> eng = ec.engine_for()  # doctest: +SKIP
    >>> sol = ec.solve_mbt(eng, ec.OperatingPoint(rpm=2000, throttle_dia_cm=1.6))  # doctest: +SKIP
    >>> 0.0 <= sol.outputs["spark_btdc"] <= 50.0  # doctest: +SKIP
    True
    """
    spark = spark_guess if not isinstance(op.spark_btdc, float) else op.spark_btdc
    sol = engine.simulate(op.model_copy(update={"spark_btdc": spark}), warm_start)
    for _ in range(max_iter):
        new = mbt_spark_for_states(engine, op, sol.closed_cycles)
        moved = abs(new - spark)
        spark = new
        last = moved < 0.5
        sol = engine.simulate(op.model_copy(update={"spark_btdc": spark}), sol.warm_start,
                              record_traces=record_traces and last)
        if last:
            break
    sol.outputs["spark_btdc"] = spark
    return sol


def _run_mode(engine: Engine, op: OperatingPoint, warm: dict | None,
              record_traces: bool = False) -> EngineSolution:
    if op.spark_btdc == "mbt":
        return solve_mbt(engine, op, warm, record_traces=record_traces)
    sol = engine.simulate(op, warm, record_traces=record_traces)
    sol.outputs["spark_btdc"] = float(op.spark_btdc)
    return sol


def solve_bmep(engine: Engine, op: OperatingPoint, warm_start: dict | None = None,
               xtol_cm: float = 0.005, record_traces: bool = False) -> EngineSolution:
    """Converged point at a target BMEP; with MBT spark, throttle and spark are alternated.

    MBT: the throttle is solved at a first spark guess, MBT is found on the trapped states
    (:func:`mbt_spark_for_states`), the throttle is re-solved at that spark, until the spark
    moves by less than 0.5°. The throttle diameter is found by Brent's method on
    BMEP(d) − target inside 0.3–4.2 cm, then polished by Newton steps to within 0.5 %
    (or 1 kPa) of the target.

    Parameters
    ----------
    engine : Engine
        The built engine.
    op : OperatingPoint
        A point with ``bmep_kpa`` [kPa] (> 0) and a spark [deg BTDC] or "mbt".
    warm_start : dict, optional
        ``EngineSolution.warm_start`` of a neighbouring point.
    xtol_cm : float
        Throttle-diameter tolerance of the root search [cm] (default 0.005).
    record_traces : bool
        Keep the crank-angle traces of the returned run.

    Returns
    -------
    EngineSolution
        The converged point; ``outputs["throttle_dia_cm"]`` [cm] is the solved throttle,
        ``outputs["spark_btdc"]`` [deg BTDC] the spark used.

    Raises
    ------
    ValueError
        One line when the target is above full load (WOT) at that speed or below what the
        smallest throttle gives.

    Checked in tests/sim/test_engine.py (one-line errors above full load, traces when the MBT
    spark does not settle) and tests/sim/test_variability.py (test-cell points at a BMEP
    target with MBT spark, COV of IMEP in the published range).

    Examples
    --------
    >>> import enginecal as ec
    >>> op = ec.OperatingPoint(rpm=2000, bmep_kpa=200, spark_btdc="mbt")
    >>> sol = ec.solve_bmep(ec.engine_for(), op)  # doctest: +SKIP
    >>> abs(sol.outputs["bmep_kpa"] - 200) <= 1.0  # doctest: +SKIP
    True
    """
    if op.spark_btdc != "mbt":
        return _solve_bmep_fixed_spark(engine, op, warm_start, xtol_cm, record_traces)
    spark = 25.0
    sol = _solve_bmep_fixed_spark(engine, op.model_copy(update={"spark_btdc": spark}),
                                  warm_start, xtol_cm)
    for i in range(3):
        new = mbt_spark_for_states(engine, op, sol.closed_cycles)
        moved = abs(new - spark)
        spark = new
        # traces on the solve that is returned: the settled one, or the last when the spark
        # has not settled within three passes (it was never recorded before: run_test_cell
        # then failed on missing traces)
        sol = _solve_bmep_fixed_spark(engine, op.model_copy(update={"spark_btdc": spark}),
                                      sol.warm_start, xtol_cm,
                                      record_traces and (moved < 0.5 or i == 2),
                                      d_guess_cm=sol.outputs["throttle_dia_cm"])
        if moved < 0.5:
            break
    sol.outputs["spark_btdc"] = spark
    return sol


BMEP_TARGET_TOL = 0.02
"""A target-BMEP solve that ends farther than this share (or 2 kPa) from its target raises
(twice the cycle-to-cycle drift of a converged part-load point, docs/design.md §6.6)."""


def _solve_bmep_fixed_spark(engine: Engine, op: OperatingPoint, warm_start: dict | None = None,
                            xtol_cm: float = 0.005, record_traces: bool = False,
                            d_guess_cm: float | None = None) -> EngineSolution:
    """Converged point at a target BMEP: the equivalent throttle diameter by root finding.

    Brent's method on BMEP(d) − target over a bracket inside 0.3–4.2 cm (found by stepping
    ±15 % from ``d_guess_cm`` when given, else the whole range), each evaluation a converged
    point warm-started from the previous one. Raises a one-line ValueError when the target is
    above full load (WOT) at that speed or below what the smallest throttle gives.
    """
    from scipy.optimize import brentq

    target = op.bmep_kpa
    lo, hi = 0.3, 4.2
    cache: dict[float, EngineSolution] = {}
    warm = [warm_start]

    def at(d: float) -> EngineSolution:
        key = round(d, 6)
        if key not in cache:
            p = op.model_copy(update={"throttle_dia_cm": d, "bmep_kpa": None})
            cache[key] = _run_mode(engine, p, warm[0])
            warm[0] = cache[key].warm_start
        return cache[key]

    def f(d: float) -> float:
        return at(d).outputs["bmep_kpa"] - target

    def too_high() -> ValueError:
        return ValueError(
            f"bmep_kpa: {target:g}: above full load at {op.rpm:g} rpm "
            f"(WOT gives {at(hi).outputs['bmep_kpa']:.0f} kPa)"
        )

    def too_low() -> ValueError:
        return ValueError(
            f"bmep_kpa: {target:g}: below the smallest throttle (0.3 cm gives "
            f"{at(lo).outputs['bmep_kpa']:.0f} kPa at {op.rpm:g} rpm)"
        )

    if d_guess_cm is None:
        if f(hi) < 0.0:
            raise too_high()
        if f(lo) > 0.0:
            raise too_low()
        a, b = lo, hi
    else:
        a = min(max(d_guess_cm, lo), hi)
        fa = f(a)
        step = 1.15 if fa < 0.0 else 1.0 / 1.15
        b = a
        while True:
            b = min(max(b * step, lo), hi)
            fb = f(b)
            if fb * fa <= 0.0:
                break
            if b in (lo, hi):
                raise too_high() if b == hi else too_low()
            a, fa = b, fb
        a, b = min(a, b), max(a, b)
    d = brentq(f, a, b, xtol=xtol_cm, rtol=1e-6)
    sol = at(d)
    # Polish: each evaluation is converged only to the cycle tolerance, so the last bracket
    # carries that noise; Newton steps with the local slope dBMEP/dd (from cached points at
    # least 0.02 cm apart) on re-converged points bring BMEP to within 0.5 %.
    near = sorted(cache.items(), key=lambda kv: abs(kv[0] - d))
    far = next((kv for kv in near if abs(kv[0] - d) >= 0.02), near[-1])
    slope = (far[1].outputs["bmep_kpa"] - sol.outputs["bmep_kpa"]) / (far[0] - d) \
        if far[0] != d else 0.0
    for _ in range(4):
        err = sol.outputs["bmep_kpa"] - target
        if abs(err) <= max(0.005 * target, 1.0) or slope <= 0.0:
            break
        d = min(max(d - err / slope, lo), hi)
        p = op.model_copy(update={"throttle_dia_cm": d, "bmep_kpa": None})
        sol = _run_mode(engine, p, warm[0])
        warm[0] = sol.warm_start
    got = sol.outputs["bmep_kpa"]
    if not abs(got - target) <= max(BMEP_TARGET_TOL * target, 2.0):
        # BMEP(d) is not monotonic here (the engine misfires or burns partially on one side):
        # the bracket held a jump, not a root; a point at another load is no answer
        raise ValueError(
            f"bmep_kpa: {target:g}: not reached at {op.rpm:g} rpm (the solved throttle gives "
            f"{got:.0f} kPa: BMEP is not monotonic in the throttle here, e.g. misfires)")
    if record_traces:
        p = op.model_copy(update={"throttle_dia_cm": d, "bmep_kpa": None,
                                  "spark_btdc": sol.outputs["spark_btdc"]})
        sol = _run_mode(engine, p, sol.warm_start, record_traces=True)
    sol.outputs["throttle_dia_cm"] = d
    return sol


CHOKED_FLOW_FRACTION = 0.94
"""Air flow of the default engine's throttle at choked conditions (MAP below ~55 kPa) over the
ideal choked-orifice flow Cd·A·p₀·ψ*/√(R·T₀) [-]: 0.93–0.96 over the 240 bundled MAF runs at
30–65 kPa MAP (src/enginecal/sensors/data/maf_reference_runs.parquet). Used only for the
first guess of :func:`solve_bmep_from_wot`; the secant iterations do not depend on it."""


def _choked_throttle_guess_cm(engine: Engine, op: OperatingPoint, air_kg_per_s: float) -> float:
    """Throttle diameter [cm] whose choked flow is ``air_kg_per_s`` (the ideal compressible
    orifice, Heywood eq. C.9 at p/p₀ ≤ 0.528, times :data:`CHOKED_FLOW_FRACTION`)."""
    gamma, r_air = 1.4, 287.0
    psi = math.sqrt(gamma / (r_air * op.t_amb_k)) * (2.0 / (gamma + 1.0)) ** (
        (gamma + 1.0) / (2.0 * (gamma - 1.0)))
    per_area = CHOKED_FLOW_FRACTION * engine.spec.intake.throttle_cd * op.p_amb_kpa * 1e3 * psi
    return 100.0 * math.sqrt(4.0 * max(air_kg_per_s, 0.0) / (math.pi * per_area))


def solve_bmep_from_wot(engine: Engine, op: OperatingPoint, wot: EngineSolution,
                        wot_dia_cm: float, rel_tol: float = 0.005,
                        bmep_max_kpa: float = math.inf, max_evals: int = 6) -> EngineSolution:
    """Converged fixed-spark point at ``op.bmep_kpa`` [kPa] when its wide-open-throttle run
    ``wot`` (at diameter ``wot_dia_cm`` [cm], same speed, cams, spark, CMV and ambient) is
    known: the campaign rows of a ``full_load = "row"`` plan.

    The first throttle is the one whose choked flow is the WOT air flow scaled by
    (target + FMEP)/(WOT BMEP + FMEP) (gross work ∝ trapped air); then secant steps on
    BMEP(d²) (choked flow is linear in the area), each run warm-started from the previous
    one (the first from a cold start at the estimated MAP), until BMEP is within ``rel_tol``
    of the target (or 1 kPa) and not above ``bmep_max_kpa``. About 2–3 runs instead of the
    ~10 of :func:`solve_bmep`'s bracket and Brent search. A converged point is only periodic
    to the cycle tolerance (a re-run from another warm start moves BMEP by up to ~1.5 % at
    light load), so a tolerance much below that makes the secant chase noise: when it has
    not settled in ``max_evals`` runs the run closest to the target (within the ceiling) is
    returned, its BMEP being the one recorded; if none is within 5 % the bracket search of
    :func:`solve_bmep` takes over. Spark "mbt" goes to :func:`solve_bmep`.

    Checked in tests/sim/test_engine.py (meets the tolerance and ceiling on the engine).
    """
    target = float(op.bmep_kpa)
    tol = max(rel_tol * target, 1.0)
    lo, hi = 0.3, wot_dia_cm
    if op.spark_btdc == "mbt":
        return solve_bmep(engine, op, wot.warm_start)
    fmep = float(wot.outputs.get("fmep_kpa", 0.0))
    b_wot = float(wot.outputs["bmep_kpa"])
    air_wot = float(wot.outputs["air_flow_kg_per_h"]) / 3600.0
    ratio = (target + fmep) / max(b_wot + fmep, 1e-9)
    d = min(max(_choked_throttle_guess_cm(engine, op, ratio * air_wot), lo), hi)
    pts = [(hi * hi, b_wot)]
    # the first part-load run starts cold (intake preset to the estimated MAP): from the WOT
    # state the plenum has to empty, which took twice the cycles (20 against 11 at 2000 rpm,
    # 140 kPa BMEP); the later runs start from the previous one
    warm = None
    best: tuple[float, float, EngineSolution] | None = None
    for _ in range(max_evals):
        p = op.model_copy(update={"throttle_dia_cm": d, "bmep_kpa": None})
        sol = _run_mode(engine, p, warm)
        sol.outputs["throttle_dia_cm"] = d
        warm = sol.warm_start
        b = float(sol.outputs["bmep_kpa"])
        if not math.isfinite(b):
            break
        if b <= bmep_max_kpa and (best is None or abs(b - target) < best[0]):
            best = (abs(b - target), d, sol)
        if abs(b - target) <= tol and b <= bmep_max_kpa:
            return sol
        u = d * d
        pts.append((u, b))
        # the first step scales u by the gross-work ratio (proportional model through the
        # origin); then the secant through the two points nearest the target (in u = d²)
        (u1, b1), (u2, b2) = sorted(pts, key=lambda q: abs(q[1] - target))[:2]
        if len(pts) == 2 and b + fmep > 0.0:
            u_new = u * (target + fmep) / (b + fmep)
        elif b2 != b1:
            u_new = u1 + (target - b1) * (u2 - u1) / (b2 - b1)
        else:
            break
        if not (math.isfinite(u_new) and u_new > 0.0):
            break
        d = min(max(math.sqrt(u_new), lo), hi)
    if best is not None and best[0] <= 0.05 * target:
        return best[2]
    return _solve_bmep_fixed_spark(engine, op, warm, d_guess_cm=d)


def run_operating_point(engine: Engine, op: OperatingPoint, warm_start: dict | None = None,
                        record_traces: bool = False) -> EngineSolution:
    """Any operating point: fixed throttle or target BMEP, fixed spark or MBT.

    The cams are checked against the engine first (before any cycle is run); a target BMEP
    goes to :func:`solve_bmep`, spark "mbt" to :func:`solve_mbt`, otherwise
    :meth:`Engine.simulate`.

    Parameters
    ----------
    engine : Engine
        The built engine (:class:`Engine` or :func:`enginecal.engine_for`).
    op : OperatingPoint
        Speed [rev/min] (500..7000), ``throttle_dia_cm`` [cm] (0.3..4.2) or ``bmep_kpa``
        [kPa], cams [deg] within the spec's phasing range, spark [deg BTDC] (0..50) or "mbt",
        CMV, ambient [kPa], [K] and φ [-].
    warm_start : dict, optional
        ``EngineSolution.warm_start`` of a neighbouring point (fewer cycles to converge).
    record_traces : bool
        Keep the last cycle's crank-angle traces in the solution.

    Returns
    -------
    EngineSolution
        ``outputs`` holds the docs/design.md §6.1 keys plus ``spark_btdc`` [deg BTDC] and
        ``throttle_dia_cm`` [cm].

    Raises
    ------
    ValueError
        One line: cams outside the phasing range, a BMEP target above full load or below
        the smallest throttle.

    Checked in tests/sim/test_engine.py against textbook ranges (docs/physics.md §12.2).

    Examples
    --------
    >>> import enginecal as ec
    >>> eng = ec.Engine(ec.load_engine())  # doctest: +SKIP
    >>> op = ec.OperatingPoint(rpm=2000, throttle_dia_cm=2.0, icl_atdc=150)
    >>> ec.run_operating_point(eng, op)  # doctest: +SKIP
    Traceback (most recent call last):
    ValueError: icl_atdc: 150.0: must be within the cam phasing range 95..135 deg
    """
    op.check_against(engine.spec)
    if op.bmep_kpa is not None:
        return solve_bmep(engine, op, warm_start, record_traces=record_traces)
    sol = _run_mode(engine, op, warm_start, record_traces=record_traces)
    sol.outputs["throttle_dia_cm"] = op.throttle_dia_cm
    return sol


def full_load_curve(spec: EngineSpec, speeds_rpm, icl_atdc: float | None = None,
                    ecl_btdc: float | None = None, cmv: str = "unblocked",
                    p_amb_kpa: float = 101.325, t_amb_k: float = 298.15,
                    engine: Engine | None = None) -> list[dict]:
    """WOT (4.2 cm) points at MBT spark over the speeds [rev/min], each warm-started from the
    previous one; each point's dict has ``rpm``, ``spark_btdc`` and the §6.1 keys.

    Parameters
    ----------
    spec : EngineSpec
        The engine.
    speeds_rpm : iterable of float
        Engine speeds [rev/min], each within 500..7000.
    icl_atdc, ecl_btdc : float, optional
        Intake / exhaust lobe centrelines [deg ATDC / deg BTDC gas exchange], within the
        spec's phasing range; default the spec's default cams.
    cmv : {"unblocked", "blocked"}
        Charge-motion valve position.
    p_amb_kpa : float
        Ambient pressure [kPa] (0..200].
    t_amb_k : float
        Ambient temperature [K] (200..350).
    engine : Engine, optional
        A built engine of ``spec`` (default: one is built).

    Returns
    -------
    list of dict
        One dict per speed, in order: ``rpm`` [rev/min], ``spark_btdc`` (MBT) [deg BTDC],
        ``throttle_dia_cm`` [cm] and the docs/design.md §6.1 keys (``bmep_kpa`` [kPa],
        ``torque_nm`` [N·m], ``power_kw`` [kW], ``vol_eff`` [-], ...).

    Checked in tests/sim/test_engine.py: full-load convergence, BMEP and volumetric
    efficiency within the textbook ranges of docs/physics.md §12.2, and wave-action tuning.

    Examples
    --------
    >>> import enginecal as ec
    >>> curve = ec.full_load_curve(ec.load_engine(), [2000, 4000])  # doctest: +SKIP
    >>> [p["rpm"] for p in curve]  # doctest: +SKIP
    [2000.0, 4000.0]
    """
    eng = engine or Engine(spec)
    out, warm = [], None
    for rpm in speeds_rpm:
        op = OperatingPoint(rpm=float(rpm), throttle_dia_cm=4.2, icl_atdc=icl_atdc,
                            ecl_btdc=ecl_btdc, spark_btdc="mbt", cmv=cmv, p_amb_kpa=p_amb_kpa,
                            t_amb_k=t_amb_k).check_against(spec)
        sol = run_operating_point(eng, op, warm)
        warm = sol.warm_start
        out.append({"rpm": float(rpm), **sol.outputs})
    return out
