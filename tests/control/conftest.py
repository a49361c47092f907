"""A small synthetic COM (random networks on realistic input ranges) for the form tests."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.control.com import NETWORKS, ControlOrientedModel


def _block(rng, lo, hi, y_lo, y_hi, h=(5, 4)):
    n_in = len(lo)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n_w = h[0] * n_in + h[0] + h[1] * h[0] + h[1] + h[1] + 1
    w = rng.normal(0.0, 0.5, n_w)
    return np.concatenate(([n_in, h[0], h[1]], lo, 2.0 / (hi - lo), [y_lo, (y_hi - y_lo) / 2],
                           w))


def synthetic_com(seed: int = 0) -> ControlOrientedModel:
    rng = np.random.default_rng(seed)
    lo5, hi5 = [1000, 20, 95, 91, 0], [4000, 100, 135, 131, 1]
    lo6, hi6 = [1000, 20, 95, 91, 10, 0], [4000, 100, 135, 131, 45, 1]
    ranges = {"torque": (-10.0, 200.0), "residual": (0.05, 0.3),
              "bsfc": (230.0, 600.0), "nox": (1.0, 40.0)}
    nets = {k: _block(rng, lo6, hi6, *ranges[k]) for k in NETWORKS if k != "air"}
    # air flow rising monotonically with MAP (and a little with speed), as an engine's does
    lo5, hi5 = np.asarray(lo5, float), np.asarray(hi5, float)
    w_air = [0.2, 0.5, 0.05, -0.05, -0.1, 0.0, 1.0, 0.0, 1.0, 0.0]  # 5-1-1-1
    nets["air"] = np.concatenate(([5, 1, 1], lo5, 2.0 / (hi5 - lo5), [0.0, 75.0], w_air))
    scalars = {
        "k_m_pa_per_kg": 287.0 * 298.15 * 1.068 / 0.004, "manifold_volume_m3": 0.004,
        "p_amb_pa": 101325.0, "t_amb_k": 298.15, "r_j_per_kg_k": 287.0, "gamma": 1.39,
        "throttle_area_poly_m2": [1e-6, 0.0, 2e-7, 0.0], "throttle_area_min_m2": 2.4e-6,
        "throttle_time_constant_s": 0.02, "throttle_rate_limit_deg_per_s": 1000.0,
        "icl_time_constant_s": 0.1, "icl_rate_limit_deg_per_s": 150.0,
        "ecl_time_constant_s": 0.1, "ecl_rate_limit_deg_per_s": 150.0,
        "cmv_switching_time_s": 0.15, "engine_inertia_kg_m2": 0.18, "n_cylinders": 4.0,
        "displacement_m3": 0.0024, "fuel_air_ratio": 1 / 14.6, "icl_default_atdc": 115.0,
        "ecl_default_btdc": 111.0, "n_sub": 2.0,
    }
    return ControlOrientedModel(scalars, nets, {"synthetic": True})


@pytest.fixture(scope="session")
def com():
    return synthetic_com()
