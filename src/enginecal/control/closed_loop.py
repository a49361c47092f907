"""Closed-loop transient control (dissertation §7.5, Fig. 7-5): feed-forward alone or FF + NMPC.

Each engine cycle the controller reads the plant (speed, the last cycle's torque and MAP, the
actuator positions), computes the feed-forward reference of :class:`~enginecal.control.
feedforward.FeedForward` for the torque demand, and

* ``ff``: sends it;
* ``nmpc``: while the transient is significant — the demand changed within the last
  ``hold_cycles`` cycles, or the last torque is off the demand by more than ``error_band``
  (the switching logic of Fig. 7-5, thresholds in :class:`SwitchingConfig`) — solves the
  NMPC problem of :mod:`enginecal.control.nmpc` from the measured state (the COM's state
  vector: MAP, throttle, cams, CMV, speed) with the feed-forward as the input reference and
  the COM's residual fraction at the feed-forward point as the residual reference, and sends
  the first move; in steady state the feed-forward alone. A solve that fails or exceeds the
  time budget sends the feed-forward for that cycle and is counted (``fallbacks``); the loop
  never stops.

Plants (:func:`make_plant`): ``com`` (the bundled COM itself), ``com-mismatch`` (the COM with
a 10 % larger manifold and 5 % less torque, :func:`~enginecal.control.com_plant.
mismatched_com`: the controller still predicts with the nominal COM) and ``hifi`` (the
high-fidelity transient engine, :class:`enginecal.sim.transient.TransientEngine`).

Checked in tests/control/test_closed_loop.py (the switching logic on a hand-made sequence;
on the COM, NMPC reaches ±5 % of a torque step sooner than the feed-forward, with no
fallbacks; a solver failure falls back to the feed-forward and is counted).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from enginecal.errors import bad

__all__ = [
    "CONTROLLERS",
    "PLANTS",
    "ControlRun",
    "FeedForwardController",
    "NmpcController",
    "SwitchingConfig",
    "make_plant",
    "run_control",
]

PLANTS = ("com", "com-mismatch", "hifi")
CONTROLLERS = ("ff", "nmpc")
MISMATCH = {"volume_factor": 1.1, "torque_factor": 0.95}
"""The ``com-mismatch`` plant: manifold volume +10 %, torque −5 % (issue 14's example)."""


class SwitchingConfig(BaseModel):
    """When the NMPC acts (Fig. 7-5); otherwise the feed-forward alone.

    ``demand_change_nm`` [N m]: a demand change larger than this starts a transient;
    ``hold_cycles``: the NMPC stays on this many cycles after the last demand change;
    ``error_band`` [-]: ... and while |T − T_d| > error_band·max(|T_d|, 10 N m) in the last
    cycle. Defaults: 0.5 N m (below the torque's cycle-to-cycle noise on the engine), 6
    cycles (twice the prediction horizon: the manifold settles in about 3), 2 % (inside the
    ±5 % band the metrics judge)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    demand_change_nm: float = Field(0.5, ge=0.0)
    hold_cycles: int = Field(6, ge=0, le=1000)
    error_band: float = Field(0.02, ge=0.0, le=1.0)

    def __init__(self, **data):
        try:
            super().__init__(**data)
        except ValidationError as exc:
            err = exc.errors()[0]
            raise bad("switching." + ".".join(str(x) for x in err["loc"]), err.get("input"),
                      err["msg"]) from None


class FeedForwardController:
    """``controller(plant, demand_nm, segment)`` sending the feed-forward every cycle."""

    name = "ff"

    def __init__(self, ff) -> None:
        self.ff = ff
        self.solve_times_s: list[float] = []
        self.fallbacks = 0
        self.active_cycles = 0

    def __call__(self, plant, demand_nm, segment) -> dict[str, float]:
        return self.ff.reference(float(plant.rpm), float(demand_nm)).commands()


def _state(plant) -> np.ndarray:
    """The COM state vector of a plant: the COM plant's own, or, for the engine, the last
    cycle's MAP with the actuator positions and the speed."""
    x = getattr(plant, "x", None)
    if x is not None and np.shape(x) == (6,):
        return np.asarray(x, dtype=float)
    a = plant.actual
    row = getattr(plant, "last_row", None)
    map_pa = (float(row["map_kpa"]) * 1e3 if row is not None
              else float(getattr(plant, "map_kpa", 60.0)) * 1e3)
    return np.array([map_pa, a.throttle_deg, a.icl_atdc, a.ecl_btdc, a.cmv, float(plant.rpm)])


class NmpcController:
    """FF + NMPC with the switching of :class:`SwitchingConfig` (module docstring).

    Parameters
    ----------
    ff : FeedForward
    solver : NmpcSolver
        Built on the nominal COM with the plant's load model.
    switching : SwitchingConfig, optional
    load_torque_nm : callable, optional
        ``f(plant) -> T_0`` [N m], the external torque the prediction model takes (0 on the
        dynamometer; the road's rolling and grade torque with a vehicle).
    """

    name = "nmpc"

    def __init__(self, ff, solver, switching: SwitchingConfig | None = None,
                 load_torque_nm=None) -> None:
        self.ff = ff
        self.solver = solver
        self.switching = switching or SwitchingConfig()
        self.load_torque_nm = load_torque_nm or (lambda plant: 0.0)
        self.solve_times_s: list[float] = []
        self.statuses: list[str] = []
        self.fallbacks = 0
        self.active_cycles = 0
        self._last_demand: float | None = None
        self._since_change = 10**9
        self._last_step_nm = 0.0  # the last demand change that started a transient [N m]

    def __call__(self, plant, demand_nm, segment) -> dict[str, float]:
        from enginecal.control.nmpc import NmpcProblem

        demand = float(demand_nm)
        change = 0.0 if self._last_demand is None else demand - self._last_demand
        if self._last_demand is not None and abs(change) > self.switching.demand_change_nm:
            self._since_change = 0
            self._last_step_nm = change
        else:
            self._since_change += 1
        self._last_demand = demand
        ref = self.ff.reference(float(plant.rpm), demand)
        row = getattr(plant, "last_row", None)
        err = (abs(float(row["torque_nm"]) - demand) if row is not None else 0.0)
        active = (self._since_change <= self.switching.hold_cycles
                  or err > self.switching.error_band * max(abs(demand), 10.0))
        if not active:
            self.solver.reset()
            return ref.commands()
        self.active_cycles += 1
        c = plant.command
        u_prev = [c.throttle_deg, c.icl_atdc, c.ecl_btdc, c.spark_btdc]
        u_ref = [ref.throttle_deg, ref.icl_atdc, ref.ecl_btdc, ref.spark_btdc]
        x0 = _state(plant)
        dyno = getattr(getattr(plant, "load", None), "rpm", None)
        t0 = time.perf_counter()
        try:
            # u_prev is clipped into the problem's bounds by NmpcProblem.arrays
            prob = NmpcProblem.build(self.solver.config, x0, u_prev, demand,
                                     ref.residual_fraction, u_ref, cmv_cmd=ref.cmv,
                                     load_torque_nm=self.load_torque_nm(plant),
                                     dyno_rpm=float(dyno) if dyno is not None else float(x0[5]),
                                     demand_change_nm=self._last_step_nm)
            res = self.solver.solve(prob)
            ok, status, dt = res.usable, res.status, res.solve_time_s
        except (ValueError, ArithmeticError) as exc:  # a bad state: feed-forward, counted
            ok, status, dt = False, f"failed ({str(exc).splitlines()[0]})", \
                time.perf_counter() - t0
        self.solve_times_s.append(dt)
        self.statuses.append(status)
        if not ok:
            self.fallbacks += 1
            self.solver.reset()
            return ref.commands()
        return {"throttle_deg": float(res.u[0]), "icl_atdc": float(res.u[1]),
                "ecl_btdc": float(res.u[2]), "spark_btdc": float(res.u[3]), "cmv": ref.cmv}


def make_plant(kind: str, scenario, spec, com):
    """The plant of ``kind`` (:data:`PLANTS`) at the scenario's initial point and load."""
    from enginecal.control.com_plant import ComPlant, mismatched_com
    from enginecal.control.scenario import make_load
    from enginecal.engines.sections_transient import transient_sections

    if kind not in PLANTS:
        raise bad("plant", kind, " | ".join(PLANTS))
    sections = transient_sections(spec)
    init = scenario.initial
    start = {"rpm": init.rpm, "throttle_deg": init.throttle_deg, "bmep_kpa": init.bmep_kpa,
             "spark_btdc": init.spark_btdc, "icl_atdc": init.icl_atdc,
             "ecl_btdc": init.ecl_btdc, "cmv": init.cmv}
    if kind in ("com", "com-mismatch"):
        model = com if kind == "com" else mismatched_com(com, **MISMATCH)
        p0 = ComPlant(model, start, None, sections)
        return ComPlant(model, start, make_load(scenario, p0.start_torque_nm), sections)
    from enginecal.sim.engine import Engine, SimulationOptions, run_operating_point
    from enginecal.sim.transient import TransientEngine

    eng = Engine(spec, SimulationOptions(tolerance=1e-3, max_cycles=40))
    op = init.operating_point(spec)
    sol = run_operating_point(eng, op)
    return TransientEngine(eng, op, load=make_load(scenario, sol.outputs["torque_nm"]),
                           sections=sections, solution=sol)


def _within_com_throttle_range(cfg, com):
    """``cfg`` with its throttle bounds intersected with the plate angles the COM's throttle
    was fitted on (``info["throttle_fit"]["range_deg"]``): outside them the cubic area law is
    an extrapolation (on the default COM it passes 5× the closed plate's leakage at 0°, so an
    NMPC that closed the throttle fully emptied the engine's manifold far faster than it
    predicted and undershot a torque cut by 65 %)."""
    rng = (com.info or {}).get("throttle_fit", {}).get("range_deg")
    if not rng:
        return cfg
    lo, hi = list(cfg.lower), list(cfg.upper)
    lo[0], hi[0] = max(lo[0], float(rng[0])), min(hi[0], float(rng[1]))
    if lo[0] >= hi[0]:
        return cfg
    return cfg.model_copy(update={"lower": tuple(lo), "upper": tuple(hi)})


class ControlRun:
    """One closed-loop run: ``rows`` (one per cycle), ``metrics``
    (:func:`enginecal.control.metrics.closed_loop_metrics` plus ``active_cycles`` and
    ``wall_time_s``), ``controller`` and ``plant`` names."""

    def __init__(self, rows, metrics, controller: str, plant: str) -> None:
        self.rows, self.metrics, self.controller, self.plant = rows, metrics, controller, plant


def run_control(scenario, plant: str = "com", controller: str = "nmpc", *, spec=None,
                com=None, maps=None, nmpc_config=None, switching=None,
                max_cycles: int | None = None) -> ControlRun:
    """Run a torque-demand scenario on a plant under a controller (``ff`` | ``nmpc``).

    ``maps``: the set-point maps (``maps.parquet`` or table; default the bundled maps of the
    default engine), ``com`` the prediction model (default the bundled COM),
    ``nmpc_config`` an :class:`~enginecal.control.nmpc.NmpcConfig` (Tc, Tp, weights, ...).
    """
    from enginecal.control.com import load_com
    from enginecal.control.feedforward import FeedForward
    from enginecal.control.metrics import closed_loop_metrics
    from enginecal.control.nmpc import NmpcConfig, NmpcSolver
    from enginecal.control.scenario import RecordingPlant, make_load, run_scenario
    from enginecal.engines.sections_transient import transient_sections
    from enginecal.engines.spec import load_engine
    from enginecal.sim.transient import VehicleLoad

    if controller not in CONTROLLERS:
        raise bad("controller", controller, " | ".join(CONTROLLERS))
    if not scenario.needs_torque_demand:
        raise bad("scenario", scenario.name, "has no torque-demand segment: nothing to control")
    spec = spec if spec is not None else load_engine()
    scenario.check_against(spec)
    com = com if com is not None else load_com()
    if maps is None:
        from enginecal.calibration.models import bundled_maps_path

        maps = bundled_maps_path()
    ff = FeedForward(com, maps)
    the_plant = make_plant(plant, scenario, spec, com)
    if controller == "ff":
        ctl: Any = FeedForwardController(ff)
    else:
        sections = transient_sections(spec)
        load = make_load(scenario, 0.0)
        t0_fn = None
        if isinstance(load, VehicleLoad):
            load.bind(sections)
            v, d = sections.vehicle, sections.driveline
            t0 = v.road_force_n(0.0) * v.wheel_radius_m / (d.overall_ratio(load.gear)
                                                            * d.efficiency)

            def t0_fn(plant, t0=t0):
                return t0
        cfg = _within_com_throttle_range(nmpc_config if nmpc_config is not None
                                         else NmpcConfig(), com)
        solver = NmpcSolver(com, cfg, None if load.__class__.__name__ == "Dynamometer"
                            else load, sections)
        ctl = NmpcController(ff, solver, switching, t0_fn)
    measured = RecordingPlant(the_plant)
    n = [0]

    class _Stop(Exception):
        pass

    def progress(row):
        n[0] += 1
        if max_cycles is not None and n[0] >= max_cycles:
            raise _Stop

    wall = time.perf_counter()
    try:
        run_scenario(scenario, measured, ctl, progress)
    except _Stop:
        pass
    rows = measured.rows
    m = closed_loop_metrics(rows, ctl.solve_times_s, ctl.fallbacks)
    m["active_cycles"] = ctl.active_cycles
    m["wall_time_s"] = time.perf_counter() - wall
    return ControlRun(rows, m, controller, plant)
