"""Tests of enginecal.physics.friction (Chen–Flynn, docs/physics.md §8.1)."""

import pytest

from enginecal.physics.friction import chen_flynn_constants_pa, chen_flynn_fmep_pa

BAR = 1e5


def test_physics_md_example_2p25_bar():
    # A = 0.4 bar, B = 0.005, C = 0.09 bar s/m, D = 0.0009 bar s²/m²; p_max = 60 bar, S̄_p = 15 m/s
    fmep = chen_flynn_fmep_pa(60 * BAR, 15.0, 0.4 * BAR, 0.005, 0.09 * BAR, 0.0009 * BAR)
    assert fmep / BAR == pytest.approx(2.25, rel=2e-3)
    # exact sum of the terms 0.4 + 0.30 + 1.35 + 0.2025
    assert fmep / BAR == pytest.approx(2.2525, rel=1e-14)


def test_spec_kpa_defaults_convert_to_the_same_example():
    consts = chen_flynn_constants_pa(40.0, 0.005, 9.0, 0.09)
    assert consts == pytest.approx((40e3, 0.005, 9e3, 90.0), rel=1e-15)
    assert chen_flynn_fmep_pa(6.0e6, 15.0, *consts) == pytest.approx(2.2525e5, rel=1e-14)


def test_terms_are_linear_and_quadratic():
    c = (0.4 * BAR, 0.005, 0.09 * BAR, 0.0009 * BAR)
    f0 = chen_flynn_fmep_pa(0.0, 0.0, *c)
    assert f0 == 0.4 * BAR
    assert chen_flynn_fmep_pa(100 * BAR, 0.0, *c) - f0 == pytest.approx(0.5 * BAR, rel=1e-14)
    assert chen_flynn_fmep_pa(0.0, 20.0, *c) - f0 == pytest.approx((1.8 + 0.36) * BAR, rel=1e-14)
