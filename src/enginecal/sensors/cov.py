"""COV-of-IMEP estimator: the final regression equations of the stability analysis (ch. 4).

Per CMV position, COV_IMEP [%] = exp(b0 + Σ_j b_j x_j) with the variables the backward
elimination kept (dissertation eqs. 4-21, 4-22: 10–90 % burn duration [deg CA] and MAP [kPa];
the candidates are :data:`CANDIDATES`). exp of the ln-scale fit, i.e. the median COV at those
inputs. :class:`CovEstimator` is an :class:`enginecal.estimator.Estimator`:

* ``CovEstimator().fit(table)`` runs the analysis of :func:`enginecal.sensors.stability.
  fit_stability` (OLS of ln COV, Box–Cox check, backward elimination per CMV position) on a
  stability table and keeps the final equations; ``CovEstimator(equations)`` takes given
  equations (e.g. the dissertation's) instead;
* ``predict(table or mapping)`` → COV [%] per row, the row's ``cmv`` choosing the equation;
* ``predict_gradient`` — exact: d exp(b0 + Σ b x)/dx_j = COV · b_j; where an equation uses
  the valve overlap and the estimator has a ``cam_reference``, the inputs are the cam
  centrelines and the overlap is computed from them (d overlap/d ICL = d overlap/d ECL = −1);
* ``in_domain`` — every used input finite and inside the range of the data the equation was
  fitted on;
* ``save`` / ``load`` — the one JSON file format (``format`` ``enginecal.cov_estimator``).

Units: COV in %, angles in deg CA (spark deg BTDC, ICL deg ATDC, ECL deg BTDC), MAP in kPa,
speed in rev/min.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from enginecal.errors import EnginecalError, bad
from enginecal.estimator import Estimator

__all__ = ["CANDIDATES", "CMV_POSITIONS", "LABELS", "RESPONSE", "TABLE_COLUMNS", "CovEstimator"]

CMV_POSITIONS: tuple[str, ...] = ("unblocked", "blocked")
"""The two charge-motion-valve positions, analysed separately (§4.5.3)."""

CANDIDATES: tuple[str, ...] = ("burn_10_90_deg", "spark_btdc", "map_kpa", "rpm", "overlap_deg")
"""The five candidate explanatory variables of §4.3, in the dissertation's order (Δθ_10-90,
spark timing, MAP, speed N, valve overlap)."""

RESPONSE = "cov_imep_pct"
"""Response: COV of IMEP [%] over the N cycles of a point (its logarithm is regressed)."""

TABLE_COLUMNS: tuple[str, ...] = (
    "cov_imep_pct", "burn_10_90_deg", "dpdtheta_max_bar_per_deg", "spark_btdc", "map_kpa",
    "rpm", "overlap_deg", "cmv",
)
"""Columns every stability table has (the collector adds more: bmep_kpa, icl_atdc, …)."""

LABELS: dict[str, str] = {
    "cov_imep_pct": "COV of IMEP [%]",
    "burn_10_90_deg": "10–90 % burn duration [deg CA]",
    "dpdtheta_max_bar_per_deg": "(dp/dθ)max [bar/deg]",
    "spark_btdc": "spark [deg BTDC]",
    "map_kpa": "MAP [kPa]",
    "rpm": "speed [rev/min]",
    "overlap_deg": "valve overlap [deg CA]",
}

MODEL_KIND = "enginecal.cov_estimator"
"""The ``format`` of a saved COV estimator."""

_CAMS = ("icl_atdc", "ecl_btdc")


def _cmv_of(value: Any) -> str:
    c = str(value).strip().lower()
    if c not in CMV_POSITIONS:
        raise bad("cmv", repr(value), "must be 'unblocked' or 'blocked'")
    return c


class CovEstimator(Estimator):
    """Real-time COV-of-IMEP estimator from the final regression equations (4-21, 4-22).

    Parameters
    ----------
    equations : dict, optional
        Given equations ``{cmv: {"intercept": b0, "coefficients": {name: b}, "domain":
        {name: [lo, hi]}, ...}}`` for both CMV positions: the estimator is ready without
        :meth:`fit`. None (default): learn them with :meth:`fit`.
    alpha : float
        Significance level of the t-tests of the elimination.
    cam_reference : dict, optional
        ``{"overlap_deg", "icl_atdc", "ecl_btdc"}`` at the default cams (from the engine spec,
        :meth:`cam_reference_from_spec`): an equation that uses the valve overlap is then fed
        with the cam centrelines (overlap = overlap₀ − (ICL − ICL₀) − (ECL − ECL₀)).
    meta : dict, optional
        Free-form notes saved with the model (e.g. the data file).
    variables : tuple of str
        Candidate variables of the analysis (default :data:`CANDIDATES`).
    adj_r2_tol, normality_alpha : float
        Elimination stops when adjusted R² would drop by more than ``adj_r2_tol`` or the
        residuals would fail Shapiro–Wilk at ``normality_alpha``.
    holdout_fraction : float
        Fraction of rows held out for the reported prediction error (0 for none).
    holdout_seed : int
        Seed of the hold-out split.

    The equations are log-linear: COV_IMEP [%] = exp(b0 + Σ b·x), with x in the units of the
    variable names (``burn_10_90_deg`` [deg CA], ``spark_btdc`` [deg BTDC], ``map_kpa``
    [kPa], ``rpm`` [rev/min], ``overlap_deg`` [deg]). :meth:`fit` returns ``self``;
    :meth:`predict` COV of IMEP [%], shape (N,); ``predict_gradient`` [% per input unit],
    exact; ``in_domain`` True where every used variable lies in its fitted ``domain``;
    :meth:`evaluate` ``{"cov_imep_pct", "extrapolated", "outside"}``.

    Checked in tests/sensors/test_cov.py (the fit matches the stability analysis, the
    gradient is exact, also through the overlap computed from the cams; corrupt files are
    one-line errors), tests/sensors/test_stability.py (the regression of docs/design.md §6.5)
    and tests/test_estimators.py.

    Examples
    --------
    >>> import enginecal as ec
    >>> eq = {"coefficients": {"burn_10_90_deg": 0.05}, "domain": {"burn_10_90_deg": [10, 40]}}
    >>> cov = ec.CovEstimator(equations={"unblocked": {"intercept": 0.0, **eq},
    ...                                  "blocked": {"intercept": -0.5, **eq}})
    >>> cov.input_names_
    ['burn_10_90_deg', 'cmv']
    >>> cov.predict({"burn_10_90_deg": [20.0, 20.0], "cmv": ["unblocked", "blocked"]}).round(3)
    array([2.718, 1.649])
    >>> cov.in_domain({"burn_10_90_deg": [20.0, 50.0], "cmv": "unblocked"})
    array([ True, False])
    >>> ec.CovEstimator().fit(stability_table)  # the chapter-4 regression  # doctest: +SKIP
    """

    _format: ClassVar[str] = MODEL_KIND
    _version: ClassVar[int] = 2
    _fitted_attr: ClassVar[str] = "equations_"

    def __init__(self, equations: Mapping[str, Mapping[str, Any]] | None = None,
                 alpha: float = 0.05, cam_reference: Mapping[str, float] | None = None,
                 meta: dict | None = None, variables: tuple[str, ...] = CANDIDATES,
                 adj_r2_tol: float = 0.02, normality_alpha: float = 0.05,
                 holdout_fraction: float = 0.2, holdout_seed: int = 0):
        self.equations = equations
        self.alpha = float(alpha)
        self.cam_reference = None if cam_reference is None else {
            k: float(cam_reference[k]) for k in ("overlap_deg", *_CAMS)}
        self.meta = dict(meta or {})
        self.variables = tuple(variables)
        self.adj_r2_tol = adj_r2_tol
        self.normality_alpha = normality_alpha
        self.holdout_fraction = holdout_fraction
        self.holdout_seed = holdout_seed
        if equations is not None:
            self._set_equations(equations)

    # -- learned state -----------------------------------------------------------------------
    def _set_equations(self, equations: Mapping[str, Mapping[str, Any]]) -> None:
        for cmv in CMV_POSITIONS:
            if cmv not in equations:
                raise bad("equations", f"no equation for cmv={cmv!r}",
                          "both CMV positions are needed")
        eqs = {}
        for c, e in equations.items():
            c = _cmv_of(c)
            coef = {str(k): float(v) for k, v in e["coefficients"].items()}
            for v, b in coef.items():
                if v not in CANDIDATES:
                    raise bad("equations", f"{c}: variable {v!r}",
                              "must be one of " + ", ".join(CANDIDATES))
                if not math.isfinite(b):
                    raise bad("equations", f"{c}: coefficient of {v} = {b}", "must be finite")
            b0 = float(e["intercept"])
            if not math.isfinite(b0):
                raise bad("equations", f"{c}: intercept = {b0}", "must be finite")
            dom = {}
            for k, lim in (e.get("domain") or {}).items():
                lo, hi = (float(x) for x in lim)
                if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                    raise bad("equations", f"{c}: domain of {k} = {list(lim)}",
                              "a finite [low, high] with low <= high")
                dom[str(k)] = [lo, hi]
            eqs[c] = {**{k: v for k, v in e.items()
                         if k not in ("intercept", "coefficients", "domain")},
                      "intercept": b0, "coefficients": coef, "domain": dom}
        self.equations_ = eqs
        used = [v for v in CANDIDATES if any(v in e["coefficients"] for e in eqs.values())]
        names = []
        for v in used:
            if v == "overlap_deg" and self.cam_reference is not None:
                names.extend(_CAMS)
            else:
                names.append(v)
        self.input_names_ = [*names, "cmv"]

    def fit(self, table: Any, y: Any = None) -> CovEstimator:
        """Run the stability analysis on ``table`` (a stability table: ``cov_imep_pct``,
        ``cmv`` and the candidate variables; see :func:`enginecal.sensors.stability.
        fit_stability`) and keep its final equations; returns self. ``fit_`` holds the whole
        analysis (elimination steps, Box–Cox check, hold-out error)."""
        from enginecal.sensors.stability import fit_stability

        result = fit_stability(table, alpha=self.alpha, variables=self.variables,
                               adj_r2_tol=self.adj_r2_tol,
                               normality_alpha=self.normality_alpha,
                               holdout_fraction=self.holdout_fraction,
                               holdout_seed=self.holdout_seed)
        self.equations = None
        self._set_equations(_equations_of(result))
        self.fit_ = result
        return self

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def from_fit(cls, fit, cam_reference: Mapping[str, float] | None = None) -> CovEstimator:
        """The final equations of a :class:`~enginecal.sensors.stability.StabilityFit`
        (with their t/p values and domain)."""
        est = cls(alpha=fit.alpha, cam_reference=cam_reference, variables=tuple(fit.variables),
                  adj_r2_tol=fit.adj_r2_tol)
        est._set_equations(_equations_of(fit))
        est.fit_ = fit
        return est

    @staticmethod
    def cam_reference_from_spec(spec) -> dict[str, float]:
        """The spec's overlap at the default centrelines (feeds the overlap from the cams)."""
        v = spec.valves
        return {"overlap_deg": float(v.overlap_deg),
                "icl_atdc": float(v.intake.default_centreline),
                "ecl_btdc": float(v.exhaust.default_centreline)}

    # -- evaluation --------------------------------------------------------------------------
    def variables_of(self, cmv: str) -> list[str]:
        """The variables of the equation for ``cmv``."""
        return list(self._eq(cmv)["coefficients"])

    def _eq(self, cmv: str) -> dict:
        self._check_fitted("predict")
        return self.equations_[_cmv_of(cmv)]

    def _values(self, cmv: str, values: Mapping[str, Any], check_finite: bool = True
                ) -> dict[str, np.ndarray]:
        """The equation's variables as float arrays (overlap from the cams when needed)."""
        eq = self._eq(cmv)
        need = list(eq["coefficients"])
        out = {}
        for v in need:
            raw = values.get(v)
            if raw is None and v == "overlap_deg" and self.cam_reference is not None \
                    and all(values.get(c) is not None for c in _CAMS):
                r = self.cam_reference
                icl = np.asarray(values["icl_atdc"], dtype=float)
                ecl = np.asarray(values["ecl_btdc"], dtype=float)
                raw = r["overlap_deg"] - (icl - r["icl_atdc"]) - (ecl - r["ecl_btdc"])
            if raw is None:
                alt = " (or icl_atdc and ecl_btdc)" if v == "overlap_deg" and \
                    self.cam_reference is not None else ""
                raise bad(v, "missing", f"the {cmv} equation needs " + ", ".join(need) + alt)
            try:
                arr = np.asarray(raw, dtype=float)
            except (TypeError, ValueError):
                raise bad(v, repr(raw), "must be a number") from None
            if check_finite and not np.all(np.isfinite(arr)):
                flat = arr.reshape(-1)
                i = int(np.argmax(~np.isfinite(flat)))
                shown = f"{flat[i]:g}" if flat.size == 1 else f"row {i} = {flat[i]:g}"
                raise bad(v, shown, "must be a finite number")
            out[v] = arr
        return out

    def evaluate(self, cmv: str, **values) -> dict[str, Any]:
        """COV and extrapolation flags: {"cov_imep_pct", "extrapolated", "outside"}.

        ``values``: the equation's variables by public name (scalars or arrays; others are
        ignored). ``extrapolated`` is True (per element) where any used variable lies outside
        the fitted domain; ``outside`` names those variables.
        """
        eq = self._eq(cmv)
        x = self._values(cmv, values)
        with np.errstate(over="ignore"):
            ln = eq["intercept"] + sum(b * x[v] for v, b in eq["coefficients"].items())
            cov = np.exp(np.asarray(ln, dtype=float))
        flag = np.zeros(np.shape(cov), dtype=bool)
        outside = []
        dom = eq.get("domain") or {}
        for v, arr in x.items():
            if v in dom:
                lo, hi = dom[v]
                o = (arr < lo) | (arr > hi)
                if np.any(o):
                    outside.append(v)
                flag = flag | o
        scalar = cov.ndim == 0
        return {"cov_imep_pct": float(cov) if scalar else cov,
                "extrapolated": bool(flag) if scalar else flag, "outside": outside}

    def _rows_by_cmv(self, cols: dict[str, np.ndarray]):
        if "cmv" not in cols:
            raise bad("cmv", "missing", "every row needs cmv ('unblocked' or 'blocked')")
        cmv = np.array([_cmv_of(c) for c in np.asarray(cols["cmv"], dtype=object)])
        for c in CMV_POSITIONS:
            m = cmv == c
            if m.any():
                yield c, m, {k: np.asarray(v)[m] for k, v in cols.items() if k != "cmv"}

    def _predict(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        n = len(next(iter(cols.values()))) if cols else 0
        out = np.full(n, np.nan)
        for c, m, sub in self._rows_by_cmv(cols):
            out[m] = np.asarray(self.evaluate(c, **sub)["cov_imep_pct"], dtype=float)
        return out

    def _predict_gradient(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        n = len(next(iter(cols.values()))) if cols else 0
        names = self.input_names_
        g = np.zeros((n, len(names)))
        for c, m, sub in self._rows_by_cmv(cols):
            eq = self.equations_[c]
            cov = np.asarray(self.evaluate(c, **sub)["cov_imep_pct"], dtype=float)
            for v, b in eq["coefficients"].items():
                if v == "overlap_deg" and self.cam_reference is not None:
                    for cam in _CAMS:  # overlap = ov0 - (icl - icl0) - (ecl - ecl0)
                        g[m, names.index(cam)] += -cov * b
                else:
                    g[m, names.index(v)] += cov * b
        return g

    def _in_domain(self, cols: dict[str, np.ndarray]) -> np.ndarray:
        n = len(next(iter(cols.values()))) if cols else 0
        ok = np.zeros(n, dtype=bool)
        if "cmv" in cols:  # an unknown CMV position is outside the domain, not an error
            known = np.array([str(c).strip().lower() in CMV_POSITIONS
                              for c in np.asarray(cols["cmv"], dtype=object)])
            if not known.all():
                sub = {k: np.asarray(v)[known] for k, v in cols.items()}
                ok[known] = self._in_domain(sub) if known.any() else []
                return ok
        for c, m, sub in self._rows_by_cmv(cols):
            eq = self.equations_[c]
            x = self._values(c, sub, check_finite=False)
            inside = np.ones(int(m.sum()), dtype=bool)
            for v, arr in x.items():
                arr = np.broadcast_to(arr, inside.shape)
                inside &= np.isfinite(arr)
                if v in eq["domain"]:
                    lo, hi = eq["domain"][v]
                    inside &= (arr >= lo) & (arr <= hi)
            ok[m] = inside
        return ok

    def predict_from_sensor(self, burn_sensor, rpm, icl_atdc, ecl_btdc, map_kpa, spark_btdc,
                            cmv: str = "unblocked"):
        """COV [%] when only rpm [rev/min], cams [deg], MAP [kPa] and spark [deg BTDC] are known.

        The 10–90 % burn duration comes from ``burn_sensor`` (the §4.3 virtual sensor, Fig.
        4-2): ``burn_sensor.predict(inputs)`` with ``inputs`` a dict of 1-D float arrays
        {"rpm", "icl_atdc", "ecl_btdc", "map_kpa", "spark_btdc"} plus "cmv" (array of str),
        returning the burn duration [deg CA] per input (an array, or a mapping with key
        ``burn_10_90_deg``). Scalars in give a float out.
        """
        scalar = np.ndim(rpm) == 0
        rpm_a = np.atleast_1d(np.asarray(rpm, dtype=float))
        n = rpm_a.size

        def col(v):
            a = np.atleast_1d(np.asarray(v, dtype=float))
            return np.broadcast_to(a, (n,)).astype(float)

        inputs = {"rpm": rpm_a, "icl_atdc": col(icl_atdc), "ecl_btdc": col(ecl_btdc),
                  "map_kpa": col(map_kpa), "spark_btdc": col(spark_btdc),
                  "cmv": np.array([str(cmv)] * n, dtype=object)}
        if not hasattr(burn_sensor, "predict"):
            raise bad("burn_sensor", type(burn_sensor).__name__,
                      "needs a predict(inputs) method returning burn_10_90_deg")
        out = burn_sensor.predict(inputs)
        if isinstance(out, Mapping):
            out = out["burn_10_90_deg"]
        burn = np.asarray(out, dtype=float).reshape(-1)
        if burn.size != n:
            raise bad("burn_sensor", f"{burn.size} values for {n} inputs",
                      "predict must return one burn duration per input")
        values = {"burn_10_90_deg": burn, "map_kpa": inputs["map_kpa"],
                  "spark_btdc": inputs["spark_btdc"], "rpm": rpm_a,
                  "icl_atdc": inputs["icl_atdc"], "ecl_btdc": inputs["ecl_btdc"]}
        if "overlap_deg" in self.variables_of(cmv) and self.cam_reference is None:
            raise bad("overlap_deg", "no cam reference",
                      "the equation needs valve overlap: build the estimator with "
                      "cam_reference (CovEstimator.cam_reference_from_spec)")
        cov = self.evaluate(cmv, **values)["cov_imep_pct"]
        return float(np.asarray(cov).reshape(-1)[0]) if scalar else cov

    def equation_text(self, cmv: str, digits: int = 4) -> str:
        """The equation as text, e.g. ``COV_IMEP = exp(-1.96 + 0.106·burn_10_90_deg + …)``."""
        eq = self._eq(cmv)
        s = f"COV_IMEP[%] = exp({eq['intercept']:.{digits}g}"
        for v, b in eq["coefficients"].items():
            s += f" {'-' if b < 0 else '+'} {abs(b):.{digits}g}·{v}"
        return s + ")"

    # -- files -------------------------------------------------------------------------------
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Constructor parameters (``variables`` as a list, for JSON)."""
        p = super().get_params(deep)
        p["variables"] = list(p["variables"])
        return p

    def _to_state(self) -> dict[str, Any]:
        from enginecal.io import json_safe

        # The same checks as on load: json_safe would write a NaN coefficient as null, and
        # the saved model would be broken (a model with non-finite numbers is never saved).
        check = CovEstimator.__new__(CovEstimator)
        check.cam_reference = self.cam_reference
        try:
            check._set_equations(self.equations_)
        except EnginecalError as exc:
            raise bad("model", "not saved", str(exc)) from None
        return {"equations": json_safe(self.equations_),
                "form": "cov_imep_pct = exp(intercept + sum(coefficients[x] * x))",
                "source": "dissertation ch. 4, eqs. (4-16), (4-21), (4-22)"}

    @classmethod
    def _from_state(cls, state: dict[str, Any], params: dict[str, Any],
                    source: str) -> CovEstimator:
        params = dict(params)
        params.pop("equations", None)
        if "variables" in params:
            params["variables"] = tuple(params["variables"])
        est = cls(**params)
        eqs = state["equations"]
        if not isinstance(eqs, Mapping):
            raise TypeError("equations must be a mapping")
        try:
            est._set_equations(eqs)
        except EnginecalError as exc:  # name the file, keep what is wrong in it
            raise bad(source, "malformed file", str(exc)) from None
        return est

    def to_json(self, path: str | os.PathLike[str] | None = None) -> str:
        """The model as JSON text; saved to ``path`` (atomically, :meth:`save`) when given."""
        import json

        if path is not None:
            self.save(path)
            return Path(path).read_text(encoding="utf-8")
        from enginecal.io import header

        return json.dumps({**header(self._format, self._version), **self.to_dict()},
                          indent=1, allow_nan=False)

    @classmethod
    def from_json(cls, source: str | os.PathLike[str], field: str = "model") -> CovEstimator:
        """Read a model saved by :meth:`save` / :meth:`to_json` (same as :meth:`load`)."""
        return cls.load(source, field)


def _equations_of(fit) -> dict[str, dict]:
    eqs = {}
    for cmv, a in fit.per_cmv.items():
        f = a.final
        eqs[cmv] = {
            "intercept": f.coef["const"],
            "coefficients": {v: f.coef[v] for v in f.variables},
            "std_err": {k: f.std_err[k] for k in ("const", *f.variables)},
            "t": {k: f.t[k] for k in ("const", *f.variables)},
            "p": {k: f.p[k] for k in ("const", *f.variables)},
            "n": f.n, "adj_r2": f.adj_r2, "sigma_ln": f.sigma_ln,
            "normality_p": f.normality["p_value"],
            "domain": {k: list(v) for k, v in a.domain.items()},
            "holdout": a.holdout,
        }
    return eqs
