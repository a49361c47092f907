"""Synthetic stand-ins for tests and benchmarks — NOT the engine's results.

The calibration is built and proven here against a smooth analytic *engine-like* function
and networks trained on it, before the real calibration campaign and the real inverse
networks exist. Nothing in this module comes from the high-fidelity simulation; never present
its maps as the default engine's calibration.

The function (all smooth, so the complex-step derivative is exact to rounding):

* valve overlap ``o = 10 − (ICL − 115) − (ECL − 111)`` [deg CA]; residual fraction
  ``x_r = 0.035 + 0.0032·(o + 25)·(1.15 − BMEP/1000)·(2000/(N + 1000))^0.5``;
* 10–90 % burn duration [deg CA] ``(16 + 110·x_r)·(1 + 4e-5·(N − 2000))·(1 + 25/(BMEP + 60))``,
  ×0.65 with the CMV blocked (faster burn);
* MBT spark ``0.75·burn + 3`` [deg BTDC]; indicated efficiency
  ``0.37·exp(−6e-4·(spark − MBT)²)·(1 − 4·(x_r − 0.06)²)·(1 − 4e-4·(ICL − 110)²)
  ·(1 − 2e-4·(ECL − 108)²)`` (+1 % blocked);
* friction ``FMEP = 60 + 0.012·N + 2.5e-6·N²`` [kPa], pumping ``PMEP = 101.325 − MAP``
  (+6 + 8·(N/3000)² kPa blocked) and
  ``MAP = (BMEP + FMEP + 101.325 + ΔPMEP) / (28·η·(1 − x_r) + 1)``
  (the gross indicated work balances brake, friction and pumping work);
* fuel flow [kg/h] = gross indicated power / (η · 44 MJ/kg).

So more overlap lowers the pumping loss and slows the burn (the trade-off of §5.6), the
blocked CMV burns faster at a small pumping cost, and the COV law of :func:`synthetic_cov`
(exp-linear in burn duration and MAP, chapter 4's form) rises at light load and high overlap.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from enginecal.calibration.problem import CalibrationModels, ExpLinearCov

__all__ = [
    "INPUTS",
    "AnalyticModel",
    "full_load_bmep_kpa",
    "responses",
    "synthetic_cov",
    "synthetic_models",
    "train_standin_networks",
    "training_table",
]

INPUTS: tuple[str, ...] = ("rpm", "bmep_kpa", "icl_atdc", "ecl_btdc", "spark_btdc", "cmv")
"""Inputs of the inverse networks (cmv as text)."""

DISPLACEMENT_M3 = 2.4e-3
LHV_KJ_PER_KG = 44.0e3
RANGES: dict[str, tuple[float, float]] = {
    "rpm": (700.0, 6000.0), "bmep_kpa": (20.0, 950.0), "icl_atdc": (100.0, 130.0),
    "ecl_btdc": (91.0, 126.0), "spark_btdc": (0.0, 50.0)}


def full_load_bmep_kpa(rpm: Any) -> np.ndarray:
    """Stand-in full-load curve [kPa] over speed [rev/min] (peaks near 4000 rpm)."""
    n = np.asarray(rpm, dtype=float)
    return 930.0 - 1.6e-5 * (n - 4000.0) ** 2


def _blocked(cmv: Any) -> np.ndarray:
    c = np.asarray(cmv)
    if c.dtype.kind in "fiuc":
        return c.astype(float)
    return (c.astype(str) == "blocked").astype(float)


def responses(cols: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The stand-in engine's fuel flow [kg/h], MAP [kPa] and burn duration [deg CA] (works
    on complex inputs for the complex-step derivative)."""
    n = np.asarray(cols["rpm"])
    b = np.asarray(cols["bmep_kpa"])
    icl = np.asarray(cols["icl_atdc"])
    ecl = np.asarray(cols["ecl_btdc"])
    s = np.asarray(cols["spark_btdc"])
    blk = _blocked(cols["cmv"])
    o = 10.0 - (icl - 115.0) - (ecl - 111.0)
    xr = 0.035 + 0.0032 * (o + 25.0) * (1.15 - b / 1000.0) * np.sqrt(2000.0 / (n + 1000.0))
    burn = ((16.0 + 110.0 * xr) * (1.0 + 4e-5 * (n - 2000.0)) * (1.0 + 25.0 / (b + 60.0))
            * (1.0 - 0.35 * blk))
    mbt = 0.75 * burn + 3.0
    eta = (0.37 * np.exp(-6e-4 * (s - mbt) ** 2) * (1.0 - 4.0 * (xr - 0.06) ** 2)
           * (1.0 - 4e-4 * (icl - 110.0) ** 2) * (1.0 - 2e-4 * (ecl - 108.0) ** 2)
           * (1.0 + 0.01 * blk))
    fmep = 60.0 + 0.012 * n + 2.5e-6 * n ** 2
    extra = (6.0 + 8.0 * (n / 3000.0) ** 2) * blk
    map_kpa = (b + fmep + 101.325 + extra) / (28.0 * eta * (1.0 - xr) + 1.0)
    imep_g = b + fmep + (101.325 - map_kpa) + extra
    p_ind_kw = imep_g * DISPLACEMENT_M3 * n / 120.0
    fuel = p_ind_kw / (eta * LHV_KJ_PER_KG) * 3600.0
    return {"fuel_flow_kg_per_h": fuel, "map_kpa": map_kpa, "burn_10_90_deg": burn}


def synthetic_cov() -> ExpLinearCov:
    """Stand-in COV-of-IMEP law [%]: ``exp(b0 + b1·burn + b2·MAP)`` per CMV position."""
    return ExpLinearCov({
        "unblocked": {"intercept": -0.3, "coefficients": {"burn_10_90_deg": 0.055,
                                                           "map_kpa": -0.012}},
        "blocked": {"intercept": -0.75, "coefficients": {"burn_10_90_deg": 0.05,
                                                         "map_kpa": -0.010}},
    })


class AnalyticModel:
    """One response of the stand-in engine with the calibration's model interface.

    ``predict`` / ``predict_gradient`` (complex-step derivative: exact to rounding) /
    ``in_domain`` (inside :data:`RANGES`, at or below the stand-in full load, blocked CMV only
    where the plan allows it, and outside ``hole`` — a box ``{name: (lo, hi)}`` of inputs
    taken out of the domain to test that no optimum is reported there).
    """

    def __init__(self, output: str, hole: Mapping[str, tuple[float, float]] | None = None):
        self.output = output
        self.input_names_ = list(INPUTS)
        self.hole = dict(hole or {})
        self.n_calls = 0

    def _f(self, cols: Mapping[str, Any]) -> np.ndarray:
        return responses(cols)[self.output]

    def predict(self, X: Mapping[str, Any]) -> np.ndarray:
        self.n_calls += 1
        return np.real(self._f(X)).astype(float)

    def predict_gradient(self, X: Mapping[str, Any]) -> np.ndarray:
        self.n_calls += 1
        n = len(np.atleast_1d(X["rpm"]))
        k = len(INPUTS) - 1  # the numeric inputs; one stacked call perturbs each in turn
        h = 1e-20
        cols = {}
        for j, name in enumerate(INPUTS[:-1]):
            v = np.tile(np.broadcast_to(np.asarray(X[name], dtype=float), (n,)), k)
            c = v.astype(complex)
            c[j * n:(j + 1) * n] += 1j * h
            cols[name] = c
        cols["cmv"] = np.tile(np.broadcast_to(np.asarray(X["cmv"]), (n,)), k)
        d = np.imag(self._f(cols)) / h
        g = np.zeros((n, len(INPUTS)))
        g[:, :k] = d.reshape(k, n).T
        return g

    def in_domain(self, X: Mapping[str, Any]) -> np.ndarray:
        ok = np.ones(len(np.atleast_1d(X["rpm"])), dtype=bool)
        for name, (lo, hi) in RANGES.items():
            v = np.asarray(X[name], dtype=float)
            ok &= (v >= lo - 1e-9) & (v <= hi + 1e-9)
        rpm = np.asarray(X["rpm"], float)
        bmep = np.asarray(X["bmep_kpa"], float)
        ok &= bmep <= full_load_bmep_kpa(rpm) + 1e-9
        blk = _blocked(X["cmv"]) > 0.5
        ok &= ~blk | ((rpm <= 3000.0 + 1e-9) & (bmep <= 400.0 + 1e-9))
        if self.hole:
            inside = np.ones_like(ok)
            for name, (lo, hi) in self.hole.items():
                v = np.asarray(X[name], dtype=float)
                inside &= (v > lo) & (v < hi)
            ok &= ~inside
        return ok


def synthetic_models(hole: Mapping[str, tuple[float, float]] | None = None) -> CalibrationModels:
    """Analytic stand-in models (fast, exact gradients) — for tests only."""
    return CalibrationModels(
        fuel=AnalyticModel("fuel_flow_kg_per_h", hole), map=AnalyticModel("map_kpa", hole),
        burn=AnalyticModel("burn_10_90_deg", hole), cov=synthetic_cov(),
        displacement_m3=DISPLACEMENT_M3,
        cam_reference={"overlap_deg": 10.0, "icl_atdc": 115.0, "ecl_btdc": 111.0})


def training_table(n: int = 2000, seed: int = 0) -> dict[str, np.ndarray]:
    """A scrambled-Sobol sample of the stand-in engine over the calibration ranges (load as a
    fraction of the stand-in full load; blocked CMV only at ≤ 3000 rpm and ≤ 400 kPa)."""
    from scipy.stats import qmc

    m = max(int(np.ceil(np.log2(max(n, 2)))), 1)
    u = qmc.Sobol(d=6, scramble=True, seed=seed).random_base2(m)[:n]
    lo = np.array([RANGES[k][0] for k in ("rpm", "icl_atdc", "ecl_btdc", "spark_btdc")])
    hi = np.array([RANGES[k][1] for k in ("rpm", "icl_atdc", "ecl_btdc", "spark_btdc")])
    rpm, icl, ecl, spark = (lo + u[:, [0, 2, 3, 4]] * (hi - lo)).T
    frac = 0.03 + 0.97 * u[:, 1]
    bmep = frac * full_load_bmep_kpa(rpm)
    cmv = np.where((u[:, 5] < 0.5) & (rpm <= 3000.0) & (bmep <= 400.0), "blocked",
                   "unblocked").astype(object)
    cols = {"rpm": rpm, "bmep_kpa": bmep, "icl_atdc": icl, "ecl_btdc": ecl,
            "spark_btdc": spark, "cmv": cmv}
    return {**cols, **{k: np.real(v) for k, v in responses(cols).items()}}


def train_standin_networks(n: int = 2000, seed: int = 0,
                           structures: Mapping[str, tuple[int, int]] | None = None,
                           max_epochs: int = 60, n_restarts: int = 1) -> dict[str, Any]:
    """MLP stand-ins of the dissertation's sizes trained on :func:`training_table` (fuel
    6-12-12-1, MAP 6-24-24-1, burn 6-12-12-1 by default). Returns ``{"fuel", "map", "burn"}``."""
    from enginecal.surrogate.mlp import MLPSurrogate

    sizes = {"fuel": (12, 12), "map": (24, 24), "burn": (12, 12), **dict(structures or {})}
    outputs = {"fuel": "fuel_flow_kg_per_h", "map": "map_kpa", "burn": "burn_10_90_deg"}
    table = training_table(n, seed)
    nets = {}
    for role, out in outputs.items():
        m = MLPSurrogate(hidden=sizes[role], n_restarts=n_restarts, max_epochs=max_epochs,
                         seed=seed)
        nets[role] = m.fit(table, inputs=list(INPUTS), output=out)
    return nets
