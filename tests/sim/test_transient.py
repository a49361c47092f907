"""The high-fidelity engine in transient (issue 13 item 1): the three checks and the actuators.

* From a converged steady state under constant commands the plant stays there within 0.5 %.
* A throttle step settles to the steady-state result at the new throttle.
* The kinetic energy of the rotating system balances against the torque integral, and the
  speed follows dN/dt = 60/(2π J)·(T_eng − T_ext) (6-13).

The start points are converged tighter (0.01 % per cycle) than the 0.5 % default: at the
default tolerance a part-load point is still ~2 % from its periodic state (the slow approach
the steady solver cuts short), which a 0.5 % check on the next cycles would see.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from enginecal.engines.sections_transient import Actuators, Driveline, TransientSections, Vehicle
from enginecal.errors import EnginecalError
from enginecal.sim.engine import Engine, SimulationOptions
from enginecal.sim.operating_point import OperatingPoint
from enginecal.sim.transient import (
    TRAJECTORY_COLUMNS,
    Commands,
    TorqueLoad,
    TransientEngine,
    VehicleLoad,
    lag_rate_step,
)

KEYS = ("torque_nm", "imep_net_kpa", "map_kpa", "residual_fraction", "air_mg_per_cyl")
RPM = 2000.0
D0_CM, D1_CM = 1.2, 1.35


@pytest.fixture(scope="module")
def engine():
    from enginecal.engines.spec import load_engine

    return Engine(load_engine(), SimulationOptions(tolerance=1e-4, max_cycles=45))


@pytest.fixture(scope="module")
def start(engine):
    op = OperatingPoint(rpm=RPM, throttle_dia_cm=D0_CM, spark_btdc=30.0)
    sol = engine.simulate(op)
    assert sol.outputs["converged"]
    return op, sol


def test_lag_rate_step_is_the_exact_first_order_response_and_respects_the_rate_limit():
    x, t, tau = 0.0, 0.0, 0.1
    for _ in range(50):
        x = lag_rate_step(x, 10.0, 0.01, tau, 1e9)
        t += 0.01
    assert x == pytest.approx(10.0 * (1.0 - math.exp(-t / tau)), rel=1e-12)
    # rate limited: 100 /s for 0.05 s moves 5, whatever the lag would do
    assert lag_rate_step(0.0, 80.0, 0.05, 0.01, 100.0) == pytest.approx(5.0)
    assert lag_rate_step(80.0, 0.0, 0.05, 0.01, 100.0) == pytest.approx(75.0)


def test_constant_commands_stay_at_the_converged_steady_state(engine, start):
    op, sol = start
    plant = TransientEngine(engine, op, solution=sol)
    rows = [plant.step_cycle() for _ in range(6)]
    o = sol.outputs
    steady = {"torque_nm": o["torque_nm"], "imep_net_kpa": o["imep_net_kpa"],
              "map_kpa": o["map_kpa"], "residual_fraction": o["residual_fraction"],
              "air_mg_per_cyl": None}
    for r in rows:
        for k in KEYS[:4]:
            assert r[k] == pytest.approx(steady[k], rel=0.005), (r["cycle"], k)
        assert set(TRAJECTORY_COLUMNS) <= set(r)
    air_ref = o["air_flow_kg_per_h"] / 3600.0 / (4 * RPM / 120.0) * 1e6  # mg per cylinder
    assert rows[-1]["air_mg_per_cyl"] == pytest.approx(air_ref, rel=0.005)
    assert sum(rows[-1][f"torque_cyl{c}_nm"] for c in range(1, 5)) == pytest.approx(
        rows[-1]["torque_nm"], rel=1e-12)
    assert rows[-1]["time_s"] == pytest.approx(6 * 120.0 / RPM, rel=1e-9)


def test_throttle_step_settles_to_the_steady_state_at_the_new_throttle(engine, start):
    op, sol = start
    new = engine.simulate(op.model_copy(update={"throttle_dia_cm": D1_CM}), sol.warm_start)
    assert new.outputs["converged"]
    plant = TransientEngine(engine, op, solution=sol)
    ang = engine.spec.intake.throttle_angle_for_diameter_deg(D1_CM * 1e-2)
    cmd = plant.command.updated(throttle_deg=ang)
    rows = [plant.step_cycle(cmd) for _ in range(22)]
    # the throttle lag (20 ms) is done within the first cycles; MAP rises, then settles
    assert rows[2]["throttle_deg"] == pytest.approx(ang, abs=1e-3)
    assert rows[0]["map_kpa"] > sol.outputs["map_kpa"]
    o = new.outputs
    for k in ("torque_nm", "imep_net_kpa", "map_kpa", "residual_fraction"):
        assert rows[-1][k] == pytest.approx(o[k], rel=0.005), k
    assert abs(rows[-1]["torque_nm"] - rows[-2]["torque_nm"]) < 0.002 * o["torque_nm"]


def test_energy_of_the_rotating_system_balances_the_torque_integral(engine, start):
    op, sol = start
    load = TorqueLoad(sol.outputs["torque_nm"] - 15.0)
    plant = TransientEngine(engine, op, load=load, solution=sol)
    e0, n0 = plant.kinetic_energy_j, plant.rpm
    rows = [plant.step_cycle() for _ in range(5)]
    work = sum((r["torque_nm"] - r["load_torque_nm"]) * math.radians(r["crank_angle_deg"])
               for r in rows)
    assert plant.kinetic_energy_j - e0 == pytest.approx(work, rel=1e-9)
    assert plant.rpm > n0 + 5.0  # 15 N m surplus accelerates it
    # (6-13) in time: ΔN = 60/(2π J) Σ (T − T_ext) Δt, to first order in the per-cycle speed
    j = plant.inertia_kg_m2
    dts = np.diff([0.0] + [r["time_s"] for r in rows])
    dn = sum(60.0 / (2 * math.pi * j) * (r["torque_nm"] - r["load_torque_nm"]) * dt
             for r, dt in zip(rows, dts, strict=True))
    assert plant.rpm - n0 == pytest.approx(dn, rel=0.02)


def test_each_cylinder_latches_its_own_cam_position(engine, start):
    op, sol = start
    sec = TransientSections(actuators=Actuators(ecl_time_constant_s=0.05,
                                                icl_time_constant_s=0.05))
    plant = TransientEngine(engine, op, sections=sec, solution=sol)
    icl0, ecl0 = plant.actual.icl_atdc, plant.actual.ecl_btdc
    cmd = plant.command.updated(icl_atdc=icl0 + 12.0, ecl_btdc=ecl0 + 10.0)
    r1 = plant.step_cycle(cmd)
    # the phasers move during the cycle: the cylinders latched different positions
    assert len(set(np.round(plant.ecl_latched, 6))) == 4
    assert ecl0 < plant.ecl_latched.min() and plant.ecl_latched.max() <= r1["ecl_btdc"]
    # every closed cylinder ends its cycle at the EVO of the exhaust cam it latched at IVC
    from enginecal.sim.cylinder import evo_deg, ivc_deg

    for c in range(4):
        assert plant.cyl_f[c, 3] == pytest.approx(evo_deg(engine.spec, plant.ecl_latched[c]))
        assert plant.cyl_f[c, 2] == pytest.approx(ivc_deg(engine.spec, plant.icl_latched[c])
                                                  + 720.0)
    rows = [plant.step_cycle(cmd) for _ in range(3)]
    assert rows[-1]["ecl_btdc"] == pytest.approx(ecl0 + 10.0, abs=0.5)
    assert all(np.isfinite(r["torque_nm"]) for r in rows)


def test_vehicle_load_inertia_and_road_torque():
    sec = TransientSections(driveline=Driveline(), vehicle=Vehicle(grade_pct=0.0))
    veh = VehicleLoad().bind(sec)
    i = sec.driveline.overall_ratio()
    j = veh.inertia_kg_m2(sec)
    assert j == pytest.approx(sec.driveline.engine_inertia_kg_m2
                              + (sec.vehicle.mass_kg * 0.31**2 + 3.2) / i**2)
    v = veh.vehicle_speed_m_per_s(3300.0, sec)
    assert 60.0 < v * 3.6 < 100.0  # third gear near 3300 rpm: about 80 km/h
    f = sec.vehicle.road_force_n(v)
    assert veh.torque_nm(3300.0, 0.0) == pytest.approx(f * 0.31 / (i * 0.92))
    uphill = Vehicle(grade_pct=5.0).road_force_n(v)
    assert uphill > f + 0.04 * sec.vehicle.mass_kg * 9.80665


def test_bad_commands_are_one_line_errors(engine, start):
    op, sol = start
    plant = TransientEngine(engine, op, solution=sol)
    for change, field in ((dict(throttle_deg=95.0), "throttle_deg"),
                          (dict(icl_atdc=20.0), "icl_atdc"), (dict(spark_btdc=70.0),
                                                              "spark_btdc"),
                          (dict(cmv=0.5), "cmv")):
        with pytest.raises(EnginecalError) as e:
            plant.step_cycle(plant.command.updated(**change))
        assert str(e.value).startswith(field + ":") and "\n" not in str(e.value)


def test_commands_updated_ignores_none():
    c = Commands(10.0, 115.0, 111.0, 30.0, 0.0)
    assert c.updated(throttle_deg=None, spark_btdc=20) == Commands(10.0, 115.0, 111.0, 20.0, 0.0)


def test_transient_sections_have_a_source_for_every_value_and_take_toml_overrides():
    from enginecal.engines.sections_transient import transient_sections

    t = transient_sections()
    for sec in (t.actuators, t.driveline, t.vehicle):
        fields = set(type(sec).model_fields) - {"sources"}
        assert set(sec.sources) == fields and all(sec.sources[f].strip() for f in fields)
    data = {"vehicle": {"mass_kg": 1200.0, "sources": {"mass_kg": "test car"}},
            "actuators": {"icl_time_constant_s": 0.2}}
    t2 = transient_sections(data=data)
    assert t2.vehicle.mass_kg == 1200.0 and t2.vehicle.source("mass_kg") == "test car"
    assert t2.vehicle.source("drag_coefficient") == t.vehicle.source("drag_coefficient")
    assert t2.actuators.icl_time_constant_s == 0.2
    with pytest.raises(ValueError, match="mass_kg"):
        transient_sections(data={"vehicle": {"mass_kg": -1.0}})
    with pytest.raises(ValueError, match="unknown key"):
        transient_sections(data={"vehicle": {"sources": {"colour": "red"}}})
    with pytest.raises(ValueError):
        transient_sections(data={"vehicle": {"mass_kg": "heavy"}})  # strict: no coercion
