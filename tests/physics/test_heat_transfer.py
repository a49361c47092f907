"""Tests of enginecal.physics.heat_transfer (Woschni, docs/physics.md §6.1)."""

import pytest

from enginecal.physics.heat_transfer import (
    woschni_coefficient_w_per_m2_k,
    woschni_motored_pressure_pa,
    woschni_velocity_m_per_s,
)


def test_computed_example_of_physics_md_with_t_exponent_minus_0p53():
    h = woschni_coefficient_w_per_m2_k(40e5, 1800.0, 0.088, 22.8, 3.26, -0.53)
    assert h == pytest.approx(930.0, rel=5e-3)
    # hand evaluation with p in kPa
    ref = 3.26 * 4000.0**0.8 * 1800.0**-0.53 * 0.088**-0.2 * 22.8**0.8
    assert h == pytest.approx(ref, rel=1e-14)
    assert h == pytest.approx(926.88, rel=1e-4)


def test_heywood_exponent_does_not_reproduce_the_example():
    h55 = woschni_coefficient_w_per_m2_k(40e5, 1800.0, 0.088, 22.8, 3.26, -0.55)
    assert h55 == pytest.approx(797.84, rel=1e-4)
    assert abs(h55 - 930.0) / 930.0 > 0.1


def test_scaling_exponents():
    base = woschni_coefficient_w_per_m2_k(20e5, 1200.0, 0.088, 10.0, 3.26, -0.53)
    assert woschni_coefficient_w_per_m2_k(40e5, 1200.0, 0.088, 10.0, 3.26, -0.53) / base == (
        pytest.approx(2.0**0.8, rel=1e-13)
    )
    assert woschni_coefficient_w_per_m2_k(20e5, 1200.0, 0.176, 10.0, 3.26, -0.53) / base == (
        pytest.approx(2.0**-0.2, rel=1e-13)
    )
    assert woschni_coefficient_w_per_m2_k(20e5, 1200.0, 0.088, 0.0, 3.26, -0.53) == 0.0


def test_motored_velocity_reduces_to_c2_sp():
    sp = 9.7
    args = (3.24e-3, 5.9e-4, 330.0, 0.95e5, 6.5e-4)
    for p in (1e5, 10e5, 30e5):
        assert woschni_velocity_m_per_s(sp, 2.28, *args, p, p) == pytest.approx(
            2.28 * sp, rel=1e-15
        )
    assert woschni_velocity_m_per_s(sp, 6.18, *args, 2e5, 2e5) == pytest.approx(
        6.18 * sp, rel=1e-15
    )


def test_combustion_term():
    sp, vd, tr, pr, vr = 9.7, 5.9e-4, 330.0, 0.95e5, 6.5e-4
    p, pm = 50e5, 30e5
    ref = 2.28 * sp + 3.24e-3 * vd * tr / (pr * vr) * (p - pm)
    got = woschni_velocity_m_per_s(sp, 2.28, 3.24e-3, vd, tr, pr, vr, p, pm)
    assert got == pytest.approx(ref, rel=1e-14)
    assert got == pytest.approx(22.116 + 20.4316, rel=1e-5)
    # below the motored curve: clipped to C2 S̄_p
    assert woschni_velocity_m_per_s(sp, 2.28, 3.24e-3, vd, tr, pr, vr, pm, p) == 2.28 * sp


def test_motored_pressure_polytropic_invariant():
    pr, vr = 0.95e5, 6.5e-4
    for v in (6.2e-5, 2e-4, 6.5e-4):
        p = woschni_motored_pressure_pa(pr, vr, v, 1.32)
        assert p * v**1.32 == pytest.approx(pr * vr**1.32, rel=1e-13)
    assert woschni_motored_pressure_pa(pr, vr, vr / 10.5, 1.32) == pytest.approx(
        0.95e5 * 10.5**1.32, rel=1e-13
    )
