"""Issue 12 item 1 (plan part): no calibration row fails for a reason the plan could have known.

Cam ranges outside the engine's cam authority are refused (never sampled), blocked CMV stays at
<= 3000 rpm and <= 400 kPa BMEP, and with ``full_load = "row"`` the load fraction is of the
WOT BMEP at the row's own cams, spark and CMV. Fast: fake engine runs, no engine is built.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from enginecal.doe.campaign import run_campaign
from enginecal.doe.plan import (
    BUNDLED_PLANS,
    MAX_BMEP_KPA,
    PlanError,
    PlanTable,
    load_fraction_to_bmep,
    load_plan,
    parse_plan,
    read_plan_table,
)
from enginecal.doe.results import store_rows
from enginecal.doe.runners import (
    WOT_DIA_CM,
    RunResult,
    get_runner,
    register_runner,
    row_full_load_target,
)
from enginecal.engines.spec import load_engine
from enginecal.errors import EnginecalError


@pytest.fixture(scope="module")
def spec():
    return load_engine()


def _cal(**over):
    d = {"name": "c", "factors": {
        "rpm": {"kind": "continuous", "low": 700.0, "high": 6000.0},
        "load_fraction": {"kind": "continuous", "low": 0.05, "high": 1.0},
        "ecl_btdc": {"kind": "continuous", "low": 91.0, "high": 126.0},
        "spark_btdc": {"kind": "continuous", "low": 0.0, "high": 50.0},
        "cmv": {"kind": "categorical", "levels": ["unblocked", "blocked"]}},
        "constraints": [{"expr": "cmv == 'unblocked' or rpm <= 3000"}]}
    d.update(over)
    return d


# ------------------------------------------------------------------------- cam authority
def test_bundled_plans_lie_within_the_default_engines_cam_authority(spec):
    lo_i, hi_i = spec.valves.intake.centreline_limits_deg
    lo_e, hi_e = spec.valves.exhaust.centreline_limits_deg
    for name in BUNDLED_PLANS:
        plan = load_plan(name)
        assert plan.check_engine(spec) is plan
    cal = load_plan("calibration")
    assert (cal.factors["ecl_btdc"].low, cal.factors["ecl_btdc"].high) == (91.0, 126.0)
    rows = cal.sample(200, seed=3, spec=spec).rows
    assert all(lo_i <= r["icl_atdc"] <= hi_i and lo_e <= r["ecl_btdc"] <= hi_e for r in rows)
    assert min(r["ecl_btdc"] for r in rows) < 92.0  # the range is used down to the stop


@pytest.mark.parametrize("factor, where, shown", [
    ({"ecl_btdc": {"kind": "continuous", "low": 90.0, "high": 126.0}}, "factors.ecl_btdc",
     "90..126"),
    ({"ecl_btdc": {"kind": "continuous", "low": 90.0, "high": 126.0,
                   "levels": [90.0, 110.0]}}, "factors.ecl_btdc", "90..110"),
    ({"ecl_btdc": {"kind": "categorical", "levels": [111.0, 90.0]}}, "factors.ecl_btdc.levels",
     "90..111"),
])
def test_cam_range_outside_the_authority_is_refused_in_one_line(spec, factor, where, shown):
    method = "factorial" if "levels" in factor["ecl_btdc"] else "lhs"
    factors = {**_cal()["factors"], **factor}
    if method == "factorial":
        factors = {"ecl_btdc": factors["ecl_btdc"], "cmv": factors["cmv"]}
    plan = parse_plan({"name": "c", "method": method, "factors": factors})
    n = None if method == "factorial" else 10
    for call in (lambda: plan.check_engine(spec), lambda: plan.sample(n, seed=0, spec=spec)):
        with pytest.raises(PlanError) as e:
            call()
        msg = str(e.value)
        assert "\n" not in msg
        assert msg == (f"{where}: {shown}: outside the engine's cam authority 91..131 deg BTDC "
                       "(valves.exhaust.centreline_limits_deg); give a range within it")
    plan.sample(None if method == "factorial" else 10, seed=0)  # valid without an engine


def test_fixed_cam_outside_the_authority_is_refused(spec):
    plan = parse_plan(_cal(fixed={"icl_atdc": 140.0}))
    with pytest.raises(PlanError, match=r"^fixed.icl_atdc: 140: outside the engine's cam "
                                        r"authority 95..135 deg ATDC"):
        plan.sample(5, seed=0, spec=spec)


def test_campaign_refuses_out_of_authority_rows_before_any_work(tmp_path, spec):
    rows = [{"run_id": 0, "rpm": 2000.0, "bmep_kpa": 200.0, "ecl_btdc": 111.0},
            {"run_id": 1, "rpm": 2000.0, "bmep_kpa": 200.0, "ecl_btdc": 90.0}]
    table = PlanTable(rows=rows, columns=list(rows[0]), plan_hash="c" * 64, seed=0, name="c")
    store = tmp_path / "s.sqlite"
    with pytest.raises(EnginecalError) as e:
        run_campaign(table, store, spec, workers=1, progress=False)
    assert str(e.value) == ("ecl_btdc: 90 (run 1): outside the engine's cam authority 91..131 "
                            "deg BTDC (valves.exhaust.centreline_limits_deg)")
    assert not store.exists()
    with pytest.raises(EnginecalError, match=r"^icl_atdc: 94 \(run 0\): outside"):
        get_runner("point").check({"run_id": 0, "icl_atdc": 94.0}, spec)


# ------------------------------------------------------------------------- 400 kPa rule
def test_blocked_rows_get_the_400_kpa_ceiling_and_stay_below_3000_rpm():
    table = load_plan("calibration").sample(400, seed=1)
    assert {"full_load", "bmep_max_kpa"} <= set(table.columns)
    blocked = [r for r in table.rows if r["cmv"] == "blocked"]
    assert len(blocked) > 40
    assert all(r["rpm"] <= 3000.0 and r["bmep_max_kpa"] == 400.0 for r in blocked)
    assert all(r["bmep_max_kpa"] == MAX_BMEP_KPA for r in table.rows if r["cmv"] == "unblocked")
    assert all(r["full_load"] == "row" for r in table.rows)


def test_load_fraction_of_the_ceiling_keeps_blocked_rows_space_filling():
    n = 2000
    rows = load_plan("calibration").sample(n, seed=2).rows

    def full_load(rpm):  # made-up torque curve, kPa: above 400 everywhere
        return 900.0 + 250.0 * np.sin(np.pi * (rpm - 700.0) / 5300.0) - 3e-5 * rpm**1.5

    out = load_fraction_to_bmep(rows, full_load, max_key="bmep_max_kpa")
    blocked = [r for r in out if r["cmv"] == "blocked"]
    assert max(r["bmep_kpa"] for r in blocked) <= 400.0
    pct = np.array([r["bmep_kpa"] / 400.0 for r in blocked])  # even in % of the ceiling
    counts, _ = np.histogram(pct, bins=5, range=(0.05, 1.0))
    assert np.all(np.abs(counts - len(pct) / 5) <= 0.3 * len(pct) / 5), counts
    unblocked = [r for r in out if r["cmv"] == "unblocked"]
    assert all(r["bmep_kpa"] == pytest.approx(r["load_fraction"] * full_load(r["rpm"]))
               for r in unblocked)
    # without max_key the mapping is the plain one (older callers)
    plain = load_fraction_to_bmep(rows[:5], full_load)
    assert all(r["bmep_kpa"] == pytest.approx(r["load_fraction"] * full_load(r["rpm"]))
               for r in plain)


def test_curve_basis_prepare_applies_the_ceiling(spec):
    plan = parse_plan(_cal(load_limits=[{"when": "cmv == 'blocked'", "max_bmep_kpa": 400.0}]))
    rows = plan.sample(60, seed=0).rows
    assert "full_load" not in rows[0]
    out = get_runner("point").prepare(rows, spec, {"full_load_bmep": lambda rpm: 1000.0})
    for r in out:
        ref = 400.0 if r["cmv"] == "blocked" else 1000.0
        assert r["bmep_kpa"] == pytest.approx(r["load_fraction"] * ref)


def test_row_basis_prepare_leaves_the_load_to_the_run(spec):
    rows = load_plan("calibration").sample(10, seed=0).rows
    out = get_runner("point").prepare(rows, spec, {"full_load_bmep": lambda rpm: 1e9})
    assert out == rows and all("bmep_kpa" not in r for r in out)


# ------------------------------------------------------------------------- row full load
def _fake_run(calls):
    """A fake engine: WOT BMEP = 20 kPa per degree of spark + 100 (unblocked); a BMEP target
    is met exactly."""
    def run(engine, op, warm):
        calls.append((op, warm))
        if op.bmep_kpa is None:
            bmep = 20.0 * float(op.spark_btdc) + (100.0 if op.cmv == "unblocked" else 0.0)
        else:
            bmep = op.bmep_kpa
        return types.SimpleNamespace(outputs={"bmep_kpa": bmep, "throttle_dia_cm": 1.0},
                                     warm_start={"from": op.throttle_dia_cm or op.bmep_kpa})
    return run


def test_row_full_load_is_the_wot_at_the_rows_own_settings(spec):
    calls = []
    eng = types.SimpleNamespace(spec=spec)
    row = {"run_id": 3, "rpm": 2500.0, "load_fraction": 0.5, "icl_atdc": 120.0,
           "ecl_btdc": 100.0, "spark_btdc": 30.0, "cmv": "unblocked", "full_load": "row",
           "bmep_max_kpa": MAX_BMEP_KPA}
    sol, extra = row_full_load_target(eng, row, {"nb": 1}, run=_fake_run(calls))
    wot, target = calls[0][0], calls[1][0]
    assert (wot.throttle_dia_cm, wot.bmep_kpa) == (WOT_DIA_CM, None)
    for op in (wot, target):  # both at the row's cams, spark and CMV
        assert (op.rpm, op.icl_atdc, op.ecl_btdc, op.spark_btdc, op.cmv) == \
            (2500.0, 120.0, 100.0, 30.0, "unblocked")
    assert calls[0][1] == {"nb": 1}  # WOT from the neighbour, the target from the WOT run
    assert calls[1][1] == {"from": WOT_DIA_CM}
    assert target.throttle_dia_cm is None and target.bmep_kpa == pytest.approx(0.5 * 700.0)
    assert extra == {"full_load_bmep_kpa": 700.0, "bmep_target_kpa": pytest.approx(350.0)}
    assert sol.outputs["bmep_kpa"] == pytest.approx(350.0)


def test_row_full_load_with_the_blocked_ceiling_and_at_wot(spec):
    eng = types.SimpleNamespace(spec=spec)
    row = {"run_id": 0, "rpm": 1500.0, "load_fraction": 0.8, "spark_btdc": 40.0,
           "cmv": "blocked", "full_load": "row", "bmep_max_kpa": 400.0}
    calls = []
    _, extra = row_full_load_target(eng, row, None, run=_fake_run(calls))
    assert extra == {"full_load_bmep_kpa": 800.0, "bmep_target_kpa": pytest.approx(320.0)}
    calls = []  # a target at WOT is the WOT run itself: no second solve
    row.update(load_fraction=1.0, bmep_max_kpa=MAX_BMEP_KPA)
    sol, extra = row_full_load_target(eng, row, None, run=_fake_run(calls))
    assert len(calls) == 1 and sol.outputs["throttle_dia_cm"] == WOT_DIA_CM
    assert extra["bmep_target_kpa"] == extra["full_load_bmep_kpa"] == 800.0


def test_row_whose_wot_is_below_the_minimum_load_fails_with_the_reason(spec):
    eng = types.SimpleNamespace(spec=spec)
    row = {"run_id": 0, "rpm": 5000.0, "load_fraction": 0.5, "spark_btdc": 0.0,
           "cmv": "blocked", "full_load": "row"}
    with pytest.raises(ValueError) as e:
        row_full_load_target(eng, row, None, run=_fake_run([]))
    assert str(e.value) == ("bmep_kpa: 0: below the minimum load 0 kPa: load fraction 0.5 of "
                            "the row's full load 0 kPa (WOT at its cams, spark and CMV gives 0 "
                            "kPa at 5000 rpm)")
    row.update(spark_btdc=2.0, bmep_min_kpa=30.0)  # WOT 40 kPa, target 20 < 30
    with pytest.raises(ValueError, match=r"^bmep_kpa: 20: below the minimum load 30 kPa"):
        row_full_load_target(eng, row, None, run=_fake_run([]))


def _setup_fake(spec):
    return types.SimpleNamespace(spec=spec)


def _run_fake_row_load(engine, row, warm):
    sol, extra = row_full_load_target(engine, row, warm, run=_fake_run([]))
    return RunResult({"bmep_kpa": sol.outputs["bmep_kpa"], **extra})


register_runner("fake_row_load_test", _run_fake_row_load, setup=_setup_fake,
                check=get_runner("point").check, default_timeout_s=60.0, replace=True)


def test_campaign_records_a_row_below_the_minimum_load_and_goes_on(tmp_path, spec):
    plan = parse_plan(_cal(kind="fake_row_load_test", full_load="row", min_bmep_kpa=10.0,
                           load_limits=[{"when": "cmv == 'blocked'", "max_bmep_kpa": 400.0}]))
    table = plan.sample(12, seed=4, spec=spec)
    table.rows[0]["spark_btdc"] = 0.0  # WOT 0 kPa blocked or 100 kPa unblocked
    table.rows[0]["load_fraction"] = 0.05
    status = run_campaign(table, tmp_path / "s.sqlite", spec, workers=1, progress=False)
    assert status["finished"] == 11 and status["failed"] == 1
    runs = {r["run_id"]: r for r in store_rows(tmp_path / "s.sqlite")}
    assert runs[0]["status"] == "failed"
    assert "below the minimum load 10 kPa" in runs[0]["reason"], runs[0]["reason"]
    for r in (runs[i] for i in range(1, 12)):
        assert r["status"] == "finished"
        assert r["bmep_kpa"] == pytest.approx(r["load_fraction"] * min(
            r["full_load_bmep_kpa"], r["bmep_max_kpa"]))
        if r["cmv"] == "blocked":
            assert r["bmep_kpa"] <= 400.0 and r["rpm"] <= 3000.0


# ------------------------------------------------------------------------- plan options
def test_load_options_leave_older_plan_hashes_alone():
    for name in ("maf", "maf_reference", "burn", "stability"):
        js = load_plan(name).canonical_json()
        assert all(k not in js for k in ("full_load", "load_limits", "min_bmep_kpa"))
    base = parse_plan(_cal())
    explicit = parse_plan(_cal(full_load="curve", load_limits=[], min_bmep_kpa=0.0))
    assert base.plan_hash(10, 0) == explicit.plan_hash(10, 0)
    assert parse_plan(_cal(full_load="row")).plan_hash(10, 0) != base.plan_hash(10, 0)


def test_load_columns_round_trip_through_parquet(tmp_path):
    table = load_plan("calibration").sample(30, seed=5)
    back = read_plan_table(table.to_parquet(tmp_path / "cal.parquet"))
    assert back.rows == table.rows and back.columns == table.columns


@pytest.mark.parametrize("over, start", [
    ({"full_load": "wot"}, "full_load: 'wot': Input should be 'curve' or 'row'"),
    ({"full_load": "row", "constraints": [], "factors": {"rpm": {
        "kind": "continuous", "low": 700.0, "high": 6000.0}}},
     "full_load: no load_fraction factor: needs a continuous 'load_fraction' factor"),
    ({"full_load": "row", "factors": {**_cal()["factors"], "load_fraction": {
        "kind": "continuous", "low": 0.05, "high": 1.2}}},
     "factors.load_fraction: 0.05..1.2: a fraction of full load within (0, 1]"),
    ({"load_limits": [{"when": "cmv == 'closed'", "max_bmep_kpa": 400.0}]},
     "load_limits[0].when: \"cmv == 'closed'\": 'closed' is not a level of 'cmv'"),
    ({"load_limits": [{"when": "cmv == 'blocked'", "max_bmep_kpa": -1.0}]},
     "load_limits[0].max_bmep_kpa: -1.0: a BMEP in kPa above min_bmep_kpa (0)"),
    ({"load_limits": [{"when": "cmv == 'blocked'", "max_bmep_kpa": 4e2, "max_kpa": 400.0}]},
     "load_limits[0].max_kpa: 400.0: unknown key; allowed keys are when, max_bmep_kpa"),
    ({"min_bmep_kpa": 20.0}, "min_bmep_kpa: 20: only with full_load = 'row'"),
    ({"full_load": "row", "min_bmep_kpa": float("nan")}, "min_bmep_kpa: nan: a BMEP in kPa"),
    ({"full_load": "row", "fixed": {"bmep_max_kpa": 1.0}},
     "bmep_max_kpa: a factor, fixed input or seed column: reserved for the load options"),
])
def test_bad_load_options_are_one_line(over, start):
    with pytest.raises(PlanError) as e:
        parse_plan(_cal(**over))
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(start), msg
