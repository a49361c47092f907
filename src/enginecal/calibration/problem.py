"""The per-cell calibration problem of the dissertation's chapter 5 (Fig. 5-5, eqs. 5-1 to 5-5).

At one map cell (engine speed ``rpm`` [rev/min], brake mean effective pressure ``bmep_kpa``
[kPa], charge-motion-valve position ``cmv``) the decision variables are the cam centrelines
and the spark advance, ``x = (icl_atdc, ecl_btdc, spark_btdc)`` [deg]. Inverse networks give
the engine's responses directly at the target load (no iteration on the throttle):

* fuel flow ``fuel_flow_kg_per_h`` [kg/h] → brake specific fuel consumption (eq. 5-1)::

      P_b [kW] = BMEP [kPa] · V_d [m³] · N [rev/min] / 120          (four-stroke)
      bsfc [g/kWh] = 1000 [g/kg] · ṁ_f [kg/h] / P_b [kW]

  which is the dissertation's ``bsfc = ṁ_f [g/h] · 2 · 10³ · 60 / (BMEP [kPa] · V_d [dm³] ·
  N [rpm])`` in other units;
* manifold pressure ``map_kpa`` [kPa] and 10–90 % burn duration ``burn_10_90_deg`` [deg CA],
  which feed the COV-of-IMEP law (chapter 4) together with spark, speed and valve overlap.

Every model is pluggable: any object with ``predict(table)``, ``predict_gradient(table)`` (or
the older ``gradient``) and ``in_domain(table)`` over named inputs (``input_names_`` or
``feature_names_in_``) drops in — the MLP surrogates, the sensors, or the synthetic stand-ins
of :mod:`enginecal.calibration.synthetic`. Gradients with respect to ``x`` are exact: the
networks' analytic input gradients chained with the derivative of bsfc and of the COV law.

Bounds (5-3): ICL 100–130 deg ATDC, ECL 90–126 deg BTDC, spark 0–50 deg BTDC, each
intersected with the engine's cam authority (``valves.*.centreline_limits_deg``); the blocked
CMV only at ≤ 3000 rpm and ≤ 400 kPa BMEP.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from enginecal.errors import bad

__all__ = [
    "CMV_POSITIONS",
    "DECISION",
    "Bounds",
    "CalibrationModels",
    "ExpLinearCov",
    "ModelAdapter",
    "as_cov_model",
    "brake_power_kw",
    "bsfc_g_per_kwh",
]

DECISION: tuple[str, ...] = ("icl_atdc", "ecl_btdc", "spark_btdc")
"""The decision variables of one cell, in the column order of every gradient here."""

CMV_POSITIONS: tuple[str, ...] = ("unblocked", "blocked")
"""Charge-motion-valve positions."""

# Default bounds of (5-3) [deg].
ICL_RANGE_ATDC = (100.0, 130.0)
ECL_RANGE_BTDC = (90.0, 126.0)
SPARK_RANGE_BTDC = (0.0, 50.0)
BLOCKED_RPM_MAX = 3000.0
BLOCKED_BMEP_MAX_KPA = 400.0


def brake_power_kw(rpm: Any, bmep_kpa: Any, displacement_m3: float) -> np.ndarray:
    """Brake power [kW] of a four-stroke engine: BMEP [kPa] · V_d [m³] · N [rev/min] / 120."""
    return np.asarray(bmep_kpa, dtype=float) * displacement_m3 * np.asarray(rpm, float) / 120.0


def bsfc_g_per_kwh(fuel_flow_kg_per_h: Any, rpm: Any, bmep_kpa: Any,
                   displacement_m3: float) -> np.ndarray:
    """Brake specific fuel consumption [g/kWh] from fuel flow [kg/h] (eq. 5-1).

    ``bsfc = 1000 · ṁ_f / P_b`` with ``P_b = BMEP · V_d · N / 120`` [kW]; BMEP in kPa, V_d in
    m³, N in rev/min. Computing bsfc from the fuel flow avoids the singular behaviour of a
    bsfc network near zero BMEP (the dissertation's reason for the inverse fuel network).

    >>> round(float(bsfc_g_per_kwh(1.0, 2000.0, 100.0, 2.4e-3)), 3)  # 1 kg/h at 4 kW
    250.0
    """
    return 1000.0 * np.asarray(fuel_flow_kg_per_h, float) / brake_power_kw(
        rpm, bmep_kpa, displacement_m3)


# =============================================================================================
# Bounds
# =============================================================================================


@dataclass(frozen=True)
class Bounds:
    """Bounds of the decision variables [deg] and the blocked-CMV region of (5-3).

    Use :meth:`from_spec` to intersect the dissertation's ranges with an engine's cam
    authority (``valves.intake/exhaust.centreline_limits_deg``).
    """

    icl_atdc: tuple[float, float] = ICL_RANGE_ATDC
    ecl_btdc: tuple[float, float] = ECL_RANGE_BTDC
    spark_btdc: tuple[float, float] = SPARK_RANGE_BTDC
    blocked_rpm_max: float = BLOCKED_RPM_MAX
    blocked_bmep_max_kpa: float = BLOCKED_BMEP_MAX_KPA

    def __post_init__(self) -> None:
        for name in DECISION:
            lo, hi = getattr(self, name)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise bad(name, f"[{lo:g}, {hi:g}]", "a range [low, high] with low < high "
                          "(after intersecting with the cam authority)")

    @classmethod
    def from_spec(cls, spec: Any, icl_atdc: tuple[float, float] = ICL_RANGE_ATDC,
                  ecl_btdc: tuple[float, float] = ECL_RANGE_BTDC,
                  spark_btdc: tuple[float, float] = SPARK_RANGE_BTDC,
                  blocked_rpm_max: float = BLOCKED_RPM_MAX,
                  blocked_bmep_max_kpa: float = BLOCKED_BMEP_MAX_KPA) -> Bounds:
        """The given ranges intersected with the spec's centreline limits (cam authority)."""
        ilo, ihi = (float(v) for v in spec.valves.intake.centreline_limits_deg)
        elo, ehi = (float(v) for v in spec.valves.exhaust.centreline_limits_deg)
        return cls(icl_atdc=(max(icl_atdc[0], ilo), min(icl_atdc[1], ihi)),
                   ecl_btdc=(max(ecl_btdc[0], elo), min(ecl_btdc[1], ehi)),
                   spark_btdc=(float(spark_btdc[0]), float(spark_btdc[1])),
                   blocked_rpm_max=blocked_rpm_max, blocked_bmep_max_kpa=blocked_bmep_max_kpa)

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds of (ICL, ECL, spark) [deg]."""
        return np.array([getattr(self, n)[0] for n in DECISION], dtype=float)

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds of (ICL, ECL, spark) [deg]."""
        return np.array([getattr(self, n)[1] for n in DECISION], dtype=float)

    def blocked_allowed(self, rpm: Any, bmep_kpa: Any) -> np.ndarray:
        """Where the blocked CMV may be used (≤ ``blocked_rpm_max``, ≤ ``blocked_bmep_max_kpa``)."""
        return ((np.asarray(rpm, float) <= self.blocked_rpm_max + 1e-9)
                & (np.asarray(bmep_kpa, float) <= self.blocked_bmep_max_kpa + 1e-9))

    def positions(self, rpm: float, bmep_kpa: float) -> tuple[str, ...]:
        """The CMV positions allowed at a cell."""
        return CMV_POSITIONS if bool(self.blocked_allowed(rpm, bmep_kpa)) else ("unblocked",)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (for reports)."""
        return {"icl_atdc": list(self.icl_atdc), "ecl_btdc": list(self.ecl_btdc),
                "spark_btdc": list(self.spark_btdc), "blocked_rpm_max": self.blocked_rpm_max,
                "blocked_bmep_max_kpa": self.blocked_bmep_max_kpa}


# =============================================================================================
# Pluggable models
# =============================================================================================


class ModelAdapter:
    """One learned model seen through the calibration's interface.

    ``model`` needs ``predict(table)`` → (N,), ``predict_gradient(table)`` (or ``gradient``) →
    (N, n_inputs) in the column order of ``input_names_`` (or ``feature_names_in_``) and
    ``in_domain(table)`` → bool (N,). The table is a dict of columns holding every cell input
    (``rpm``, ``bmep_kpa``, ``icl_atdc``, ``ecl_btdc``, ``spark_btdc``, ``cmv`` as text); the
    model takes the columns it names.
    """

    def __init__(self, model: Any, role: str):
        names = getattr(model, "input_names_", None)
        if names is None:
            names = getattr(model, "feature_names_in_", None)
        if names is None:
            raise bad(role, type(model).__name__, "a fitted model with named inputs "
                      "(input_names_ or feature_names_in_) is needed")
        self.model = model
        self.role = role
        self.names: list[str] = [str(n) for n in names]
        grad = getattr(model, "predict_gradient", None) or getattr(model, "gradient", None)
        if grad is None or not hasattr(model, "predict") or not hasattr(model, "in_domain"):
            raise bad(role, type(model).__name__,
                      "needs predict, predict_gradient (or gradient) and in_domain")
        self._grad: Callable[[Any], np.ndarray] = grad
        # where each decision variable sits among the model's inputs (None: not an input)
        self._cols = [self.names.index(n) if n in self.names else None for n in DECISION]
        self._ranges = self._domain_ranges()

    def _domain_ranges(self) -> dict[str, tuple[float, float]]:
        dom = getattr(self.model, "domain_", None)
        lo, hi = getattr(dom, "lower", None), getattr(dom, "upper", None)
        if lo is None or hi is None:
            return {}
        cat = np.asarray(getattr(dom, "categorical", np.zeros(len(self.names), bool)), bool)
        return {n: (float(lo[i]), float(hi[i])) for i, n in enumerate(self.names)
                if i < len(lo) and not cat[i]}

    def range_of(self, name: str) -> tuple[float, float] | None:
        """The training range of input ``name`` when the model exposes it."""
        return self._ranges.get(name)

    def _table(self, cols: Mapping[str, np.ndarray]) -> Any:
        """The model's input: an (N, i) matrix with category codes when the model lists its
        categorical levels in ``categories_`` (fast path), else a dict of columns."""
        missing = [n for n in self.names if n not in cols]
        if missing:
            raise bad(self.role, f"input {missing[0]!r}",
                      "the calibration provides rpm, bmep_kpa, icl_atdc, ecl_btdc, "
                      "spark_btdc, cmv")
        cats = getattr(self.model, "categories_", None)
        if not isinstance(cats, Mapping):
            return {n: cols[n] for n in self.names}
        n_rows = len(next(iter(cols.values())))
        M = np.empty((n_rows, len(self.names)))
        for j, name in enumerate(self.names):
            c = cols[name]
            if name in cats:
                levels = [str(v) for v in cats[name]]
                text = np.asarray(c).astype(str)
                codes = np.full(n_rows, np.nan)
                for k, lv in enumerate(levels):
                    codes[text == lv] = k
                if np.isnan(codes).any():
                    raise bad(name, repr(str(text[np.isnan(codes)][0])),
                              f"the {self.role} model knows " + ", ".join(levels))
                M[:, j] = codes
            else:
                M[:, j] = np.asarray(c, dtype=float)
        return M

    def knows(self, name: str, level: str) -> bool:
        """False when ``name`` is a categorical input whose levels (``categories_``) lack
        ``level`` (e.g. a network trained on unblocked-CMV data only)."""
        cats = getattr(self.model, "categories_", None)
        if name not in self.names or not isinstance(cats, Mapping) or name not in cats:
            return True
        return str(level) in [str(v) for v in cats[name]]

    def value(self, cols: Mapping[str, np.ndarray]) -> np.ndarray:
        """Model output per row."""
        return np.asarray(self.model.predict(self._table(cols)), dtype=float).reshape(-1)

    def _scatter(self, g: np.ndarray) -> np.ndarray:
        out = np.zeros((g.shape[0], len(DECISION)))
        for k, j in enumerate(self._cols):
            if j is not None:
                out[:, k] = g[:, j]
        return out

    def gradient_x(self, cols: Mapping[str, np.ndarray]) -> np.ndarray:
        """d(output)/d(icl, ecl, spark), shape (N, 3) (zero for a variable not an input)."""
        g = np.asarray(self._grad(self._table(cols)), dtype=float)
        return self._scatter(g.reshape(len(next(iter(cols.values()))), len(self.names)))

    def value_and_gradient_x(self, cols: Mapping[str, np.ndarray]
                             ) -> tuple[np.ndarray, np.ndarray]:
        """Output and d(output)/d(icl, ecl, spark); one point goes through the model's
        compiled ``value_and_gradient`` when it has one (a few µs instead of ~100)."""
        t = self._table(cols)
        vg = getattr(self.model, "value_and_gradient", None)
        if vg is not None and isinstance(t, np.ndarray) and t.shape[0] == 1:
            v, g = vg(t[0])
            return np.array([float(v)]), self._scatter(np.asarray(g, float).reshape(1, -1))
        v = np.asarray(self.model.predict(t), dtype=float).reshape(-1)
        g = np.asarray(self._grad(t), dtype=float).reshape(v.size, len(self.names))
        return v, self._scatter(g)

    def in_domain(self, cols: Mapping[str, np.ndarray]) -> np.ndarray:
        """Inside the model's validity domain, per row."""
        return np.asarray(self.model.in_domain(self._table(cols)), dtype=bool).reshape(-1)


COV_VARIABLES: tuple[str, ...] = ("burn_10_90_deg", "spark_btdc", "map_kpa", "rpm",
                                  "overlap_deg")
"""Variables a COV-of-IMEP law may use (chapter 4's candidates)."""


class ExpLinearCov:
    """The COV-of-IMEP law of chapter 4: ``COV [%] = exp(b0 + Σ_j b_j·v_j)`` per CMV position.

    ``equations`` maps ``"unblocked"`` / ``"blocked"`` to ``{"intercept": b0,
    "coefficients": {variable: b_j}}`` with variables among :data:`COV_VARIABLES` — the
    format of :class:`enginecal.sensors.stability.CovEstimator.equations`. The derivative is
    analytic: ``dCOV/dv_j = COV · b_j``.
    """

    def __init__(self, equations: Mapping[str, Mapping[str, Any]]):
        self.equations: dict[str, tuple[float, dict[str, float]]] = {}
        for cmv in CMV_POSITIONS:
            if cmv not in equations:
                raise bad("cov.equations", f"no equation for cmv={cmv!r}",
                          "both CMV positions are needed")
            e = equations[cmv]
            coefs = {str(k): float(v) for k, v in dict(e["coefficients"]).items()}
            for v in coefs:
                if v not in COV_VARIABLES:
                    raise bad("cov.equations", f"{cmv}: variable {v!r}",
                              "one of " + ", ".join(COV_VARIABLES))
            self.equations[cmv] = (float(e["intercept"]), coefs)

    @property
    def variables(self) -> list[str]:
        """Every variable any equation uses."""
        return sorted({v for _, c in self.equations.values() for v in c})

    def value_and_gradient(self, cols: Mapping[str, np.ndarray]
                           ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """COV [%] per row and dCOV/dv for each variable v (dict of arrays)."""
        cmv = np.asarray(cols["cmv"]).astype(str)
        n = cmv.shape[0]
        cov = np.full(n, np.nan)
        grads = {v: np.zeros(n) for v in COV_VARIABLES}
        for pos, (b0, coefs) in self.equations.items():
            m = cmv == pos
            if not m.any():
                continue
            ln = np.full(int(m.sum()), b0)
            for v, b in coefs.items():
                ln = ln + b * np.asarray(cols[v], float)[m]
            c = np.exp(ln)
            cov[m] = c
            for v, b in coefs.items():
                grads[v][m] = c * b
        bad_rows = ~np.isin(cmv, CMV_POSITIONS)
        if bad_rows.any():
            raise bad("cmv", repr(str(cmv[bad_rows][0])), "unblocked or blocked")
        return cov, grads


class _EstimatorCov:
    """A COV estimator of the :class:`~enginecal.estimator.Estimator` kind (``input_names_``
    among :data:`COV_VARIABLES` plus ``cmv``, ``predict`` / ``predict_gradient``)."""

    def __init__(self, model: Any):
        self.model = model
        self.names = [str(n) for n in model.input_names_]
        unknown = [n for n in self.names if n not in (*COV_VARIABLES, "cmv", "bmep_kpa",
                                                       "icl_atdc", "ecl_btdc")]
        if unknown:
            raise bad("cov", f"input {unknown[0]!r}",
                      "a COV model may use " + ", ".join((*COV_VARIABLES, "cmv")))

    def value_and_gradient(self, cols: Mapping[str, np.ndarray]
                           ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        table = {n: cols[n] for n in self.names}
        cov = np.asarray(self.model.predict(table), float).reshape(-1)
        g = np.asarray(self.model.predict_gradient(table), float).reshape(len(cov), -1)
        grads = {n: g[:, j] for j, n in enumerate(self.names) if n != "cmv"}
        return cov, grads


def as_cov_model(obj: Any) -> ExpLinearCov | _EstimatorCov:
    """A COV law from: an :class:`ExpLinearCov`, an object with ``equations_`` or
    ``equations`` (the chapter-4 ``CovEstimator``; its overlap is computed from the cams with
    :attr:`CalibrationModels.cam_reference`), an estimator with ``input_names_`` /
    ``predict_gradient``, or an equations mapping."""
    if isinstance(obj, ExpLinearCov | _EstimatorCov):
        return obj
    for attr in ("equations_", "equations"):  # the exp-linear law directly: fastest, exact
        eqs = getattr(obj, attr, None)
        if isinstance(eqs, Mapping):
            return ExpLinearCov(eqs)
    if hasattr(obj, "input_names_") and hasattr(obj, "predict_gradient"):
        return _EstimatorCov(obj)
    if isinstance(obj, Mapping):
        return ExpLinearCov(obj)
    raise bad("cov", type(obj).__name__, "a COV estimator (equations or input_names_ with "
              "predict_gradient) is needed")


# =============================================================================================
# The models of one calibration
# =============================================================================================


@dataclass
class Evaluation:
    """Responses at N set points (arrays of shape (N,), gradients (N, 3) over ICL, ECL, spark)."""

    fuel_flow_kg_per_h: np.ndarray
    bsfc_g_per_kwh: np.ndarray
    map_kpa: np.ndarray
    burn_10_90_deg: np.ndarray
    cov_imep_pct: np.ndarray
    overlap_deg: np.ndarray
    in_domain: np.ndarray
    d_bsfc: np.ndarray | None = None
    d_cov: np.ndarray | None = None
    d_map: np.ndarray | None = None


@dataclass
class CalibrationModels:
    """The inverse networks and the COV law of a calibration (Fig. 5-5).

    Parameters
    ----------
    fuel, map, burn : model
        Inverse networks of fuel flow [kg/h], MAP [kPa] and 10–90 % burn duration [deg CA]
        over (rpm, bmep_kpa, icl_atdc, ecl_btdc, spark_btdc, cmv) (any subset of these by
        name); see :class:`ModelAdapter` for the interface.
    cov : COV law
        See :func:`as_cov_model`.
    displacement_m3 : float
        Engine displacement [m³] (bsfc from fuel flow, eq. 5-1).
    cam_reference : dict
        ``overlap_deg``, ``icl_atdc``, ``ecl_btdc`` at the default cams: overlap at a setting is
        ``overlap₀ − (ICL − ICL₀) − (ECL − ECL₀)`` [deg CA].
    """

    fuel: Any
    map: Any
    burn: Any
    cov: Any
    displacement_m3: float
    cam_reference: Mapping[str, float] = field(
        default_factory=lambda: {"overlap_deg": 10.0, "icl_atdc": 115.0, "ecl_btdc": 111.0})
    n_evaluations: int = 0

    def __post_init__(self) -> None:
        self._fuel = ModelAdapter(self.fuel, "fuel")
        self._map = ModelAdapter(self.map, "map")
        self._burn = ModelAdapter(self.burn, "burn")
        self._cov = as_cov_model(self.cov)
        if not (np.isfinite(self.displacement_m3) and self.displacement_m3 > 0):
            raise bad("displacement_m3", f"{self.displacement_m3:g}", "a positive volume [m³]")

    @classmethod
    def from_spec(cls, spec: Any, fuel: Any, map: Any, burn: Any, cov: Any) -> CalibrationModels:
        """Models for an engine: displacement and cam reference from ``spec``."""
        v = spec.valves
        return cls(fuel=fuel, map=map, burn=burn, cov=cov,
                   displacement_m3=float(spec.geometry.displacement_m3),
                   cam_reference={"overlap_deg": float(v.overlap_deg),
                                  "icl_atdc": float(v.intake.default_centreline),
                                  "ecl_btdc": float(v.exhaust.default_centreline)})

    @property
    def adapters(self) -> tuple[ModelAdapter, ModelAdapter, ModelAdapter]:
        """The three networks as :class:`ModelAdapter`."""
        return self._fuel, self._map, self._burn

    def knows_cmv(self, cmv: str) -> bool:
        """Every network has seen the CMV position ``cmv`` in its training data."""
        return all(ad.knows("cmv", cmv) for ad in self.adapters)

    def domain_bounds(self, bounds: Bounds) -> tuple[np.ndarray, np.ndarray]:
        """``bounds`` narrowed to the networks' training ranges where they expose them."""
        lo, hi = bounds.lower.copy(), bounds.upper.copy()
        for ad in self.adapters:
            for k, n in enumerate(DECISION):
                r = ad.range_of(n)
                if r is not None:
                    lo[k], hi[k] = max(lo[k], r[0]), min(hi[k], r[1])
        return lo, hi

    def overlap_deg(self, icl_atdc: Any, ecl_btdc: Any) -> np.ndarray:
        """Valve overlap [deg CA] at a cam setting (see the class docstring)."""
        r = self.cam_reference
        return (r["overlap_deg"] - (np.asarray(icl_atdc, float) - r["icl_atdc"])
                - (np.asarray(ecl_btdc, float) - r["ecl_btdc"]))

    @staticmethod
    def columns(rpm: Any, bmep_kpa: Any, X: np.ndarray, cmv: Any) -> dict[str, np.ndarray]:
        """The input table of N set points ``X`` (N, 3) at per-row or common rpm/BMEP/CMV."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        n = X.shape[0]
        cmv_a = np.asarray(cmv, dtype=object)
        cmv_col = (np.full(n, str(cmv_a), dtype=object) if cmv_a.ndim == 0
                   else cmv_a.astype(str).astype(object))
        return {"rpm": np.broadcast_to(np.asarray(rpm, float), (n,)).copy(),
                "bmep_kpa": np.broadcast_to(np.asarray(bmep_kpa, float), (n,)).copy(),
                "icl_atdc": X[:, 0].copy(), "ecl_btdc": X[:, 1].copy(),
                "spark_btdc": X[:, 2].copy(), "cmv": cmv_col}

    def evaluate(self, rpm: Any, bmep_kpa: Any, X: np.ndarray, cmv: Any, *,
                 gradient: bool = False, domain: bool = True) -> Evaluation:
        """Responses (and, with ``gradient``, exact gradients over x) at N set points."""
        cols = self.columns(rpm, bmep_kpa, X, cmv)
        n = cols["rpm"].shape[0]
        self.n_evaluations += n
        if gradient:
            fuel, g_fuel = self._fuel.value_and_gradient_x(cols)
            map_kpa, g_map = self._map.value_and_gradient_x(cols)
            burn, g_burn = self._burn.value_and_gradient_x(cols)
        else:
            fuel = self._fuel.value(cols)
            map_kpa = self._map.value(cols)
            burn = self._burn.value(cols)
        overlap = self.overlap_deg(cols["icl_atdc"], cols["ecl_btdc"])
        cov_cols = {**cols, "map_kpa": map_kpa, "burn_10_90_deg": burn, "overlap_deg": overlap}
        cov, dcov_dv = self._cov.value_and_gradient(cov_cols)
        power = brake_power_kw(cols["rpm"], cols["bmep_kpa"], self.displacement_m3)
        bsfc = 1000.0 * fuel / power
        if domain:
            ok = self._fuel.in_domain(cols) & self._map.in_domain(cols) & \
                self._burn.in_domain(cols)
        else:
            ok = np.ones(n, dtype=bool)
        ev = Evaluation(fuel, bsfc, map_kpa, burn, cov, overlap, ok)
        if gradient:
            ev.d_bsfc = 1000.0 * g_fuel / power[:, None]
            ev.d_map = g_map
            d = np.zeros((n, 3))
            if "burn_10_90_deg" in dcov_dv:
                d += dcov_dv["burn_10_90_deg"][:, None] * g_burn
            if "map_kpa" in dcov_dv:
                d += dcov_dv["map_kpa"][:, None] * g_map
            if "overlap_deg" in dcov_dv:  # d overlap / d(icl, ecl) = -1, -1
                d[:, 0] -= dcov_dv["overlap_deg"]
                d[:, 1] -= dcov_dv["overlap_deg"]
            for k, name in enumerate(DECISION):  # a COV law may use a cam or the spark directly
                if name in dcov_dv:
                    d[:, k] += dcov_dv[name]
            ev.d_cov = d
        return ev


def stack(values: Sequence[Any]) -> np.ndarray:
    """Rows of set points as an (N, 3) float array."""
    return np.atleast_2d(np.asarray(values, dtype=float)).reshape(-1, 3)
