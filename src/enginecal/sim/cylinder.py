"""Two-zone quasi-dimensional spark-ignition cylinder, closed part of the cycle (IVC → EVO).

The model is the dissertation's (chapter 2, SIS): a single zone from IVC to spark, then an
unburned and a burned zone with the turbulent entrainment model

* entrainment  dm_e/dt = ρ_u A_f (u' + S_L)                          (2-1)
* burn-up      dm_b/dt = (m_e − m_b)/τ_b,   τ_b = λ/S_L                (2-2, 2-3)
* turbulence   K–k cascade (2-4)–(2-10) from the IVC state up to spark; rapid distortion after
  spark, L/L0 = (ρ_u0/ρ_u)^(1/3), u'/u'0 = C_M (ρ_u/ρ_u0)^(1/3)        (2-11, 2-12)
* flame front  A_f(r, x_p) and enflamed volume V_f(r, x_p) from the chamber's flame tables
  (:mod:`enginecal.physics.flame_geometry`), V_f = V_b + (m_e − m_b)/ρ_u
* heat loss    Woschni, split between the zones by volume fraction, three wall temperatures
* NO           extended Zeldovich in the burned zone with equilibrium O, OH, H, N2
* properties   unburned fuel vapour + air + residual from NASA-7 polynomials (frozen); burned gas
  in chemical equilibrium from the offline Cantera table (:mod:`enginecal.physics.thermo`)

The total internal energy U is integrated (dU = −p dV − δQ) together with the unburned zone's
entropy (T_u ds_u = −δq_u, mass leaves the unburned zone at its own state); p, T_u and T_b
follow each step from the volume constraint and U (docs/physics.md §5.1, "robust choice"). Energy is
therefore conserved by construction up to the quadrature of p dV, which the tests check with an
independent trapezoid integral of the recorded trace.

Checked against (tests/sim/test_cylinder.py): a motored adiabatic cycle returns to its start
state with zero net work; constant-property compression follows p·V^γ; the energy balance with
combustion closes within 0.2 %; a constant-volume burn ends at Cantera's UV-equilibrium
temperature of the same charge; the dissertation's trends (C_M ≈ 2 speeds the burn markedly,
larger C_β slows it, an off-centre plug and more residual slow it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from enginecal.engines.spec import EngineSpec
from enginecal.physics import thermo
from enginecal.physics.flame_geometry import Chamber, FlameTable
from enginecal.physics.nox import emission_index_nox_g_per_kg
from enginecal.sim import _cylinder_kernel as K
from enginecal.sim.valvetrain import (
    effective_area_curve_m2,
    lift_curve_m,
    lobe_centreline_deg,
    opening_half_width_deg,
)

CmvPosition = Literal["unblocked", "blocked"]


class IVCState(BaseModel):
    """Cylinder state at intake valve closing, where the closed-valve calculation starts.

    The full-engine simulation (1-D gas exchange) provides it; for stand-alone use,
    :meth:`from_induction` computes the IVC turbulence from the K–k cascade over induction.

    Parameters
    ----------
    p_pa : float
        Pressure at IVC [Pa], > 0.
    t_k : float
        Charge temperature at IVC [K], 150..1500 (exclusive).
    residual_fraction : float
        Residual (burned-gas) mass fraction [-], 0 ≤ x_r < 0.6 (default 0).
    phi : float
        Fuel-air equivalence ratio [-], 0.6..1.5 (default 1).
    mean_flow_velocity_m_per_s : float
        Mean-flow velocity U of the K–k model at IVC, K = m U²/2 [m/s], ≥ 0 (docs/physics.md
        §2.2).
    turbulence_intensity_m_per_s : float
        Turbulence intensity u' at IVC, k = 3 m u'²/2 [m/s], ≥ 0.
    theta_deg : float, optional
        Crank angle of IVC [deg, 0 = firing TDC], −360..0; None = the engine's IVC.

    The closed cycle started from it is checked in tests/sim/test_cylinder.py (conservation of
    energy, p V^γ compression, the C_β and residual trends of docs/physics.md §2.2).

    Examples
    --------
    >>> import enginecal as ec
    >>> ivc = ec.IVCState(p_pa=60e3, t_k=330.0, residual_fraction=0.08)
    >>> ivc.phi, ivc.theta_deg
    (1.0, None)
    >>> try:
    ...     ec.IVCState(p_pa=60e3, t_k=100.0)
    ... except ValueError as err:
    ...     print(err.errors()[0]["loc"], err.errors()[0]["msg"])
    ('t_k',) Input should be greater than 150
    >>> ivc = ec.IVCState.from_induction(ec.load_engine(), 2000, 60e3, 330.0)  # doctest: +SKIP
    >>> ivc.turbulence_intensity_m_per_s > 0  # doctest: +SKIP
    True
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    p_pa: float = Field(gt=0.0, description="pressure at IVC [Pa]")
    t_k: float = Field(gt=150.0, lt=1500.0, description="charge temperature at IVC [K]")
    residual_fraction: float = Field(0.0, ge=0.0, lt=0.6, description="residual mass fraction [-]")
    phi: float = Field(1.0, ge=0.6, le=1.5, description="fuel-air equivalence ratio [-]")
    mean_flow_velocity_m_per_s: float = Field(
        0.0, ge=0.0, description="mean-flow velocity U of the K–k model at IVC, K = m U²/2 [m/s]"
    )
    turbulence_intensity_m_per_s: float = Field(
        0.0, ge=0.0, description="turbulence intensity u' at IVC, k = 3 m u'²/2 [m/s]"
    )
    theta_deg: float | None = Field(
        None, ge=-360.0, le=0.0,
        description="crank angle of IVC [deg, 0 = firing TDC]; None = the engine's IVC",
    )

    @classmethod
    def from_induction(
        cls,
        spec: EngineSpec,
        rpm: float,
        p_pa: float,
        t_k: float,
        residual_fraction: float = 0.08,
        phi: float = 1.0,
        icl_atdc: float | None = None,
        c_beta: float | None = None,
    ) -> IVCState:
        """IVC state whose turbulence comes from the K–k cascade over the induction stroke.

        The mean-flow and turbulent kinetic energies at IVC follow from integrating (2-4), (2-5)
        from intake opening to IVC with the intake-valve jet as the source (quasi-steady,
        constant-density induction at the IVC state: ṁ_in = ρ dV/dt, v_in = (dV/dt)/(C_D A) of
        the intake valves at their lift, capped at sonic; backflow after BDC carries K and k
        out in proportion). This is the closed-cycle stand-in for the 1-D gas exchange, which
        feeds the same equations with the computed valve flow; it makes the IVC turbulence
        depend on speed, valve lift, cam timing and C_β as the dissertation's model does (a
        larger C_β converts the jet's mean-flow energy into turbulence earlier, where it is
        dissipated, and leaves less to sustain turbulence up to spark: Fig. 2-15).

        Parameters
        ----------
        spec : EngineSpec
            The engine (geometry, intake valves and cams, C_β).
        rpm : float
            Engine speed [rev/min].
        p_pa, t_k : float
            IVC pressure [Pa] (> 0) and temperature [K] (150..1500).
        residual_fraction : float
            Residual mass fraction [-], 0 ≤ x_r < 0.6 (default 0.08).
        phi : float
            Equivalence ratio [-], 0.6..1.5.
        icl_atdc : float, optional
            Intake cam centreline [deg ATDC gas exchange] (default: the spec's).
        c_beta : float, optional
            C_β of the K–k cascade (default: the spec's).

        Returns
        -------
        IVCState
            With ``mean_flow_velocity_m_per_s`` U and ``turbulence_intensity_m_per_s`` u'
            [m/s] from the cascade and ``theta_deg`` the engine's IVC [deg, 0 = firing TDC].
        """
        iv = spec.valves.intake
        g = spec.geometry
        icl = iv.default_centreline if icl_atdc is None else icl_atdc
        centre = lobe_centreline_deg(iv, icl, "intake")
        theta_open = centre - opening_half_width_deg(iv)
        theta_close = ivc_deg(spec, icl)
        th_tab = np.linspace(theta_open, theta_close, 721)
        a_tab = effective_area_curve_m2(iv, lift_curve_m(iv, th_tab, centre), "in")
        mix = thermo.UnburnedMixture(phi, residual_fraction)
        r = mix.r_j_per_kg_k
        rho = p_pa / (r * t_k)
        c_sound = math.sqrt(float(mix.gamma(t_k)) * r * t_k)
        cb = spec.combustion.c_beta if c_beta is None else c_beta
        par_i = np.array(
            [g.bore_m, g.stroke_m, g.conrod_m, g.compression_ratio, rpm, rho, c_sound, cb]
        )
        u_mean, u_prime = K.induction_turbulence(theta_open, theta_close, 0.25, par_i, th_tab,
                                                 a_tab)
        return cls(
            p_pa=p_pa,
            t_k=t_k,
            residual_fraction=residual_fraction,
            phi=phi,
            mean_flow_velocity_m_per_s=u_mean,
            turbulence_intensity_m_per_s=u_prime,
            theta_deg=theta_close,
        )


class ClosedCycleOptions(BaseModel):
    """Numerical and modelling switches of one closed-cycle run."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    step_deg: float = Field(0.2, gt=0.0, le=2.0, description="RK4 step [deg CA]")
    theta_end_deg: float | None = Field(
        None, description="end angle [deg]; None = the engine's EVO (for the given exhaust cam)"
    )
    heat_transfer: bool = True
    fixed_volume: bool = Field(
        False, description="hold the volume at its start value (constant-volume bomb)"
    )
    constant_gamma: float | None = Field(
        None, gt=1.0, lt=1.8,
        description="replace the unburned NASA properties by a constant-γ ideal gas (motored only)",
    )
    no_freeze_t_k: float = Field(
        1600.0, ge=1000.0,
        description="burned-gas temperature below which NO chemistry is frozen [K] "
        "(docs/physics.md §7: chemistry freezes below ≈1800–2000 K; 1600 K is conservative)",
    )


@dataclass(frozen=True)
class ClosedCycleResult:
    """Crank-angle traces and summary of one closed cycle.

    ``traces`` arrays, all on the output angle grid: ``theta_deg``, ``p_pa``, ``v_m3``,
    ``t_u_k``, ``t_b_k`` (NaN before spark), ``mfb`` (burned mass fraction m_b/m),
    ``x_entrained``, ``u_prime_m_per_s``, ``flame_radius_m``, ``flame_area_m2``,
    ``laminar_flame_speed_m_per_s``, ``heat_loss_j`` (cumulative), ``work_j`` (cumulative),
    ``no_mol``, ``u_j`` (total internal energy), ``integral_scale_m``.
    """

    traces: dict[str, np.ndarray]
    summary: dict[str, float]
    inputs: dict[str, float | str]
    final_state: np.ndarray = field(repr=False)


_TRACE_NAMES = {
    K.O_THETA: "theta_deg",
    K.O_P: "p_pa",
    K.O_V: "v_m3",
    K.O_TU: "t_u_k",
    K.O_TB: "t_b_k",
    K.O_XB: "mfb",
    K.O_XE: "x_entrained",
    K.O_UPRIME: "u_prime_m_per_s",
    K.O_RF: "flame_radius_m",
    K.O_AF: "flame_area_m2",
    K.O_SL: "laminar_flame_speed_m_per_s",
    K.O_Q: "heat_loss_j",
    K.O_W: "work_j",
    K.O_NO: "no_mol",
    K.O_U: "u_j",
    K.O_TAYLOR: "integral_scale_m",
}


def ivc_deg(spec: EngineSpec, icl_atdc: float | None = None) -> float:
    """Intake valve closing angle [deg, 0 = firing TDC, negative before it] for a cam position.

    IVC = 360 + ICL + D/2 − 720, D = intake event duration (events at the spec's event lift).
    """
    iv = spec.valves.intake
    icl = iv.default_centreline if icl_atdc is None else icl_atdc
    return 360.0 + icl + 0.5 * iv.event_duration_deg - 720.0


def evo_deg(spec: EngineSpec, ecl_btdc: float | None = None) -> float:
    """Exhaust valve opening angle [deg after firing TDC] for a cam position.

    EVO = 360 − ECL − D/2, D = exhaust event duration (events at the spec's event lift).
    """
    ev = spec.valves.exhaust
    ecl = ev.default_centreline if ecl_btdc is None else ecl_btdc
    return 360.0 - ecl - 0.5 * ev.event_duration_deg


def _constant_gamma_coefficients(gamma: float, r: float) -> np.ndarray:
    """NASA-7 mass coefficients of an ideal gas with constant cp = γR/(γ−1) (both ranges)."""
    c = np.zeros((2, 7))
    c[:, 0] = gamma / (gamma - 1.0)
    return c


class ClosedCylinder:
    """One cylinder of an engine, closed-valve part, with its flame tables built once.

    Parameters
    ----------
    spec : EngineSpec
        Engine definition (geometry, chamber, combustion, heat-transfer constants).
    flame_table : FlameTable, optional
        Precomputed flame-front tables (built from ``spec.chamber`` if omitted).

    Building it takes about 2 s (the flame-front tables of docs/physics.md §4); :meth:`run`
    integrates one closed cycle (two-zone model, docs/physics.md §5) in well under a second.
    :meth:`run` returns a :class:`ClosedCycleResult`: crank-angle ``traces`` and a
    ``summary`` dict (``imep_closed_kpa`` [kPa], ``work_j`` and ``heat_loss_j`` [J],
    ``trapped_mass_mg`` and ``fuel_mass_mg`` [mg], ``peak_pressure_bar`` [bar],
    ``peak_pressure_deg`` and ``mfb10_deg`` / ``mfb50_deg`` / ``mfb90_deg`` [deg ATDC
    firing], ``burn_0_10_deg`` / ``burn_10_90_deg`` [deg CA], ``nox_ei_g_per_kg`` [g/kg fuel],
    ``t_end_k`` [K], ...).

    Checked in tests/sim/test_cylinder.py against conservation laws and analytic solutions: a
    motored adiabatic cycle returns to its start, constant-property compression follows
    p V^γ = const, adiabatic combustion conserves energy, a constant-volume burn ends at the
    u-v equilibrium, and step refinement converges.

    Examples
    --------
    >>> import enginecal as ec
    >>> spec = ec.load_engine()
    >>> cyl = ec.ClosedCylinder(spec)  # doctest: +SKIP
    >>> ivc = ec.IVCState(p_pa=60e3, t_k=330.0)
    >>> res = cyl.run(ivc, rpm=2000, spark_btdc=25.0)  # doctest: +SKIP
    >>> 0.0 < res.summary["mfb50_deg"] < 30.0  # doctest: +SKIP
    True
    """

    def __init__(self, spec: EngineSpec, flame_table: FlameTable | None = None) -> None:
        self.spec = spec
        self.chamber = Chamber.from_spec(spec)
        #: head, liner and piston areas at TDC [m²], computed once (the chamber is frozen; every
        #: closed cycle and the engine's gas-exchange heat loss need them)
        self.tdc_areas_m2 = tuple(float(a) for a in self.chamber.surface_areas_m2(0.0))
        if flame_table is None:  # built once per chamber, then read from the disk cache
            from enginecal.cache import cached_flame_table

            flame_table = cached_flame_table(self.chamber)
        self.flame_table = flame_table
        self._burned_cache: dict[float, thermo.BurnedSlice] = {}
        ft = self.flame_table
        self._ftab_v = np.ascontiguousarray(ft.volume_m3, dtype=np.float64)
        self._ftab_a = np.ascontiguousarray(ft.area_m2, dtype=np.float64)
        self._fgrid = np.array(
            [
                ft.r_m[0],
                ft.r_m[1] - ft.r_m[0],
                float(ft.r_m.size),
                ft.x_p_m[0],
                ft.x_p_m[1] - ft.x_p_m[0],
                float(ft.x_p_m.size),
            ]
        )

    # ------------------------------------------------------------------ helpers
    def _burned(self, phi: float) -> thermo.BurnedSlice:
        key = round(float(phi), 6)
        if key not in self._burned_cache:
            self._burned_cache[key] = thermo.BurnedGasTable.load().at_phi(key)
        return self._burned_cache[key]

    def fuel_mass_kg(self, trapped_mass_kg: float, ivc: IVCState) -> float:
        """Fuel in the trapped charge [kg]: m (1 − x_r) F/(1 + F), F = φ/(A/F)_st."""
        f = ivc.phi / thermo.stoich_afr()
        return trapped_mass_kg * (1.0 - ivc.residual_fraction) * f / (1.0 + f)

    # ------------------------------------------------------------------ run
    def run(
        self,
        ivc: IVCState,
        rpm: float,
        spark_btdc: float | None,
        cmv: CmvPosition = "unblocked",
        ecl_btdc: float | None = None,
        options: ClosedCycleOptions | None = None,
        c_m: float | None = None,
        c_beta: float | None = None,
        u_prime_factor: float = 1.0,
        kernel_radius_m: float | None = None,
    ) -> ClosedCycleResult:
        """Integrate the closed cycle from IVC to EVO.

        Parameters
        ----------
        ivc : IVCState
            State at IVC (its ``theta_deg`` or the engine's default IVC).
        rpm : float
            Engine speed [rev/min], 300–8000.
        spark_btdc : float or None
            Spark advance [deg before firing TDC], −20…60 here (the CLI limits it to 0–50);
            None = motored (no combustion).
        cmv : "unblocked" | "blocked"
            Charge-motion valve position; selects C_M (spec.combustion.c_m_*).
        ecl_btdc : float, optional
            Exhaust cam centreline [deg BTDC gas exchange] setting EVO (default: the spec's).
        options : ClosedCycleOptions, optional
        c_m, c_beta : float, optional
            Override the spec's C_M (for this CMV position) and C_β, e.g. for calibration sweeps.
        u_prime_factor : float
            Multiplier on the turbulence intensity at spark u'₀ (cycle-to-cycle variability).
        kernel_radius_m : float, optional
            Flame-kernel radius at spark [m] (default: the spec's kernel_radius_mm).

        Returns
        -------
        ClosedCycleResult
            ``traces`` (crank-angle arrays, see :class:`ClosedCycleResult`), ``summary``
            (``imep_closed_kpa`` [kPa], ``work_j`` [J], ``peak_pressure_bar`` [bar],
            ``mfb50_deg`` [deg ATDC firing], ``burn_10_90_deg`` [deg CA],
            ``nox_ei_g_per_kg`` [g/kg], ...), ``inputs`` and ``final_state`` (at EVO).

        Raises
        ------
        ValueError
            One line for a speed, CMV position or spark outside the ranges above.
        """
        opt = options or ClosedCycleOptions()
        if not 300.0 <= rpm <= 8000.0:
            raise ValueError(f"rpm: {rpm}: must be within 300..8000 rev/min")
        if cmv not in ("unblocked", "blocked"):
            raise ValueError(f"cmv: {cmv!r}: must be 'unblocked' or 'blocked'")
        if spark_btdc is not None and not -20.0 <= spark_btdc <= 60.0:
            raise ValueError(f"spark_btdc: {spark_btdc}: must be within -20..60 deg BTDC")
        spec = self.spec
        g = spec.geometry
        comb = spec.combustion
        ht = spec.heat_transfer
        theta0 = ivc_deg(spec) if ivc.theta_deg is None else ivc.theta_deg
        theta_end = evo_deg(spec, ecl_btdc) if opt.theta_end_deg is None else opt.theta_end_deg
        if theta_end <= theta0:
            raise ValueError(
                f"theta_end_deg: {theta_end}: must be after the start angle {theta0} deg"
            )
        n_steps = math.ceil((theta_end - theta0) / opt.step_deg - 1e-9)
        step = (theta_end - theta0) / n_steps

        mix = thermo.UnburnedMixture(ivc.phi, ivc.residual_fraction)
        r_u = mix.r_j_per_kg_k
        if opt.constant_gamma is not None:
            if spark_btdc is not None:
                raise ValueError(
                    "constant_gamma: set: constant properties are for motored runs only "
                    "(spark_btdc must be None)"
                )
            ucoef = _constant_gamma_coefficients(opt.constant_gamma, r_u)
            t_mid = 1000.0
        else:
            ucoef = np.ascontiguousarray(mix.coeffs, dtype=np.float64)
            t_mid = float(mix.t_mid_k)
        burned = self._burned(ivc.phi)
        bgrid = np.array(
            [burned.t0_k, burned.dt_k, float(burned.n_t), burned.lnp0, burned.dlnp,
             float(burned.n_p)]
        )

        v0 = float(self.chamber_volume(theta0))
        mass = ivc.p_pa * v0 / (r_u * ivc.t_k)
        heads, _liner, piston = self.tdc_areas_m2
        cm_value = c_m if c_m is not None else (
            comb.c_m_blocked if cmv == "blocked" else comb.c_m_unblocked
        )
        par = np.zeros(K.N_PAR)
        par[K.P_BORE] = g.bore_m
        par[K.P_STROKE] = g.stroke_m
        par[K.P_ROD] = g.conrod_m
        par[K.P_CR] = g.compression_ratio
        par[K.P_RPM] = rpm
        par[K.P_THETA0] = theta0
        par[K.P_STEP] = step
        par[K.P_NSTEPS] = n_steps
        par[K.P_THETA_SPARK] = -spark_btdc if spark_btdc is not None else 1e9
        par[K.P_COMBUSTION] = 1.0 if spark_btdc is not None else 0.0
        par[K.P_HEAT] = 1.0 if opt.heat_transfer else 0.0
        par[K.P_FIXED_VOLUME] = 1.0 if opt.fixed_volume else 0.0
        par[K.P_MASS] = mass
        par[K.P_XRES] = ivc.residual_fraction
        par[K.P_PHI] = ivc.phi
        par[K.P_R_U] = r_u
        par[K.P_TMID_U] = t_mid
        par[K.P_PREF] = 1.0e5
        par[K.P_CBETA] = c_beta if c_beta is not None else comb.c_beta
        par[K.P_CM] = cm_value
        par[K.P_KERNEL_R] = comb.kernel_radius_m if kernel_radius_m is None else kernel_radius_m
        par[K.P_UPRIME_FACTOR] = u_prime_factor
        par[K.P_SL_BM] = comb.flame_speed_bm_m_per_s
        par[K.P_SL_BPHI] = comb.flame_speed_bphi_m_per_s
        par[K.P_SL_PHIM] = comb.flame_speed_phi_m
        par[K.P_SL_A0] = comb.flame_speed_alpha0
        par[K.P_SL_A1] = comb.flame_speed_alpha1
        par[K.P_SL_B0] = comb.flame_speed_beta0
        par[K.P_SL_B1] = comb.flame_speed_beta1
        par[K.P_SL_DC] = comb.dilution_coeff
        par[K.P_SL_DE] = comb.dilution_exponent
        par[K.P_WO_C1] = ht.woschni_c1
        par[K.P_WO_TEXP] = ht.woschni_t_exponent
        par[K.P_WO_C2] = ht.woschni_c2_closed
        par[K.P_WO_C3] = ht.woschni_c3_m_per_s_k
        par[K.P_WO_NMOT] = ht.woschni_n_motored
        par[K.P_TW_HEAD] = ht.wall_temperature_head_k
        par[K.P_TW_LINER] = ht.wall_temperature_liner_k
        par[K.P_TW_PISTON] = ht.wall_temperature_piston_k
        par[K.P_A_HEAD] = heads
        par[K.P_A_PISTON] = piston
        par[K.P_DECK] = self.chamber.deck_clearance_m
        par[K.P_P_REF0] = ivc.p_pa
        par[K.P_T_REF0] = ivc.t_k
        par[K.P_V_REF0] = v0
        par[K.P_NO_FREEZE_T] = opt.no_freeze_t_k

        u0 = K.nasa7_u_mass(ucoef, t_mid, r_u, ivc.t_k)
        s0 = K.nasa7_s0_mass(ucoef, t_mid, r_u, ivc.t_k) - r_u * math.log(ivc.p_pa / 1.0e5)
        y0 = np.zeros(K.N_STATE)
        y0[K.IY_U] = mass * u0
        y0[K.IY_SU] = s0
        y0[K.IY_KM] = 0.5 * mass * ivc.mean_flow_velocity_m_per_s**2
        # a tiny floor keeps u' = sqrt(2k/3m) differentiable when no turbulence is given
        y0[K.IY_KT] = max(1.5 * mass * ivc.turbulence_intensity_m_per_s**2, 1e-12 * mass)

        out, y_end = K.run_kernel(
            y0, par, ucoef, burned.data, bgrid, self._ftab_v, self._ftab_a, self._fgrid,
            float(ivc.t_k),
        )
        traces = {name: out[:, col].copy() for col, name in _TRACE_NAMES.items()}
        m_fuel = self.fuel_mass_kg(mass, ivc)
        summary = _summarise(
            traces, spec, mass, m_fuel, spark_btdc, y_end, ivc.residual_fraction
        )
        inputs: dict[str, float | str] = {
            "rpm": rpm,
            "spark_btdc": float("nan") if spark_btdc is None else spark_btdc,
            "cmv": cmv,
            "c_m": cm_value,
            "c_beta": float(par[K.P_CBETA]),
            "p_ivc_kpa": ivc.p_pa / 1e3,
            "t_ivc_k": ivc.t_k,
            "residual_fraction": ivc.residual_fraction,
            "phi": ivc.phi,
            "theta_ivc_deg": theta0,
            "theta_end_deg": theta_end,
        }
        return ClosedCycleResult(traces=traces, summary=summary, inputs=inputs, final_state=y_end)

    def chamber_volume(self, theta_deg: float | np.ndarray) -> np.ndarray:
        """Cylinder volume [m³] at crank angle θ [deg] (slider-crank, physics.kinematics)."""
        g = self.spec.geometry
        th = np.radians(np.asarray(theta_deg, dtype=float))
        if th.ndim == 0:  # one angle (every closed cycle's start): no np.vectorize set-up
            return np.asarray(K.cylinder_volume_m3(float(th), g.bore_m, g.stroke_m, g.conrod_m,
                                                   g.compression_ratio))
        return np.vectorize(K.cylinder_volume_m3)(
            th, g.bore_m, g.stroke_m, g.conrod_m, g.compression_ratio
        )


def crossing_angle(theta: np.ndarray, x: np.ndarray, level: float) -> float:
    """First crank angle where the non-decreasing curve x(θ) reaches ``level`` (linear interp.).

    Returns NaN when the level is never reached.
    """
    idx = np.nonzero(x >= level)[0]
    if idx.size == 0:
        return float("nan")
    i = int(idx[0])
    if i == 0:
        return float(theta[0])
    x0, x1 = x[i - 1], x[i]
    return float(theta[i - 1] + (level - x0) / (x1 - x0) * (theta[i] - theta[i - 1]))


def _summarise(traces, spec, mass, m_fuel, spark_btdc, y_end, x_res) -> dict[str, float]:
    theta = traces["theta_deg"]
    p = traces["p_pa"]
    v = traces["v_m3"]
    vd = spec.geometry.displacement_per_cyl_m3
    work_trapz = float(np.trapezoid(p, v))
    dpdth = np.gradient(p, theta) / 1e5
    i_pk = int(np.argmax(p))
    out: dict[str, float] = {
        "imep_closed_kpa": work_trapz / vd / 1e3,
        "work_j": work_trapz,
        "heat_loss_j": float(y_end[K.IY_Q]),
        "trapped_mass_mg": mass * 1e6,
        "fuel_mass_mg": m_fuel * 1e6,
        "peak_pressure_bar": float(p[i_pk] / 1e5),
        "peak_pressure_deg": float(theta[i_pk]),
        "dpdtheta_max_bar_per_deg": float(np.max(dpdth)),
        "residual_fraction": x_res,
    }
    if spark_btdc is None:
        return out
    mfb = traces["mfb"]
    m10 = crossing_angle(theta, mfb, 0.10)
    m50 = crossing_angle(theta, mfb, 0.50)
    m90 = crossing_angle(theta, mfb, 0.90)
    out.update(
        {
            "mfb10_deg": m10,
            "mfb50_deg": m50,
            "mfb90_deg": m90,
            "burn_0_10_deg": m10 + spark_btdc,
            "burn_10_90_deg": m90 - m10,
            "mfb_end": float(mfb[-1]),
            "nox_ei_g_per_kg": float(emission_index_nox_g_per_kg(max(y_end[K.IY_NO], 0.0), m_fuel)),
            # mass-averaged gas temperature at the end angle (EVO)
            "t_end_k": float(
                (1.0 - mfb[-1]) * traces["t_u_k"][-1] + mfb[-1] * traces["t_b_k"][-1]
            ),
        }
    )
    return out
