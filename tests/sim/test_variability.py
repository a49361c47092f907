"""Virtual test cell: reproducibility, COV_IMEP trends and magnitude, measured-data long form.

COV_IMEP ranges: docs/physics.md §12.2 / §10 — below 2–3 % in normal operation, a 3–5 % practitioner
target, about 10 % the drivability limit, rising steeply with dilution (residual, overlap) and
toward idle ([S31]; the dissertation's chapter 4 data show the same trends).
"""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.analysis.pressure import CylinderGeometry, analyze_cycles, read_pressure_table
from enginecal.engines.spec import load_engine
from enginecal.sim.engine import Engine
from enginecal.sim.operating_point import OperatingPoint
from enginecal.sim.variability import run_test_cell, write_test_cell


@pytest.fixture(scope="module")
def engine():
    return Engine(load_engine())


@pytest.fixture(scope="module")
def light_load(engine):
    """2000 rpm, BMEP 200 kPa, MBT spark: unblocked, blocked CMV, more overlap; same seed."""
    base = OperatingPoint(rpm=2000, bmep_kpa=200, spark_btdc="mbt")
    return (
        run_test_cell(engine, base, seed=3),
        run_test_cell(engine, base.model_copy(update={"cmv": "blocked"}), seed=3),
        run_test_cell(engine, base.model_copy(update={"icl_atdc": 100.0, "ecl_btdc": 96.0}),
                      seed=3),
    )


def test_same_seed_same_cycles_and_other_seed_differs(engine):
    op = OperatingPoint(rpm=3000, throttle_dia_cm=1.6, spark_btdc=28.0)
    a = run_test_cell(engine, op, cycles=12, seed=7)
    b = run_test_cell(engine, op, cycles=12, seed=7)
    c = run_test_cell(engine, op, cycles=12, seed=8)
    np.testing.assert_array_equal(a.traces["pressure_kpa"], b.traces["pressure_kpa"])
    assert not np.array_equal(a.traces["pressure_kpa"], c.traces["pressure_kpa"])
    assert a.summary["cycles"] == 12


def test_mid_load_cov_in_the_published_range(engine):
    r = run_test_cell(engine, OperatingPoint(rpm=3000, throttle_dia_cm=1.6, spark_btdc=28.0))
    assert r.summary["cycles"] == 84
    assert 0.7 < r.summary["cov_imep_pct"] < 3.0
    assert 0.85 < r.summary["lnv_imep"] < 1.0


@pytest.mark.slow
def test_cov_rises_toward_idle(engine, light_load):
    idle = run_test_cell(engine, OperatingPoint(rpm=800, throttle_dia_cm=0.5, spark_btdc=15.0),
                         seed=3)
    assert idle.summary["cov_imep_pct"] > 1.5 * light_load[0].summary["cov_imep_pct"]


@pytest.mark.slow
def test_cov_rises_with_overlap_and_falls_with_blocked_cmv(light_load):
    unb, blk, ovl = (r.summary["cov_imep_pct"] for r in light_load)
    assert 1.0 < unb < 5.0
    assert ovl > 1.3 * unb  # more residual gas (the dissertation's Fig. 4-3 trend)
    assert blk < unb  # faster burn with the blocked CMV (Figs. 4-3, 4-4)


@pytest.mark.slow
def test_traces_have_the_measured_long_form(tmp_path, engine, light_load):
    r = light_load[0]
    path = write_test_cell(r, tmp_path / "cell.parquet")
    table = read_pressure_table(path)
    geo = CylinderGeometry.from_spec(engine.spec)
    _per, summary = analyze_cycles(**table, geometry=geo,
                                   spark_deg=-r.operating_point["spark_btdc"])
    assert summary["cov_imep_pct"] == pytest.approx(r.summary["cov_imep_pct"], rel=1e-9)
    assert summary["cycles"] == 84


def test_bad_test_cell_requests(engine):
    with pytest.raises(ValueError, match=r"^cycles: 1:"):
        run_test_cell(engine, OperatingPoint(rpm=2000, throttle_dia_cm=1.0, spark_btdc=25.0),
                      cycles=1)
