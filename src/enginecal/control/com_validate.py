"""Validation of the COM against the high-fidelity transient engine (dissertation Figs. 6-6 … 6-8).

Both plants run the same scenarios (throttle steps at 1500 and 3000 rpm, cam and spark steps at
2000 rpm, on the dynamometer) from the same initial commands. Reported per scenario:

* **steady errors** — torque and MAP of the COM against the engine in the last cycle of every
  segment (where both have settled), relative [%];
* **transient errors** — rms torque and MAP differences over the whole run;
* **MAP response time** — after each throttle step, the time until MAP has covered 63.2 % of
  its change (interpolated between cycles), for both plants, and their ratio;

and, from the COM alone, the manifold time constant against speed: the 63.2 % time of the MAP
response to a small throttle step on the dynamometer at 1500 … 4000 rpm, beside the
dissertation's estimate τ_MAP = 2 V_m / (η_v V_d n) (7-19 context: it must shrink as speed
rises).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["VALIDATION_SCENARIOS", "manifold_time_constants", "map_response_times",
           "validate_com"]

VALIDATION_SCENARIOS = ("throttle_step_1500", "throttle_step_3000", "cam_step_2000",
                        "spark_step_2000")


def map_response_times(rows: list[dict], scenario) -> list[float]:
    """63.2 % MAP response time [s] after each segment that changes the throttle."""
    t = np.array([r["time_s"] for r in rows])
    m = np.array([r["map_kpa"] for r in rows])
    seg = np.array([r["segment"] for r in rows])
    out = []
    for i, s in enumerate(scenario.segments):
        if i == 0 or s.throttle_deg is None:
            continue
        idx = np.nonzero(seg == i)[0]
        if idx.size < 3:
            continue
        k0 = idx[0]
        t_step = t[k0 - 1]  # the step acts from the end of the previous cycle on
        m0, m1 = m[k0 - 1], m[idx[-1]]
        if abs(m1 - m0) < 1e-6:
            continue
        frac = (m[idx] - m0) / (m1 - m0)
        j = int(np.argmax(frac >= 1.0 - math.exp(-1.0)))
        if j == 0:
            # reached within the first cycle: interpolate from the step instant
            out.append(float((t[idx[0]] - t_step) * (1.0 - math.exp(-1.0)) / max(frac[0], 1e-9)))
            continue
        f0, f1 = frac[j - 1], frac[j]
        tj = t[idx[j - 1]] + (1.0 - math.exp(-1.0) - f0) / (f1 - f0) * (t[idx[j]] - t[idx[j - 1]])
        out.append(float(tj - t_step))
    return out


def manifold_time_constants(com, speeds_rpm=(1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0),
                            map_kpa: float = 50.0, step_deg: float = 0.5) -> list[dict]:
    """COM manifold time constant [s] against speed: 63.2 % MAP response to a small throttle
    step (throttle lag included) from the throttle giving ``map_kpa`` at each speed, with the
    estimate 2 V_m/(η_v V_d n) (η_v at manifold density)."""
    from scipy.optimize import brentq

    s = com.scalars
    icl, ecl = s["icl_default_atdc"], s["ecl_default_btdc"]
    out = []
    for n in speeds_rpm:
        def map_err(a, n=n):
            return com.steady_state(n, a, icl, ecl, 30.0, 0.0)[0] / 1e3 - map_kpa

        throttle_deg = float(brentq(map_err, 2.0, 60.0, xtol=1e-3))
        x = com.steady_state(n, throttle_deg, icl, ecl, 30.0, 0.0)
        u = np.array([throttle_deg + step_deg, s["icl_default_atdc"], s["ecl_default_btdc"],
                      30.0, 0.0, 0.0, n])
        xs, ys = com.simulate(x, u, 60)
        pm = xs[:, 0]
        frac = (pm - pm[0]) / (pm[-1] - pm[0])
        t = np.arange(len(pm)) * 120.0 / n
        j = int(np.argmax(frac >= 1.0 - math.exp(-1.0)))
        tau = t[j - 1] + (1.0 - math.exp(-1.0) - frac[j - 1]) / (frac[j] - frac[j - 1]) \
            * (t[j] - t[j - 1])
        # η_v from the steady air flow at the start, at manifold density
        air = ys[0, 10] / 3600.0
        rho = pm[0] / (s["r_j_per_kg_k"] * s["t_amb_k"])
        eta_v = air / (rho * s["displacement_m3"] * n / 120.0)
        tau_est = 2.0 * s["manifold_volume_m3"] / (eta_v * s["displacement_m3"] * n / 60.0)
        out.append({"rpm": n, "throttle_deg": throttle_deg, "tau_map_s": float(tau),
                    "tau_estimate_s": float(tau_est),
                    "vol_eff": float(eta_v), "map_kpa": float(pm[0] / 1e3)})
    return out


def _rel(a: float, b: float) -> float:
    return float(100.0 * (a - b) / b) if b != 0 else float("nan")


def validate_com(com, spec, scenarios=VALIDATION_SCENARIOS, engine=None, progress=None) -> dict:
    """Run the validation scenarios on both plants; returns the report (see module doc)."""
    from enginecal.control.com_plant import ComPlant
    from enginecal.control.scenario import load_scenario, make_load, run_scenario
    from enginecal.engines.sections_transient import transient_sections
    from enginecal.sim.engine import Engine, SimulationOptions, run_operating_point
    from enginecal.sim.transient import TransientEngine

    sections = transient_sections(spec)
    eng = engine or Engine(spec, SimulationOptions(tolerance=1e-3, max_cycles=40))
    report = {"scenarios": {}}
    for name in scenarios:
        sc = load_scenario(name).check_against(spec)
        op = sc.initial.operating_point(spec)
        sol = run_operating_point(eng, op)
        hifi = TransientEngine(eng, op, load=make_load(sc, sol.outputs["torque_nm"]),
                               sections=sections, solution=sol)
        init = sc.initial
        start = {"rpm": init.rpm, "throttle_deg": init.throttle_deg, "bmep_kpa": init.bmep_kpa,
                 "spark_btdc": init.spark_btdc, "icl_atdc": init.icl_atdc,
                 "ecl_btdc": init.ecl_btdc, "cmv": init.cmv}
        comp = ComPlant(com, start, None, sections)
        rows_h = run_scenario(sc, hifi)
        rows_c = run_scenario(sc, comp)
        segs = []
        for i in range(len(sc.segments)):
            kh = max(k for k, r in enumerate(rows_h) if r["segment"] == i)
            segs.append({
                "segment": i,
                "torque_hifi_nm": rows_h[kh]["torque_nm"], "torque_com_nm": rows_c[kh]["torque_nm"],
                "torque_error_pct": _rel(rows_c[kh]["torque_nm"], rows_h[kh]["torque_nm"]),
                "map_hifi_kpa": rows_h[kh]["map_kpa"], "map_com_kpa": rows_c[kh]["map_kpa"],
                "map_error_pct": _rel(rows_c[kh]["map_kpa"], rows_h[kh]["map_kpa"]),
            })
        th = np.array([r["torque_nm"] for r in rows_h])
        tc = np.array([r["torque_nm"] for r in rows_c])
        mh = np.array([r["map_kpa"] for r in rows_h])
        mc = np.array([r["map_kpa"] for r in rows_c])
        rt_h = map_response_times(rows_h, sc)
        rt_c = map_response_times(rows_c, sc)
        report["scenarios"][name] = {
            "cycles": len(rows_h),
            "steady": segs,
            "torque_rms_error_nm": float(np.sqrt(np.mean((tc - th) ** 2))),
            "map_rms_error_kpa": float(np.sqrt(np.mean((mc - mh) ** 2))),
            "map_response_time_hifi_s": rt_h,
            "map_response_time_com_s": rt_c,
            "map_response_time_ratio": [c / h for c, h in zip(rt_c, rt_h, strict=False)
                                        if h > 0],
            "trajectory": {"time_s": [r["time_s"] for r in rows_h],
                           "torque_hifi_nm": th.tolist(), "torque_com_nm": tc.tolist(),
                           "map_hifi_kpa": mh.tolist(), "map_com_kpa": mc.tolist()},
        }
        if progress is not None:
            progress(name, report["scenarios"][name])
    steady = [s for v in report["scenarios"].values() for s in v["steady"]]
    ratios = [r for v in report["scenarios"].values() for r in v["map_response_time_ratio"]]
    report["max_steady_torque_error_pct"] = max(abs(s["torque_error_pct"]) for s in steady)
    report["max_steady_map_error_pct"] = max(abs(s["map_error_pct"]) for s in steady)
    report["map_response_time_ratio"] = ratios
    report["manifold_time_constant"] = manifold_time_constants(com)
    return report
