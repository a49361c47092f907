"""The full four-cylinder engine on the default spec: convergence and credible behaviour.

Ranges used (docs/physics.md §12.2, "textbook-range targets", mostly UNSOURCED typical values, and
the dissertation where it gives numbers):
* WOT volumetric efficiency of an NA four-valve engine: ≈ 0.85–0.95 at the torque peak,
  falling at low and high speed (docs/physics.md §12.2);
* residual gas fraction: ≈ 5–8 % at WOT, 10–25 % at light load with overlap, higher at idle
  (docs/physics.md §12.2);
* 10–90 % burn: 20–35° CA at mid-load, longer with dilution (docs/physics.md §12.2); we accept
  12–40° at part load, where our C_β calibration gives 16–20°;
* minimum bsfc of a modern NA PFI SI engine ≈ 235–270 g/kWh (docs/physics.md §12.2); at 2 bar BMEP
  part load bsfc is well above the minimum (pumping and friction): 330–460 g/kWh;
* blocked CMV: burns up to twice as fast at light load (dissertation §2.5–2.6, Figs. 2-14,
  2-16) and cuts air flow by up to 23 % at 6000 rpm and MAP 0.9 atm (dissertation §3.6,
  docs/design.md §7).
"""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.engines.spec import load_engine
from enginecal.sim.engine import Engine, full_load_curve, run_operating_point
from enginecal.sim.operating_point import OUTPUT_KEYS, OperatingPoint

SPARK = 30.0


@pytest.fixture(scope="module")
def spec():
    return load_engine()


@pytest.fixture(scope="module")
def engine(spec):
    return Engine(spec)


@pytest.fixture(scope="module")
def part_load(engine):
    """2000 rpm, BMEP 200 kPa, both CMV positions and a high-overlap cam setting."""
    unb = run_operating_point(engine, OperatingPoint(rpm=2000, bmep_kpa=200, spark_btdc=SPARK))
    blk = run_operating_point(
        engine, OperatingPoint(rpm=2000, bmep_kpa=200, spark_btdc=SPARK, cmv="blocked"),
        unb.warm_start,
    )
    ovl = run_operating_point(
        engine,
        OperatingPoint(rpm=2000, bmep_kpa=200, spark_btdc=SPARK, icl_atdc=100.0, ecl_btdc=96.0),
        unb.warm_start,
    )
    return unb.outputs, blk.outputs, ovl.outputs


@pytest.fixture(scope="module")
def wot_curve(spec, engine):
    return full_load_curve(spec, np.arange(1000.0, 6501.0, 500.0), engine=engine)


def test_outputs_carry_exactly_the_system_keys(part_load):
    unb = part_load[0]
    for key in OUTPUT_KEYS:
        assert key in unb
    assert all(np.isfinite(unb[k]) for k in OUTPUT_KEYS if k not in ("converged", "cycles"))


def test_converges_at_idle(engine):
    sol = run_operating_point(engine, OperatingPoint(rpm=700, throttle_dia_cm=0.5,
                                                     spark_btdc=15.0))
    o = sol.outputs
    assert o["converged"]
    assert 0.0 < o["bmep_kpa"] < 200.0  # idle: a small load
    assert 25.0 < o["map_kpa"] < 60.0
    assert 0.15 < o["residual_fraction"] < 0.45  # higher than light load (docs/physics.md §12.2)


def test_part_load_is_credible(part_load):
    unb = part_load[0]
    assert unb["converged"]
    assert unb["bmep_kpa"] == pytest.approx(200.0, abs=3.0)
    assert 0.10 < unb["residual_fraction"] < 0.25
    assert 12.0 < unb["burn_10_90_deg"] < 40.0
    assert 330.0 < unb["bsfc_g_per_kwh"] < 460.0
    assert unb["pmep_kpa"] > 20.0  # throttled: pumping loss
    assert unb["map_kpa"] < 60.0


def test_full_load_converges_and_is_credible(wot_curve):
    ve = np.array([p["vol_eff"] for p in wot_curve])
    assert all(p["converged"] for p in wot_curve)
    assert 0.85 <= ve.max() <= 1.02
    assert ve.min() > 0.6
    assert all(0.02 < p["residual_fraction"] < 0.10 for p in wot_curve)
    assert all(12.0 < p["burn_10_90_deg"] < 35.0 for p in wot_curve)
    bsfc_min = min(p["bsfc_g_per_kwh"] for p in wot_curve)
    assert 220.0 < bsfc_min < 280.0
    torque = np.array([p["torque_nm"] for p in wot_curve])
    assert 170.0 < torque.max() < 260.0  # 2.4 L NA: ~ 90–105 Nm/L
    # MBT spark within the search range, MFB50 near the MBT phasing (docs/physics.md §12.2)
    assert all(0.0 < p["spark_btdc"] < 50.0 for p in wot_curve)
    assert all(2.0 < p["mfb50_deg"] < 14.0 for p in wot_curve)


def test_wave_action_tunes_volumetric_efficiency(spec, engine, wot_curve):
    ve = np.array([p["vol_eff"] for p in wot_curve])
    d = np.diff(ve)
    assert np.any(d > 0.005) and np.any(d < -0.005)  # not monotonic: runner tuning
    longer = Engine(spec.updated({"intake.runner_length_mm": 600.0}), cylinder=engine.cylinder)
    speeds = [p["rpm"] for p in wot_curve]
    ve_long, warm = [], None
    for rpm in speeds:
        sol = run_operating_point(
            longer, OperatingPoint(rpm=rpm, throttle_dia_cm=4.2, spark_btdc=25.0), warm
        )
        warm = sol.warm_start
        ve_long.append(sol.outputs["vol_eff"])
    assert np.max(np.abs(np.array(ve_long) - ve)) > 0.03


def test_more_throttle_gives_more_air(engine):
    air, warm = [], None
    for d in (0.6, 0.9, 1.3, 2.0, 4.2):
        sol = run_operating_point(
            engine, OperatingPoint(rpm=2000, throttle_dia_cm=d, spark_btdc=SPARK), warm
        )
        warm = sol.warm_start
        air.append(sol.outputs["air_flow_kg_per_h"])
    assert np.all(np.diff(air) > 0.0)


def test_blocked_cmv_burns_faster_at_light_load(part_load):
    unb, blk, _ = part_load
    assert blk["burn_10_90_deg"] < 0.75 * unb["burn_10_90_deg"]


def test_blocked_cmv_cuts_air_flow_at_high_speed(engine):
    op = OperatingPoint(rpm=6000, throttle_dia_cm=4.2, spark_btdc=SPARK)
    unb = run_operating_point(engine, op)
    blk = run_operating_point(engine, op.model_copy(update={"cmv": "blocked"}), unb.warm_start)
    cut = 1.0 - blk.outputs["air_flow_kg_per_h"] / unb.outputs["air_flow_kg_per_h"]
    assert 0.10 < cut < 0.35  # the dissertation: up to 23 % at 6000 rpm
    assert blk.outputs["p_behind_cmv_kpa"] < unb.outputs["p_behind_cmv_kpa"]


def test_lower_ambient_pressure_lowers_air_flow(engine):
    op = OperatingPoint(rpm=2000, throttle_dia_cm=2.0, spark_btdc=SPARK)
    sea = run_operating_point(engine, op)
    alt = run_operating_point(engine, op.model_copy(update={"p_amb_kpa": 80.0}), sea.warm_start)
    ratio = alt.outputs["air_flow_kg_per_h"] / sea.outputs["air_flow_kg_per_h"]
    assert 0.70 < ratio < 0.90  # roughly in proportion to the ambient density (80/101.3)


def test_more_overlap_raises_residual_and_lowers_pumping(part_load):
    unb, _, ovl = part_load
    assert ovl["residual_fraction"] > unb["residual_fraction"] + 0.03
    assert ovl["pmep_kpa"] < unb["pmep_kpa"] - 3.0


def test_requests_that_cannot_be_met_give_one_line_errors(engine):
    with pytest.raises(ValueError, match=r"^bmep_kpa: 1900: above full load"):
        run_operating_point(engine, OperatingPoint(rpm=2000, bmep_kpa=1900, spark_btdc=SPARK))
    with pytest.raises(ValueError, match=r"^icl_atdc: 150"):
        run_operating_point(engine, OperatingPoint(rpm=2000, throttle_dia_cm=2.0, icl_atdc=150))
    with pytest.raises(ValueError):
        OperatingPoint(rpm=8000, throttle_dia_cm=2.0)
    with pytest.raises(ValueError):
        OperatingPoint(rpm=2000, throttle_dia_cm=2.0, p_amb_kpa=0.0)


def test_mbt_bmep_solve_records_traces_when_the_spark_does_not_settle(monkeypatch):
    """Regression: with a spark still moving after three passes no solve recorded traces,
    so run_test_cell failed on ``network_traces`` None."""
    import enginecal.sim.engine as eng_mod

    calls = []

    class Sol:
        def __init__(self, traces):
            self.outputs = {"throttle_dia_cm": 1.0}
            self.closed_cycles, self.warm_start = [], {}
            self.network_traces = "traces" if traces else None

    def fake_solve(engine, op, warm, xtol, record=False, d_guess_cm=None):
        calls.append(record)
        return Sol(record)

    sparks = iter([30.0, 40.0, 28.0])  # never within 0.5° of the previous one
    monkeypatch.setattr(eng_mod, "_solve_bmep_fixed_spark", fake_solve)
    monkeypatch.setattr(eng_mod, "mbt_spark_for_states", lambda *a: next(sparks))
    op = OperatingPoint(rpm=1390.0, bmep_kpa=171.0, spark_btdc="mbt")
    sol = eng_mod.solve_bmep(None, op, record_traces=True)
    assert calls == [False, False, False, True]
    assert sol.network_traces == "traces" and sol.outputs["spark_btdc"] == 28.0


# ------------------------------------------------------------ BMEP target from the WOT run
def _fake_engine_runs(monkeypatch, noise_kpa=0.0):
    """A fake engine whose BMEP is a choked-throttle law: BMEP(d) = min(a·d², WOT) − FMEP,
    with an alternating 'warm-start noise' of ±noise_kpa; the runs are counted."""
    import types

    import enginecal.sim.engine as E

    calls = []

    def run_mode(engine, op, warm, record_traces=False):
        d = op.throttle_dia_cm
        calls.append(d)
        b = min(180.0 * d * d, 900.0) - 60.0 + noise_kpa * (-1) ** len(calls)
        return types.SimpleNamespace(outputs={"bmep_kpa": b, "fmep_kpa": 60.0,
                                              "air_flow_kg_per_h": 0.1 * (b + 60.0)},
                                     warm_start={"n": len(calls)})

    monkeypatch.setattr(E, "_run_mode", run_mode)
    return calls


@pytest.mark.parametrize("target", [45.0, 150.0, 390.0, 700.0])
def test_bmep_from_wot_meets_the_tolerance_in_a_few_runs(monkeypatch, spec, target):
    import types

    from enginecal.sim.engine import solve_bmep_from_wot

    calls = _fake_engine_runs(monkeypatch)
    wot = types.SimpleNamespace(outputs={"bmep_kpa": 840.0, "fmep_kpa": 60.0,
                                         "air_flow_kg_per_h": 90.0}, warm_start={"n": 0})
    op = OperatingPoint(rpm=2000, bmep_kpa=target, spark_btdc=25.0)
    sol = solve_bmep_from_wot(types.SimpleNamespace(spec=spec), op, wot, 4.2, rel_tol=0.005)
    assert abs(sol.outputs["bmep_kpa"] - target) <= max(0.005 * target, 1.0)
    assert len(calls) <= 4, calls  # the bracket search of solve_bmep takes ~10
    assert sol.outputs["throttle_dia_cm"] == calls[-1]


def test_bmep_from_wot_keeps_the_ceiling_and_does_not_chase_noise(monkeypatch, spec):
    import types

    from enginecal.sim.engine import solve_bmep_from_wot

    calls = _fake_engine_runs(monkeypatch, noise_kpa=4.0)  # ±1 % at 400 kPa
    wot = types.SimpleNamespace(outputs={"bmep_kpa": 840.0, "fmep_kpa": 60.0,
                                         "air_flow_kg_per_h": 90.0}, warm_start={"n": 0})
    op = OperatingPoint(rpm=2000, bmep_kpa=398.0, spark_btdc=25.0)
    sol = solve_bmep_from_wot(types.SimpleNamespace(spec=spec), op, wot, 4.2, rel_tol=0.002,
                              bmep_max_kpa=400.0, max_evals=5)
    # 0.2 % is below the noise: after 5 runs the closest run under the ceiling is returned
    assert len(calls) == 5
    assert sol.outputs["bmep_kpa"] <= 400.0
    assert abs(sol.outputs["bmep_kpa"] - 398.0) <= 0.05 * 398.0


def test_target_bmep_across_a_misfire_jump_is_an_error_not_another_load(monkeypatch):
    """BMEP(d) that jumps from a misfire (−17 kPa) to a fired 154 kPa at d = 1 cm: the bracket
    holds a jump, not a root, so a 50 kPa target raises instead of returning 154 kPa (the
    calibrated maps' check at 1000 rpm / 50 kPa / largest overlap did just that)."""
    import types

    import enginecal.sim.engine as se

    def fake_run(engine, op, warm=None, record_traces=False):
        bmep = 154.0 if op.throttle_dia_cm >= 1.0 else -17.0
        return types.SimpleNamespace(outputs={"bmep_kpa": bmep, "spark_btdc": 30.0},
                                     warm_start=None)

    monkeypatch.setattr(se, "_run_mode", fake_run)
    op = se.OperatingPoint(rpm=1000.0, bmep_kpa=50.0, spark_btdc=30.0)
    with pytest.raises(ValueError, match=r"^bmep_kpa: 50: not reached at 1000 rpm"):
        se._solve_bmep_fixed_spark(object(), op)


def test_cold_start_presets_the_air_box_and_duct_to_ambient_temperature(engine):
    """The inlet duct and the air box hold the intake's slowest thermal mode: a cold start
    sets them to the ambient temperature at their pressure (so the energy density stays),
    and at the network's own 298.15 K leaves them untouched, bit for bit."""
    from enginecal.sim.operating_point import OperatingPoint

    gas = engine.network.gas
    r, cv = gas[0], gas[1]
    duct = engine.network.pipe_cells(engine._duct)
    for t_amb, t_expect in ((298.15, 298.15), (268.15, 268.15), (328.15, 328.15)):
        st = engine._initial_state.copy()
        q0, v0 = st.q[duct].copy(), np.array(st.vol[engine._airbox], dtype=float)
        engine._preset_intake_pressure(st, OperatingPoint(rpm=2000.0, throttle_dia_cm=1.2,
                                                          t_amb_k=t_amb))
        m, u, _mb = (float(x) for x in st.vol[engine._airbox])
        v = st.vol_v[engine._airbox]
        assert u / (m * cv) == pytest.approx(t_expect, rel=1e-12)
        assert m * r * (u / (m * cv)) / v == pytest.approx(v0[0] * r * v0[1] / (v0[0] * cv) / v,
                                                           rel=1e-12)  # pressure kept
        rho, e = st.q[duct, 0], st.q[duct, 2]
        assert np.allclose(e / (rho * cv), t_expect, rtol=1e-12)
        assert np.array_equal(e, q0[:, 2])
        if t_amb == 298.15:
            assert np.array_equal(st.q[duct], q0)
            assert np.array_equal(np.array(st.vol[engine._airbox], dtype=float), v0)


def test_inlet_temperature_preset_starts_the_air_box_at_its_periodic_temperature(spec):
    """``preset_inlet_temperature``: the air box starts at the heated duct's outlet
    temperature for the estimated flow, i.e. at its periodic temperature, so a point settled
    by the usual test is no longer biased by the box's slow warm-up (docs/physics.md §16.4).

    Judged against 25 cycles from the preset start (the periodic state; from either start
    the box tends to the same temperature). From ambient the box is still > 2 K short when
    the point counts as settled and BMEP > 1 % high; preset, within 0.5 K and 0.5 %."""
    from enginecal.sim.engine import SimulationOptions
    from enginecal.sim.gasdyn import _r_cv

    op = OperatingPoint(rpm=2000.0, throttle_dia_cm=0.955, spark_btdc=30.0)

    def run(**kw):
        eng = Engine(spec, options=SimulationOptions(**kw))
        sol = eng.simulate(op)
        m, u, mb = sol.warm_start["network"]["vol"][eng._airbox]
        _r, cv = _r_cv(eng.network.gas, mb / m)
        return u / (m * cv), sol.outputs

    t_ref, o_ref = run(preset_inlet_temperature=True, tolerance=1e-12, max_cycles=25)
    t_pre, o_pre = run(preset_inlet_temperature=True)
    t_amb, o_amb = run()
    assert o_pre["converged"] and o_amb["converged"]
    assert 300.0 < t_ref < 320.0  # heated by the 320 K duct wall
    assert abs(t_pre - t_ref) < 0.5
    assert o_pre["bmep_kpa"] == pytest.approx(o_ref["bmep_kpa"], rel=5e-3)
    assert t_ref - t_amb > 2.0
    assert o_amb["bmep_kpa"] > 1.01 * o_ref["bmep_kpa"]


def test_step_schedule_only_ever_refines_and_keeps_every_step_under_the_cfl_bound():
    """`_StepSchedule`: each bin crossed in a whole number of equal steps ≤ factor × the
    smallest CFL step seen in it; a later, larger CFL step never lowers a count (so the
    schedule freezes once a point settles), a smaller one raises it; unseen bins take the
    smallest step of the seen ones."""
    from enginecal.sim.engine import _StepSchedule

    s = _StepSchedule(90, 2000.0, 0.9)
    bin_s = 8.0 / (6.0 * 2000.0)  # an 8-degree bin at 2000 rpm [s]
    assert s.bin_s == pytest.approx(bin_s)
    assert not s.built and s.min_dt_s == 0.0
    rng = np.random.default_rng(3)
    cfl = rng.uniform(30e-6, 37e-6, 90)
    s.bin_min_dt[:] = cfl
    s.bin_min_dt[7] = 0.0  # a bin the cycle did not reach
    s.update()
    assert s.built
    seen = np.arange(90) != 7
    assert np.all(s.dt_s[seen] <= 0.9 * cfl[seen] * (1 + 1e-12))
    # the fewest such steps: one fewer would exceed the bound
    n = s.n_steps[seen]
    assert np.all(s.dt_s[seen] * n / (n - 1) > 0.9 * cfl[seen])
    assert s.dt_s[7] <= 0.9 * cfl[seen].min() * (1 + 1e-12)
    assert np.allclose(s.n_steps * s.dt_s, bin_s, rtol=1e-14)
    n0 = s.n_steps.copy()
    s.bin_min_dt[:] = 1.05 * cfl  # a later cycle with larger CFL steps: nothing changes
    s.update()
    assert np.array_equal(s.n_steps, n0)
    s.bin_min_dt[:] = cfl
    s.bin_min_dt[20] = 0.5 * cfl[20]  # a smaller one: that bin is refined
    s.update()
    assert s.n_steps[20] > n0[20] and np.array_equal(np.delete(s.n_steps, 20), np.delete(n0, 20))


def test_step_schedule_lands_on_every_bin_end_and_matches_the_single_fixed_step(spec):
    """With the crank-angle schedule the settled cycle's steps land exactly on every 8° bin
    end (the discrete map is the same every cycle), no scheduled step exceeded the CFL step,
    and the settled point agrees with the old single fixed step (0.9 × the first cycle's
    smallest CFL step, `step_bin_deg = 0`) within 0.5 % in BMEP and η_v: the two differ only
    in Δt, which MUSCL–Hancock's second order makes a small change (docs/physics.md §16.5)."""
    from enginecal.sim.engine import SimulationOptions

    op = OperatingPoint(rpm=3000.0, throttle_dia_cm=1.589, spark_btdc=30.0)
    sol = Engine(spec).simulate(op, record_traces=True)
    old = Engine(spec, options=SimulationOptions(step_bin_deg=0.0)).simulate(op)
    assert sol.outputs["converged"] and old.outputs["converged"]
    theta, _p = sol.network_traces
    frac = np.mod(theta, 8.0)
    on_edge = np.minimum(frac, 8.0 - frac) < 1e-9
    ends = np.round(theta[on_edge] / 8.0)
    assert np.unique(ends).size == 90  # all 90 bin ends of the recorded cycle
    assert sol.warm_start["steps_cfl_capped"] == 0
    n = sol.warm_start["step_schedule_n"]
    assert n.min() >= 1 and sol.warm_start["dt_fixed_s"] == pytest.approx(
        8.0 / (6.0 * 3000.0) / n.max())
    for k in ("bmep_kpa", "vol_eff"):
        assert sol.outputs[k] == pytest.approx(old.outputs[k], rel=5e-3)


@pytest.mark.parametrize("kw, field", [({"step_bin_deg": 7.0}, "step_bin_deg"),
                                       ({"step_bin_deg": -8.0}, "step_bin_deg"),
                                       ({"fixed_step_factor": 1.2}, "fixed_step_factor")])
def test_bad_simulation_options_are_one_line_errors(kw, field):
    from enginecal.sim.engine import SimulationOptions

    with pytest.raises(ValueError, match=f"^{field}: ") as exc:
        SimulationOptions(**kw)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("throttle_dia_cm", [0.5747462513371039, 0.65])
def test_light_load_points_that_blew_up_from_a_near_vacuum_start_now_run(engine,
                                                                            throttle_dia_cm):
    """A MAF-plan point (3653 rpm, blocked CMV, 95.8 kPa ambient) went NaN in its first cycle:
    the η_v = 0.7 guess put the intake at 7.9 kPa against its periodic ~15 kPa, and the first
    overlap's backflow blew the explicit solution up. With the cold-start floor of 0.15 p_amb
    (`Engine.COLD_START_MAP_FLOOR`) it runs to finite, physical outputs: MAP 15–20 kPa and
    negative BMEP, a misfiring light load that does not settle within 25 cycles from any
    start (like the 4925 rpm point of docs/physics.md §16.4)."""
    op = OperatingPoint(rpm=3652.545998951861, icl_atdc=121.6328251212035,
                        ecl_btdc=91.40808866670797, throttle_dia_cm=throttle_dia_cm,
                        p_amb_kpa=95.79332443785238, cmv="blocked", spark_btdc=30.0)
    assert engine.estimate_map_pa(op) < 0.11 * op.p_amb_kpa * 1e3  # the guess is that low
    o = engine.simulate(op).outputs
    assert all(np.isfinite(float(o[k])) for k in ("bmep_kpa", "map_kpa", "vol_eff",
                                                  "residual_fraction", "exhaust_temp_k"))
    assert 12.0 < o["map_kpa"] < 22.0
    assert 0.0 < o["vol_eff"] < 0.2


def test_a_non_finite_trapped_state_is_a_one_line_numerical_error(engine):
    """Should the 1-D solution ever go non-finite, IVC reports it in one line as a numerical
    failure (FloatingPointError), not as a 5-line validation error of the IVC state that the
    CLI would take for a user's input error."""
    state = engine._initial_state.copy()
    state.vol[engine._cyl_vols[0]] = np.nan
    kk = np.zeros((engine.spec.geometry.n_cylinders, 2))
    with pytest.raises(FloatingPointError, match="non-finite") as exc:
        engine._close_cylinder(state, kk, 0, 580.0, 2000.0, 30.0, "unblocked", 111.0, 1.0)
    assert "\n" not in str(exc.value) and not isinstance(exc.value, ValueError)
