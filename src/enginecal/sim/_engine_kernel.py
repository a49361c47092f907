"""Numba inner loop of the full engine: gas-exchange cylinders inside the 1-D network.

Between two cylinder events (IVC or EVO of any cylinder) the network of
:mod:`enginecal.sim.gasdyn` is stepped here with the CFL time step, and every cylinder whose
valves are open is a 0-D volume of the network whose volume, valve flow areas, wall heat loss
and K–k turbulence are updated each step. The closed part of each cylinder's cycle is computed
by the two-zone kernel (:mod:`enginecal.sim._cylinder_kernel`) when the cylinder reaches IVC
(called from Python: :mod:`enginecal.sim.engine`), since with shut valves it does not interact
with the network.

Arrays (n_c cylinders):
  cyl_i[n_c, 3]   int: network volume index, intake-valve connection, exhaust-valve connection
  cyl_f[n_c, 4]   float: firing-TDC angle [deg engine], open flag (1 = valves can be open),
                  this cylinder's IVC and EVO [deg, 0..720 cylinder frame] (per cylinder, so
                  that in a transient each cylinder keeps the cam position it latched)
  kk[n_c, 2]      K, k of the K–k cascade (2-4)–(2-7) [J]
  acc[n_c, N_ACC] cycle accumulators (see A_* below)
  par[N_EP]       engine scalars (see E_* below)
  valve tables    th_tab [deg, 0..720 cylinder frame], cda tables [n_c, n_tab] [m²], one row
                  per cylinder: intake in/out, exhaust in/out (in = into the cylinder)

Engine speed is ``par[E_RPM]``, constant within one call; the transient plant
(:mod:`enginecal.sim.transient`) changes it between calls (at every cylinder event).
"""

from __future__ import annotations

import math

from numba import njit

from enginecal.physics.heat_transfer import woschni_coefficient_w_per_m2_k
from enginecal.physics.kinematics import (
    cylinder_dvdtheta_m3_per_rad,
    cylinder_volume_m3,
    piston_displacement_m,
)
from enginecal.physics.turbulence import integral_scale_m
from enginecal.sim.gasdyn import (
    _connections,
    _internal_fluxes,
    _r_cv,
    _reconstruct,
    _time_step,
    _update_cells,
    _update_volumes,
)

#: Sources (relative to the enginecal package) whose numba functions and constants this
#: module's compiled kernels (run_to_event) inline. numba's ``cache=True`` keys a cached kernel
#: on its own file's contents only: after an edit of one of these alone it would load the
#: stale kernel. ``NUMBA_DEPENDENCY_SHA256`` is their hash
#: (`enginecal.cache.numba_dependency_hash`); tests/sim/test_kernel_caches.py fails until it
#: is updated (``python scripts/update_numba_hashes.py``), and updating it (an edit of this
#: file) makes numba compile afresh.
NUMBA_DEPENDENCIES = ("constants.py", "physics/heat_transfer.py", "physics/kinematics.py",
                       "physics/turbulence.py", "physics/valves.py", "sim/gasdyn.py")
NUMBA_DEPENDENCY_SHA256 = "ee0a6e1e7d9a78418d1790289736359fd13dea6e5eab6b8a39e522328034bbd9"

(
    E_BORE,
    E_STROKE,
    E_ROD,
    E_CR,
    E_RPM,
    E_WO_C1,
    E_WO_TEXP,
    E_WO_C2GE,
    E_T_WALL,
    E_A_HEAD,
    E_A_PISTON,
    E_DECK,
    E_CBETA,
    E_IVC720,  # default IVC/EVO of the point (the per-cylinder ones are in cyl_f[:, 2:4])
    E_EVO720,
    E_DTH_TAB,
    E_N_TAB,
    E_CFL,
    E_PLENUM_VOL,
    E_CMV_PIPE_CELL,
    E_EXH_FACE,
    E_DT_FIXED,
) = range(22)
N_EP = 22

# Per-cylinder accumulators over a cycle
(
    A_W_OPEN,  # ∫ p dV with the valves open [J]
    A_W_GROSS_OPEN,  # part of it inside the gross window (θ_c in 540..720 or 0..180) [J]
    A_M_IN_INT,  # mass into the cylinder through the intake valves [kg]
    A_M_OUT_INT,  # back-flow out through the intake valves [kg]
    A_M_OUT_EXH,  # mass out through the exhaust valves [kg]
    A_M_IN_EXH,  # exhaust back-flow into the cylinder [kg]
    A_Q_OPEN,  # wall heat loss with the valves open [J]
) = range(7)
N_ACC = 7

# Engine-wide accumulators (index into eacc)
G_T, G_P_PLENUM, G_P_CMV, G_M_EXH, G_H_EXH, G_DT_MIN, G_N_CFL_CAP = range(7)
N_GACC = 7


@njit(cache=True, inline="always")
def _interp_tab(th_c, par, tab, c):
    x = th_c / par[E_DTH_TAB]
    i = int(x)
    n = int(par[E_N_TAB])
    if i >= n - 1:
        i = n - 2
    w = x - i
    return (1.0 - w) * tab[c, i] + w * tab[c, i + 1]


@njit(cache=True, inline="always")
def _cylinder_updates(theta_deg, dt_s, par, gas, cyl_i, cyl_f, kk, acc, th_tab, cda_int_in,
                      cda_int_out, cda_exh_in, cda_exh_out, vol, vol_v, vol_dvdt, vol_active,
                      vol_q_loss_w, bc_cda_in, bc_cda_out, bc_mdot, bc_u_jet):
    """Set volumes, valve areas and heat loss of the open cylinders; advance their K–k by dt."""
    omega = par[E_RPM] * math.pi / 30.0
    sp = 2.0 * par[E_STROKE] * par[E_RPM] / 60.0
    for c in range(cyl_i.shape[0]):
        j = cyl_i[c, 0]
        ci = cyl_i[c, 1]
        ce = cyl_i[c, 2]
        if cyl_f[c, 1] < 0.5:
            bc_cda_in[ci] = 0.0
            bc_cda_out[ci] = 0.0
            bc_cda_in[ce] = 0.0
            bc_cda_out[ce] = 0.0
            continue
        th_c = (theta_deg - cyl_f[c, 0]) % 720.0
        # intake connection is pipe→volume(cylinder): "in" = into the volume
        bc_cda_in[ci] = _interp_tab(th_c, par, cda_int_in, c)
        bc_cda_out[ci] = _interp_tab(th_c, par, cda_int_out, c)
        bc_cda_in[ce] = _interp_tab(th_c, par, cda_exh_in, c)
        bc_cda_out[ce] = _interp_tab(th_c, par, cda_exh_out, c)
        th = math.radians(th_c)
        v = cylinder_volume_m3(th, par[E_BORE], par[E_STROKE], par[E_ROD], par[E_CR])
        dvdt = cylinder_dvdtheta_m3_per_rad(th, par[E_BORE], par[E_STROKE], par[E_ROD],
                                            par[E_CR]) * omega
        vol_v[j] = v
        vol_dvdt[j] = dvdt
        m = vol[j, 0]
        y = vol[j, 2] / m
        r, cv = _r_cv(gas, y)
        t = vol[j, 1] / (m * cv)
        p = m * r * t / v
        # Woschni with the gas-exchange constant (docs/physics.md §6.1), area-weighted wall T
        h = woschni_coefficient_w_per_m2_k(p, t, par[E_BORE], par[E_WO_C2GE] * sp,
                                           par[E_WO_C1], par[E_WO_TEXP])
        x_p = piston_displacement_m(th, par[E_STROKE], par[E_ROD])
        area = par[E_A_HEAD] + par[E_A_PISTON] + math.pi * par[E_BORE] * (par[E_DECK] + x_p)
        q_loss = h * area * (t - par[E_T_WALL])
        vol_q_loss_w[j] = q_loss
        # K–k cascade fed by the valve jets (2-4)–(2-10). Connection flows are positive into
        # the pipe end, i.e. out of the cylinder.
        m_in = 0.0
        e_in = 0.0
        m_out = 0.0
        for cc in (ci, ce):
            md = bc_mdot[cc]
            if md < 0.0:
                m_in -= md
                e_in += 0.5 * (-md) * bc_u_jet[cc] * bc_u_jet[cc]
            else:
                m_out += md
        k_mean = max(kk[c, 0], 0.0)
        k_turb = max(kk[c, 1], 1e-12 * m)
        l_int = integral_scale_m(v, par[E_BORE])
        u_prime = math.sqrt(2.0 * k_turb / (3.0 * m))
        prod = 0.3307 * par[E_CBETA] * (k_mean / l_int) * math.sqrt(k_turb / m)
        eps = u_prime**3 / l_int
        kk[c, 0] = k_mean + dt_s * (e_in - prod - k_mean * m_out / m)
        kk[c, 1] = k_turb + dt_s * (prod - m * eps - k_turb * m_out / m)
        if kk[c, 0] < 0.0:
            kk[c, 0] = 0.0
        if kk[c, 1] < 1e-12 * m:
            kk[c, 1] = 1e-12 * m
        # accumulators (flows of the last network step, applied over this step: first order)
        acc[c, A_W_OPEN] += p * dvdt * dt_s
        if th_c >= 540.0 or th_c <= 180.0:
            acc[c, A_W_GROSS_OPEN] += p * dvdt * dt_s
        acc[c, A_Q_OPEN] += q_loss * dt_s
        md = bc_mdot[ci]
        if md < 0.0:
            acc[c, A_M_IN_INT] -= md * dt_s
        else:
            acc[c, A_M_OUT_INT] += md * dt_s
        md = bc_mdot[ce]
        if md > 0.0:
            acc[c, A_M_OUT_EXH] += md * dt_s
        else:
            acc[c, A_M_IN_EXH] -= md * dt_s
    return 0


@njit(cache=True, _nrt=False)
def run_to_event(net_args, state_args, par, cyl_i, cyl_f, kk, acc, eacc, th_tab, cda_int_in,
                 cda_int_out, cda_exh_in, cda_exh_out, theta_deg, theta_stop_deg, rec_theta,
                 rec_p, rec_n, rec_stride, sched_dt, bin_min_dt):
    """Step the engine from θ until a cylinder reaches IVC or EVO, or θ reaches θ_stop.

    The time step: the CFL step of `max_time_step_s` (par[E_CFL]), or a deterministic step
    that is the same in every cycle, so that the discrete map does not move with the state
    (see the comment at the fixed step below). With n_b = sched_dt.size > 0 the engine cycle is
    cut into n_b crank-angle bins of 720/n_b deg; a bin with sched_dt[b] > 0 is crossed in
    steps of sched_dt[b] [s] (the caller makes it an integer fraction of the bin: the steps
    land on its end, and the last is stretched by ≤ 5 % rather than leave a sliver), capped by
    the CFL step (each such step counts in eacc[G_N_CFL_CAP]); bin_min_dt[b] collects the
    smallest CFL step seen in bin b [s] (≤ 0 = none yet), from which the caller builds the
    schedule. With sched_dt[b] = 0 (or n_b = 0) the step is par[E_DT_FIXED] when > 0, else the
    CFL step, both capped by the CFL step.

    Returns (θ [deg, engine], event): event = −1 at θ_stop, else 2·c + 0 for IVC of cylinder c
    and 2·c + 1 for EVO. Every ``rec_stride`` steps (while k < rec_theta.size; rec_n[0] counts)
    rec_theta[k] = θ and rec_p[k, 4c:4c+4] = cylinder c's pressure [Pa] and temperature [K]
    (NaN while closed), intake- and exhaust-valve mass flow into the cylinder [kg/s];
    rec_p[k, 4 n_c] = plenum pressure [Pa].
    """
    # the arrays by name, once per call: the network's kernels below are inlined
    # (inline="always"), so passing them costs no reference counting per step. Before, the
    # tuples were unpacked into non-inlined calls at every step, and numba's atomic
    # incref/decref of ~600 arrays per step took ~40 % of the engine's CPU time (perf).
    # The names follow gasdyn.NET_KERNEL_ARGS / STATE_KERNEL_ARGS (tests/sim/test_kernel_caches.py).
    (
        gas, pipe_cell0, pipe_ncell, pipe_face0, pipe_dx_m, pipe_t_wall_k, pipe_heat_kind,
        pipe_heat_mult, pipe_friction_mult, pipe_roughness_m, cell_dia_m, cell_vol_m3,
        face_area_m2, bc_type, bc_pipe, bc_side, bc_vol, jn_first, jn_count, jn_conn,
    ) = net_args
    (
        q, vol, vol_v, vol_dvdt, vol_active, vol_fixed, vol_q_loss_w, bc_cda_in, bc_cda_out,
        bc_p_amb, bc_t_amb, bc_y_amb, bc_mdot, bc_mass, bc_mass_b, bc_u_jet, bc_p_face,
        face_flux, time_s, w, wl, wr, vol_acc, work, rc, bc_slope, cell_wall, wall_age,
        bc_p_prev,
    ) = state_args
    omega_deg = par[E_RPM] * 6.0  # [deg/s]
    n_c = cyl_i.shape[0]
    step = 0
    dt_prev = 0.0
    while True:
        if theta_deg >= theta_stop_deg:
            return theta_deg, -1
        # volumes, valve areas and heat loss at θ; K–k and accumulators advanced over the
        # previous step with that step's valve flows (the network's last records)
        _cylinder_updates(theta_deg, dt_prev, par, gas, cyl_i, cyl_f, kk, acc, th_tab,
                          cda_int_in, cda_int_out, cda_exh_in, cda_exh_out, vol, vol_v,
                          vol_dvdt, vol_active, vol_q_loss_w, bc_cda_in, bc_cda_out, bc_mdot,
                          bc_u_jet)
        dt = _time_step(gas, pipe_cell0, pipe_ncell, pipe_face0, pipe_dx_m, face_area_m2, bc_type,
                        bc_pipe, bc_side, bc_vol, q, vol, vol_v, vol_active, vol_fixed,
                        bc_cda_in, bc_cda_out, vol_acc, par[E_CFL])  # = max_time_step_s
        if eacc[G_DT_MIN] <= 0.0 or dt < eacc[G_DT_MIN]:
            eacc[G_DT_MIN] = dt
        # a fixed step or a crank-angle schedule (when set) keeps the discrete map the same
        # from cycle to cycle: with a state-dependent CFL step the MUSCL–Hancock solution's
        # small Δt dependence fed back into period-3..5 limit cycles of 0.5–3 % at some
        # operating points
        land = False
        bin_end = 0.0
        n_b = sched_dt.shape[0]
        b = -1
        k_abs = 0.0
        if n_b > 0:
            bw = 720.0 / n_b
            k_abs = math.floor(theta_deg / bw + 1e-9)
            b = int(k_abs) % n_b
            if bin_min_dt[b] <= 0.0 or dt < bin_min_dt[b]:
                bin_min_dt[b] = dt
        if b >= 0 and sched_dt[b] > 0.0:
            stretch = 1.05
            if sched_dt[b] <= dt:
                dt = sched_dt[b]
            else:
                eacc[G_N_CFL_CAP] += 1.0
                stretch = 1.0
            bin_end = (k_abs + 1.0) * bw
            rem = (bin_end - theta_deg) / omega_deg
            if rem <= stretch * dt:
                dt = rem
                land = True
            if abs(bin_end - theta_stop_deg) < 1e-9:
                bin_end = theta_stop_deg
            elif theta_deg + dt * omega_deg > theta_stop_deg:
                dt = (theta_stop_deg - theta_deg) / omega_deg + 1e-12
                land = False
        else:
            if par[E_DT_FIXED] > 0.0 and par[E_DT_FIXED] < dt:
                dt = par[E_DT_FIXED]
            if theta_deg + dt * omega_deg > theta_stop_deg:
                dt = (theta_stop_deg - theta_deg) / omega_deg + 1e-12
        # land exactly on the next cylinder event (IVC of an open, EVO of a closed cylinder),
        # so that the trapped state never depends on where the CFL steps happen to fall
        for c in range(n_c):
            a0 = (theta_deg - cyl_f[c, 0]) % 720.0
            ev = cyl_f[c, 2] if cyl_f[c, 1] > 0.5 else cyl_f[c, 3]
            d_ev = (ev - a0) % 720.0
            if 1e-9 < d_ev < dt * omega_deg:
                dt = d_ev / omega_deg * (1.0 + 1e-12)
                land = False
        # = gasdyn.advance(..., dt), its body written out: CPython passes a call of more
        # than 30 arguments as *args, which numba cannot inline, so calling advance would
        # pay the reference counting of its 49 arrays every step
        _reconstruct(gas, pipe_cell0, pipe_ncell, pipe_dx_m, pipe_face0, cell_vol_m3,
                     face_area_m2, q, w, wl, wr, dt)
        _internal_fluxes(pipe_cell0, pipe_ncell, pipe_face0, face_area_m2, w, wl, wr, face_flux)
        _connections(gas, pipe_cell0, pipe_ncell, pipe_face0, face_area_m2, bc_type, bc_pipe,
                     bc_side, bc_vol, jn_first, jn_count, jn_conn, vol, vol_v, vol_active,
                     bc_cda_in, bc_cda_out, bc_p_amb, bc_t_amb, bc_y_amb, bc_mdot, bc_mass,
                     bc_mass_b, bc_u_jet, bc_p_face, face_flux, wl, wr, vol_acc, work, rc,
                     bc_slope, bc_p_prev, dt)
        _update_cells(gas, pipe_cell0, pipe_ncell, pipe_face0, pipe_t_wall_k, pipe_heat_kind,
                      pipe_heat_mult, pipe_friction_mult, pipe_roughness_m, cell_dia_m,
                      cell_vol_m3, face_area_m2, q, w, wl, wr, face_flux, cell_wall, wall_age,
                      dt)
        _update_volumes(gas, vol, vol_v, vol_dvdt, vol_active, vol_fixed, vol_q_loss_w,
                        vol_acc, dt)
        time_s[0] += dt
        dt_prev = dt
        # engine-wide accumulators: plenum and behind-CMV pressures, exhaust enthalpy flow
        eacc[G_T] += dt
        jp = int(par[E_PLENUM_VOL])
        m = vol[jp, 0]
        y = vol[jp, 2] / m
        r, cv = _r_cv(gas, y)
        eacc[G_P_PLENUM] += dt * (vol[jp, 1] / cv) * r / vol_v[jp]
        ic = int(par[E_CMV_PIPE_CELL])
        rho = q[ic, 0]
        u = q[ic, 1] / rho
        yc = q[ic, 3] / rho
        r_c, cv_c = _r_cv(gas, yc)
        eacc[G_P_CMV] += dt * (r_c / cv_c) * (q[ic, 2] - 0.5 * rho * u * u)
        fe = int(par[E_EXH_FACE])
        eacc[G_M_EXH] += dt * face_flux[fe, 0]
        eacc[G_H_EXH] += dt * face_flux[fe, 2]
        th_old = theta_deg
        if land:  # exactly on the bin's end (bins tile the cycle: θ_stop is one of them)
            theta_deg = bin_end
            # the wall terms are refreshed at the first step of a bin and every
            # WALL_REFRESH_STEPS after it, the same steps in every cycle
            wall_age[0] = 0
        else:
            theta_deg += dt * omega_deg
        step += 1
        k = rec_n[0]
        if step % rec_stride == 0 and k < rec_theta.shape[0]:
            rec_theta[k] = theta_deg
            for c in range(n_c):
                j = cyl_i[c, 0]
                if cyl_f[c, 1] > 0.5:
                    mm = vol[j, 0]
                    yy = vol[j, 2] / mm
                    rr, cvv = _r_cv(gas, yy)
                    tt = vol[j, 1] / (mm * cvv)
                    rec_p[k, 4 * c] = mm * rr * tt / vol_v[j]
                    rec_p[k, 4 * c + 1] = tt
                else:
                    rec_p[k, 4 * c] = math.nan
                    rec_p[k, 4 * c + 1] = math.nan
                # valve flows, positive into the cylinder [kg/s]
                rec_p[k, 4 * c + 2] = -bc_mdot[cyl_i[c, 1]]
                rec_p[k, 4 * c + 3] = -bc_mdot[cyl_i[c, 2]]
            rec_p[k, 4 * n_c] = (vol[jp, 1] / cv) * r / vol_v[jp]
            rec_n[0] = k + 1
        # events
        for c in range(n_c):
            a0 = (th_old - cyl_f[c, 0]) % 720.0
            a1 = a0 + (theta_deg - th_old)
            if cyl_f[c, 1] > 0.5:
                ev = cyl_f[c, 2]
                if a0 < ev <= a1 or a0 < ev + 720.0 <= a1:
                    return theta_deg, 2 * c
            else:
                ev = cyl_f[c, 3]
                if a0 < ev <= a1 or a0 < ev + 720.0 <= a1:
                    return theta_deg, 2 * c + 1
