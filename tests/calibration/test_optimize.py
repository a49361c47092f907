"""Two-step global optimiser: global optimum against a dense grid, validity domain, bounds."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from enginecal.calibration import Bounds, grid_search_cell, optimise_cell
from enginecal.calibration.synthetic import synthetic_models

CELLS = [(800, 60), (1000, 100), (1250, 300), (1500, 200), (2000, 150), (2000, 400),
         (2500, 250), (3000, 350), (3500, 600), (4000, 300), (4500, 450), (5500, 500)]


@pytest.mark.parametrize("which", ["analytic", "mlp"])
def test_finds_the_global_optimum_of_a_dense_grid(which, models, mlp_models):
    m = models if which == "analytic" else mlp_models
    b = Bounds(ecl_btdc=(91.0, 126.0))
    within = 0
    for rpm, bmep in CELLS:
        cmv = "blocked" if (rpm <= 3000 and bmep <= 400 and rpm % 1000 == 0) else "unblocked"
        r = optimise_cell(m, rpm, bmep, cmv, b)
        pts = (31, 36, 51) if which == "analytic" else (25, 29, 41)
        g = grid_search_cell(m, rpm, bmep, cmv, b, points=pts)
        assert r.found and g.found
        assert np.all(r.x >= b.lower - 1e-9) and np.all(r.x <= b.upper + 1e-9)
        # never worse than the grid by more than 0.5 %; usually better (the grid is coarse)
        if r.bsfc_g_per_kwh <= g.bsfc_g_per_kwh * 1.005:
            within += 1
        assert r.sqp_iterations > 0
    assert within == len(CELLS) >= 10


def test_constrained_mode_keeps_cov_under_the_limit(models):
    for rpm, bmep in ((800, 60), (1000, 100), (1500, 120)):
        free = optimise_cell(models, rpm, bmep, "unblocked")
        con = optimise_cell(models, rpm, bmep, "unblocked", mode="constrained",
                            cov_limit_pct=3.0)
        grid = grid_search_cell(models, rpm, bmep, "unblocked", mode="constrained",
                                cov_limit_pct=3.0)
        assert free.cov_imep_pct > 3.0  # the constraint is active at these light loads
        assert con.cov_ok and con.cov_imep_pct <= 3.0 * (1 + 1e-6)
        assert con.bsfc_g_per_kwh >= free.bsfc_g_per_kwh - 1e-9
        assert con.bsfc_g_per_kwh <= grid.bsfc_g_per_kwh * 1.005


def test_weighted_mode_trades_bsfc_for_cov(models):
    a = optimise_cell(models, 1000, 100, "unblocked", mode="weighted", w_ratio=0.0)
    b = optimise_cell(models, 1000, 100, "unblocked", mode="weighted", w_ratio=50.0)
    assert b.cov_imep_pct < a.cov_imep_pct and b.bsfc_g_per_kwh > a.bsfc_g_per_kwh


def test_an_optimum_outside_the_validity_domain_is_never_reported():
    free = optimise_cell(synthetic_models(), 2000, 200, "unblocked")
    icl, ecl, _ = free.x
    hole = {"icl_atdc": (icl - 6.0, icl + 6.0), "ecl_btdc": (ecl - 6.0, ecl + 6.0)}
    m = synthetic_models(hole=hole)
    r = optimise_cell(m, 2000, 200, "unblocked")
    assert r.found and r.in_domain
    inside = all(lo < v < hi for v, (lo, hi) in zip(r.x[:2], hole.values(), strict=True))
    assert not inside
    assert m.evaluate(2000, 200, r.x[None], "unblocked").in_domain[0]
    assert r.bsfc_g_per_kwh > free.bsfc_g_per_kwh  # the true optimum was taken away


def test_a_cell_outside_every_domain_has_no_set_point(models):
    r = optimise_cell(models, 5000, 300, "blocked")  # blocked CMV is not in the data there
    assert not r.found and not r.in_domain and np.all(np.isnan(r.x))
    r = optimise_cell(models, 1000, 990, "unblocked")  # above the stand-in full load
    assert not r.found


def test_bad_mode_is_one_line(models):
    from enginecal.errors import EnginecalError

    with pytest.raises(EnginecalError, match=r"^mode: 'best': one of"):
        optimise_cell(models, 1000, 100, "unblocked", mode="best")


def test_networks_without_the_blocked_cmv_give_no_blocked_set_point():
    from enginecal.calibration import CalibrationModels
    from enginecal.calibration.synthetic import AnalyticModel, synthetic_cov

    class UnblockedOnly(AnalyticModel):  # a model that lists the CMV levels it was fitted on
        categories_: ClassVar[dict] = {"cmv": ["unblocked"]}

    m = CalibrationModels(fuel=UnblockedOnly("fuel_flow_kg_per_h"), map=AnalyticModel(
        "map_kpa"), burn=AnalyticModel("burn_10_90_deg"), cov=synthetic_cov(),
        displacement_m3=2.4e-3)
    assert m.knows_cmv("unblocked") and not m.knows_cmv("blocked")
    r = optimise_cell(m, 2000, 200, "blocked", n_candidates=32, n_starts=1)
    assert not r.found and not r.in_domain
