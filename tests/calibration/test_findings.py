"""chapter5_findings() on a calibration of the synthetic stand-in engine (NOT the engine):
each number recomputed from the table, and a finding that fails reported as not holding."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.calibration import Bounds, calibrate
from enginecal.calibration.findings import chapter5_findings
from enginecal.calibration.synthetic import full_load_bmep_kpa, synthetic_models

RPM = [1000.0, 2000.0, 3000.0, 4000.0]
BMEP = [100.0, 250.0, 400.0, 650.0]
REF = {"overlap_deg": 10.0, "icl_atdc": 115.0, "ecl_btdc": 111.0}


@pytest.fixture(scope="module")
def table():
    res = calibrate(synthetic_models(), RPM, BMEP, bounds=Bounds(ecl_btdc=(91.0, 126.0)),
                    full_load=full_load_bmep_kpa, n_candidates=64, n_starts=1,
                    fixed_cams=(115.0, 111.0))
    return res.table


def test_numbers_are_the_tables(table):
    f = chapter5_findings(table, REF)
    t = table
    fuel = (t["objective"] == "fuel") & t["in_domain"]
    part = fuel & (t["rpm"] <= 3000) & (t["bmep_kpa"] <= 400)
    assert f["divvt_gain_part_load"]["gain_part_load_mean_pct"] == pytest.approx(
        np.mean(t["bsfc_gain_vs_fixed_cam_pct"][part]))
    ov = 10.0 - (t["icl_atdc"] - 115.0) - (t["ecl_btdc"] - 111.0)
    assert f["overlap_part_load"]["overlap_part_load_mean_deg"] == pytest.approx(
        np.mean(ov[fuel & (t["bmep_kpa"] <= 300)]))
    stab = (t["objective"] == "fuel+stability") & t["in_domain"]
    assert f["blocked_region_grows"]["blocked_cells_fuel_stability"] == int(
        np.sum(stab & (t["cmv"] == "blocked")))
    for v in f.values():
        assert v["holds"] in (True, False) and v["statement"]
    cost = f["stability_cost"]
    assert cost["cost_max_pct"] >= cost["cost_mean_pct"] >= -1e-9
    # with a 0 % allowance any positive cost is reported as not holding
    strict = chapter5_findings(table, REF, stability_cost_max_pct=0.0)["stability_cost"]
    assert strict["holds"] is (cost["cost_max_pct"] <= 0.0)
    assert cost["cost_max_all_cells_pct"] >= cost["cost_max_pct"]


def test_cells_whose_fuel_optimum_misfires_are_reported_apart(table):
    t = {k: np.array(v, copy=True) for k, v in table.items()}
    fuel = (t["objective"] == "fuel") & t["in_domain"]
    stab = (t["objective"] == "fuel+stability") & t["in_domain"]
    # make one cell's fuel-only optimum 20 % cheaper at COV 25 %: the stability cost there is
    # 25 % and counted only in the all-cells figure
    i = int(np.flatnonzero(fuel)[0])
    same = (t["rpm"] == t["rpm"][i]) & (t["bmep_kpa"] == t["bmep_kpa"][i])
    j = int(np.flatnonzero(stab & same)[0])
    t["bsfc_g_per_kwh"][i] = t["bsfc_g_per_kwh"][j] / 1.25
    t["cov_imep_pct"][i] = 25.0
    base = chapter5_findings(table, REF)["stability_cost"]
    f = chapter5_findings(t, REF)["stability_cost"]
    assert f["cells_fuel_optimum_beyond_misfire_limit"] == base[
        "cells_fuel_optimum_beyond_misfire_limit"] + 1
    assert f["cost_max_all_cells_pct"] == pytest.approx(25.0)
    assert f["holds_all_cells"] is False
    assert f["cost_max_pct"] <= base["cost_max_all_cells_pct"] + 1e-9


def test_a_single_objective_leaves_the_comparisons_undecided(table):
    fuel = {k: np.asarray(v)[np.asarray(table["objective"]) == "fuel"]
            for k, v in table.items()}
    f = chapter5_findings(fuel, REF)
    assert f["blocked_region_grows"]["holds"] is None
    assert f["stability_cost"]["holds"] is None and "n/a" in f["stability_cost"]["statement"]
