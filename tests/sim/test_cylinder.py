"""Closed two-zone cylinder: conservation laws, analytic limits, equilibrium and trends."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest

from enginecal.engines.spec import load_engine
from enginecal.physics import thermo
from enginecal.sim.cylinder import ClosedCycleOptions, ClosedCylinder, IVCState, evo_deg, ivc_deg

RPM = 2000.0


@pytest.fixture(scope="module")
def spec():
    return load_engine()


@pytest.fixture(scope="module")
def cyl(spec):
    return ClosedCylinder(spec)


def _ivc(spec, p_pa=50e3, t_k=330.0, x_res=0.10, **kw):
    return IVCState.from_induction(spec, rpm=RPM, p_pa=p_pa, t_k=t_k, residual_fraction=x_res, **kw)


def _burn(cyl, spec, spark=30.0, cmv="unblocked", **kw):
    ivc = kw.pop("ivc", None) or _ivc(spec)
    return cyl.run(ivc, rpm=RPM, spark_btdc=spark, cmv=cmv, **kw).summary


# ---------------------------------------------------------------- motored, valves shut
def test_motored_adiabatic_cycle_returns_to_start(cyl, spec):
    ivc = IVCState(p_pa=60e3, t_k=330.0, residual_fraction=0.1, theta_deg=-180.0,
                   mean_flow_velocity_m_per_s=10.0, turbulence_intensity_m_per_s=3.0)
    opt = ClosedCycleOptions(theta_end_deg=180.0, heat_transfer=False)
    res = cyl.run(ivc, rpm=RPM, spark_btdc=None, options=opt)
    tr = res.traces
    assert tr["theta_deg"][0] == pytest.approx(-180.0)
    assert tr["theta_deg"][-1] == pytest.approx(180.0)
    assert abs(tr["p_pa"][-1] / tr["p_pa"][0] - 1.0) < 1e-3
    assert abs(tr["t_u_k"][-1] / tr["t_u_k"][0] - 1.0) < 1e-3
    # compression work = −∫p dV from BDC to TDC (positive), net work ≈ 0
    half = tr["theta_deg"] <= 0.0
    w_comp = -np.trapezoid(tr["p_pa"][half], tr["v_m3"][half])
    w_net = np.trapezoid(tr["p_pa"], tr["v_m3"])
    assert w_comp > 0.0
    assert abs(w_net) < 1e-3 * w_comp
    # the compression really happened: ~CR^γ pressure ratio at TDC
    assert tr["p_pa"].max() / tr["p_pa"][0] > 15.0


def test_constant_property_compression_follows_p_v_gamma(cyl, spec):
    gamma = 1.35
    ivc = IVCState(p_pa=100e3, t_k=300.0, theta_deg=-180.0)
    opt = ClosedCycleOptions(theta_end_deg=0.0, heat_transfer=False, constant_gamma=gamma)
    tr = cyl.run(ivc, rpm=RPM, spark_btdc=None, options=opt).traces
    pv = tr["p_pa"] * tr["v_m3"] ** gamma
    assert np.max(np.abs(pv / pv[0] - 1.0)) < 5e-3
    # and the temperature follows T V^(γ−1)
    tv = tr["t_u_k"] * tr["v_m3"] ** (gamma - 1.0)
    assert np.max(np.abs(tv / tv[0] - 1.0)) < 5e-3


def test_heat_transfer_removes_energy_on_a_motored_cycle(cyl, spec):
    ivc = IVCState(p_pa=60e3, t_k=330.0, theta_deg=-180.0, turbulence_intensity_m_per_s=3.0)
    res = cyl.run(ivc, rpm=RPM, spark_btdc=None,
                  options=ClosedCycleOptions(theta_end_deg=180.0))
    tr = res.traces
    # net heat loss (walls at 400–500 K, gas hotter near TDC) → negative net work, lower end T
    assert res.summary["heat_loss_j"] > 0.0
    assert np.trapezoid(tr["p_pa"], tr["v_m3"]) < 0.0
    assert tr["p_pa"][-1] < tr["p_pa"][0]


# ---------------------------------------------------------------- combustion, energy
def _state_energy(phi, x_res, t_u, t_b, p, m, m_b):
    mix = thermo.UnburnedMixture(phi, x_res)
    burned = thermo.BurnedGasTable.load().at_phi(phi)
    u_b = thermo.burned_u_r(burned.data, burned.t0_k, burned.dt_k, burned.n_t, burned.lnp0,
                            burned.dlnp, burned.n_p, t_b, p)[0]
    return (m - m_b) * float(mix.u(t_u)) + m_b * u_b


def test_adiabatic_combustion_conserves_energy(cyl, spec):
    ivc = _ivc(spec, p_pa=80e3)
    opt = ClosedCycleOptions(heat_transfer=False)
    res = cyl.run(ivc, rpm=RPM, spark_btdc=25.0, options=opt)
    tr, s = res.traces, res.summary
    m = s["trapped_mass_mg"] * 1e-6
    mix = thermo.UnburnedMixture(ivc.phi, ivc.residual_fraction)
    u_start = m * float(mix.u(ivc.t_k))
    x_b = tr["mfb"][-1]
    u_end = _state_energy(ivc.phi, ivc.residual_fraction, tr["t_u_k"][-1], tr["t_b_k"][-1],
                          tr["p_pa"][-1], m, x_b * m)
    w = np.trapezoid(tr["p_pa"], tr["v_m3"])  # independent of the integrator's own ∫p dV
    released = s["fuel_mass_mg"] * 1e-6 * spec.fuel.lhv_mj_per_kg * 1e6 * x_b
    assert x_b > 0.99
    assert abs(u_start - u_end - w) < 2e-3 * released


def test_constant_volume_burn_ends_at_uv_equilibrium(cyl, spec):
    ref = json.loads(
        resources.files("enginecal.physics").joinpath("data/thermo_reference.json").read_text()
    )
    uv = _find_uv_reference(ref, t0=700.0, p0_bar=20.0, x_res=0.0)
    ivc = IVCState(p_pa=uv["p0_pa"], t_k=uv["t0_k"], residual_fraction=0.0, phi=1.0,
                   theta_deg=0.0, turbulence_intensity_m_per_s=5.0)
    opt = ClosedCycleOptions(theta_end_deg=240.0, heat_transfer=False, fixed_volume=True)
    res = cyl.run(ivc, rpm=600.0, spark_btdc=0.0, options=opt)
    tr = res.traces
    assert tr["mfb"][-1] > 0.999
    assert tr["v_m3"][-1] == pytest.approx(tr["v_m3"][0])
    assert abs(tr["t_b_k"][-1] - uv["t_k"]) < 50.0
    assert tr["p_pa"][-1] == pytest.approx(uv["p_pa"], rel=0.02)


def _find_uv_reference(ref, t0, p0_bar, x_res):
    for case in ref["uv"]:
        if (case["phi"] == 1.0 and abs(case["t0_k"] - t0) < 1e-6
                and abs(case["p0_pa"] - p0_bar * 1e5) < 1.0
                and abs(case["x_res"] - x_res) < 1e-9):
            return case
    raise AssertionError(f"no UV reference for {t0} K, {p0_bar} bar, x_res {x_res}")


# ---------------------------------------------------------------- plausibility and trends
def test_fired_cycle_is_physically_credible(cyl, spec):
    s = _burn(cyl, spec, spark=30.0)
    # docs/physics.md §12.2: 0–10 % in 15–30° CA, 10–90 % in 20–35° CA at mid-load;
    # MBT MFB50 ≈ 8–10°
    assert 10.0 < s["burn_0_10_deg"] < 40.0
    assert 15.0 < s["burn_10_90_deg"] < 45.0
    assert -5.0 < s["mfb50_deg"] < 30.0
    assert 15.0 < s["peak_pressure_bar"] < 60.0  # p_IVC = 0.5 bar: light-to-mid load
    assert 0.0 < s["peak_pressure_deg"] < 30.0
    assert 1.0 < s["nox_ei_g_per_kg"] < 80.0
    assert s["mfb_end"] > 0.98


def test_blocked_cmv_c_m_2_shortens_the_burn_markedly(cyl, spec):
    unb = _burn(cyl, spec, cmv="unblocked", c_m=1.0)
    blk = _burn(cyl, spec, cmv="blocked", c_m=2.0)
    assert blk["burn_10_90_deg"] < 0.75 * unb["burn_10_90_deg"]
    assert blk["burn_0_10_deg"] < unb["burn_0_10_deg"]


def test_larger_c_beta_slows_burning(cyl, spec):
    # Fig. 2-15 / §2.5: C_β swept upward from unity slows the burn. C_β acts through the K–k
    # cascade over induction and compression, so the IVC state is computed with the same C_β.
    runs = []
    for cb in (1.0, 2.0, 4.0):
        ivc = IVCState.from_induction(spec, rpm=RPM, p_pa=50e3, t_k=330.0,
                                      residual_fraction=0.10, c_beta=cb)
        runs.append(_burn(cyl, spec, ivc=ivc, c_beta=cb))
    mfb90 = [r["mfb90_deg"] for r in runs]
    burn = [r["burn_10_90_deg"] for r in runs]
    assert mfb90[0] + 3.0 < mfb90[1] < mfb90[2]
    assert burn[0] < burn[1] < burn[2]


def test_off_centre_plug_lengthens_the_burn(cyl, spec):
    # moved 18 mm along the pent-roof ridge (y), so the gap keeps its height below the roof
    off = ClosedCylinder(spec.updated({"chamber.spark_plug_y_mm": 18.0}))
    central = _burn(cyl, spec)
    offset = _burn(off, off.spec)
    assert offset["burn_10_90_deg"] > central["burn_10_90_deg"] + 1.0


def test_more_residual_slows_the_burn(cyl, spec):
    lean = _burn(cyl, spec, ivc=_ivc(spec, x_res=0.05))
    dilute = _burn(cyl, spec, ivc=_ivc(spec, x_res=0.20))
    assert dilute["burn_0_10_deg"] > lean["burn_0_10_deg"]
    assert dilute["burn_10_90_deg"] > lean["burn_10_90_deg"]
    # dilution lowers the burned-gas temperature and hence NO (docs/physics.md §7)
    assert dilute["nox_ei_g_per_kg"] < lean["nox_ei_g_per_kg"]


def test_cycle_window_follows_cam_timing(spec):
    assert ivc_deg(spec) == pytest.approx(-129.0)
    assert evo_deg(spec) == pytest.approx(129.0)
    assert ivc_deg(spec, icl_atdc=125.0) == pytest.approx(-119.0)
    assert evo_deg(spec, ecl_btdc=101.0) == pytest.approx(139.0)


def test_step_refinement_converges(cyl, spec):
    coarse = _burn(cyl, spec, options=ClosedCycleOptions(step_deg=0.5))
    fine = _burn(cyl, spec, options=ClosedCycleOptions(step_deg=0.1))
    assert coarse["imep_closed_kpa"] == pytest.approx(fine["imep_closed_kpa"], rel=5e-3)
    assert coarse["mfb50_deg"] == pytest.approx(fine["mfb50_deg"], abs=0.3)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"rpm": 100.0}, "rpm"),
        ({"spark_btdc": 80.0}, "spark_btdc"),
        ({"cmv": "half"}, "cmv"),
    ],
)
def test_bad_run_arguments_give_one_line_errors(cyl, spec, kwargs, field):
    args = {"rpm": RPM, "spark_btdc": 20.0, "cmv": "unblocked"} | kwargs
    with pytest.raises(ValueError) as exc:
        cyl.run(_ivc(spec), **args)
    msg = str(exc.value)
    assert msg.startswith(field + ":") and "\n" not in msg
