"""1-D gas dynamics of the engine's gas path: pipes, 0-D volumes, orifices and junctions (numba).

Everything here is SI: Pa, K, kg, m, s, J, W. The network is a set of arrays (`Network`,
frozen topology and geometry) plus a mutable `NetworkState`; one explicit time step of the
whole network is the njit function `advance`, which allocates nothing. The per-cell kernels
are compiled with ``error_model="numpy"`` (no zero-divisor checks, ~5 % faster; a division by
zero, which a valid state cannot produce, gives inf/NaN instead of an exception).

Gas model
---------
Two calorically perfect ideal-gas components per cell or volume, fresh charge (f) and burned gas
(b), ``gas = [R_f, cv_f, R_b, cv_b]`` [J/(kg K)]. The burned mass fraction Y is a passive
scalar: R(Y) = R_f + Y (R_b − R_f), c_v(Y) = c_v,f + Y (c_v,b − c_v,f), γ = 1 + R/c_v,
e = c_v T (sensible, zero at 0 K, no reactions), h = c_p T.

Pipes (finite volume)
---------------------
Quasi-1-D Euler equations with area change, wall friction and wall heat transfer (docs/physics.md
§9.1). Conserved per unit volume ``q[i] = (ρ, ρu, E = ρ(e + u²/2), ρY)``, cell volume V_i (exact
frustum of the linear diameter taper), face areas A_f. Per step Δt:

* MUSCL–Hancock: van Leer limited slopes of the primitives (ρ, u, p, Y) (zero slope in the first
  and last cell of each pipe), half-step predictor of the face values with the primitive
  equations including the area terms −ρu A'/A and −γpu A'/A; first-order fallback where the
  predicted ρ or p would be ≤ 0.
* HLLC fluxes (Toro) with the left and right γ: Davis wave speeds S_L = min(u_L − a_L,
  u_R − a_R), S_R = max(u_L + a_L, u_R + a_R) with a_K = sqrt(γ_K p_K/ρ_K); each star state
  uses its own side's E, p, γ (the contact separates the two gases); the Y flux is Y_upwind ×
  mass flux.
* update  V_i Δq_i/Δt = F_{i−½}A_{i−½} − F_{i+½}A_{i+½} + S_i with the area source
  p̄_i (A_{i+½} − A_{i−½}) in the momentum equation, p̄_i = mean of the cell's two predicted
  face pressures, so a gas at rest at uniform pressure stays at rest exactly (well-balanced);
  friction −ρ 2 f u|u|/D (Fanning f, `fanning_friction_factor`) and wall heat
  4 h (T_w − T)/D (h from `pipe_nusselt`), both per unit volume, at the time-n cell state.
* Δt from `max_time_step_s`: CFL on the cells, Δt ≤ C Δx/(|u| + a), and the volumes'
  explicit-coupling limit (see there).

Connections (boundary conditions)
---------------------------------
Every pipe end belongs to exactly one connection. Pipe-end faces are solved as generalised
Riemann problems: the pipe side is connected to the face state through the exact wave curve
(rarefaction or shock) of the end cell's predicted state, sampled at the face (so a face can
also be sonic or see a supersonic cell); the other side is a quasi-steady relation:

``BC_CLOSED`` (1)
    reflective wall: u_face = 0, closed-form star pressure; no mass or energy flux.
``BC_OPEN`` (2)
    pipe end ↔ ambient (p_amb, T_amb, Y_amb in the state arrays `bc_p_amb`, `bc_t_amb`,
    `bc_y_amb`). Outflow: the face exhausts into the ambient through its own area, i.e. face
    static pressure = p_amb while subsonic, sonic face when choked. Inflow: isentropic
    acceleration from the ambient stagnation state through the effective area
    ``bc_cda_out`` (= inflow_cd · A_face, inflow_cd ≤ 1 being the optional loss: a vena
    contracta followed by a constant-pressure sudden expansion to the pipe area).
``BC_PIPE_VOLUME`` (3)
    pipe end ↔ 0-D volume, direct: the same nozzle model with C_D A = A_face both ways (the
    volume is the stagnation reservoir of inflow, and outflow exhausts into it at its
    pressure). No loss beyond the jet's kinetic energy, which becomes the volume's internal
    energy.
``BC_PIPE_VOLUME_ORIFICE`` (4)
    pipe end ↔ volume through effective areas ``bc_cda_in[c]`` (flow into the volume) and
    ``bc_cda_out[c]`` (flow out of the volume) that the caller may change every step (valves,
    throttle). Quasi-steady compressible nozzle (docs/physics.md §1.3, choked or not) from the
    upstream stagnation state to the downstream static pressure: for outflow from the pipe
    the upstream stagnation state is the face state's (p0, T0) (isentropic from the end cell's
    wave), for inflow it is the volume's (p, T); the throat area is min(C_D A, A_face); the
    flow downstream of the throat expands at constant pressure (jet) to the face.
``BC_VOLUME_VOLUME`` (5)
    volume a ↔ volume b through ``bc_cda_in`` (a → b) and ``bc_cda_out`` (b → a), the same
    nozzle law between the two volumes' stagnation states.
``BC_PIPE_PIPE`` (6)
    pipe end a ↔ pipe end b through ``bc_cda_in`` (a → b) and ``bc_cda_out`` (b → a): the
    upstream end's face (outflow, wave curve) feeds the nozzle, whose jet enters the
    downstream end at its face pressure (inflow, wave curve, same h0), solved as nested
    monotone root problems. When both areas are ≥ min(A_face,a, A_face,b) the pair is an
    internal face instead (ordinary HLLC flux between the two end cells, mass and energy
    through min(A_a, A_b)): an unblocked CMV is then a plain pipe continuation with no loss.
``BC_JUNCTION`` (7)
    one branch of a constant-pressure junction of N pipe ends (the 4-into-1). All branch faces
    share one static pressure p_J (a common sound speed level, as OpenWAM's `TCCRamificacion`
    (docs/physics.md §9.3)), found so that the branch mass fluxes sum to zero; each branch's face
    state follows from its wave curve at p_J; branches flowing into the junction mix (mass,
    energy, Y) and the mixture leaves through the other branches with the mixed stagnation
    enthalpy and Y. Mass is rescaled to sum to exactly zero, so mass, energy and burned mass
    are conserved to round-off; momentum is not (a junction takes wall forces). No storage.

0-D volumes ``vol[j] = (m [kg], U = m c_v(Y) T [J], m_b [kg])`` with ``vol_v[j]`` [m³] and
``vol_dvdt[j]`` [m³/s] set by the caller (cylinders); per step dm = Σṁ Δt,
dU = (Σ ṁ h0 − p dV/dt − Q̇) Δt with Q̇ = ``vol_q_loss_w[j]`` [W], dm_b = Σ ṁ Y Δt.
``vol_active[j] == False``: the volume is integrated elsewhere (cylinder with shut valves); it
is not updated and exchanges nothing (its pipe ends act as closed ends).
``vol_fixed[j] == True``: a reservoir whose state is held (exchanges flow, is not updated).

Sign conventions and records (per connection c, state arrays)
-------------------------------------------------------------
``bc_mdot[c]`` [kg/s], last step: positive INTO the pipe end for the one-pipe types (closed,
open, pipe–volume, orifice, junction branch); positive from volume a INTO volume b for
volume–volume; positive from pipe end a INTO pipe end b for pipe–pipe. ``bc_mass[c]``,
``bc_mass_b[c]`` [kg]: cumulative ∫ṁ dt and ∫ṁ Y_upstream dt with the same sign.
``bc_u_jet[c]`` [m/s]: throat (vena-contracta) velocity of the last step, same sign as
``bc_mdot`` (for the direct types it is the face velocity; 0 for closed ends).
``bc_p_face[c, k]`` [Pa]: face static pressure of end k (k = 0: the connection's first pipe
end, k = 1: its second) of the last step; also the warm start of the face solvers.
``face_flux[f]`` = (ṁ [kg/s], momentum [N], energy [W], burned mass [kg/s]) through face f in +x
direction (the total flux, i.e. times the face area), last step.

Pipe sides: side 0 is the end at x = 0 (the pipe's first face), side 1 the end at x = L.

Calling `advance` from your own njit code
-----------------------------------------
``advance(*net.kernel_args(), *state.kernel_args(), dt_s)`` and
``max_time_step_s(*net.kernel_args(), *state.kernel_args(), cfl)``; the argument order is
`NET_KERNEL_ARGS` followed by `STATE_KERNEL_ARGS` (tuples of the attribute names). Or pass the
two tuples whole: ``advance_packed(net_args, state_args, dt_s)``,
``max_time_step_packed(net_args, state_args, cfl)``.

Performance (one core, after compilation, measured on the 2-core development machine)
--------------------------------------------------------------------------------------
≈ 13 million cell-updates/s for a 300-cell pipe with friction and wall heat (≈ 20 million
without), i.e. 300 cells × 3000 steps ≈ 0.07 s; ≈ 8 million/s (≈ 33 µs per step) for an
engine-like network of 279 cells with 30 connections, all eight valves open, a junction and
four orifice CMVs (each face solve takes ≈ 3–4 residual evaluations, warm-started with the
last step's face pressure and residual slope). To measure::

    net, st = ...; run_until(net, st, 1e-4)              # compile and warm up
    t0 = time.perf_counter(); n = run_until(net, st, st.t_s + 0.02)
    print(net.n_cells * n / (time.perf_counter() - t0), "cell-updates/s")

numba reference counting. Every array a compiled function receives is reference counted
(an atomic increment and decrement of its meminfo, ~20 cycles each, that also serialise the
pipeline), and numba's pruning pass leaves most of those pairs in functions with loops and
branches. In the engine that was ~40 % of the CPU time (perf: ~600 pairs per step from the
per-cell and per-face helpers, the face solvers and the argument tuples). So the per-cell and
per-face helpers are ``inline="always"`` (no call, one body), the network step's building
blocks are called with their arrays by name (a Python call of more than 30 arguments is
compiled as ``*args``, which numba cannot inline: `_engine_kernel.run_to_event` therefore
calls the blocks of `advance` itself), and the kernels that only read and write arrays they are
given, never allocate (`_connections` here, `_engine_kernel.run_to_event`, the two-zone RK4's
helpers), are compiled with ``_nrt=False``: numba's (private, long-standing) flag for code
without its runtime, where arrays are plain views and nothing is counted. A kernel with that
flag that tried to allocate would fail to compile, loudly. The outputs are unchanged to the
last printed digit (`benchmarks/bench_sim.py` prints them against the code before).

Checked against (tests/sim/test_gasdyn.py, test_pipes.py, test_boundaries.py): the Sod shock tube
against the exact Riemann solution (:mod:`enginecal.sim.riemann`); round-off conservation of mass
and energy in closed pipes and in a closed network of every connection type; an open–closed
pipe ringing at c/(4L); orifice flows against the compressible-flow formula (choked and
unchoked, volumes and pipes); junction mass balance and common pressure; rest at uniform
pressure with area change; laminar friction against Hagen–Poiseuille and turbulent friction
against Colebrook–White; a steady heated pipe against its energy balance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from enginecal.physics.turbulence import SUTHERLAND_C1_PA_S_PER_SQRT_K, SUTHERLAND_S_K
from enginecal.physics.valves import orifice_mass_flow_kg_per_s

#: Sources (relative to the enginecal package) whose numba functions and constants this
#: module's compiled kernels (advance, max_time_step_s) inline. numba's ``cache=True`` keys
#: a cached kernel on its own file's contents only: after an edit of one of these alone it
#: would load the stale kernel. ``NUMBA_DEPENDENCY_SHA256`` is their hash
#: (`enginecal.cache.numba_dependency_hash`); tests/sim/test_kernel_caches.py fails until it
#: is updated (``python scripts/update_numba_hashes.py``), and updating it (an edit of this
#: file) makes numba compile afresh.
NUMBA_DEPENDENCIES = ("constants.py", "physics/turbulence.py", "physics/valves.py")
NUMBA_DEPENDENCY_SHA256 = "836fbdaf359743a68e24e86ebaa05f3c29d04f2db257b1042c9d690389ed846f"

# --------------------------------------------------------------------------------------------
# Constants
# --------------------------------------------------------------------------------------------

BC_CLOSED = 1
BC_OPEN = 2
BC_PIPE_VOLUME = 3
BC_PIPE_VOLUME_ORIFICE = 4
BC_VOLUME_VOLUME = 5
BC_PIPE_PIPE = 6
BC_JUNCTION = 7

#: Heat-transfer kinds of a pipe (docs/physics.md §9.1 table; OpenWAM
#: `CalculaCoeficientePeliculaInterior`).
HEAT_NONE = 0
HEAT_INTAKE = 1  # Nu = 0.0694 Re^0.75 (Depcik–Assanis), intake pipe / port
HEAT_EXHAUST_PORT = 2  # Nu = 0.1 Re^0.8 Pr (μ/μ_w)^0.14 (Caton + M. Reyes)
HEAT_EXHAUST_PIPE = 3  # Nu = 1.6 Re^0.4 · C_turb (M. Reyes); C_turb = the pipe's heat_mult
HEAT_KINDS = {
    "none": HEAT_NONE,
    "intake": HEAT_INTAKE,
    "exhaust_port": HEAT_EXHAUST_PORT,
    "exhaust_pipe": HEAT_EXHAUST_PIPE,
}

#: Prandtl number of the pipe gas (docs/physics.md §9.1, OpenWAM k = μ c_p / 0.709) [-].
PRANDTL = 0.709
#: Reynolds number below which the Fanning factor is laminar, f = 16/Re [-].
RE_LAMINAR = 2000.0
_LOG10_574 = math.log10(5.74)
_INV_LN10 = 1.0 / math.log(10.0)
#: Factor F on the explicit-coupling time-step limit of an orifice between two volumes (see
#: `max_time_step_s`): near Δp = 0 the explicit orifice flow ~ sqrt(Δp) settles into a ±δp
#: limit cycle with δp/p ≈ (γ/2)(F cfl V/V_eff)² ≤ 2γ (F cfl)², i.e. ≤ 1e-4 at cfl = 0.8.
VOLUME_ORIFICE_DT_FACTOR = 0.0075

#: Names of the `Network` arrays passed to the kernels, in order.
NET_KERNEL_ARGS = (
    "gas",
    "pipe_cell0",
    "pipe_ncell",
    "pipe_face0",
    "pipe_dx_m",
    "pipe_t_wall_k",
    "pipe_heat_kind",
    "pipe_heat_mult",
    "pipe_friction_mult",
    "pipe_roughness_m",
    "cell_dia_m",
    "cell_vol_m3",
    "face_area_m2",
    "bc_type",
    "bc_pipe",
    "bc_side",
    "bc_vol",
    "jn_first",
    "jn_count",
    "jn_conn",
)
#: Names of the `NetworkState` arrays passed to the kernels, in order (w … rc are scratch;
#: bc_slope holds the face solvers' warm-start slopes, bc_p_prev the face pressures of the
#: step before the last, for their extrapolated start). The order is fixed: new arrays are
#: only ever appended.
STATE_KERNEL_ARGS = (
    "q",
    "vol",
    "vol_v",
    "vol_dvdt",
    "vol_active",
    "vol_fixed",
    "vol_q_loss_w",
    "bc_cda_in",
    "bc_cda_out",
    "bc_p_amb",
    "bc_t_amb",
    "bc_y_amb",
    "bc_mdot",
    "bc_mass",
    "bc_mass_b",
    "bc_u_jet",
    "bc_p_face",
    "face_flux",
    "time_s",
    "w",
    "wl",
    "wr",
    "vol_acc",
    "work",
    "rc",
    "bc_slope",
    "cell_wall",
    "wall_age",
    "bc_p_prev",
)
_SCRATCH = ("w", "wl", "wr", "vol_acc", "work", "rc")
#: The wall terms' transcendental parts (viscosity, turbulent friction factor, Nusselt number)
#: are refreshed every this many steps and held in between (`_update_cells`); the terms
#: themselves follow ρ, u and T every step. At 4 against 1, the settled engine outputs of 13
#: sample points moved by ≤ 0.04 % (BMEP) and ≤ 0.42 % (NOx), and the points ran 1.12× faster
#: (docs/physics.md §16.5).
WALL_REFRESH_STEPS = 4
N_WORK_COLS = 17


def default_gas() -> np.ndarray:
    """Default ``gas = [R_f, cv_f, R_b, cv_b]`` [J/(kg K)] for a stoichiometric gasoline engine.

    Fresh charge: stoichiometric iso-octane vapour–air, R_f = 273.8 J/(kg K), γ_f = 1.355 (at
    300 K); burned gas: its frozen complete-combustion products, R_b = 289.6 J/(kg K),
    γ_b = 1.30 (at ≈ 900 K, a typical exhaust temperature); c_v = R/(γ − 1). Computed with
    :class:`enginecal.physics.thermo.UnburnedMixture` (NASA-7 data); calorically perfect here,
    so the temperature dependence of γ is frozen at these values.

    Checked against: `UnburnedMixture(1.0, 0.0)` and `UnburnedMixture(1.0, 0.999)` (R within
    0.1 %, γ at 300 K and 900 K within 0.5 %).
    """
    r_f, g_f = 273.8, 1.355
    r_b, g_b = 289.6, 1.30
    return np.array([r_f, r_f / (g_f - 1.0), r_b, r_b / (g_b - 1.0)])


def perfect_gas(r_j_per_kg_k: float, gamma: float) -> np.ndarray:
    """``gas`` array of a single calorically perfect gas (both components equal) [J/(kg K)].

    r_j_per_kg_k: gas constant [J/(kg K)]; gamma: ratio of specific heats [-] (e.g. air:
    287.05, 1.4).
    """
    cv = r_j_per_kg_k / (gamma - 1.0)
    return np.array([r_j_per_kg_k, cv, r_j_per_kg_k, cv])


# --------------------------------------------------------------------------------------------
# Scalar physics kernels
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _r_cv(gas, y):
    """Gas constant and c_v [J/(kg K)] of a fresh/burned mixture with burned fraction y."""
    return gas[0] + y * (gas[2] - gas[0]), gas[1] + y * (gas[3] - gas[1])


@njit(cache=True, error_model="numpy")
def _mu_sutherland(t):
    """Sutherland viscosity [Pa s], the formula of `sutherland_viscosity_pa_s` without pow."""
    return SUTHERLAND_C1_PA_S_PER_SQRT_K * t * math.sqrt(t) / (t + SUTHERLAND_S_K)


@njit(cache=True, error_model="numpy")
def _fanning(re, ln_re, rel_roughness):
    """Fanning factor for Re > 0; ln_re = ln(Re) is only used for Re ≥ RE_LAMINAR."""
    if re < RE_LAMINAR:
        return 16.0 / re
    if rel_roughness > 0.0:
        lg = math.log10(rel_roughness / 3.7 + 5.74 * math.exp(-0.9 * ln_re))
    else:  # smooth: log10(5.74 Re^-0.9) = log10(5.74) − 0.9 log10(Re)
        lg = _LOG10_574 - 0.9 * _INV_LN10 * ln_re
    return 0.0625 / (lg * lg)


@njit(cache=True)
def fanning_friction_factor(re, rel_roughness):
    """Fanning friction factor f [-] of a pipe: 16/Re laminar, Swamee–Jain turbulent.

    re: Reynolds number ρ|u|D/μ [-]; rel_roughness: ε/D [-]. Laminar (Re < 2000): f = 16/Re,
    the Fanning value (OpenWAM's `TTubo::Colebrook` uses 32/Re, which docs/physics.md §9.1 flags:
    32/Re is twice the Fanning and half the Darcy laminar factor). Turbulent (Re ≥ 2000): the
    Swamee–Jain explicit Colebrook form written as a Fanning factor,
    f = 0.0625/[log10(ε/(3.7D) + 5.74/Re^0.9)]² (docs/physics.md §9.1, [S7]). Re ≤ 0 returns 0.
    The wall shear stress is τ_w = f ρu²/2, the pressure gradient of steady flow
    dp/dx = −2 f ρ u|u|/D.

    Checked against: Hagen–Poiseuille (16/Re gives dp/dx = 32 μ ū/D² exactly) and the implicit
    Colebrook–White equation 1/sqrt(4f) = −2 log10(ε/(3.7D) + 2.51/(Re sqrt(4f))) within
    1.5 % for 5e3 ≤ Re ≤ 1e8, 0 ≤ ε/D ≤ 0.01.
    """
    if re <= 0.0:
        return 0.0
    return _fanning(re, math.log(re), rel_roughness)


@njit(cache=True, error_model="numpy")
def _nusselt(kind, re, ln_re, ln_mu_ratio):
    """Nusselt number for Re > 0; ln_re, ln_mu_ratio only used by the exhaust kinds."""
    if kind == HEAT_INTAKE:  # Re^0.75 = sqrt(Re) · Re^0.25
        sr = math.sqrt(re)
        return 0.0694 * sr * math.sqrt(sr)
    if kind == HEAT_EXHAUST_PORT:
        return 0.1 * PRANDTL * math.exp(0.8 * ln_re + 0.14 * ln_mu_ratio)
    if kind == HEAT_EXHAUST_PIPE:
        return 1.6 * math.exp(0.4 * ln_re)
    return 0.0


@njit(cache=True)
def pipe_nusselt(kind, re, mu_ratio):
    """Nusselt number of pipe wall heat transfer [-] (docs/physics.md §9.1 table, OpenWAM [S7]).

    kind: HEAT_INTAKE (1) Nu = 0.0694 Re^0.75; HEAT_EXHAUST_PORT (2) Nu = 0.1 Re^0.8 Pr
    (μ/μ_w)^0.14 with Pr = 0.709; HEAT_EXHAUST_PIPE (3) Nu = 1.6 Re^0.4 (times C_turb, applied by
    the caller as the pipe's heat multiplier); anything else 0. re: Reynolds number [-];
    mu_ratio: μ(T_gas)/μ(T_wall) [-] (kind 2 only). Re ≤ 0 returns 0. The coefficient is
    h = Nu k/D with k = μ c_p/Pr; the wall heat flux into the gas per unit volume 4 h (T_w − T)/D.

    Checked against: the three correlations evaluated by hand at Re = 1e4 and 1e5.
    """
    if re <= 0.0 or mu_ratio <= 0.0:
        return 0.0
    return _nusselt(kind, re, math.log(re), math.log(mu_ratio))


def steady_heated_pipe_temperature_k(x_m, mdot_kg_per_s: float, t_in_k: float, t_wall_k: float,
                                     diameter_m: float, heat_mult: float = 1.0):
    """Gas temperature [K] at x_m [m] along a pipe in steady flow with HEAT_INTAKE wall heat.

    The steady energy balance of the kernel's wall-heat source (`_update_cells`: per unit
    volume (4/Pr)·hm·Nu·μ·c_p·(T_w − T)/D², Nu = 0.0694 Re^0.75, Re = 4ṁ/(πDμ)) with the
    convection ṁ c_p dT/dx gives the exponential approach T(x) = T_w − (T_w − T_in)·e^(−x/λ),
    λ = Pr·ṁ / (π·hm·Nu·μ) [m] (c_p cancels; μ and Nu are taken at T_in, which moves λ by
    < 1 % for a 20 K rise). Kinetic energy and friction heating are left out (Mach < 0.1 in an
    inlet duct). mdot_kg_per_s ≤ 0 returns t_in_k.

    Checked against the finite-volume kernel (a heated pipe between two reservoirs run to its
    steady state, tests/sim/test_pipes.py).
    """
    x = np.asarray(x_m, dtype=float)
    if mdot_kg_per_s <= 0.0 or heat_mult <= 0.0:
        return np.full_like(x, t_in_k) if x.ndim else float(t_in_k)
    mu = _mu_sutherland(float(t_in_k))
    re = 4.0 * mdot_kg_per_s / (math.pi * diameter_m * mu)
    nu = pipe_nusselt(HEAT_INTAKE, re, 1.0)
    lam = PRANDTL * mdot_kg_per_s / (math.pi * heat_mult * nu * mu)
    t = t_wall_k - (t_wall_k - t_in_k) * np.exp(-x / lam)
    return t if x.ndim else float(t)


@njit(cache=True, inline="always")
def hllc_flux(rl, ul, pl, yl, rr, ur, pr, yr, gas, out):
    """HLLC flux per unit area of the two-component Euler equations, written into out[0:4].

    Left/right primitives ρ [kg/m³], u [m/s], p [Pa], Y [-]; gas = [R_f, cv_f, R_b, cv_b]. Out:
    (mass [kg/(m² s)], momentum [Pa], energy [W/m²], burned mass [kg/(m² s)]). Each side's γ
    from its own Y; Davis wave-speed estimates; star states per Toro (10.39) with the side's
    own E and p; the burned-mass flux is Y_upwind times the mass flux.

    Checked against: consistency F(U, U) = physical flux; a stationary contact (equal p, u = 0,
    different ρ, Y) gives exactly zero mass and energy flux and momentum flux p; the Sod
    problem against the exact solution (through `advance`).
    """
    r_l, cv_l = _r_cv(gas, yl)
    r_r, cv_r = _r_cv(gas, yr)
    _hllc(rl, ul, pl, yl, 1.0 + r_l / cv_l, rr, ur, pr, yr, 1.0 + r_r / cv_r, out)


@njit(cache=True, error_model="numpy", inline="always")
def _hllc(rl, ul, pl, yl, gl, rr, ur, pr, yr, gr, out):
    """`hllc_flux` with the two ratios of specific heats gl, gr given."""
    al = math.sqrt(gl * pl / rl)
    ar = math.sqrt(gr * pr / rr)
    el = pl / (gl - 1.0) + 0.5 * rl * ul * ul
    er = pr / (gr - 1.0) + 0.5 * rr * ur * ur
    sl = min(ul - al, ur - ar)
    sr = max(ul + al, ur + ar)
    if sl >= 0.0:
        m = rl * ul
        out[0] = m
        out[1] = m * ul + pl
        out[2] = ul * (el + pl)
        out[3] = m * yl
        return
    if sr <= 0.0:
        m = rr * ur
        out[0] = m
        out[1] = m * ur + pr
        out[2] = ur * (er + pr)
        out[3] = m * yr
        return
    dl = rl * (sl - ul)
    dr = rr * (sr - ur)
    ss = (pr - pl + ul * dl - ur * dr) / (dl - dr)
    if ss >= 0.0:
        fac = dl / (sl - ss)  # ρ*_L
        dfac = rl * (ss - ul) / (sl - ss)  # ρ*_L − ρ_L, exact zero for a contact at rest
        m = rl * ul + sl * dfac
        out[0] = m
        out[1] = rl * ul * ul + pl + sl * (rl * (ss - ul) + dfac * ss)
        out[2] = ul * (el + pl) + sl * (
            dfac / rl * el + fac * (ss - ul) * (ss + pl / dl)
        )
        out[3] = m * yl
    else:
        fac = dr / (sr - ss)
        dfac = rr * (ss - ur) / (sr - ss)
        m = rr * ur + sr * dfac
        out[0] = m
        out[1] = rr * ur * ur + pr + sr * (rr * (ss - ur) + dfac * ss)
        out[2] = ur * (er + pr) + sr * (
            dfac / rr * er + fac * (ss - ur) * (ss + pr / dr)
        )
        out[3] = m * yr


@njit(cache=True)
def _closed_star_pressure(rho, u, p, a, g):
    """Face pressure at a reflective wall; u is the velocity towards the wall [m/s].

    Exact Riemann solution of the mirrored state: rarefaction (u < 0) closed form, shock
    (u > 0) from the quadratic A x² − u² x − u²(p + B) = 0 for x = p* − p.
    """
    if u <= 0.0:
        base = 1.0 + 0.5 * (g - 1.0) * u / a
        if base <= 0.0:
            return 0.0
        return p * base ** (2.0 * g / (g - 1.0))
    ac = 2.0 / ((g + 1.0) * rho)
    bc = (g - 1.0) / (g + 1.0) * p
    u2 = u * u
    x = (u2 + math.sqrt(u2 * u2 + 4.0 * ac * u2 * (p + bc))) / (2.0 * ac)
    return p + x


@njit(cache=True)
def _end_wave(p, rho, u, pc, a, g):
    """Pipe-side wave of an end face at star pressure p, in the outward frame.

    rho, u, pc, a, g: the end cell's (predicted) state, u positive towards the face.
    Returns (u_star, rho_f, u_f, p_f): u_star = contact velocity; for u_star ≥ 0 the face holds
    pipe gas in the sampled state (star region, sonic point of a fan, or the undisturbed cell
    when the wave is swept out); for u_star < 0 the face holds the other side's gas
    (rho_f = 0 returned), u_f = u_star, p_f = p.
    """
    if p <= pc:
        lnr = math.log(p / pc)
        prz = math.exp(0.5 * (g - 1.0) / g * lnr)
        us = u - 2.0 * a / (g - 1.0) * (prz - 1.0)
        if us < 0.0:
            return us, 0.0, us, p
        if u - a >= 0.0:
            return us, rho, u, pc
        if us - a * prz <= 0.0:
            return us, rho * p / (pc * prz * prz), us, p  # ρ (p/p_c)^(1/γ)
        uf = 2.0 / (g + 1.0) * (a + 0.5 * (g - 1.0) * u)
        lr = math.log(uf / a)
        return us, rho * math.exp(2.0 / (g - 1.0) * lr), uf, pc * math.exp(
            2.0 * g / (g - 1.0) * lr
        )
    ac = 2.0 / ((g + 1.0) * rho)
    bc = (g - 1.0) / (g + 1.0) * pc
    us = u - (p - pc) * math.sqrt(ac / (p + bc))
    if us < 0.0:
        return us, 0.0, us, p
    pr = p / pc
    if u - a * math.sqrt(0.5 * (g + 1.0) / g * pr + 0.5 * (g - 1.0) / g) >= 0.0:
        return us, rho, u, pc
    g1 = (g - 1.0) / (g + 1.0)
    return us, rho * (pr + g1) / (g1 * pr + 1.0), us, p


@njit(cache=True)
def _nozzle_s(p_d, pf, tf, t0, g):
    """s = (p_d/p0)^((γ−1)/γ) for a gas at static (pf, tf) with stagnation temperature t0."""
    return math.exp((g - 1.0) / g * math.log(p_d / pf)) * tf / t0


@njit(cache=True)
def _nozzle_flow(a_t, p_d, pf, tf, t0, g, r):
    """Isentropic nozzle mass flow [kg/s] (docs/physics.md §1.3) from a gas at static pressure pf
    [Pa], static temperature tf [K] and stagnation temperature t0 [K] (pf = p0, tf = t0 for a
    reservoir) through the throat area a_t [m²] to the static pressure p_d [Pa].

    With s = (p_d/p0)^((γ−1)/γ) = T_throat/T0 the unchoked flow is
    ṁ = a_t p_d/(s R) sqrt(2 c_p (1 − s)/T0) (the same as C_D A p0/sqrt(R T0) sqrt(2γ/(γ−1)
    (pr^(2/γ) − pr^((γ+1)/γ))), one log and one exp); choked for s ≤ 2/(γ+1) (pr ≤ pr*).
    Returns 0 for p_d ≥ p0 or a_t ≤ 0.
    """
    if a_t <= 0.0:
        return 0.0
    s = _nozzle_s(p_d, pf, tf, t0, g)
    if s >= 1.0:
        return 0.0
    if s <= 2.0 / (g + 1.0):
        p0 = pf * math.exp(g / (g - 1.0) * math.log(t0 / tf))
        return orifice_mass_flow_kg_per_s(a_t, p0, t0, 0.0, g, r)
    cp = g * r / (g - 1.0)
    return a_t * p_d / (s * r) * math.sqrt(2.0 * cp * (1.0 - s) / t0)


@njit(cache=True)
def _throat_velocity(p_d, pf, tf, t0, g, r):
    """Isentropic throat velocity [m/s] of `_nozzle_flow`'s nozzle, sonic when choked."""
    if p_d <= 0.0:
        s = 2.0 / (g + 1.0)
    else:
        s = max(_nozzle_s(p_d, pf, tf, t0, g), 2.0 / (g + 1.0))
    if s >= 1.0:
        return 0.0
    return math.sqrt(2.0 * g * r / (g - 1.0) * t0 * (1.0 - s))


# --------------------------------------------------------------------------------------------
# Reverse-communication root finder for non-increasing scalar functions
# --------------------------------------------------------------------------------------------
# rc[k, :] = lo, r_lo, hi, r_hi, has_lo, has_hi, x_prev, r_prev, has_prev, step, iter, side,
#            x_min, x_max, n_eval (cumulative count of residual evaluations, never reset),
#            slope guess for the first step, the point before x_prev
(_LO, _RLO, _HI, _RHI, _HLO, _HHI, _XP, _RP, _HP, _STEP, _IT, _SIDE, _XMIN, _XMAX, _NEVAL,
 _SLOPE, _XQ, _RQ) = range(18)
N_RC_COLS = 18
_MAX_IT = 80
#: Relative tolerance of the face solvers on the pressure, and on φ(ṁ)/(ρ a A)² (squared
#: mass-flux residuals); conservation does not depend on them (the same flux is applied to
#: both sides), only the accuracy of the face state does.
_XTOL = 1e-10
_RTOL = 1e-20
#: Residuals below this fraction of their terms are round-off: converged.
_ROUND = 1e-13


@njit(cache=True, inline="always")
def _rc_init(rc, k, step, x_min, x_max, slope):
    """Start a search; slope < 0: dr/dx estimate (e.g. the last step's) for a first Newton step."""
    for j in range(N_RC_COLS):
        if j != _NEVAL:
            rc[k, j] = 0.0
    rc[k, _STEP] = step
    rc[k, _SIDE] = -1.0
    rc[k, _XMIN] = x_min
    rc[k, _XMAX] = x_max
    rc[k, _SLOPE] = slope


@njit(cache=True, inline="always")
def _rc_slope(rc, k):
    """Secant slope dr/dx through the last two evaluated points (0 if unavailable)."""
    dx = rc[k, _XP] - rc[k, _XQ]
    if rc[k, _IT] < 2.0 or dx == 0.0:
        return 0.0
    return (rc[k, _RP] - rc[k, _RQ]) / dx


@njit(cache=True, inline="always")
def _rc_next(rc, k, x, r, xtol, rtol):
    """One step of a safeguarded secant / Illinois search for r(x) = 0, r non-increasing in x.

    Returns (x_next, done). When done, x (the point just evaluated) is the answer, so the
    caller's buffered evaluation at x is the final state. Before a sign change is found the
    secant step is taken when it points the right way (and at most doubles or halves x),
    otherwise a geometric step that grows tenfold each time; once bracketed, the secant step
    when it stays inside the bracket, else Illinois false position, else bisection.
    """
    it = rc[k, _IT] + 1.0
    rc[k, _IT] = it
    rc[k, _NEVAL] += 1.0
    if abs(r) <= rtol or it >= _MAX_IT:
        return x, True
    if r > 0.0:
        rc[k, _LO] = x
        rc[k, _RLO] = r
        rc[k, _HLO] = 1.0
        side = 0.0
    else:
        rc[k, _HI] = x
        rc[k, _RHI] = r
        rc[k, _HHI] = 1.0
        side = 1.0
    xs = math.nan
    if rc[k, _HP] > 0.0 and r != rc[k, _RP]:
        xp = rc[k, _XP]
        xs = x - r * (x - xp) / (r - rc[k, _RP])
    elif rc[k, _HP] == 0.0 and rc[k, _SLOPE] < 0.0:
        xs = x - r / rc[k, _SLOPE]
    rc[k, _XQ] = rc[k, _XP]
    rc[k, _RQ] = rc[k, _RP]
    rc[k, _XP] = x
    rc[k, _RP] = r
    rc[k, _HP] = 1.0
    if rc[k, _HLO] > 0.0 and rc[k, _HHI] > 0.0:
        lo = rc[k, _LO]
        hi = rc[k, _HI]
        if side == rc[k, _SIDE]:  # Illinois: the same end moved twice, halve the other's r
            if side == 0.0:
                rc[k, _RHI] *= 0.5
            else:
                rc[k, _RLO] *= 0.5
        rc[k, _SIDE] = side
        a = min(lo, hi)
        b = max(lo, hi)
        if xs >= a and xs <= b:
            xn = xs
        else:
            rlo = rc[k, _RLO]
            rhi = rc[k, _RHI]
            xn = lo + rlo * (hi - lo) / (rlo - rhi)
            if not (xn > a and xn < b):
                xn = 0.5 * (a + b)
        if abs(xn - x) <= xtol * abs(x) or b - a <= xtol * abs(x):
            return x, True
        return xn, False
    step = rc[k, _STEP]
    if r > 0.0:
        if xs > x and xs <= 2.0 * x:
            xn = xs
        else:
            xn = x * (1.0 + step)
            rc[k, _STEP] = min(step * 10.0, 1.0)
        if xn > rc[k, _XMAX]:
            xn = 0.5 * (x + rc[k, _XMAX])
    else:
        if xs < x and xs >= 0.5 * x:
            xn = xs
        else:
            xn = x / (1.0 + step)
            rc[k, _STEP] = min(step * 10.0, 1.0)
        if xn < rc[k, _XMIN]:
            xn = 0.5 * (x + rc[k, _XMIN])
    if abs(xn - x) <= xtol * abs(x):
        return x, True
    return xn, False


# --------------------------------------------------------------------------------------------
# Boundary kernels (outward frame)
# --------------------------------------------------------------------------------------------
# work row layout (one pipe end): inputs 0..8, outputs 9..16
_W_RHO, _W_U, _W_P, _W_A, _W_G, _W_R, _W_CP, _W_Y, _W_AF = range(9)
_W_MD, _W_UF, _W_PF, _W_H0, _W_YF, _W_TF, _W_T0, _W_FLAG = range(9, 17)


@njit(cache=True, inline="always")
def _load_end(work, row, rho, u_out, p, y, gas, area):
    r, cv = _r_cv(gas, y)
    g = 1.0 + r / cv
    work[row, _W_RHO] = rho
    work[row, _W_U] = u_out
    work[row, _W_P] = p
    work[row, _W_A] = math.sqrt(g * p / rho)
    work[row, _W_G] = g
    work[row, _W_R] = r
    work[row, _W_CP] = r + cv
    work[row, _W_Y] = y
    work[row, _W_AF] = area


@njit(cache=True, inline="always")
def _outflow_face(work, row, p):
    """Evaluate the outflow face of end `row` at star pressure p; returns u_star.

    For u_star ≥ 0 stores ṁ_out, u_f, p_f, h0, Y, T_f, T0 of the face (pipe gas).
    """
    us, rf, uf, pf = _end_wave(p, work[row, _W_RHO], work[row, _W_U], work[row, _W_P],
                               work[row, _W_A], work[row, _W_G])
    if us >= 0.0:
        cp = work[row, _W_CP]
        tf = pf / (rf * work[row, _W_R])
        t0 = tf + 0.5 * uf * uf / cp
        work[row, _W_MD] = rf * uf * work[row, _W_AF]
        work[row, _W_UF] = uf
        work[row, _W_PF] = pf
        work[row, _W_H0] = cp * t0
        work[row, _W_YF] = work[row, _W_Y]
        work[row, _W_TF] = tf
        work[row, _W_T0] = t0
    return us


@njit(cache=True, inline="always")
def _inflow_face(work, row, us, p, t0, r, cp, y):
    """Store the inflow face of end `row`: gas (t0, r, cp, y) at pressure p, velocity us < 0."""
    tf = t0 - 0.5 * us * us / cp
    tmin = 0.05 * t0
    if tf < tmin:
        tf = tmin
    md = p / (r * tf) * us * work[row, _W_AF]
    work[row, _W_MD] = md
    work[row, _W_UF] = us
    work[row, _W_PF] = p
    work[row, _W_H0] = cp * t0
    work[row, _W_YF] = y
    work[row, _W_TF] = tf
    work[row, _W_T0] = t0
    return md


@njit(cache=True)
def _sq(m):
    """m|m|: a monotone map that makes the orifice residuals smooth near zero flow."""
    return m * abs(m)


@njit(cache=True, inline="always")
def _solve_reservoir(work, rc, p_guess, a_out, a_in, p_r, t_r, g_r, r_r, cp_r, y_r, slope):
    """Face of a pipe end (work row 0) on a reservoir (p_r, t_r, gas g_r, r_r, cp_r, y_r).

    a_out: throat area for outflow from the pipe into the reservoir, a_in: for inflow [m²]
    (both already clipped to the face area). Unknown: the face pressure; residual
    φ(ṁ_face) − φ(ṁ_nozzle) with φ(m) = m|m| (same root and monotonicity as ṁ_face − ṁ_nozzle,
    but smooth where the nozzle law has its square-root singularity at zero flow). ṁ_nozzle is
    the two-way nozzle flow between the face and the reservoir, whichever the face branch, so
    the residual stays continuous (and nonzero) where the contact velocity changes sign.
    Result in work row 0 outputs; returns the jet (throat) velocity, positive outward.
    """
    g = work[0, _W_G]
    r = work[0, _W_R]
    scale = work[0, _W_RHO] * work[0, _W_A] * work[0, _W_AF]
    x = p_guess
    if not (x > 0.0):
        x = work[0, _W_P]
    _rc_init(rc, 0, 1e-6, 1e-6 * min(work[0, _W_P], p_r), math.inf, slope)
    t_c = work[0, _W_P] / (work[0, _W_RHO] * r)
    for _ in range(_MAX_IT + 2):
        us = _outflow_face(work, 0, x)
        if us >= 0.0:
            f1 = _sq(work[0, _W_MD])
            m_n = _nozzle_flow(a_out, p_r, work[0, _W_PF], work[0, _W_TF], work[0, _W_T0], g, r)
            if m_n == 0.0:  # p_r ≥ the face's p0: the nozzle would flow into the pipe
                m_n = -_nozzle_flow(a_in, work[0, _W_PF], p_r, t_r, t_r, g_r, r_r)
        else:
            f1 = _sq(_inflow_face(work, 0, us, x, t_r, r_r, cp_r, y_r))
            m_n = -_nozzle_flow(a_in, x, p_r, t_r, t_r, g_r, r_r)
            if m_n == 0.0:  # p ≥ p_r: the nozzle would flow out of the pipe
                m_n = _nozzle_flow(a_out, p_r, x, t_c, t_c, g, r)
        f2 = _sq(m_n)
        tol = max(_RTOL * scale * scale, _ROUND * (abs(f1) + abs(f2)))
        xn, done = _rc_next(rc, 0, x, f1 - f2, _XTOL, tol)
        if done:
            break
        x = xn
    if work[0, _W_MD] >= 0.0:
        return _throat_velocity(p_r, work[0, _W_PF], work[0, _W_TF], work[0, _W_T0], g, r)
    return -_throat_velocity(work[0, _W_PF], p_r, t_r, t_r, g_r, r_r)


@njit(cache=True, inline="always")
def _closed_face(work, row):
    """Reflective wall at end `row`: zero flux, closed-form face pressure."""
    pf = _closed_star_pressure(
        work[row, _W_RHO], work[row, _W_U], work[row, _W_P], work[row, _W_A], work[row, _W_G]
    )
    work[row, _W_MD] = 0.0
    work[row, _W_UF] = 0.0
    work[row, _W_PF] = pf
    work[row, _W_H0] = 0.0
    work[row, _W_YF] = work[row, _W_Y]
    return pf


@njit(cache=True, inline="always")
def _downstream_pressure(work, rc, row, md, t0, r, cp, y, p_guess, p_stop, slope):
    """Face pressure of end `row` receiving the jet ṁ = md ≥ 0 with stagnation t0 (gas r, cp, y)."""
    scale = work[row, _W_RHO] * work[row, _W_A] * work[row, _W_AF]
    x = p_guess
    if not (x > p_stop):
        x = p_stop * (1.0 + 1e-6)
    _rc_init(rc, 1, 1e-6, p_stop, math.inf, slope)
    rho = work[row, _W_RHO]
    g = work[row, _W_G]
    for _ in range(_MAX_IT + 2):
        us, _rf, _uf, _pf = _end_wave(
            x, rho, work[row, _W_U], work[row, _W_P], work[row, _W_A], g
        )
        if us < 0.0:
            m_in = _inflow_face(work, row, us, x, t0, r, cp, y)
        else:
            m_in = rho * us * work[row, _W_AF]
            work[row, _W_MD] = 0.0
            work[row, _W_UF] = 0.0
            work[row, _W_PF] = x
            work[row, _W_H0] = cp * t0
            work[row, _W_YF] = y
        tol = max(math.sqrt(_RTOL) * scale, _ROUND * abs(md))
        xn, done = _rc_next(rc, 1, x, md + m_in, _XTOL, tol)
        if done:
            break
        x = xn
    return x


@njit(cache=True, inline="always")
def _solve_pipe_pipe(work, rc, up, dn, a_t, p_guess_up, p_guess_dn, slope):
    """Orifice between two pipe ends, flow from end `up` to end `dn` (work rows).

    Outer unknown: the upstream face pressure (outflow face → ṁ, T0); inner: the downstream
    face pressure receiving ṁ at constant h0; residual φ(ṁ) − φ(nozzle(a_t, upstream face,
    p_dn)), φ(m) = m|m|. Returns the jet velocity (≥ 0).
    """
    p_stop_up = _closed_star_pressure(
        work[up, _W_RHO], work[up, _W_U], work[up, _W_P], work[up, _W_A], work[up, _W_G]
    )
    p_stop_dn = _closed_star_pressure(
        work[dn, _W_RHO], work[dn, _W_U], work[dn, _W_P], work[dn, _W_A], work[dn, _W_G]
    )
    g = work[up, _W_G]
    r = work[up, _W_R]
    cp = work[up, _W_CP]
    y = work[up, _W_Y]
    scale = work[up, _W_RHO] * work[up, _W_A] * work[up, _W_AF]
    x = p_guess_up
    if not (x > 0.0 and x < p_stop_up):
        x = p_stop_up * (1.0 - 1e-6)
    p_dn = p_guess_dn
    # rc row 2 for the outer search (row 1 is used by the inner one)
    _rc_init(rc, 2, 1e-6, 1e-6 * p_stop_up, p_stop_up, slope[0])
    inner_slope = slope[1]
    for _ in range(_MAX_IT + 2):
        us = _outflow_face(work, up, x)
        if us >= 0.0:
            md = work[up, _W_MD]
            p_dn = _downstream_pressure(
                work, rc, dn, md, work[up, _W_T0], r, cp, y, p_dn, p_stop_dn, inner_slope
            )
            s_in = _rc_slope(rc, 1)
            if s_in < 0.0:
                inner_slope = s_in
            f1 = _sq(md)
            f2 = _sq(_nozzle_flow(a_t, p_dn, work[up, _W_PF], work[up, _W_TF], work[up, _W_T0],
                                  g, r))
        else:
            f1 = -_sq(work[up, _W_RHO] * us * work[up, _W_AF])
            f2 = 0.0
        tol = max(_RTOL * scale * scale, _ROUND * (abs(f1) + abs(f2)))
        xn, done = _rc_next(rc, 2, x, f1 - f2, _XTOL, tol)
        if done:
            break
        x = xn
    s_out = _rc_slope(rc, 2)
    if s_out < 0.0:
        slope[0] = s_out
    slope[1] = inner_slope
    return _throat_velocity(work[dn, _W_PF], work[up, _W_PF], work[up, _W_TF], work[up, _W_T0],
                            g, r)


@njit(cache=True, inline="always")
def _junction_residual(work, nb, p, gas):
    """Σ and Σ|·| of the outward branch mass flows [kg/s] at junction pressure p (rows 0..nb−1).

    Branches whose contact moves into the junction (u* ≥ 0) carry their own gas; their mass,
    enthalpy, Y and c_p sums define the mixture that enters the other branches.
    """
    m_out = 0.0
    h_out = 0.0
    b_out = 0.0
    cp_out = 0.0
    for b in range(nb):
        us = _outflow_face(work, b, p)
        if us >= 0.0:
            work[b, _W_FLAG] = 1.0
            md = work[b, _W_MD]
            m_out += md
            h_out += md * work[b, _W_H0]
            b_out += md * work[b, _W_Y]
            cp_out += md * work[b, _W_CP]
        else:
            work[b, _W_FLAG] = 0.0
            work[b, _W_UF] = us
    total = m_out
    m_abs = m_out
    if m_out > 0.0:
        y_mix = b_out / m_out
        cp_mix = cp_out / m_out
        t0_mix = h_out / cp_out
        r_mix, _cv = _r_cv(gas, y_mix)
        for b in range(nb):
            if work[b, _W_FLAG] == 0.0:
                md = _inflow_face(work, b, work[b, _W_UF], p, t0_mix, r_mix, cp_mix, y_mix)
                total += md
                m_abs -= md
    else:
        for b in range(nb):
            if work[b, _W_FLAG] == 0.0:
                md = work[b, _W_RHO] * work[b, _W_UF] * work[b, _W_AF]
                work[b, _W_MD] = md
                work[b, _W_PF] = p
                work[b, _W_H0] = 0.0
                work[b, _W_YF] = work[b, _W_Y]
                total += md
                m_abs -= md
    return total, m_abs


@njit(cache=True, inline="always")
def _solve_junction(work, rc, nb, p_guess, gas, slope):
    """Common face pressure of a constant-pressure junction; conservative branch fluxes.

    After the root search the inflow branches' mass flows are rescaled so that Σṁ = 0 to
    round-off (their energy and Y fluxes are ṁ h0_mix and ṁ Y_mix).
    """
    p_min = math.inf
    scale = 0.0
    for b in range(nb):
        p_min = min(p_min, work[b, _W_P])
        scale = max(scale, work[b, _W_RHO] * work[b, _W_A] * work[b, _W_AF])
    x = p_guess
    if not (x > 0.0):
        x = 0.0
        for b in range(nb):
            x += work[b, _W_P] / nb
    _rc_init(rc, 0, 1e-6, 1e-6 * p_min, math.inf, slope[0])
    for _ in range(_MAX_IT + 2):
        res, m_abs = _junction_residual(work, nb, x, gas)
        tol = max(math.sqrt(_RTOL) * scale, _ROUND * m_abs)
        xn, done = _rc_next(rc, 0, x, res, _XTOL, tol)
        if done:
            break
        x = xn
    s_new = _rc_slope(rc, 0)
    if s_new < 0.0:
        slope[0] = s_new
    m_out = 0.0
    m_in = 0.0
    for b in range(nb):
        if work[b, _W_FLAG] > 0.0:
            m_out += work[b, _W_MD]
        else:
            m_in += work[b, _W_MD]
    if m_out > 0.0 and m_in < 0.0:
        s = -m_out / m_in
        for b in range(nb):
            if work[b, _W_FLAG] == 0.0:
                work[b, _W_MD] *= s
    else:
        for b in range(nb):
            work[b, _W_MD] = 0.0
            work[b, _W_UF] = 0.0
            work[b, _W_PF] = x
    return x


# --------------------------------------------------------------------------------------------
# Pipe kernels
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _van_leer(a, b):
    if a * b <= 0.0:
        return 0.0
    return 2.0 * a * b / (a + b)


@njit(cache=True, error_model="numpy", inline="always")
def _reconstruct(gas, pipe_cell0, pipe_ncell, pipe_dx_m, pipe_face0, cell_vol_m3, face_area_m2,
                 q, w, wl, wr, dt):
    """Primitives w = (ρ, u, p, Y, γ) and the MUSCL–Hancock predicted face values wl, wr."""
    n_cells = q.shape[0]
    for i in range(n_cells):
        rho = q[i, 0]
        inv = 1.0 / rho
        u = q[i, 1] * inv
        y = q[i, 3] * inv
        r, cv = _r_cv(gas, y)
        gm1 = r / cv
        w[i, 0] = rho
        w[i, 1] = u
        w[i, 2] = gm1 * (q[i, 2] - 0.5 * q[i, 1] * u)
        w[i, 3] = y
        w[i, 4] = 1.0 + gm1
    h = 0.5 * dt
    for k in range(pipe_cell0.shape[0]):
        c0 = pipe_cell0[k]
        n = pipe_ncell[k]
        f0 = pipe_face0[k]
        inv_dx = 1.0 / pipe_dx_m[k]
        for j in range(n):
            i = c0 + j
            rho = w[i, 0]
            u = w[i, 1]
            p = w[i, 2]
            y = w[i, 3]
            g = w[i, 4]
            if j == 0 or j == n - 1:
                d_r = 0.0
                d_u = 0.0
                d_p = 0.0
                d_y = 0.0
            else:
                d_r = _van_leer(rho - w[i - 1, 0], w[i + 1, 0] - rho)
                d_u = _van_leer(u - w[i - 1, 1], w[i + 1, 1] - u)
                d_p = _van_leer(p - w[i - 1, 2], w[i + 1, 2] - p)
                d_y = _van_leer(y - w[i - 1, 3], w[i + 1, 3] - y)
            dlna = (face_area_m2[f0 + j + 1] - face_area_m2[f0 + j]) / cell_vol_m3[i]
            r_t = h * (-(u * d_r + rho * d_u) * inv_dx - rho * u * dlna)
            u_t = h * (-(u * d_u + d_p / rho) * inv_dx)
            p_t = h * (-(u * d_p + g * p * d_u) * inv_dx - g * p * u * dlna)
            y_t = h * (-u * d_y * inv_dx)
            rl = rho - 0.5 * d_r + r_t
            rr = rho + 0.5 * d_r + r_t
            pl = p - 0.5 * d_p + p_t
            pr = p + 0.5 * d_p + p_t
            if rl <= 0.0 or rr <= 0.0 or pl <= 0.0 or pr <= 0.0:
                wl[i, 0] = rho
                wl[i, 1] = u
                wl[i, 2] = p
                wl[i, 3] = y
                wr[i, 0] = rho
                wr[i, 1] = u
                wr[i, 2] = p
                wr[i, 3] = y
                continue
            wl[i, 0] = rl
            wl[i, 1] = u - 0.5 * d_u + u_t
            wl[i, 2] = pl
            wl[i, 3] = y - 0.5 * d_y + y_t
            wr[i, 0] = rr
            wr[i, 1] = u + 0.5 * d_u + u_t
            wr[i, 2] = pr
            wr[i, 3] = y + 0.5 * d_y + y_t


@njit(cache=True, error_model="numpy", inline="always")
def _internal_fluxes(pipe_cell0, pipe_ncell, pipe_face0, face_area_m2, w, wl, wr, face_flux):
    """HLLC fluxes (times the face area) on all faces inside the pipes (γ of each cell)."""
    for k in range(pipe_cell0.shape[0]):
        c0 = pipe_cell0[k]
        f0 = pipe_face0[k]
        for j in range(1, pipe_ncell[k]):
            f = f0 + j
            a = c0 + j - 1
            b = a + 1
            out = face_flux[f]
            _hllc(wr[a, 0], wr[a, 1], wr[a, 2], wr[a, 3], w[a, 4],
                  wl[b, 0], wl[b, 1], wl[b, 2], wl[b, 3], w[b, 4], out)
            area = face_area_m2[f]
            out[0] *= area
            out[1] *= area
            out[2] *= area
            out[3] *= area


@njit(cache=True, error_model="numpy", inline="always")
def _update_cells(gas, pipe_cell0, pipe_ncell, pipe_face0, pipe_t_wall_k, pipe_heat_kind,
                  pipe_heat_mult, pipe_friction_mult, pipe_roughness_m, cell_dia_m, cell_vol_m3,
                  face_area_m2, q, w, wl, wr, face_flux, cell_wall, wall_age, dt):
    """Finite-volume update with the area, friction and wall-heat sources.

    The wall terms' costly parts are cached per cell in cell_wall (μ [Pa s], the turbulent
    Fanning factor at max(Re, RE_LAMINAR), the heat coefficient (4/Pr)·hm·Nu·μ·c_p·V/D²
    [W/K]) and refreshed when wall_age[0] ≤ 0, then every WALL_REFRESH_STEPS steps; in
    between, the friction uses the cell's own Re with the cached μ (16/Re when laminar, so
    it stays linear in u through a flow reversal) and the heat flux the cell's own T.
    """
    refresh = wall_age[0] <= 0
    if refresh:
        wall_age[0] = WALL_REFRESH_STEPS
    wall_age[0] -= 1
    for k in range(pipe_cell0.shape[0]):
        c0 = pipe_cell0[k]
        f0 = pipe_face0[k]
        fm = pipe_friction_mult[k]
        kind = pipe_heat_kind[k]
        hm = pipe_heat_mult[k]
        tw = pipe_t_wall_k[k]
        rough = pipe_roughness_m[k]
        heat = kind > 0 and hm > 0.0
        wall = fm > 0.0 or heat
        need_ln = fm > 0.0
        heat_ln = heat and kind != HEAT_INTAKE
        mu_w = _mu_sutherland(tw)
        for j in range(pipe_ncell[k]):
            i = c0 + j
            fl = f0 + j
            fr = fl + 1
            c = dt / cell_vol_m3[i]
            s_mom = 0.5 * (wl[i, 2] + wr[i, 2]) * (face_area_m2[fr] - face_area_m2[fl])
            s_en = 0.0
            if wall:
                rho = w[i, 0]
                u = w[i, 1]
                r, cv = _r_cv(gas, w[i, 3])
                t = w[i, 2] / (rho * r)
                d = cell_dia_m[i]
                inv_d = 1.0 / d
                vol = cell_vol_m3[i]
                if refresh:
                    mu = _mu_sutherland(t)
                    re = rho * abs(u) * d / mu
                    ff_t = 0.0
                    if need_ln:
                        re_t = max(re, RE_LAMINAR)
                        ff_t = _fanning(re_t, math.log(re_t), rough * inv_d)
                    h_c = 0.0
                    if heat and re > 0.0:
                        ln_re = math.log(re) if heat_ln else 0.0
                        ln_mu = math.log(mu / mu_w) if kind == HEAT_EXHAUST_PORT else 0.0
                        nu = _nusselt(kind, re, ln_re, ln_mu)
                        h_c = (4.0 / PRANDTL) * hm * nu * mu * (r + cv) * (inv_d * inv_d * vol)
                    cell_wall[i, 0] = mu
                    cell_wall[i, 1] = ff_t
                    cell_wall[i, 2] = h_c
                else:
                    mu = cell_wall[i, 0]
                    ff_t = cell_wall[i, 1]
                    h_c = cell_wall[i, 2]
                if fm > 0.0:
                    re = rho * abs(u) * d / mu
                    if re > 0.0:
                        ff = 16.0 / re if re < RE_LAMINAR else ff_t
                        s_mom -= fm * 2.0 * ff * rho * u * abs(u) * inv_d * vol
                s_en += h_c * (tw - t)
            q[i, 0] += c * (face_flux[fl, 0] - face_flux[fr, 0])
            q[i, 1] += c * (face_flux[fl, 1] - face_flux[fr, 1] + s_mom)
            q[i, 2] += c * (face_flux[fl, 2] - face_flux[fr, 2] + s_en)
            q[i, 3] += c * (face_flux[fl, 3] - face_flux[fr, 3])


# --------------------------------------------------------------------------------------------
# Connections
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _load_pipe_end(work, row, k, side, pipe_cell0, pipe_ncell, pipe_face0, face_area_m2, wl, wr,
                   gas):
    """Load the predicted face state of pipe k's end `side` into work row; (face, sign)."""
    if side == 0:
        i = pipe_cell0[k]
        f = pipe_face0[k]
        _load_end(work, row, wl[i, 0], -wl[i, 1], wl[i, 2], wl[i, 3], gas, face_area_m2[f])
        return f, -1.0
    i = pipe_cell0[k] + pipe_ncell[k] - 1
    f = pipe_face0[k] + pipe_ncell[k]
    _load_end(work, row, wr[i, 0], wr[i, 1], wr[i, 2], wr[i, 3], gas, face_area_m2[f])
    return f, 1.0


@njit(cache=True, inline="always")
def _store_face(work, row, face_flux, f, sgn):
    """Write the face flux (x direction, total) of the end in work row."""
    md = work[row, _W_MD]
    face_flux[f, 0] = sgn * md
    face_flux[f, 1] = md * work[row, _W_UF] + work[row, _W_PF] * work[row, _W_AF]
    face_flux[f, 2] = sgn * md * work[row, _W_H0]
    face_flux[f, 3] = sgn * md * work[row, _W_YF]


@njit(cache=True, inline="always")
def _vol_state(gas, vol, vol_v, j):
    """(p [Pa], T [K], Y [-], R, c_v [J/(kg K)]) of volume j."""
    m = vol[j, 0]
    y = vol[j, 2] / m
    r, cv = _r_cv(gas, y)
    t = vol[j, 1] / (m * cv)
    return m * r * t / vol_v[j], t, y, r, cv


@njit(cache=True)
def _extrapolated_guess(p_last, p_prev):
    """Face-solver start: the last two steps' face pressures extrapolated linearly (the step is
    constant within a bin of the engine's schedule), kept within a factor 2 of the last; the
    last alone when there is no earlier one. Cuts the residual evaluations per step by ~1/6."""
    if p_prev > 0.0 and p_last > 0.0:
        p_x = 2.0 * p_last - p_prev
        if 0.5 * p_last < p_x < 2.0 * p_last:
            return p_x
    return p_last


@njit(cache=True, _nrt=False)
def _connections(gas, pipe_cell0, pipe_ncell, pipe_face0, face_area_m2, bc_type, bc_pipe, bc_side,
                 bc_vol, jn_first, jn_count, jn_conn, vol, vol_v, vol_active, bc_cda_in,
                 bc_cda_out, bc_p_amb, bc_t_amb, bc_y_amb, bc_mdot, bc_mass, bc_mass_b, bc_u_jet,
                 bc_p_face, face_flux, wl, wr, vol_acc, work, rc, bc_slope, bc_p_prev, dt):
    """All boundary faces: fluxes into the pipe-end faces, volume accumulators, records."""
    for j in range(vol_acc.shape[0]):
        vol_acc[j, 0] = 0.0
        vol_acc[j, 1] = 0.0
        vol_acc[j, 2] = 0.0
    for c in range(bc_type.shape[0]):
        t = bc_type[c]
        if t == BC_JUNCTION:
            continue
        if t == BC_VOLUME_VOLUME:
            ja = bc_vol[c, 0]
            jb = bc_vol[c, 1]
            md = 0.0
            uj = 0.0
            yf = 0.0
            h0 = 0.0
            if vol_active[ja] and vol_active[jb]:
                pa, ta, ya, ra, cva = _vol_state(gas, vol, vol_v, ja)
                pb, tb, yb, rb, cvb = _vol_state(gas, vol, vol_v, jb)
                ga = 1.0 + ra / cva
                gb = 1.0 + rb / cvb
                if pa >= pb:
                    md = orifice_mass_flow_kg_per_s(bc_cda_in[c], pa, ta, pb, ga, ra)
                    h0 = (ra + cva) * ta
                    yf = ya
                    if md > 0.0:
                        uj = _throat_velocity(pb, pa, ta, ta, ga, ra)
                else:
                    md = -orifice_mass_flow_kg_per_s(bc_cda_out[c], pb, tb, pa, gb, rb)
                    h0 = (rb + cvb) * tb
                    yf = yb
                    if md < 0.0:
                        uj = -_throat_velocity(pa, pb, tb, tb, gb, rb)
                vol_acc[ja, 0] -= md
                vol_acc[ja, 1] -= md * h0
                vol_acc[ja, 2] -= md * yf
                vol_acc[jb, 0] += md
                vol_acc[jb, 1] += md * h0
                vol_acc[jb, 2] += md * yf
                bc_p_face[c, 0] = pa
                bc_p_face[c, 1] = pb
            bc_mdot[c] = md
            bc_mass[c] += md * dt
            bc_mass_b[c] += md * yf * dt
            bc_u_jet[c] = uj
            continue
        fa, sa = _load_pipe_end(work, 0, bc_pipe[c, 0], bc_side[c, 0], pipe_cell0, pipe_ncell,
                                pipe_face0, face_area_m2, wl, wr, gas)
        af = work[0, _W_AF]
        if t == BC_PIPE_PIPE:
            fb, sb = _load_pipe_end(work, 1, bc_pipe[c, 1], bc_side[c, 1], pipe_cell0,
                                    pipe_ncell, pipe_face0, face_area_m2, wl, wr, gas)
            bfac = work[1, _W_AF]
            a_min = min(af, bfac)
            if bc_cda_in[c] >= a_min and bc_cda_out[c] >= a_min:
                # internal face: HLLC between the two end cells in the a → b frame
                out = work[2]
                hllc_flux(work[0, _W_RHO], work[0, _W_U], work[0, _W_P], work[0, _W_Y],
                          work[1, _W_RHO], -work[1, _W_U], work[1, _W_P], work[1, _W_Y], gas,
                          out)
                m = out[0] * a_min
                face_flux[fa, 0] = sa * m
                face_flux[fa, 1] = out[1] * af
                face_flux[fa, 2] = sa * out[2] * a_min
                face_flux[fa, 3] = sa * out[3] * a_min
                face_flux[fb, 0] = -sb * m
                face_flux[fb, 1] = out[1] * bfac
                face_flux[fb, 2] = -sb * out[2] * a_min
                face_flux[fb, 3] = -sb * out[3] * a_min
                up_rho = work[0, _W_RHO] if m >= 0.0 else work[1, _W_RHO]
                uj = out[0] / up_rho
                pf = out[1] - out[0] * uj
                bc_mdot[c] = m
                bc_mass[c] += m * dt
                bc_mass_b[c] += out[3] * a_min * dt
                bc_u_jet[c] = uj
                bc_p_face[c, 0] = pf
                bc_p_face[c, 1] = pf
                continue
            p_stop_a = _closed_star_pressure(work[0, _W_RHO], work[0, _W_U], work[0, _W_P],
                                             work[0, _W_A], work[0, _W_G])
            p_stop_b = _closed_star_pressure(work[1, _W_RHO], work[1, _W_U], work[1, _W_P],
                                             work[1, _W_A], work[1, _W_G])
            if p_stop_a >= p_stop_b:
                up = 0
                dn = 1
                a_t = min(bc_cda_in[c], a_min)
            else:
                up = 1
                dn = 0
                a_t = min(bc_cda_out[c], a_min)
            uj = 0.0
            if a_t > 0.0 and p_stop_a != p_stop_b:
                uj = _solve_pipe_pipe(work, rc, up, dn, a_t, bc_p_face[c, up], bc_p_face[c, dn],
                                      bc_slope[c])
                work[dn, _W_MD] = -work[up, _W_MD]  # exact mass conservation
            else:
                _closed_face(work, 0)
                _closed_face(work, 1)
            _store_face(work, 0, face_flux, fa, sa)
            _store_face(work, 1, face_flux, fb, sb)
            md = work[up, _W_MD]
            m_ab = md if up == 0 else -md
            bc_mdot[c] = m_ab
            bc_mass[c] += m_ab * dt
            bc_mass_b[c] += m_ab * work[up, _W_YF] * dt
            bc_u_jet[c] = uj if up == 0 else -uj
            bc_p_face[c, 0] = work[0, _W_PF]
            bc_p_face[c, 1] = work[1, _W_PF]
            continue
        # ---- one pipe end on a wall, the ambient or a volume
        closed = t == BC_CLOSED
        jv = -1
        p_r = 0.0
        t_r = 0.0
        y_r = 0.0
        a_out = 0.0
        a_in = 0.0
        if t == BC_OPEN:
            p_r = bc_p_amb[c]
            t_r = bc_t_amb[c]
            y_r = bc_y_amb[c]
            a_out = min(bc_cda_in[c], af)
            a_in = min(bc_cda_out[c], af)
        elif t == BC_PIPE_VOLUME or t == BC_PIPE_VOLUME_ORIFICE:
            jv = bc_vol[c, 0]
            if vol_active[jv]:
                p_r, t_r, y_r, _r, _cv = _vol_state(gas, vol, vol_v, jv)
                if t == BC_PIPE_VOLUME:
                    a_out = af
                    a_in = af
                else:
                    a_out = min(bc_cda_in[c], af)
                    a_in = min(bc_cda_out[c], af)
            else:
                closed = True
        if not closed and a_out <= 0.0 and a_in <= 0.0:
            closed = True
        uj = 0.0
        if closed:
            _closed_face(work, 0)
        else:
            r_r, cv_r = _r_cv(gas, y_r)
            p_g = _extrapolated_guess(bc_p_face[c, 0], bc_p_prev[c])
            bc_p_prev[c] = bc_p_face[c, 0]
            uj = _solve_reservoir(work, rc, p_g, a_out, a_in, p_r, t_r,
                                  1.0 + r_r / cv_r, r_r, r_r + cv_r, y_r, bc_slope[c, 0])
            s_new = _rc_slope(rc, 0)
            if s_new < 0.0:
                bc_slope[c, 0] = s_new
        _store_face(work, 0, face_flux, fa, sa)
        md = work[0, _W_MD]
        if jv >= 0 and not closed:
            vol_acc[jv, 0] += md
            vol_acc[jv, 1] += md * work[0, _W_H0]
            vol_acc[jv, 2] += md * work[0, _W_YF]
        bc_mdot[c] = -md
        bc_mass[c] -= md * dt
        bc_mass_b[c] -= md * work[0, _W_YF] * dt
        bc_u_jet[c] = -uj
        bc_p_face[c, 0] = work[0, _W_PF]
    # ---- constant-pressure junctions
    for jn in range(jn_first.shape[0]):
        nb = jn_count[jn]
        b0 = jn_first[jn]
        for b in range(nb):
            c = jn_conn[b0 + b]
            _load_pipe_end(work, b, bc_pipe[c, 0], bc_side[c, 0], pipe_cell0, pipe_ncell,
                           pipe_face0, face_area_m2, wl, wr, gas)
        c0 = jn_conn[b0]
        p_g = _extrapolated_guess(bc_p_face[c0, 0], bc_p_prev[c0])
        bc_p_prev[c0] = bc_p_face[c0, 0]
        _solve_junction(work, rc, nb, p_g, gas, bc_slope[c0])
        for b in range(nb):
            c = jn_conn[b0 + b]
            k = bc_pipe[c, 0]
            if bc_side[c, 0] == 0:
                f = pipe_face0[k]
                sgn = -1.0
            else:
                f = pipe_face0[k] + pipe_ncell[k]
                sgn = 1.0
            _store_face(work, b, face_flux, f, sgn)
            md = work[b, _W_MD]
            bc_mdot[c] = -md
            bc_mass[c] -= md * dt
            bc_mass_b[c] -= md * work[b, _W_YF] * dt
            bc_u_jet[c] = -work[b, _W_UF]
            bc_p_face[c, 0] = work[b, _W_PF]


@njit(cache=True, inline="always")
def _update_volumes(gas, vol, vol_v, vol_dvdt, vol_active, vol_fixed, vol_q_loss_w, vol_acc, dt):
    for j in range(vol.shape[0]):
        if vol_active[j] and not vol_fixed[j]:
            p, _t, _y, _r, _cv = _vol_state(gas, vol, vol_v, j)
            vol[j, 0] += dt * vol_acc[j, 0]
            vol[j, 1] += dt * (vol_acc[j, 1] - p * vol_dvdt[j] - vol_q_loss_w[j])
            vol[j, 2] += dt * vol_acc[j, 2]


# --------------------------------------------------------------------------------------------
# Public kernels
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def advance(gas, pipe_cell0, pipe_ncell, pipe_face0, pipe_dx_m, pipe_t_wall_k, pipe_heat_kind,
            pipe_heat_mult, pipe_friction_mult, pipe_roughness_m, cell_dia_m, cell_vol_m3,
            face_area_m2, bc_type, bc_pipe, bc_side, bc_vol, jn_first, jn_count, jn_conn,
            q, vol, vol_v, vol_dvdt, vol_active, vol_fixed, vol_q_loss_w, bc_cda_in, bc_cda_out,
            bc_p_amb, bc_t_amb, bc_y_amb, bc_mdot, bc_mass, bc_mass_b, bc_u_jet, bc_p_face,
            face_flux, time_s, w, wl, wr, vol_acc, work, rc, bc_slope, cell_wall, wall_age,
            bc_p_prev, dt_s):
    """Advance the whole network (pipes, connections, volumes) by one explicit step dt_s [s].

    Arguments: the arrays named in `NET_KERNEL_ARGS` then `STATE_KERNEL_ARGS` (use
    ``advance(*net.kernel_args(), *state.kernel_args(), dt_s)``), then dt_s [s], which must
    not exceed `max_time_step_s`. Updates in place q, vol, the connection records,
    face_flux and time_s[0] (+= dt_s); allocates nothing. The caller may change vol_v,
    vol_dvdt, vol_active, vol_fixed, vol_q_loss_w, bc_cda_in, bc_cda_out and the ambient
    arrays between calls.

    Checked against: Sod's shock tube vs the exact Riemann solution, round-off conservation
    of mass and energy in closed systems, c/(4L) ringing of an open–closed pipe, orifice and
    junction steady flows (tests/sim/test_gasdyn.py, test_pipes.py, test_boundaries.py).
    """
    _reconstruct(gas, pipe_cell0, pipe_ncell, pipe_dx_m, pipe_face0, cell_vol_m3, face_area_m2,
                 q, w, wl, wr, dt_s)
    _internal_fluxes(pipe_cell0, pipe_ncell, pipe_face0, face_area_m2, w, wl, wr, face_flux)
    _connections(gas, pipe_cell0, pipe_ncell, pipe_face0, face_area_m2, bc_type, bc_pipe,
                 bc_side, bc_vol, jn_first, jn_count, jn_conn, vol, vol_v, vol_active,
                 bc_cda_in, bc_cda_out, bc_p_amb, bc_t_amb, bc_y_amb, bc_mdot, bc_mass,
                 bc_mass_b, bc_u_jet, bc_p_face, face_flux, wl, wr, vol_acc, work, rc, bc_slope,
                 bc_p_prev, dt_s)
    _update_cells(gas, pipe_cell0, pipe_ncell, pipe_face0, pipe_t_wall_k, pipe_heat_kind,
                  pipe_heat_mult, pipe_friction_mult, pipe_roughness_m, cell_dia_m,
                  cell_vol_m3, face_area_m2, q, w, wl, wr, face_flux, cell_wall, wall_age, dt_s)
    _update_volumes(gas, vol, vol_v, vol_dvdt, vol_active, vol_fixed, vol_q_loss_w, vol_acc,
                    dt_s)
    time_s[0] += dt_s


@njit(cache=True, error_model="numpy")
def max_time_step_s(gas, pipe_cell0, pipe_ncell, pipe_face0, pipe_dx_m, pipe_t_wall_k,
                    pipe_heat_kind, pipe_heat_mult, pipe_friction_mult, pipe_roughness_m,
                    cell_dia_m, cell_vol_m3, face_area_m2, bc_type, bc_pipe, bc_side, bc_vol,
                    jn_first, jn_count, jn_conn, q, vol, vol_v, vol_dvdt, vol_active, vol_fixed,
                    vol_q_loss_w, bc_cda_in, bc_cda_out, bc_p_amb, bc_t_amb, bc_y_amb, bc_mdot,
                    bc_mass, bc_mass_b, bc_u_jet, bc_p_face, face_flux, time_s, w, wl, wr,
                    vol_acc, work, rc, bc_slope, cell_wall, wall_age, bc_p_prev, cfl):
    """Largest stable time step [s] of the network for the Courant number cfl [-] (e.g. 0.8).

    Δt = cfl / max(max_cells (|u| + a)/Δx, max_volumes Σ_c Y_c a_j / V_j): the CFL limit of the
    cells and the explicit-coupling limit of every active, non-fixed volume j, whose pressure
    relaxes through a connection c at the rate a_j Y_c/V_j (dp/dt = a² ṁ/V). Y_c = the throat
    area min(C_D A, A_face) of a pipe connection (the pipe's acoustic admittance
    δṁ/δp = A/a bounds the connection's); Y_c = C_D A / VOLUME_ORIFICE_DT_FACTOR for an
    orifice between two volumes, whose admittance grows without bound as Δp → 0: at this limit
    the explicit flow settles into a limit cycle of |Δp| ≤ 1e-4 p instead of Δp = 0 (at the
    pipes' usually smaller Δt it is smaller still, ∝ Δt²). Arguments as `advance` with cfl in
    place of dt_s. Returns +inf for an empty network.

    Checked against: the closed forms cfl Δx/a and cfl V/(C_D A a) for a pipe at rest on a
    small volume, stable conservative runs at that limit, and the δp ≤ 1e-4 p limit cycle of
    two small volumes through a large orifice (tests/sim/test_boundaries.py).
    """
    return _time_step(gas, pipe_cell0, pipe_ncell, pipe_face0, pipe_dx_m, face_area_m2, bc_type,
                      bc_pipe, bc_side, bc_vol, q, vol, vol_v, vol_active, vol_fixed, bc_cda_in,
                      bc_cda_out, vol_acc, cfl)


@njit(cache=True, error_model="numpy", inline="always")
def _time_step(gas, pipe_cell0, pipe_ncell, pipe_face0, pipe_dx_m, face_area_m2, bc_type, bc_pipe,
               bc_side, bc_vol, q, vol, vol_v, vol_active, vol_fixed, bc_cda_in, bc_cda_out,
               vol_acc, cfl):
    """`max_time_step_s` on the arrays it reads (≤ 30 arguments: inlinable, see advance)."""
    inv = 0.0
    for k in range(pipe_cell0.shape[0]):
        c0 = pipe_cell0[k]
        inv_dx = 1.0 / pipe_dx_m[k]
        for i in range(c0, c0 + pipe_ncell[k]):
            irho = 1.0 / q[i, 0]
            u = q[i, 1] * irho
            r, cv = _r_cv(gas, q[i, 3] * irho)
            gm1 = r / cv
            a2 = (1.0 + gm1) * gm1 * (q[i, 2] * irho - 0.5 * u * u)
            s = (abs(u) + math.sqrt(a2)) * inv_dx
            if s > inv:
                inv = s
    for j in range(vol.shape[0]):
        vol_acc[j, 3] = 0.0
    for c in range(bc_type.shape[0]):
        t = bc_type[c]
        if t == BC_PIPE_VOLUME or t == BC_PIPE_VOLUME_ORIFICE:
            jv = bc_vol[c, 0]
            k = bc_pipe[c, 0]
            f = pipe_face0[k] if bc_side[c, 0] == 0 else pipe_face0[k] + pipe_ncell[k]
            area = face_area_m2[f]
            if t == BC_PIPE_VOLUME_ORIFICE:
                area = min(max(bc_cda_in[c], bc_cda_out[c]), area)
            vol_acc[jv, 3] += max(area, 0.0)
        elif t == BC_VOLUME_VOLUME:
            area = max(bc_cda_in[c], bc_cda_out[c], 0.0) / VOLUME_ORIFICE_DT_FACTOR
            vol_acc[bc_vol[c, 0], 3] += area
            vol_acc[bc_vol[c, 1], 3] += area
    for j in range(vol.shape[0]):
        if vol_active[j] and not vol_fixed[j] and vol_acc[j, 3] > 0.0:
            _p, t_j, _y, r, cv = _vol_state(gas, vol, vol_v, j)
            a = math.sqrt((1.0 + r / cv) * r * t_j)
            s = vol_acc[j, 3] * a / vol_v[j]
            if s > inv:
                inv = s
    if inv <= 0.0:
        return math.inf
    return cfl / inv


@njit(cache=True)
def advance_packed(net_args, state_args, dt_s):
    """`advance` with the two argument tuples ``net.kernel_args()``, ``state.kernel_args()``."""
    advance(*net_args, *state_args, dt_s)


@njit(cache=True)
def max_time_step_packed(net_args, state_args, cfl):
    """`max_time_step_s` with the two argument tuples of `advance_packed` [s]."""
    return max_time_step_s(*net_args, *state_args, cfl)


@njit(cache=True)
def _run_kernel(net_args, state_args, t_end_s, cfl, max_steps, probe, t_out, prim_out):
    """Step until time_s reaches t_end_s (the last step is shortened to land on it).

    Records after each step the time and (ρ, u, p, T, Y) of the probe cells while there is room
    in t_out/prim_out. Returns the number of steps taken (stops early at max_steps).
    """
    gas = net_args[0]
    q = state_args[0]
    time_s = state_args[18]
    n = 0
    while n < max_steps and time_s[0] < t_end_s:
        dt = max_time_step_s(*net_args, *state_args, cfl)
        if time_s[0] + dt >= t_end_s:
            dt = t_end_s - time_s[0]
        elif time_s[0] + 2.0 * dt > t_end_s:
            dt = 0.5 * (t_end_s - time_s[0])
        advance(*net_args, *state_args, dt)
        if n < t_out.shape[0]:
            t_out[n] = time_s[0]
            for m in range(probe.shape[0]):
                i = probe[m]
                rho = q[i, 0]
                u = q[i, 1] / rho
                y = q[i, 3] / rho
                r, cv = _r_cv(gas, y)
                p = r / cv * (q[i, 2] - 0.5 * q[i, 1] * u)
                prim_out[n, m, 0] = rho
                prim_out[n, m, 1] = u
                prim_out[n, m, 2] = p
                prim_out[n, m, 3] = p / (rho * r)
                prim_out[n, m, 4] = y
        n += 1
    return n


@njit(cache=True)
def cell_primitives(gas, q):
    """Per-cell primitives, array (n_cells, 5): ρ [kg/m³], u [m/s], p [Pa], T [K], Y [-].

    gas: [R_f, cv_f, R_b, cv_b]; q: conserved (ρ, ρu, E, ρY) per cell. Allocates the result.

    Checked against: p = ρ R(Y) T and E = ρ(c_v T + u²/2) for the state set by
    `set_pipe_state` (round trip).
    """
    n = q.shape[0]
    out = np.empty((n, 5))
    for i in range(n):
        rho = q[i, 0]
        u = q[i, 1] / rho
        y = q[i, 3] / rho
        r, cv = _r_cv(gas, y)
        p = r / cv * (q[i, 2] - 0.5 * q[i, 1] * u)
        out[i, 0] = rho
        out[i, 1] = u
        out[i, 2] = p
        out[i, 3] = p / (rho * r)
        out[i, 4] = y
    return out


@njit(cache=True)
def volume_pressure_pa(gas, vol, vol_v):
    """Pressure p = (γ(Y) − 1) U/V [Pa] of every volume (array), vol = (m, U, m_b), vol_v [m³].

    Checked against: p = m R T/V for the state set by `set_volume_state`.
    """
    out = np.empty(vol.shape[0])
    for j in range(vol.shape[0]):
        out[j] = _vol_state(gas, vol, vol_v, j)[0]
    return out


@njit(cache=True)
def volume_temperature_k(gas, vol):
    """Temperature T = U/(m c_v(Y)) [K] of every volume (array), vol = (m, U, m_b).

    Checked against: the temperature given to `set_volume_state` (round trip).
    """
    out = np.empty(vol.shape[0])
    for j in range(vol.shape[0]):
        m = vol[j, 0]
        _r, cv = _r_cv(gas, vol[j, 2] / m)
        out[j] = vol[j, 1] / (m * cv)
    return out


# --------------------------------------------------------------------------------------------
# Python layer: network description, state, builder, drivers
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Network:
    """Topology and geometry of a gas-path network (contiguous arrays; build with NetworkBuilder).

    Pipes k: cells ``pipe_cell0[k] … pipe_cell0[k] + pipe_ncell[k] − 1``, faces
    ``pipe_face0[k] … pipe_face0[k] + pipe_ncell[k]`` (n + 1 per pipe), cell length
    ``pipe_dx_m[k]`` [m], wall temperature ``pipe_t_wall_k[k]`` [K], heat-transfer kind
    (HEAT_*), multiplier on h (for HEAT_EXHAUST_PIPE: C_turb) ``pipe_heat_mult``, multiplier on
    the friction factor ``pipe_friction_mult`` (0 = frictionless), wall roughness
    ``pipe_roughness_m`` [m]. Per cell: hydraulic diameter ``cell_dia_m`` [m], volume
    ``cell_vol_m3`` [m³], centre position along its pipe ``cell_x_m`` [m]; per face: area
    ``face_area_m2`` [m²]. Connections c: ``bc_type`` (BC_*), ``bc_pipe[c, 0:2]`` and
    ``bc_side[c, 0:2]`` (pipe index and side 0 = x = 0 / 1 = x = L of the connection's first
    and second pipe end, −1 if none), ``bc_vol[c, 0:2]`` (volume a, b or −1),
    ``bc_junction[c]`` (junction index of a branch, else −1). Junction n: branch connections
    ``jn_conn[jn_first[n] : jn_first[n] + jn_count[n]]``. The wall temperatures and
    multipliers may be changed in place between runs.
    """

    gas: np.ndarray
    pipe_cell0: np.ndarray
    pipe_ncell: np.ndarray
    pipe_face0: np.ndarray
    pipe_dx_m: np.ndarray
    pipe_t_wall_k: np.ndarray
    pipe_heat_kind: np.ndarray
    pipe_heat_mult: np.ndarray
    pipe_friction_mult: np.ndarray
    pipe_roughness_m: np.ndarray
    cell_dia_m: np.ndarray
    cell_vol_m3: np.ndarray
    face_area_m2: np.ndarray
    bc_type: np.ndarray
    bc_pipe: np.ndarray
    bc_side: np.ndarray
    bc_vol: np.ndarray
    jn_first: np.ndarray
    jn_count: np.ndarray
    jn_conn: np.ndarray
    bc_junction: np.ndarray
    cell_x_m: np.ndarray
    pipe_length_m: np.ndarray
    pipe_names: tuple[str, ...]
    vol_names: tuple[str, ...]
    bc_names: tuple[str, ...]

    def kernel_args(self) -> tuple:
        """The arrays of `NET_KERNEL_ARGS`, in order (first part of `advance`'s arguments)."""
        return tuple(getattr(self, name) for name in NET_KERNEL_ARGS)

    @property
    def n_pipes(self) -> int:
        return int(self.pipe_cell0.shape[0])

    @property
    def n_cells(self) -> int:
        return int(self.cell_vol_m3.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.face_area_m2.shape[0])

    @property
    def n_conn(self) -> int:
        return int(self.bc_type.shape[0])

    def pipe_cells(self, k: int) -> slice:
        """Slice of pipe k's cells in the cell arrays."""
        c0 = int(self.pipe_cell0[k])
        return slice(c0, c0 + int(self.pipe_ncell[k]))

    def pipe_faces(self, k: int) -> slice:
        """Slice of pipe k's n + 1 faces in the face arrays."""
        f0 = int(self.pipe_face0[k])
        return slice(f0, f0 + int(self.pipe_ncell[k]) + 1)

    def end_cell(self, k: int, side: int) -> int:
        """Index of the cell at side 0 (x = 0) or 1 (x = L) of pipe k."""
        return int(self.pipe_cell0[k]) + (0 if side == 0 else int(self.pipe_ncell[k]) - 1)

    def end_face(self, k: int, side: int) -> int:
        """Index of the face at side 0 (x = 0) or 1 (x = L) of pipe k."""
        return int(self.pipe_face0[k]) + (0 if side == 0 else int(self.pipe_ncell[k]))

    def pipe_index(self, name: str) -> int:
        return self.pipe_names.index(name)

    def volume_index(self, name: str) -> int:
        return self.vol_names.index(name)

    def connection_index(self, name: str) -> int:
        return self.bc_names.index(name)


_STATE_UNITS = {
    "vol_v_m3": "vol_v",
    "vol_dvdt_m3_per_s": "vol_dvdt",
    "bc_cda_in_m2": "bc_cda_in",
    "bc_cda_out_m2": "bc_cda_out",
    "bc_p_amb_pa": "bc_p_amb",
    "bc_t_amb_k": "bc_t_amb",
    "bc_mdot_kg_per_s": "bc_mdot",
    "bc_mass_kg": "bc_mass",
    "bc_mass_b_kg": "bc_mass_b",
    "bc_u_jet_m_per_s": "bc_u_jet",
    "bc_p_face_pa": "bc_p_face",
}


@dataclass
class NetworkState:
    """Mutable state of a network, plus the scratch arrays of `advance` (no allocation per step).

    Cells: ``q[n_cells, 4]`` = (ρ [kg/m³], ρu [kg/(m² s)], E [J/m³], ρY [kg/m³]).
    Volumes: ``vol[n_vol, 3]`` = (m [kg], U = m c_v(Y) T [J], m_b [kg]); set by the caller
    before a step where needed: ``vol_v`` [m³], ``vol_dvdt`` [m³/s], ``vol_active`` (bool),
    ``vol_fixed`` (bool, held reservoir), ``vol_q_loss_w`` [W] (heat lost by the gas).
    Connections: ``bc_cda_in``, ``bc_cda_out`` [m²] (effective areas into / out of the volume,
    or a → b / b → a), ``bc_p_amb`` [Pa], ``bc_t_amb`` [K], ``bc_y_amb`` [-] (open ends);
    records of the last step ``bc_mdot`` [kg/s], ``bc_u_jet`` [m/s], ``bc_p_face[c, 2]`` [Pa],
    cumulative ``bc_mass``, ``bc_mass_b`` [kg] (signs: module docstring); ``face_flux[n_faces,
    4]`` (total fluxes of the last step); ``time_s[0]`` [s]. Unit-named aliases
    (``vol_v_m3``, ``bc_mdot_kg_per_s``, …) refer to the same arrays.
    Scratch (contents meaningless between steps): w, wl, wr, vol_acc, work, rc. Derived
    cache: ``cell_wall[n_cells, 3]`` and ``wall_age[1]`` of the wall terms (`_update_cells`);
    set ``wall_age[0] = 0`` after changing ``q`` by hand to refresh it at the next step
    (`set_pipe_state` does).
    """

    q: np.ndarray
    vol: np.ndarray
    vol_v: np.ndarray
    vol_dvdt: np.ndarray
    vol_active: np.ndarray
    vol_fixed: np.ndarray
    vol_q_loss_w: np.ndarray
    bc_cda_in: np.ndarray
    bc_cda_out: np.ndarray
    bc_p_amb: np.ndarray
    bc_t_amb: np.ndarray
    bc_y_amb: np.ndarray
    bc_mdot: np.ndarray
    bc_mass: np.ndarray
    bc_mass_b: np.ndarray
    bc_u_jet: np.ndarray
    bc_p_face: np.ndarray
    face_flux: np.ndarray
    time_s: np.ndarray
    w: np.ndarray
    wl: np.ndarray
    wr: np.ndarray
    vol_acc: np.ndarray
    work: np.ndarray
    rc: np.ndarray
    bc_slope: np.ndarray
    cell_wall: np.ndarray
    wall_age: np.ndarray
    bc_p_prev: np.ndarray

    def __getattr__(self, name):
        alias = _STATE_UNITS.get(name)
        if alias is None:
            raise AttributeError(name)
        return getattr(self, alias)

    def kernel_args(self) -> tuple:
        """The arrays of `STATE_KERNEL_ARGS`, in order (second part of `advance`'s arguments)."""
        return tuple(getattr(self, name) for name in STATE_KERNEL_ARGS)

    @property
    def t_s(self) -> float:
        """Simulated time [s]."""
        return float(self.time_s[0])

    def copy(self) -> NetworkState:
        """Deep copy (for warm starts)."""
        return NetworkState(**{f.name: getattr(self, f.name).copy() for f in fields(self)})

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain dict of copies of the non-scratch arrays (e.g. for ``np.savez``)."""
        return {
            f.name: getattr(self, f.name).copy() for f in fields(self) if f.name not in _SCRATCH
        }

    @classmethod
    def from_arrays(cls, arrays) -> NetworkState:
        """State from a dict made by `to_arrays` (or an ``np.load`` archive); scratch rebuilt."""
        n_cells, n_c = len(arrays["q"]), len(arrays["bc_mdot"])
        fresh = _warm_start(n_cells, n_c)  # what an older save may lack
        kw = {}
        for f in fields(cls):
            if f.name in _SCRATCH:
                continue
            if f.name in arrays or f.name not in fresh:
                kw[f.name] = np.ascontiguousarray(arrays[f.name]).copy()
            else:
                kw[f.name] = fresh[f.name]
        kw.update(_scratch(n_cells, len(arrays["vol"]), n_c))
        return cls(**kw)


def _scratch(n_cells: int, n_vol: int, n_conn: int) -> dict[str, np.ndarray]:
    return {
        "w": np.zeros((n_cells, 5)),
        "wl": np.zeros((n_cells, 4)),
        "wr": np.zeros((n_cells, 4)),
        "vol_acc": np.zeros((n_vol, 4)),
        "work": np.zeros((max(3, n_conn), N_WORK_COLS)),
        "rc": np.zeros((3, N_RC_COLS)),
    }


def _warm_start(n_cells: int, n_conn: int) -> dict[str, np.ndarray]:
    """The state's warm starts as a fresh network has them: no face-solver slope, no earlier
    face pressure, the wall-term cache empty (rebuilt at the first step: wall_age 0). Saved
    by `NetworkState.to_arrays` so that a saved state goes on bit for bit; an older save
    without them starts from these."""
    return {
        "bc_slope": np.zeros((n_conn, 2)),
        "cell_wall": np.zeros((n_cells, 3)),
        "wall_age": np.zeros(1, dtype=np.int64),
        "bc_p_prev": np.zeros(n_conn),
    }


def _side(side) -> int:
    if side in (0, 1):
        return int(side)
    raise ValueError(f"side must be 0 (x = 0) or 1 (x = L), got {side!r}")


class NetworkBuilder:
    """Builds a `Network` and its initial `NetworkState` from pipes, volumes and connections.

    Example (a runner between a plenum and a cylinder valve)::

        b = NetworkBuilder(default_gas())
        pl = b.add_volume(3e-3, p_pa=90e3, t_k=300.0, name="plenum")
        cyl = b.add_volume(5e-4, p_pa=90e3, t_k=300.0, name="cyl1")
        run = b.add_pipe(0.35, 18, 0.04, 0.035, t_wall_k=320.0, heat="intake")
        b.connect_pipe_volume(run, 0, pl)
        valve = b.connect_pipe_volume_orifice(run, 1, cyl, cda_in_m2=0.0, cda_out_m2=0.0)
        net, state = b.build()
        state.bc_cda_in[valve] = 3e-4          # every step, from the valve lift
        run_until(net, state, 0.01)

    Every pipe side must be used by exactly one connection.
    """

    def __init__(self, gas: np.ndarray | None = None):
        self.gas = np.array(default_gas() if gas is None else gas, dtype=float)
        if self.gas.shape != (4,) or np.any(self.gas <= 0.0):
            raise ValueError("gas must be [R_f, cv_f, R_b, cv_b] > 0 [J/(kg K)]")
        self._pipes: list[dict] = []
        self._vols: list[dict] = []
        self._conns: list[dict] = []
        self._junctions: list[list[int]] = []
        self._used: set[tuple[int, int]] = set()

    # ---------------------------------------------------------------- elements
    def add_pipe(self, length_m: float, n_cells: int, d0_m: float, d1_m: float | None = None, *,
                 t_wall_k: float = 300.0, heat: str | int = "none", heat_mult: float = 1.0,
                 friction: float = 1.0, roughness_m: float = 0.0, p_pa: float = 101325.0,
                 t_k: float = 298.15, u_m_per_s: float = 0.0, y: float = 0.0,
                 name: str | None = None) -> int:
        """Add a pipe; returns its index.

        length_m [m], n_cells (≥ 1), diameters d0_m at x = 0 and d1_m at x = L [m] (linear taper;
        default: d1 = d0), wall temperature t_wall_k [K], heat: "none", "intake",
        "exhaust_port", "exhaust_pipe" (or HEAT_* int), heat_mult: multiplier on h (C_turb for
        "exhaust_pipe"), friction: multiplier on the Fanning factor (0 = frictionless),
        roughness_m [m]; uniform initial state p_pa [Pa], t_k [K], u_m_per_s [m/s] (+x),
        y burned fraction [-].
        """
        d1_m = d0_m if d1_m is None else d1_m
        if not (length_m > 0.0 and d0_m > 0.0 and d1_m > 0.0) or int(n_cells) < 1:
            raise ValueError("pipe needs length_m > 0, diameters > 0 and n_cells ≥ 1")
        kind = HEAT_KINDS[heat] if isinstance(heat, str) else int(heat)
        if kind not in HEAT_KINDS.values():
            raise ValueError(f"heat must be one of {sorted(HEAT_KINDS)}, got {heat!r}")
        if friction < 0.0 or heat_mult < 0.0 or roughness_m < 0.0:
            raise ValueError("friction, heat_mult and roughness_m must be ≥ 0")
        k = len(self._pipes)
        self._pipes.append(dict(length=float(length_m), n=int(n_cells), d0=float(d0_m),
                                d1=float(d1_m), tw=float(t_wall_k), kind=kind,
                                hm=float(heat_mult), fm=float(friction),
                                rough=float(roughness_m), p=float(p_pa), t=float(t_k),
                                u=float(u_m_per_s), y=float(y),
                                name=name if name is not None else f"pipe{k}"))
        return k

    def add_volume(self, v_m3: float, *, p_pa: float = 101325.0, t_k: float = 298.15,
                   y: float = 0.0, dvdt_m3_per_s: float = 0.0, active: bool = True,
                   fixed: bool = False, name: str | None = None) -> int:
        """Add a 0-D volume of v_m3 [m³] at p_pa [Pa], t_k [K], burned fraction y; its index.

        active=False: integrated elsewhere (exchanges nothing); fixed=True: a reservoir whose
        state is held constant (exchanges flow). Both can be changed in the state later.
        """
        if not (v_m3 > 0.0 and p_pa > 0.0 and t_k > 0.0):
            raise ValueError("volume needs v_m3, p_pa, t_k > 0")
        j = len(self._vols)
        self._vols.append(dict(v=float(v_m3), p=float(p_pa), t=float(t_k), y=float(y),
                               dvdt=float(dvdt_m3_per_s), active=bool(active),
                               fixed=bool(fixed), name=name if name is not None else f"vol{j}"))
        return j

    # ---------------------------------------------------------------- connections
    def _use(self, pipe: int, side) -> tuple[int, int]:
        s = _side(side)
        if not 0 <= pipe < len(self._pipes):
            raise ValueError(f"no pipe {pipe}")
        if (pipe, s) in self._used:
            raise ValueError(f"side {s} of pipe {self._pipes[pipe]['name']!r} is already connected")
        self._used.add((pipe, s))
        return pipe, s

    def _vol(self, j: int) -> int:
        if not 0 <= j < len(self._vols):
            raise ValueError(f"no volume {j}")
        return j

    def _add(self, kind: int, name: str | None, pipes=(-1, -1), sides=(-1, -1), vols=(-1, -1),
             cda_in=0.0, cda_out=0.0, p_amb=0.0, t_amb=0.0, y_amb=0.0, junction=-1) -> int:
        c = len(self._conns)
        self._conns.append(dict(kind=kind, pipes=pipes, sides=sides, vols=vols,
                                cda_in=float(cda_in), cda_out=float(cda_out), p_amb=float(p_amb),
                                t_amb=float(t_amb), y_amb=float(y_amb), junction=junction,
                                name=name if name is not None else f"conn{c}"))
        return c

    def _face_area(self, pipe: int, side: int) -> float:
        d = self._pipes[pipe]["d0" if side == 0 else "d1"]
        return 0.25 * math.pi * d * d

    def add_closed_end(self, pipe: int, side: int, name: str | None = None) -> int:
        """Reflective closed end (BC_CLOSED) at side 0 (x = 0) or 1 (x = L) of pipe."""
        k, s = self._use(pipe, side)
        return self._add(BC_CLOSED, name, pipes=(k, -1), sides=(s, -1))

    def add_open_end(self, pipe: int, side: int, *, p_amb_pa: float = 101325.0,
                     t_amb_k: float = 298.15, y_amb: float = 0.0, inflow_cd: float = 1.0,
                     name: str | None = None) -> int:
        """Open end to the ambient (BC_OPEN); inflow_cd ≤ 1: discharge coefficient of inflow.

        Sets bc_cda_in = A_face (outflow unrestricted) and bc_cda_out = inflow_cd · A_face.
        """
        if not (p_amb_pa > 0.0 and t_amb_k > 0.0 and 0.0 < inflow_cd <= 1.0):
            raise ValueError("open end needs p_amb_pa, t_amb_k > 0 and 0 < inflow_cd ≤ 1")
        k, s = self._use(pipe, side)
        area = self._face_area(k, s)
        return self._add(BC_OPEN, name, pipes=(k, -1), sides=(s, -1), cda_in=area,
                         cda_out=inflow_cd * area, p_amb=p_amb_pa, t_amb=t_amb_k, y_amb=y_amb)

    def connect_pipe_volume(self, pipe: int, side: int, vol: int, name: str | None = None) -> int:
        """Direct connection pipe end ↔ volume (BC_PIPE_VOLUME, nozzle of the pipe's area)."""
        k, s = self._use(pipe, side)
        return self._add(BC_PIPE_VOLUME, name, pipes=(k, -1), sides=(s, -1),
                         vols=(self._vol(vol), -1))

    def connect_pipe_volume_orifice(self, pipe: int, side: int, vol: int, cda_in_m2: float,
                                    cda_out_m2: float, name: str | None = None) -> int:
        """Pipe end ↔ volume through effective areas [m²] into / out of the volume (valve)."""
        if cda_in_m2 < 0.0 or cda_out_m2 < 0.0:
            raise ValueError("effective areas must be ≥ 0")
        k, s = self._use(pipe, side)
        return self._add(BC_PIPE_VOLUME_ORIFICE, name, pipes=(k, -1), sides=(s, -1),
                         vols=(self._vol(vol), -1), cda_in=cda_in_m2, cda_out=cda_out_m2)

    def connect_volumes(self, vol_a: int, vol_b: int, cda_in_m2: float, cda_out_m2: float,
                        name: str | None = None) -> int:
        """Orifice volume a ↔ volume b (BC_VOLUME_VOLUME): areas [m²] for a → b and b → a."""
        if cda_in_m2 < 0.0 or cda_out_m2 < 0.0:
            raise ValueError("effective areas must be ≥ 0")
        if vol_a == vol_b:
            raise ValueError("an orifice needs two different volumes")
        return self._add(BC_VOLUME_VOLUME, name, vols=(self._vol(vol_a), self._vol(vol_b)),
                         cda_in=cda_in_m2, cda_out=cda_out_m2)

    def connect_pipes(self, pipe_a: int, side_a: int, pipe_b: int, side_b: int,
                      cda_in_m2: float = math.inf, cda_out_m2: float = math.inf,
                      name: str | None = None) -> int:
        """Pipe end a ↔ pipe end b (BC_PIPE_PIPE) through areas [m²] for a → b and b → a.

        With both areas ≥ the smaller face area (default: inf) the pair is an internal face
        with the ordinary HLLC flux (plain continuation, e.g. an unblocked CMV); smaller areas
        make it an orifice (blocked CMV). The areas may change every step.
        """
        if cda_in_m2 < 0.0 or cda_out_m2 < 0.0:
            raise ValueError("effective areas must be ≥ 0")
        ka, sa = self._use(pipe_a, side_a)
        kb, sb = self._use(pipe_b, side_b)
        return self._add(BC_PIPE_PIPE, name, pipes=(ka, kb), sides=(sa, sb), cda_in=cda_in_m2,
                         cda_out=cda_out_m2)

    def add_junction(self, ends, name: str | None = None) -> list[int]:
        """Constant-pressure junction of the pipe ends [(pipe, side), …] (≥ 2); returns the
        branch connections (BC_JUNCTION), one per end, in the given order."""
        ends = list(ends)
        if len(ends) < 2:
            raise ValueError("a junction needs at least two pipe ends")
        jn = len(self._junctions)
        base = name if name is not None else f"junction{jn}"
        conns = []
        for b, (pipe, side) in enumerate(ends):
            k, s = self._use(pipe, side)
            conns.append(self._add(BC_JUNCTION, f"{base}.{b}", pipes=(k, -1), sides=(s, -1),
                                   junction=jn))
        self._junctions.append(conns)
        return conns

    # ---------------------------------------------------------------- build
    def build(self) -> tuple[Network, NetworkState]:
        """Arrays of the network and its initial state."""
        missing = [
            f"{p['name']!r} side {s}"
            for k, p in enumerate(self._pipes)
            for s in (0, 1)
            if (k, s) not in self._used
        ]
        if missing:
            raise ValueError("unconnected pipe ends: " + ", ".join(missing))
        gas = self.gas.copy()
        n_p = len(self._pipes)
        ncell = np.array([p["n"] for p in self._pipes], dtype=np.int64)
        cell0 = np.zeros(n_p, dtype=np.int64)
        face0 = np.zeros(n_p, dtype=np.int64)
        if n_p:
            cell0[1:] = np.cumsum(ncell)[:-1]
            face0[1:] = np.cumsum(ncell + 1)[:-1]
        n_cells = int(ncell.sum())
        n_faces = n_cells + n_p
        dx = np.array([p["length"] / p["n"] for p in self._pipes])
        cell_dia = np.zeros(n_cells)
        cell_vol = np.zeros(n_cells)
        cell_x = np.zeros(n_cells)
        face_area = np.zeros(n_faces)
        q = np.zeros((n_cells, 4))
        for k, p in enumerate(self._pipes):
            n = p["n"]
            xf = np.linspace(0.0, p["length"], n + 1)
            df = p["d0"] + (p["d1"] - p["d0"]) * xf / p["length"]
            face_area[face0[k]:face0[k] + n + 1] = 0.25 * math.pi * df * df
            sl = slice(cell0[k], cell0[k] + n)
            dl, dr = df[:-1], df[1:]
            cell_vol[sl] = math.pi * dx[k] / 12.0 * (dl * dl + dl * dr + dr * dr)
            cell_dia[sl] = 0.5 * (dl + dr)
            cell_x[sl] = 0.5 * (xf[:-1] + xf[1:])
            q[sl] = _conserved(gas, p["p"], p["t"], p["u"], p["y"])
        n_c = len(self._conns)
        jn_first, jn_count, jn_conn = [], [], []
        for conns in self._junctions:
            jn_first.append(len(jn_conn))
            jn_count.append(len(conns))
            jn_conn.extend(conns)
        net = Network(
            gas=gas,
            pipe_cell0=cell0,
            pipe_ncell=ncell,
            pipe_face0=face0,
            pipe_dx_m=dx,
            pipe_t_wall_k=np.array([p["tw"] for p in self._pipes], dtype=float),
            pipe_heat_kind=np.array([p["kind"] for p in self._pipes], dtype=np.int64),
            pipe_heat_mult=np.array([p["hm"] for p in self._pipes], dtype=float),
            pipe_friction_mult=np.array([p["fm"] for p in self._pipes], dtype=float),
            pipe_roughness_m=np.array([p["rough"] for p in self._pipes], dtype=float),
            cell_dia_m=cell_dia,
            cell_vol_m3=cell_vol,
            face_area_m2=face_area,
            bc_type=np.array([c["kind"] for c in self._conns], dtype=np.int64),
            bc_pipe=np.array([c["pipes"] for c in self._conns], dtype=np.int64).reshape(n_c, 2),
            bc_side=np.array([c["sides"] for c in self._conns], dtype=np.int64).reshape(n_c, 2),
            bc_vol=np.array([c["vols"] for c in self._conns], dtype=np.int64).reshape(n_c, 2),
            jn_first=np.array(jn_first, dtype=np.int64),
            jn_count=np.array(jn_count, dtype=np.int64),
            jn_conn=np.array(jn_conn, dtype=np.int64),
            bc_junction=np.array([c["junction"] for c in self._conns], dtype=np.int64),
            cell_x_m=cell_x,
            pipe_length_m=np.array([p["length"] for p in self._pipes], dtype=float),
            pipe_names=tuple(p["name"] for p in self._pipes),
            vol_names=tuple(v["name"] for v in self._vols),
            bc_names=tuple(c["name"] for c in self._conns),
        )
        n_v = len(self._vols)
        vol = np.zeros((n_v, 3))
        for j, v in enumerate(self._vols):
            vol[j] = _volume_mub(gas, v["p"], v["t"], v["y"], v["v"])
        p_face = np.zeros((n_c, 2))
        for c, cd in enumerate(self._conns):
            for e in (0, 1):
                if cd["pipes"][e] >= 0:
                    p_face[c, e] = self._pipes[cd["pipes"][e]]["p"]
        state = NetworkState(
            q=q,
            vol=vol,
            vol_v=np.array([v["v"] for v in self._vols], dtype=float),
            vol_dvdt=np.array([v["dvdt"] for v in self._vols], dtype=float),
            vol_active=np.array([v["active"] for v in self._vols], dtype=np.bool_),
            vol_fixed=np.array([v["fixed"] for v in self._vols], dtype=np.bool_),
            vol_q_loss_w=np.zeros(n_v),
            bc_cda_in=np.array([c["cda_in"] for c in self._conns], dtype=float),
            bc_cda_out=np.array([c["cda_out"] for c in self._conns], dtype=float),
            bc_p_amb=np.array([c["p_amb"] for c in self._conns], dtype=float),
            bc_t_amb=np.array([c["t_amb"] for c in self._conns], dtype=float),
            bc_y_amb=np.array([c["y_amb"] for c in self._conns], dtype=float),
            bc_mdot=np.zeros(n_c),
            bc_mass=np.zeros(n_c),
            bc_mass_b=np.zeros(n_c),
            bc_u_jet=np.zeros(n_c),
            bc_p_face=p_face,
            face_flux=np.zeros((n_faces, 4)),
            time_s=np.zeros(1),
            **_scratch(n_cells, n_v, n_c),
            **_warm_start(n_cells, n_c),
        )
        return net, state


def _conserved(gas, p_pa, t_k, u_m_per_s, y):
    """Conserved (ρ, ρu, E, ρY) from p [Pa], T [K], u [m/s], Y [-] (arrays broadcast)."""
    p_pa, t_k, u_m_per_s, y = np.broadcast_arrays(
        np.asarray(p_pa, float), np.asarray(t_k, float), np.asarray(u_m_per_s, float),
        np.asarray(y, float)
    )
    r = gas[0] + y * (gas[2] - gas[0])
    cv = gas[1] + y * (gas[3] - gas[1])
    rho = p_pa / (r * t_k)
    return np.stack(
        [rho, rho * u_m_per_s, rho * (cv * t_k + 0.5 * u_m_per_s**2), rho * y], axis=-1
    )


def _volume_mub(gas, p_pa, t_k, y, v_m3):
    r = gas[0] + y * (gas[2] - gas[0])
    cv = gas[1] + y * (gas[3] - gas[1])
    m = p_pa * v_m3 / (r * t_k)
    return np.array([m, m * cv * t_k, m * y])


def set_pipe_state(net: Network, state: NetworkState, pipe: int, p_pa, t_k, u_m_per_s=0.0,
                   y=0.0) -> None:
    """Set pipe `pipe`'s cells from p [Pa], T [K], u [m/s] (+x), Y [-] (scalars or per cell)."""
    sl = net.pipe_cells(pipe)
    state.q[sl] = _conserved(net.gas, p_pa, t_k, u_m_per_s, y)
    state.wall_age[0] = 0  # the wall-term cache is refreshed at the next step


def set_volume_state(net: Network, state: NetworkState, vol: int, p_pa: float, t_k: float,
                     y: float = 0.0, v_m3: float | None = None) -> None:
    """Set volume `vol` from p [Pa], T [K], Y [-] (and optionally its volume v_m3 [m³])."""
    if v_m3 is not None:
        state.vol_v[vol] = v_m3
    state.vol[vol] = _volume_mub(net.gas, p_pa, t_k, y, state.vol_v[vol])


def pipe_primitives(net: Network, state: NetworkState, pipe: int) -> dict[str, np.ndarray]:
    """Cell-centre profiles of one pipe: x_m, rho_kg_per_m3, u_m_per_s, p_pa, t_k, y."""
    sl = net.pipe_cells(pipe)
    w = cell_primitives(net.gas, state.q[sl])
    return {"x_m": net.cell_x_m[sl].copy(), "rho_kg_per_m3": w[:, 0], "u_m_per_s": w[:, 1],
            "p_pa": w[:, 2], "t_k": w[:, 3], "y": w[:, 4]}


def total_mass_kg(net: Network, state: NetworkState) -> float:
    """Gas mass in all cells and all non-fixed volumes [kg]."""
    m = float(np.dot(state.q[:, 0], net.cell_vol_m3))
    return m + float(state.vol[~state.vol_fixed, 0].sum())


def total_energy_j(net: Network, state: NetworkState) -> float:
    """Energy (internal + kinetic in cells, internal in non-fixed volumes) [J]."""
    e = float(np.dot(state.q[:, 2], net.cell_vol_m3))
    return e + float(state.vol[~state.vol_fixed, 1].sum())


def total_burned_mass_kg(net: Network, state: NetworkState) -> float:
    """Burned-gas mass in all cells and all non-fixed volumes [kg]."""
    m = float(np.dot(state.q[:, 3], net.cell_vol_m3))
    return m + float(state.vol[~state.vol_fixed, 2].sum())


def time_step_s(net: Network, state: NetworkState, cfl: float = 0.8) -> float:
    """`max_time_step_s` for a network and state [s]."""
    return float(max_time_step_packed(net.kernel_args(), state.kernel_args(), cfl))


def step(net: Network, state: NetworkState, dt_s: float) -> None:
    """One `advance` step of dt_s [s] (Python wrapper)."""
    advance_packed(net.kernel_args(), state.kernel_args(), float(dt_s))


_NO_PROBE = np.zeros(0, dtype=np.int64)


def run_until(net: Network, state: NetworkState, t_end_s: float, cfl: float = 0.8,
              max_steps: int = 100_000_000) -> int:
    """Advance with the largest stable steps until state time = t_end_s [s]; returns the steps.

    The last steps are shortened to land exactly on t_end_s.
    """
    return int(_run_kernel(net.kernel_args(), state.kernel_args(), float(t_end_s), float(cfl),
                           int(max_steps), _NO_PROBE, np.zeros(0), np.zeros((0, 0, 5))))


def run_recording(net: Network, state: NetworkState, t_end_s: float, cells, cfl: float = 0.8
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Like `run_until`, recording after every step the primitives of the given cells.

    Returns (t_s [n_steps], prim [n_steps, len(cells), 5] = ρ, u, p, T, Y).
    """
    probe = np.asarray(cells, dtype=np.int64).reshape(-1)
    ts, ps = [], []
    while state.time_s[0] < t_end_s:
        dt = time_step_s(net, state, cfl)
        chunk = int(min(max((t_end_s - state.time_s[0]) / dt * 1.2 + 16, 16), 2_000_000))
        t_out = np.zeros(chunk)
        p_out = np.zeros((chunk, probe.size, 5))
        n = int(_run_kernel(net.kernel_args(), state.kernel_args(), float(t_end_s), float(cfl),
                            chunk, probe, t_out, p_out))
        ts.append(t_out[:n])
        ps.append(p_out[:n])
        if n == 0:
            break
    if not ts:
        return np.zeros(0), np.zeros((0, probe.size, 5))
    return np.concatenate(ts), np.concatenate(ps)
