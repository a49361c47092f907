"""Tests of enginecal.physics.flame_speed against the docs/physics.md §3.1 check values."""

import pytest

from enginecal.physics.flame_speed import (
    DILUTION_ENGINE_CODE,
    DILUTION_MK_LINEAR,
    MK_EXPONENTS,
    MK_ISO_OCTANE,
    dilution_factor,
    laminar_flame_speed_m_per_s,
)

ATM = 101325.0


def sl(t, p_atm, phi=1.0, x=0.0, dil=DILUTION_ENGINE_CODE):
    phi_m, bm, bphi = MK_ISO_OCTANE
    a0, a1, b0, b1 = MK_EXPONENTS
    return laminar_flame_speed_m_per_s(
        t, p_atm * ATM, phi, x, bm, bphi, phi_m, a0, a1, b0, b1, dil[0], dil[1]
    )


def test_coefficients_are_the_spec_defaults():
    assert MK_ISO_OCTANE == (1.13, 0.2632, -0.8472)
    assert MK_EXPONENTS == (2.18, -0.8, -0.16, 0.22)
    assert DILUTION_ENGINE_CODE == (2.06, 0.77)


@pytest.mark.parametrize(
    ("t_k", "p_atm", "cm_per_s"),
    [(298.0, 1.0, 24.9), (500.0, 5.0, 59.4), (700.0, 20.0, 99.2), (800.0, 40.0, 118.7)],
)
def test_check_values_of_physics_md(t_k, p_atm, cm_per_s):
    assert sl(t_k, p_atm) * 100.0 == pytest.approx(cm_per_s, rel=1e-2)
    # and tighter, to the rounding of the published digit
    assert abs(sl(t_k, p_atm) * 100.0 - cm_per_s) < 0.06


def test_reference_point_is_s_l0():
    # at T0 = 298 K and 1 atm, S_L = B_m + B_φ (φ − φ_m)²
    for phi in (0.8, 1.0, 1.13, 1.3):
        assert sl(298.0, 1.0, phi) == pytest.approx(0.2632 - 0.8472 * (phi - 1.13) ** 2, rel=1e-14)


def test_dilution_factor_0p650():
    assert dilution_factor(0.10, 2.06, 0.77) == pytest.approx(0.650, abs=5e-4)
    assert sl(700.0, 20.0, x=0.10) / sl(700.0, 20.0) == pytest.approx(0.650, abs=5e-4)
    assert sl(700.0, 20.0, x=0.10) * 100.0 == pytest.approx(64.5, abs=0.06)


def test_linear_mk_dilution_option():
    for f in (0.0, 0.05, 0.1, 0.2):
        assert dilution_factor(f, *DILUTION_MK_LINEAR) == pytest.approx(1.0 - 2.1 * f, rel=1e-14)
        assert sl(500.0, 5.0, x=f, dil=DILUTION_MK_LINEAR) == pytest.approx(
            sl(500.0, 5.0) * (1.0 - 2.1 * f), rel=1e-13
        )


def test_clipping_at_zero():
    assert dilution_factor(0.6, 2.06, 0.77) == 0.0
    assert sl(700.0, 20.0, x=0.6) == 0.0
    assert dilution_factor(-0.1, 2.06, 0.77) == 1.0
    # far outside φ range S_L0 < 0 → clipped
    assert sl(500.0, 5.0, phi=2.0) == 0.0


def test_phi_dependence_of_exponents():
    # lean φ = 0.8: α = 2.34, β = −0.204
    phi = 0.8
    s0 = 0.2632 - 0.8472 * (phi - 1.13) ** 2
    ref = s0 * (600.0 / 298.0) ** 2.34 * 10.0 ** (-0.204)
    assert sl(600.0, 10.0, phi) == pytest.approx(ref, rel=1e-12)
