"""Whole-map smoothing under rate limits: exact limits, minimal change, optimality."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.calibration import RateLimits, enforce_limits, max_violation, optimise_cell
from enginecal.calibration.smooth import map_edges, smooth_maps
from enginecal.errors import EnginecalError


def _grid(nr=6, nb=5):
    r, b = np.meshgrid(np.linspace(1000, 3500, nr), np.linspace(50, 450, nb), indexing="ij")
    return r.ravel(), b.ravel()


def test_enforce_limits_is_exact_and_leaves_feasible_maps_alone():
    rng = np.random.default_rng(0)
    rpm, bmep = _grid(8, 7)
    cmv = np.where((rpm <= 2000) & (bmep <= 250), "blocked", "unblocked")
    lim = RateLimits(cam_deg_per_rpm=0.004, cam_deg_per_kpa=0.02, spark_deg_per_rpm=0.002,
                     spark_deg_per_kpa=0.03)
    e = map_edges(rpm, bmep, cmv, lim)
    X = rng.uniform([100, 91, 0], [130, 126, 50], size=(rpm.size, 3))
    assert max_violation(X, e) > 1.0
    Y = enforce_limits(X, e)
    assert max_violation(Y, e) <= 0.0  # every limit holds exactly (with the 1e-9 margin)
    assert np.all(Y >= X.min(axis=0) - 1e-12) and np.all(Y <= X.max(axis=0) + 1e-12)
    assert np.array_equal(enforce_limits(Y, e), Y) or np.allclose(enforce_limits(Y, e), Y,
                                                                    rtol=0, atol=1e-12)
    # spark is not tied across the CMV boundary, the cams are not either by default
    diff_cmv = cmv[e.a] != cmv[e.b]
    assert np.all(np.isinf(e.caps[diff_cmv]))
    lim2 = RateLimits(0.004, 0.02, 0.002, 0.03, across_cmv=True)
    e2 = map_edges(rpm, bmep, cmv, lim2)
    d2 = cmv[e2.a] != cmv[e2.b]
    assert np.all(np.isfinite(e2.caps[d2][:, :2])) and np.all(np.isinf(e2.caps[d2][:, 2]))


def test_rate_limits_are_checked():
    with pytest.raises(EnginecalError, match=r"^cam_deg_per_rpm: -1"):
        RateLimits(cam_deg_per_rpm=-1)


def test_whole_map_smoothing_meets_limits_and_beats_plain_repair(mlp_models):
    models = mlp_models
    rpm, bmep = _grid(6, 5)
    cmv = np.full(rpm.size, "unblocked", dtype=object)
    X0 = np.array([optimise_cell(models, r, b, "unblocked", n_candidates=64, n_starts=2).x
                   for r, b in zip(rpm, bmep, strict=True)])
    lim = RateLimits(cam_deg_per_rpm=0.0004, cam_deg_per_kpa=0.004,
                     spark_deg_per_rpm=0.0008, spark_deg_per_kpa=0.005)
    e = map_edges(rpm, bmep, cmv, lim)
    assert max_violation(X0, e) > 0.5  # the per-cell optima break these tight limits
    res = smooth_maps(models, rpm, bmep, cmv, X0, lim)
    assert res.violation_after_deg <= 0.0
    assert max_violation(res.x, e) <= 0.0
    assert np.all(res.in_domain)
    assert np.all(res.cost_pct >= -1e-3)  # smoothing never beats the per-cell optimum
    assert res.cost_pct.max() > 0.0
    naive = enforce_limits(X0, e)
    bsfc0 = models.evaluate(rpm, bmep, X0, cmv).bsfc_g_per_kwh
    bsfc_naive = models.evaluate(rpm, bmep, naive, cmv).bsfc_g_per_kwh
    # the whole-map problem's objective (sum of relative bsfc) beats a plain feasibility repair
    assert np.sum(res.bsfc_g_per_kwh / bsfc0) < np.sum(bsfc_naive / bsfc0) - 1e-4
    assert len(res.stages) == 5 and res.iterations > 0


def test_feasible_optima_are_not_moved(models):
    rpm, bmep = _grid(4, 3)
    cmv = np.full(rpm.size, "unblocked", dtype=object)
    X0 = np.array([optimise_cell(models, r, b, "unblocked", n_candidates=64, n_starts=2).x
                   for r, b in zip(rpm, bmep, strict=True)])
    res = smooth_maps(models, rpm, bmep, cmv, X0, RateLimits(1.0, 1.0, 1.0, 1.0))
    assert np.allclose(res.x, X0, atol=1e-12) and np.allclose(res.cost_pct, 0.0, atol=1e-9)


def test_a_cell_pushed_out_of_the_domain_is_pinned_at_its_optimum():
    from enginecal.calibration.synthetic import synthetic_models

    m = synthetic_models()
    rpm, bmep = _grid(4, 3)
    cmv = np.full(rpm.size, "unblocked", dtype=object)
    X0 = np.array([optimise_cell(m, r, b, "unblocked", n_candidates=64, n_starts=2).x
                   for r, b in zip(rpm, bmep, strict=True)])
    lim = RateLimits(cam_deg_per_rpm=0.0004, cam_deg_per_kpa=0.002,
                     spark_deg_per_rpm=0.0008, spark_deg_per_kpa=0.004)
    free = smooth_maps(m, rpm, bmep, cmv, X0, lim)
    move = np.abs(free.x - X0)
    k, j = np.unravel_index(np.argmax(move[:, :2]), (rpm.size, 2))
    assert move[k, j] > 0.2
    name = ("icl_atdc", "ecl_btdc")[j]
    w = 0.5 * move[k, j]
    hole = {"rpm": (rpm[k] - 1, rpm[k] + 1), "bmep_kpa": (bmep[k] - 1, bmep[k] + 1),
            name: (free.x[k, j] - w, free.x[k, j] + w)}
    m2 = synthetic_models(hole=hole)
    assert not m2.evaluate(rpm, bmep, free.x, cmv).in_domain[k]  # the free result is outside
    res = smooth_maps(m2, rpm, bmep, cmv, X0, lim)
    assert k in res.pinned and res.in_domain.all()
    assert res.violation_after_deg <= 0.0
    assert np.allclose(res.x[k], X0[k], atol=1e-6)
