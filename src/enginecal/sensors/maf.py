"""Virtual sensor of the cylinder air flow with ambient compensation (dissertation ch. 3).

Architecture of Figure 3-7, in three parts:

1. **Reference network** ``ṁ_ref(rpm, ICL, ECL, MAP, CMV)``: the air flow at the reference
   ambient (p_ref = 101.325 kPa, T_ref = 298.15 K), trained on a campaign run at the
   reference ambient (plan ``maf_reference``) by the structure search of Fig. 3-6. The network
   learns the speed-density volumetric efficiency ``η_sd = ṁ / ṁ_sd`` with
   ``ṁ_sd = MAP/(R·T_ref) · V_d · rpm/120`` (the ideal filling at manifold conditions, how
   production speed-density systems are calibrated), from the inputs with the speed as
   ln(rpm). Both choices leave the relative error of ṁ equal to that of the network output,
   so the ±5 % criterion is unchanged; they remove the bilinear rpm × MAP trend the network
   would otherwise spend neurons on and stretch the low-speed range where the gas exchange
   changes fastest (measured on the default engine's campaign: at the same structure the
   share of test runs within ±5 % went from about 0.82 to 0.89 with these, and the low-speed
   runs from 0.48 to 0.82).
2. **Ambient-pressure compensation network** ``k(rpm, ICL, ECL, MAP, CMV, Δp_amb)``
   (configuration Fig. 3-8 (b): Δp_amb is an input), trained on the Table 3-2 campaign with
   p_amb over 0.7–1.3 atm (plan ``maf``). It multiplies the pressure-similar reference flow::

       ṁ(p_amb) = k · ṁ_ref(rpm, ICL, ECL, MAP·p_ref/p_amb, CMV) · p_amb/p_ref

   The similar state keeps every pressure ratio of the reference state (MAP/p_amb, hence
   the throttle and valve pressure ratios) and scales the density with p_amb, which is the
   ideal-gas, same-temperature similarity of compressible flow. ``k`` learns what does not
   scale (heat transfer, friction, combustion and residual gas, the exhaust back-pressure
   set by p_amb). It also keeps the reference network inside its domain: MAP above
   101 kPa at high ambient pressure maps back to ≤ p_ref.
3. **Temperature correction** (thermodynamics, not learned; Wu et al., SAE 2005-01-3757 as
   cited by the dissertation §3.4): at a given MAP the charge density, and the trapped air
   mass, scale with 1/T, so ``ṁ(T_amb) = ṁ(T_ref) · (T_ref/T_amb)^n``; n = 1 is the ideal
   gas with the charge at the ambient temperature (the default). Runner-wall heat transfer
   and the hot residual make the charge temperature follow the ambient only in part;
   :func:`fit_temperature_exponent` measures n on the high-fidelity engine, and the bundled
   sensor stores the measured value.

Because ṁ = k·base, the relative error of the compensated air flow equals the relative error
of k: the structure-search criterion (±5 %) on k is the criterion on the sensor output.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from enginecal.constants import P_AMB_REF_KPA, R_AIR_J_PER_KG_K, S_PER_H, T_AMB_REF_K
from enginecal.errors import bad
from enginecal.estimator import Estimator, as_columns
from enginecal.io import json_safe, read_json
from enginecal.surrogate import (
    ErrorCriterion,
    MLPSurrogate,
    error_metrics,
    split_indices,
    structure_search,
)
from enginecal.surrogate.composite import (
    ln_rpm,
    nested_network,
    params_from_json,
    params_to_json,
)
from enginecal.surrogate.data import KNOWN_CATEGORIES

__all__ = ["BUNDLED_SENSOR", "COMP_INPUTS", "MAF_INPUTS", "P_REF_KPA", "SENSOR_INPUTS",
           "T_REF_K", "MafSensor", "build_maf_sensor", "fit_temperature_exponent",
           "parity_figures", "plot_maf_figures", "reference_training_table",
           "speed_density_flow_kg_per_h"]

P_REF_KPA = P_AMB_REF_KPA
"""Reference ambient pressure [kPa] (101.325)."""
T_REF_K = T_AMB_REF_K
"""Reference ambient temperature [K] (298.15)."""
MAF_INPUTS = ("rpm", "icl_atdc", "ecl_btdc", "map_kpa", "cmv")
COMP_INPUTS = (*MAF_INPUTS, "dp_amb_kpa")
SENSOR_INPUTS = (*MAF_INPUTS, "p_amb_kpa", "t_amb_k")
"""Inputs of :meth:`MafSensor.predict` (the last two optional: default reference ambient)."""
REF_FEATURES = ("ln_rpm", "icl_atdc", "ecl_btdc", "map_kpa", "cmv")
COMP_FEATURES = (*REF_FEATURES, "dp_amb_kpa")
OUTPUT = "air_flow_kg_per_h"


def speed_density_flow_kg_per_h(rpm, map_kpa, displacement_m3: float, t_k: float = T_REF_K):
    """Ideal filling ṁ_sd = ρ(MAP, T)·V_d·rpm/120 [kg/h] (four-stroke; ρ ideal gas)."""
    rho = np.asarray(map_kpa, dtype=float) * 1e3 / (R_AIR_J_PER_KG_K * t_k)
    return rho * displacement_m3 * np.asarray(rpm, dtype=float) / 120.0 * S_PER_H


def _features(rpm, icl, ecl, map_kpa, cmv, dp=None) -> dict:
    f = {"ln_rpm": ln_rpm(rpm), "icl_atdc": np.asarray(icl, float),
         "ecl_btdc": np.asarray(ecl, float), "map_kpa": np.asarray(map_kpa, float),
         "cmv": np.asarray(cmv, dtype=object)}
    if dp is not None:
        f["dp_amb_kpa"] = np.asarray(dp, dtype=float)
    return f


BUNDLED_SENSOR = Path(__file__).with_name("data") / "maf_sensor.json"
"""The sensor trained for the bundled default engine (``make sensor-data``)."""
_REF_TOL_KPA = 0.05  # runs within this of p_ref count as reference-ambient runs
_T_SPAN_K = 30.0  # default temperature domain: T_ref ± 30 K (where n is measured)


def _cmv_text(cmv: np.ndarray) -> np.ndarray:
    """The CMV column as text (codes 0/1 of the fixed order unblocked/blocked accepted)."""
    a = np.asarray(cmv).ravel()
    if a.dtype.kind in "US":
        return a.astype(object)
    if a.dtype.kind == "O" and all(isinstance(v, str) for v in a):
        return a
    levels = KNOWN_CATEGORIES["cmv"]
    out = np.empty(a.size, dtype=object)
    for i, v in enumerate(a):
        if (isinstance(v, int | float | np.number) and not isinstance(v, bool)
                and float(v) in (0.0, 1.0)):
            out[i] = levels[int(v)]
        else:
            out[i] = v if isinstance(v, str) else str(v)
    return out


def _floats(v, strict: bool, name: str) -> np.ndarray:
    """``v`` as a float array; text that is not a number is an error (``strict``) or NaN."""
    try:
        return np.atleast_1d(np.asarray(v, dtype=float))
    except (TypeError, ValueError):
        if strict:
            raise bad(name, "text", "a number is needed") from None
        flat = np.atleast_1d(np.asarray(v, dtype=object))
        out = np.full(flat.shape, np.nan)
        for i, x in enumerate(flat.ravel()):
            try:
                out.flat[i] = float(x)
            except (TypeError, ValueError):
                pass
        return out


class MafSensor(Estimator):
    """Reference network + compensation network + temperature correction (Fig. 3-7).

    An :class:`~enginecal.estimator.Estimator`: ``MafSensor(displacement_m3=...).fit(runs)``
    runs the two structure searches on campaign runs (see :meth:`fit`), ``predict(table)``
    gives the air flow [kg/h], ``predict_gradient`` its analytic derivatives, ``in_domain``
    checks every input, ``save`` / ``load`` one JSON file.

    Parameters
    ----------
    displacement_m3 : float
        Displaced volume of the engine [m³] (speed-density normalisation of the reference
        network).
    temperature_exponent : float
        n of ``ṁ ∝ (T_ref/T_amb)^n``; 1 = ideal gas. :meth:`calibrate_temperature` measures it.
        With ``temperature_exponent_slope`` it is n at ``temperature_flow_ref_kg_per_h``.
    temperature_exponent_slope, temperature_flow_ref_kg_per_h : float
        n varies with the air flow at the reference temperature, ṁ₀ [kg/h]:
        n(ṁ₀) = n + slope · ln(ṁ₀ / flow_ref), held within [0, 1]. The intake walls heat a
        small flow more (Depcik–Assanis Nu ∝ Re^0.75: NTU ∝ ṁ^−0.25), so the charge follows the
        inlet temperature less at light load: on the default engine 0.06 at 53 kg/h, 0.33 at
        121, 0.54 at 312 (docs/physics.md §16). 0 (default): one exponent, as sensors saved
        before this option.
    p_ref_kpa, t_ref_k : float
        Reference ambient [kPa, K] of the reference network.
    t_amb_range_k : (float, float)
        Ambient temperatures [K] inside the domain (default T_ref ± 30 K, where the exponent
        is measured; :meth:`calibrate_temperature` sets the measured range).
    seed, holdout_fraction, criterion, start, max_hidden, n_restarts, max_epochs, gamma :
        Structure search of the reference network (Fig. 3-6); ``holdout_fraction`` of the
        runs is kept out of the search and reported.
    comp_start, comp_gamma :
        First hidden size and msereg γ of the compensation network's search.
    fired_only : bool
        Leave out runs with net IMEP ≤ 0 (motored points at closed throttle).

    Learned attributes
    ------------------
    ``reference_`` and ``compensation_`` (:class:`MLPSurrogate`, the latter None without
    ambient runs), ``report_`` (dict: searches, held-out errors, temperature fit);
    ``reference``, ``compensation`` and ``report`` read them.

    Returns of the main methods: :meth:`fit` returns ``self``; :meth:`predict` the cylinder
    air flow [kg/h], shape (N,); ``predict_gradient`` shape (N, 7) over :attr:`input_names_`
    (``rpm``, ``icl_atdc``, ``ecl_btdc``, ``map_kpa``, ``cmv``, ``p_amb_kpa``, ``t_amb_k``),
    [kg/h] per input unit, zero for ``cmv``; ``in_domain`` a bool array (every input checked,
    non-finite ones are outside); :meth:`load` the sensor.

    Checked in tests/sensors/test_maf_sensor.py (held-out runs within ±5 %, the compensation
    corrects 0.7–1.3 atm ambients, the temperature correction matches the engine, the blocked
    CMV restricts flow only at high speed) and tests/sensors/test_maf_unit.py (the stages
    compose as documented; the temperature correction is the ideal-gas scaling); design in
    docs/design.md §6.4.

    Examples
    --------
    >>> import enginecal as ec
    >>> from enginecal.sensors.maf import BUNDLED_SENSOR
    >>> maf = ec.MafSensor.load(BUNDLED_SENSOR)
    >>> point = {"rpm": 2000.0, "icl_atdc": 115.0, "ecl_btdc": 111.0, "map_kpa": 60.0,
    ...          "cmv": "unblocked"}
    >>> 60.0 < float(maf.predict(point)[0]) < 90.0, bool(maf.in_domain(point)[0])
    (True, True)
    >>> bool(maf.in_domain({**point, "t_amb_k": 5000.0})[0])
    False
    >>> try:
    ...     maf.predict({**point, "t_amb_k": float("nan")})
    ... except ec.EnginecalError as err:
    ...     print(err.field, "|", err.allowed)
    t_amb_k | inputs must be finite
    """

    _format = "enginecal.sensor.maf"
    _version = 2
    _fitted_attr = "reference_"

    def __init__(self, displacement_m3: float | None = None, *,
                 temperature_exponent: float = 1.0, temperature_exponent_slope: float = 0.0,
                 temperature_flow_ref_kg_per_h: float = 100.0, p_ref_kpa: float = P_REF_KPA,
                 t_ref_k: float = T_REF_K,
                 t_amb_range_k: tuple[float, float] = (T_REF_K - _T_SPAN_K, T_REF_K + _T_SPAN_K),
                 seed: int = 0, holdout_fraction: float = 0.1,
                 criterion: ErrorCriterion | None = None, start: int = 4, max_hidden: int = 30,
                 n_restarts: int = 5, max_epochs: int = 300, gamma: float = 1.0,
                 comp_start: int = 2, comp_gamma: float = 0.99, fired_only: bool = True):
        self.displacement_m3 = displacement_m3
        self.temperature_exponent = temperature_exponent
        self.temperature_exponent_slope = temperature_exponent_slope
        self.temperature_flow_ref_kg_per_h = temperature_flow_ref_kg_per_h
        self.p_ref_kpa = p_ref_kpa
        self.t_ref_k = t_ref_k
        self.t_amb_range_k = t_amb_range_k
        self.seed = seed
        self.holdout_fraction = holdout_fraction
        self.criterion = criterion
        self.start = start
        self.max_hidden = max_hidden
        self.n_restarts = n_restarts
        self.max_epochs = max_epochs
        self.gamma = gamma
        self.comp_start = comp_start
        self.comp_gamma = comp_gamma
        self.fired_only = fired_only

    @classmethod
    def from_networks(cls, reference: MLPSurrogate, compensation: MLPSurrogate | None,
                      displacement_m3: float, *, report: dict | None = None,
                      **params: Any) -> MafSensor:
        """A fitted sensor assembled from trained networks (``params``: constructor
        parameters such as ``temperature_exponent``)."""
        s = cls(displacement_m3=displacement_m3, **params)
        s.reference_ = reference
        s.compensation_ = compensation
        s.report_ = dict(report or {})
        return s

    # ------------------------------------------------------------------ learned parts
    @property
    def reference(self) -> MLPSurrogate:
        """The reference network (``reference_``)."""
        self._check_fitted("reference")
        return self.reference_

    @property
    def compensation(self) -> MLPSurrogate | None:
        """The ambient-pressure compensation network (``compensation_``) or None."""
        self._check_fitted("compensation")
        return self.compensation_

    @property
    def report(self) -> dict:
        """How the sensor was found: searches, held-out errors, temperature fit."""
        self._check_fitted("report")
        return self.report_

    @property
    def input_names_(self) -> tuple[str, ...]:
        """The inputs, in the column order of :meth:`predict_gradient`."""
        if "reference_" not in self.__dict__:
            raise AttributeError("input_names_")
        return SENSOR_INPUTS

    # ------------------------------------------------------------------ fit
    def fit(self, table: Any, y: Any = None, *,
            progress: Callable[[str, dict], None] | None = None) -> MafSensor:
        """Train the sensor on campaign runs (columns of
        :func:`~enginecal.sensors.runs.read_runs`: rpm, icl_atdc, ecl_btdc, map_kpa, cmv,
        p_amb_kpa, air_flow_kg_per_h; imep_net_kpa if present). Returns ``self``.

        Runs at the reference ambient (|p_amb − p_ref| ≤ 0.05 kPa) train the reference
        network; the others the compensation network. ``holdout_fraction`` of each set
        (stratified by CMV, seeded) is kept out of the search altogether and used only for
        the validation in ``report`` (never seen by training or structure selection);
        ``report`` keeps their positions within the reference / ambient subsets
        (``*_holdout_index``).

        ``comp_gamma``: msereg ratio γ (3-2) of the compensation network. Its target k stays
        within a few per cent of 1, and with plain mse (γ = 1) the small networks the search
        accepts extrapolated wildly on single held-out runs (up to 34 % off on the default
        engine); γ = 0.99 keeps the weights small and k smooth (held-out runs within ±5 %:
        91 % with γ = 1, 97 % with γ = 0.99).

        ``fired_only``: runs with net IMEP ≤ 0 are left out (and counted in the report). They
        lie at nearly closed throttle (MAP ≈ 8–22 kPa on the default engine), where the
        engine is motored rather than fired (an ECU is in deceleration fuel cut-off there)
        and the residual-dominated, misfiring cycles make the air flow a different function;
        on the default engine's campaign they were a third of the runs outside ±5 %.

        ``progress(part, row)`` receives each structure-search try (part "reference" or
        "compensation").
        """
        if y is not None:
            raise bad("y", type(y).__name__, f"the runs table carries the output {OUTPUT}")
        disp = self.displacement_m3
        if not (isinstance(disp, int | float) and np.isfinite(disp) and 0.0 < disp < 0.1):
            raise bad("displacement_m3", f"{disp!r}", "the engine's displaced volume, "
                      "0 to 0.1 m³ (e.g. spec.geometry.displacement_m3)")
        runs = as_columns(table, field="runs")
        need = [*MAF_INPUTS, "p_amb_kpa", OUTPUT]
        missing = [c for c in need if c not in runs]
        if missing:
            raise ValueError(f"columns: {missing[0]!r} missing: the MAF sensor needs "
                             f"{', '.join(need)}")
        for k in self.__dict__.copy():
            if k.endswith("_") and not k.startswith("_"):
                delattr(self, k)
        p_ref = float(self.p_ref_kpa)
        crit = self.criterion or ErrorCriterion()
        n_motored = 0
        if self.fired_only and "imep_net_kpa" in runs:
            fired = np.asarray(runs["imep_net_kpa"], dtype=float) > 0.0
            n_motored = int(np.sum(~fired))
            runs = _subset(runs, fired)
        pamb = np.asarray(runs["p_amb_kpa"], dtype=float)
        is_ref = np.abs(pamb - p_ref) <= _REF_TOL_KPA
        if is_ref.sum() < 20:
            raise ValueError(f"p_amb_kpa: {int(is_ref.sum())} runs at the reference ambient "
                             f"{p_ref} kPa: at least 20 are needed (run plan 'maf_reference')")
        cmv_code = lambda t: (np.asarray(t["cmv"]) == "blocked").astype(int)  # noqa: E731
        ref_all = _subset(runs, is_ref)
        fit_i, hold_i = split_indices(len(ref_all["rpm"]), self.holdout_fraction,
                                      self.seed + 101, cmv_code(ref_all))
        ref_fit, ref_hold = _subset(ref_all, fit_i), _subset(ref_all, hold_i)
        cb = (lambda row: progress("reference", row)) if progress else None
        ref_t, sd = reference_training_table(ref_fit, float(disp))
        ref_res = structure_search(ref_t, "speed_density_ve", inputs=list(REF_FEATURES),
                                   start=self.start, max_hidden=self.max_hidden,
                                   n_restarts=self.n_restarts, max_epochs=self.max_epochs,
                                   gamma=self.gamma, criterion=crit, seed=self.seed,
                                   stratify="cmv", progress=cb)
        self.reference_ = ref_res.model
        self.compensation_ = None
        self.report_ = {}
        report = {"reference": ref_res.report(ref_t, "speed_density_ve", scale=sd),
                  "reference_holdout": error_metrics(ref_hold[OUTPUT], self.predict(ref_hold),
                                                     crit.tolerance),
                  "reference_holdout_index": hold_i.tolist()}
        amb = _subset(runs, ~is_ref)
        if len(amb["rpm"]) >= 20:
            fit_i, hold_i = split_indices(len(amb["rpm"]), self.holdout_fraction,
                                          self.seed + 202, cmv_code(amb))
            amb_fit, amb_hold = _subset(amb, fit_i), _subset(amb, hold_i)
            base = self.components(amb_fit["rpm"], amb_fit["icl_atdc"], amb_fit["ecl_btdc"],
                                   amb_fit["map_kpa"], amb_fit["cmv"],
                                   amb_fit["p_amb_kpa"])["similarity"]
            comp_t = _features(amb_fit["rpm"], amb_fit["icl_atdc"], amb_fit["ecl_btdc"],
                               amb_fit["map_kpa"], amb_fit["cmv"],
                               amb_fit["p_amb_kpa"] - p_ref)
            comp_t["maf_compensation"] = np.asarray(amb_fit[OUTPUT], dtype=float) / base
            cb = (lambda row: progress("compensation", row)) if progress else None
            comp_res = structure_search(comp_t, "maf_compensation", inputs=list(COMP_FEATURES),
                                        start=self.comp_start, max_hidden=self.max_hidden,
                                        n_restarts=self.n_restarts, max_epochs=self.max_epochs,
                                        gamma=self.comp_gamma, criterion=crit,
                                        seed=self.seed + 1, stratify="cmv", progress=cb)
            uncompensated = self.predict(amb_hold)  # still without the compensation network
            self.compensation_ = comp_res.model
            hold_pred = self.predict(amb_hold)
            raw_ref = self.reference_flow(amb_hold["rpm"], amb_hold["icl_atdc"],
                                          amb_hold["ecl_btdc"], amb_hold["map_kpa"],
                                          amb_hold["cmv"])
            report |= {
                "compensation": comp_res.report(comp_t, "maf_compensation", scale=base),
                "compensation_factor_range": [float(np.min(comp_t["maf_compensation"])),
                                              float(np.max(comp_t["maf_compensation"]))],
                "ambient_holdout": error_metrics(amb_hold[OUTPUT], hold_pred, crit.tolerance),
                "ambient_holdout_index": hold_i.tolist(),
                "ambient_holdout_similarity_only": error_metrics(
                    amb_hold[OUTPUT], uncompensated, crit.tolerance),
                "ambient_holdout_no_ambient_handling": error_metrics(amb_hold[OUTPUT], raw_ref,
                                                                     crit.tolerance),
            }
        self.report_ = report | {"criterion": crit.describe(), "seed": self.seed,
                                 "motored_runs_left_out": n_motored,
                                 "n_reference_runs": int(is_ref.sum()),
                                 "n_ambient_runs": int((~is_ref).sum())}
        return self

    # ------------------------------------------------------------------ predict
    def _checked(self, rpm, icl_atdc, ecl_btdc, map_kpa, cmv, p_amb_kpa, t_amb_k, strict: bool):
        names = ("rpm", "icl_atdc", "ecl_btdc", "map_kpa", "p_amb_kpa", "t_amb_k")
        b = np.broadcast_arrays(*(_floats(v, strict, n) for v, n in
                                  zip((rpm, icl_atdc, ecl_btdc, map_kpa, p_amb_kpa, t_amb_k),
                                      names, strict=True)))
        arrs = [np.ascontiguousarray(v).ravel() for v in b]
        cmv_ = _cmv_text(np.broadcast_to(np.asarray(cmv, dtype=object), b[0].shape).ravel())
        if strict:
            for name, a in zip(names, arrs, strict=True):
                badrow = ~np.isfinite(a)
                if badrow.any():
                    i = int(np.argmax(badrow))
                    raise bad(name, f"row {i} = {a[i]!r}", "inputs must be finite")
            for name, a in (("rpm", arrs[0]), ("p_amb_kpa", arrs[4]), ("t_amb_k", arrs[5])):
                if np.any(a <= 0.0):
                    i = int(np.argmax(a <= 0.0))
                    raise bad(name, f"row {i} = {a[i]:g}", "must be > 0")
        return (*arrs, cmv_)

    def predict(self, X: Any) -> np.ndarray:
        """Cylinder air flow [kg/h] (all cylinders), shape (N,).

        ``X``: a table (dict of columns, pyarrow Table, pandas DataFrame) or a mapping of one
        point with ``rpm`` [rev/min], ``icl_atdc``, ``ecl_btdc`` [deg], ``map_kpa`` [kPa],
        ``cmv`` (``unblocked`` / ``blocked``) and optionally ``p_amb_kpa`` [kPa] and
        ``t_amb_k`` [K] (default: the reference ambient); scalars are broadcast. A
        non-finite or non-positive value is a one-line error; use :meth:`in_domain` to
        know whether the point lies inside the data the sensor was trained on, and
        :meth:`components` for every stage.
        """
        return super().predict(X)

    def components(self, rpm, icl_atdc, ecl_btdc, map_kpa, cmv, p_amb_kpa=P_REF_KPA,
                   t_amb_k=T_REF_K) -> dict[str, np.ndarray]:
        """Every stage of the sensor for broadcastable inputs [rpm, deg, deg, kPa, -, kPa, K].

        Keys: ``reference`` (ṁ_ref at the similar state, kg/h), ``similarity`` (·p_amb/p_ref),
        ``compensation`` (k), ``temperature`` ((T_ref/T)^n), ``air_flow_kg_per_h`` and
        ``in_domain`` (every input: both networks' validity domains, the ambient temperature
        range, finite positive values). A non-finite or non-positive speed, ambient pressure
        or temperature is a one-line error here (``in_domain`` flags them instead).
        """
        self._check_fitted("predict")
        rpm_, icl_, ecl_, map_, pamb, tamb, cmv_ = self._checked(
            rpm, icl_atdc, ecl_btdc, map_kpa, cmv, p_amb_kpa, t_amb_k, strict=True)
        ratio = pamb / self.p_ref_kpa
        ref_q = _features(rpm_, icl_, ecl_, map_ / ratio, cmv_)
        m_ref = self.reference_.predict(ref_q) * speed_density_flow_kg_per_h(
            rpm_, map_ / ratio, self.displacement_m3)
        sim = m_ref * ratio
        k = np.ones_like(sim)
        if self.compensation_ is not None:
            comp_q = _features(rpm_, icl_, ecl_, map_, cmv_, pamb - self.p_ref_kpa)
            at_ref = np.abs(pamb - self.p_ref_kpa) <= _REF_TOL_KPA
            k = np.where(at_ref, 1.0, self.compensation_.predict(comp_q))
        n_exp, _dn = self._exponent(sim * k)
        temp = (self.t_ref_k / tamb) ** n_exp
        ok = self._domain(rpm_, icl_, ecl_, map_, pamb, tamb, cmv_)
        return {"reference": m_ref, "similarity": sim, "compensation": k, "temperature": temp,
                "air_flow_kg_per_h": sim * k * temp, "in_domain": ok}

    def _exponent(self, flow_ref_kg_per_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """n at the reference-temperature air flow ṁ₀ [kg/h] and dn/d ln ṁ₀ (0 where n is
        held at 0 or 1)."""
        m0 = np.asarray(flow_ref_kg_per_h, dtype=float)
        s = float(self.temperature_exponent_slope)
        if s == 0.0:
            return np.full_like(m0, float(self.temperature_exponent)), np.zeros_like(m0)
        raw = self.temperature_exponent + s * np.log(
            np.maximum(m0, 1e-9) / self.temperature_flow_ref_kg_per_h)
        n = np.clip(raw, 0.0, 1.0)
        return n, np.where((raw > 0.0) & (raw < 1.0), s, 0.0)

    def _domain(self, rpm_, icl_, ecl_, map_, pamb, tamb, cmv_) -> np.ndarray:
        with np.errstate(all="ignore"):
            ok = np.isfinite(np.column_stack([rpm_, icl_, ecl_, map_, pamb, tamb])).all(axis=1)
            ok &= (rpm_ > 0.0) & (pamb > 0.0) & (tamb > 0.0)
            lo, hi = (float(v) for v in self.t_amb_range_k)
            ok &= (tamb >= lo - 1e-9) & (tamb <= hi + 1e-9)
            ratio = pamb / self.p_ref_kpa
            ok &= self.reference_.in_domain(_features(rpm_, icl_, ecl_, map_ / ratio, cmv_))
            if self.compensation_ is not None:
                at_ref = np.abs(pamb - self.p_ref_kpa) <= _REF_TOL_KPA
                comp_q = _features(rpm_, icl_, ecl_, map_, cmv_, pamb - self.p_ref_kpa)
                ok &= at_ref | self.compensation_.in_domain(comp_q)
        return ok

    def _inputs(self, cols: dict) -> list:
        missing = [c for c in MAF_INPUTS if c not in cols]
        if missing:
            raise bad(missing[0], "missing column",
                      f"the MAF sensor needs {', '.join(MAF_INPUTS)} (and optionally "
                      "p_amb_kpa, t_amb_k)")
        n = len(np.atleast_1d(cols["rpm"]))
        return [cols["rpm"], cols["icl_atdc"], cols["ecl_btdc"], cols["map_kpa"], cols["cmv"],
                cols.get("p_amb_kpa", np.full(n, self.p_ref_kpa)),
                cols.get("t_amb_k", np.full(n, self.t_ref_k))]

    def _predict(self, cols: dict) -> np.ndarray:
        return self.components(*self._inputs(cols))["air_flow_kg_per_h"]

    def _in_domain(self, cols: dict) -> np.ndarray:
        return self._domain(*self._checked(*self._inputs(cols), strict=False))

    def _predict_gradient(self, cols: dict) -> np.ndarray:
        """Analytic chain: ṁ = η_sd(ln rpm, ICL, ECL, MAP·p_ref/p_amb, CMV)·c·MAP·rpm ·
        k(ln rpm, ICL, ECL, MAP, CMV, p_amb − p_ref) · (T_ref/T_amb)^n."""
        rpm_, icl_, ecl_, map_, pamb, tamb, cmv_ = self._checked(*self._inputs(cols),
                                                                 strict=True)
        ratio = pamb / self.p_ref_kpa
        ms = map_ / ratio
        ref_q = _features(rpm_, icl_, ecl_, ms, cmv_)
        eta = self.reference_.predict(ref_q)
        ge = self.reference_.gradient(ref_q)  # d η / d (ln rpm, icl, ecl, ms, cmv code)
        c = speed_density_flow_kg_per_h(1.0, 1.0, self.displacement_m3)  # kg/h per rpm·kPa
        sim = eta * c * map_ * rpm_
        d_sim = np.zeros((len(rpm_), 7))
        d_sim[:, 0] = c * map_ * (eta + ge[:, 0])  # rpm · dη/drpm = dη/d ln rpm
        d_sim[:, 1] = c * map_ * rpm_ * ge[:, 1]
        d_sim[:, 2] = c * map_ * rpm_ * ge[:, 2]
        d_sim[:, 3] = c * rpm_ * (eta + ms * ge[:, 3])
        d_sim[:, 5] = -c * map_ * rpm_ * ge[:, 3] * ms / pamb
        k = np.ones_like(sim)
        d_k = np.zeros_like(d_sim)
        if self.compensation_ is not None:
            comp_q = _features(rpm_, icl_, ecl_, map_, cmv_, pamb - self.p_ref_kpa)
            at_ref = np.abs(pamb - self.p_ref_kpa) <= _REF_TOL_KPA
            gk = self.compensation_.gradient(comp_q)
            k = np.where(at_ref, 1.0, self.compensation_.predict(comp_q))
            off = ~at_ref
            d_k[off, 0] = gk[off, 0] / rpm_[off]
            d_k[off, 1] = gk[off, 1]
            d_k[off, 2] = gk[off, 2]
            d_k[off, 3] = gk[off, 3]
            d_k[off, 5] = gk[off, 5]
        m0 = sim * k
        n_exp, dn = self._exponent(m0)
        lt = np.log(self.t_ref_k / tamb)
        temp = np.exp(n_exp * lt)
        # ṁ = ṁ₀ (T_ref/T)^n(ṁ₀): dṁ/dx = (T_ref/T)^n (1 + ln(T_ref/T) dn/d ln ṁ₀) dṁ₀/dx
        g = (temp * (1.0 + lt * dn))[:, None] * (d_sim * k[:, None] + sim[:, None] * d_k)
        g[:, 6] = m0 * (-n_exp * temp / tamb)
        g[:, 4] = 0.0  # cmv: a position switch
        return g

    def domain_reasons(self, X: Any) -> list[str]:
        """Why each row is outside the domain ('' for rows inside): the first input that is
        not finite or not positive, an ambient temperature outside ``t_amb_range_k``, or the
        network whose validity domain the point leaves."""
        self._check_fitted("in_domain")
        args = self._checked(*self._inputs(self._columns(X)), strict=False)
        rpm_, icl_, ecl_, map_, pamb, tamb, cmv_ = args
        ok = self._domain(*args)
        names = ("rpm", "icl_atdc", "ecl_btdc", "map_kpa", "p_amb_kpa", "t_amb_k")
        vals = (rpm_, icl_, ecl_, map_, pamb, tamb)
        lo, hi = (float(v) for v in self.t_amb_range_k)
        with np.errstate(all="ignore"):
            ratio = pamb / self.p_ref_kpa
            ref_r = self.reference_.domain_reasons(_features(rpm_, icl_, ecl_, map_ / ratio,
                                                             cmv_))
            comp_r = (self.compensation_.domain_reasons(
                _features(rpm_, icl_, ecl_, map_, cmv_, pamb - self.p_ref_kpa))
                if self.compensation_ is not None else [""] * len(rpm_))
        out = []
        for i in range(len(rpm_)):
            if ok[i]:
                out.append("")
                continue
            why = next((f"{n} = {v[i]:g} is not finite" for n, v in zip(names, vals,
                                                                         strict=True)
                        if not np.isfinite(v[i])), "")
            why = why or next((f"{n} = {v[i]:g} must be > 0" for n, v in
                               (("rpm", rpm_), ("p_amb_kpa", pamb), ("t_amb_k", tamb))
                               if v[i] <= 0.0), "")
            if not why and not lo - 1e-9 <= tamb[i] <= hi + 1e-9:
                why = (f"t_amb_k = {tamb[i]:g} outside the temperature range {lo:g}..{hi:g} K "
                       "of the correction")
            if not why and ref_r[i]:
                why = ("reference network (at MAP·p_ref/p_amb = "
                       f"{map_[i] / ratio[i]:g} kPa): {_physical(ref_r[i], rpm_[i], pamb[i])}")
            if not why and comp_r[i]:
                why = f"compensation network: {_physical(comp_r[i], rpm_[i], pamb[i])}"
            out.append(why or "outside the validity domain")
        return out

    def calibrate_temperature(self, spec, engine=None) -> dict:
        """Measure the temperature exponent on the engine (:func:`fit_temperature_exponent`),
        store it, its data and the measured temperature range in the sensor; returns the
        fit."""
        fit = fit_temperature_exponent(spec, engine=engine,
                                       flow_ref_kg_per_h=self.temperature_flow_ref_kg_per_h)
        self.temperature_exponent = fit["temperature_exponent"]
        self.temperature_exponent_slope = fit["temperature_exponent_slope"]
        temps = [float(r["t_amb_k"]) for r in fit["per_point"]]
        self.t_amb_range_k = (min(temps), max(temps))
        self.report["temperature_fit"] = fit
        return fit

    def reference_flow(self, rpm, icl_atdc, ecl_btdc, map_kpa, cmv) -> np.ndarray:
        """The reference network alone at the given MAP [kg/h] (no ambient handling)."""
        q = _features(rpm, icl_atdc, ecl_btdc, map_kpa, cmv)
        return self.reference.predict(q) * speed_density_flow_kg_per_h(rpm, map_kpa,
                                                                        self.displacement_m3)

    def predict_table(self, t) -> np.ndarray:
        """Same as :meth:`predict` (kept for earlier callers)."""
        return self.predict(t)

    # ------------------------------------------------------------------ files
    def _to_state(self) -> dict[str, Any]:
        return {"reference": self.reference_.to_dict(),
                "compensation": (None if self.compensation_ is None
                                 else self.compensation_.to_dict()),
                "report": json_safe(self.report_)}

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d["params"] = params_to_json(self)
        return d

    @classmethod
    def _from_state(cls, state: dict[str, Any], params: dict[str, Any],
                    source: str) -> MafSensor:
        p = params_from_json(cls, params, source, tuples=("t_amb_range_k",))
        comp = state.get("compensation")
        return cls.from_networks(
            nested_network(state["reference"], f"{source}: reference", REF_FEATURES),
            None if comp is None else nested_network(comp, f"{source}: compensation",
                                                     COMP_FEATURES),
            report=dict(state.get("report") or {}), **p)

    @classmethod
    def from_dict(cls, d, source: str = "sensor") -> MafSensor:
        """Rebuild from :meth:`to_dict` data (or a version-1 file of earlier enginecal)."""
        if isinstance(d, dict) and d.get("format") == cls._format and d.get("version") == 1:
            from enginecal.surrogate.mlp import _guarded

            def v1():
                rep = dict(d.get("report") or {})
                fit = rep.get("temperature_fit") or {}
                temps = [float(r["t_amb_k"]) for r in fit.get("per_point", [])]
                t_ref = float(d["t_ref_k"])
                rng = (min(temps), max(temps)) if temps else (t_ref - _T_SPAN_K,
                                                              t_ref + _T_SPAN_K)
                comp = d.get("compensation")
                return cls.from_networks(
                    nested_network(d["reference"], f"{source}: reference", REF_FEATURES),
                    None if comp is None else nested_network(comp, f"{source}: compensation",
                                                             COMP_FEATURES),
                    float(d["displacement_m3"]), report=rep,
                    temperature_exponent=float(d["temperature_exponent"]),
                    p_ref_kpa=float(d["p_ref_kpa"]), t_ref_k=t_ref, t_amb_range_k=rng)
            return _guarded(v1, source)
        return super().from_dict(d, source)

    @classmethod
    def load(cls, path: str | Path, field: str = "sensor") -> MafSensor:
        """Read a sensor file written by :meth:`save` (or by earlier enginecal)."""
        d = read_json(path, field, format=cls._format, version=(cls._version, 1),
                      what="MAF sensor")
        return cls.from_dict(d, f"{field} {str(path)!r}")


def _physical(reason: str, rpm: float, p_amb_kpa: float) -> str:
    """A network's domain reason in the sensor's inputs (ln_rpm → rpm, dp_amb → p_amb)."""
    import re

    m = re.match(r"ln_rpm = \S+ outside the training range (\S+)\.\.(\S+)$", reason)
    if m:
        a, b = (float(x) for x in m.groups())
        return f"rpm = {rpm:g} outside the training range {np.exp(a):.6g}..{np.exp(b):.6g}"
    m = re.match(r"dp_amb_kpa = \S+ outside the training range (\S+)\.\.(\S+)$", reason)
    if m:
        a, b = (float(x) + P_REF_KPA for x in m.groups())
        return f"p_amb_kpa = {p_amb_kpa:g} outside the training range {a:.6g}..{b:.6g}"
    return reason


def fit_temperature_exponent(spec, points=((1500.0, 1.0), (2500.0, 1.6), (4000.0, 4.2)),
                             t_amb_k=(T_REF_K - 30.0, T_REF_K, T_REF_K + 30.0),
                             engine=None, flow_ref_kg_per_h: float = 100.0) -> dict:
    """Exponent n of ``ṁ ∝ MAP · (T_ref/T_amb)^n`` from the high-fidelity engine.

    At each (rpm, throttle diameter [cm]) the engine runs at the default cams and MBT-free
    spark 25° BTDC for every ambient temperature; n is the least-squares slope of
    ln(ṁ/MAP) against ln(T_ref/T_amb) over all points (ṁ/MAP removes the small change of
    MAP with temperature at a fixed throttle). Ideal gas without heat exchange gives n = 1;
    wall heat transfer in the runners and the hot residual lower it (Heywood, *Internal
    Combustion Engine Fundamentals*, §6.2: η_v ∝ √T_inlet, i.e. n ≈ 0.5).

    Also fitted: n(ṁ₀) = n_ref + slope · ln(ṁ₀ / ``flow_ref_kg_per_h``) with ṁ₀ the point's
    air flow at T_ref (least squares, linear in n_ref and slope); with one point the slope is
    0. Returns {"temperature_exponent" (n_ref), "temperature_exponent_slope",
    "temperature_exponent_single" (one n for all points), "per_point_exponent" (n per point
    with its ṁ₀), "per_point": [...]}.
    """
    from enginecal.sim.engine import Engine, run_operating_point
    from enginecal.sim.operating_point import OperatingPoint

    if not any(abs(t - T_REF_K) < 1e-9 for t in t_amb_k):
        raise ValueError(f"t_amb_k: {list(t_amb_k)}: must include T_ref = {T_REF_K} K")
    eng = engine or Engine(spec)

    def through_origin(xy: np.ndarray) -> float:  # least-squares n of ln ratio = n · ln(T_ref/T)
        return float(np.sum(xy[:, 0] * xy[:, 1]) / np.sum(xy[:, 0] ** 2))

    pairs, rows, lnm, per_point = [], [], [], []
    for rpm, thr in points:
        per_t = {}
        for t in t_amb_k:
            op = OperatingPoint(rpm=float(rpm), throttle_dia_cm=float(thr), spark_btdc=25.0,
                                t_amb_k=float(t))
            o = run_operating_point(eng, op.check_against(spec)).outputs
            per_t[float(t)] = (o["air_flow_kg_per_h"], o["map_kpa"])
            rows.append({"rpm": rpm, "throttle_dia_cm": thr, "t_amb_k": t,
                         "air_flow_kg_per_h": o["air_flow_kg_per_h"], "map_kpa": o["map_kpa"]})
        m0, map0 = next(v for t, v in per_t.items() if abs(t - T_REF_K) < 1e-9)
        mine = np.array([(np.log(T_REF_K / t), np.log((m / p) / (m0 / map0)))
                         for t, (m, p) in per_t.items() if abs(t - T_REF_K) >= 1e-9])
        pairs.append(mine)
        lnm += [np.log(m0 / flow_ref_kg_per_h)] * len(mine)
        per_point.append({"rpm": rpm, "throttle_dia_cm": thr, "air_flow_ref_kg_per_h": m0,
                          "exponent": through_origin(mine)})
    a = np.concatenate(pairs)
    n_single = through_origin(a)
    if len(points) > 1:
        design = np.column_stack([a[:, 0], a[:, 0] * np.array(lnm)])
        (n_ref, slope), *_ = np.linalg.lstsq(design, a[:, 1], rcond=None)
    else:
        n_ref, slope = n_single, 0.0
    return {"temperature_exponent": float(n_ref), "temperature_exponent_slope": float(slope),
            "temperature_exponent_single": n_single, "per_point_exponent": per_point,
            "flow_ref_kg_per_h": float(flow_ref_kg_per_h), "per_point": rows}


def reference_training_table(runs: dict, displacement_m3: float) -> tuple[dict, np.ndarray]:
    """Features (ln rpm, ICL, ECL, MAP, CMV) and target ``speed_density_ve`` = ṁ/ṁ_sd of
    reference-ambient runs, and ṁ_sd [kg/h] per run (to turn η back into air flow)."""
    sd = speed_density_flow_kg_per_h(runs["rpm"], runs["map_kpa"], displacement_m3)
    t = _features(runs["rpm"], runs["icl_atdc"], runs["ecl_btdc"], runs["map_kpa"], runs["cmv"])
    t["speed_density_ve"] = np.asarray(runs[OUTPUT], dtype=float) / sd
    return t, sd


def _subset(t: dict, idx) -> dict:
    return {k: np.asarray(v)[idx] for k, v in t.items()}


def build_maf_sensor(runs: dict, *, displacement_m3: float, seed: int = 0,
                     holdout_fraction: float = 0.1,
                     criterion: ErrorCriterion | None = None, start: int = 4,
                     max_hidden: int = 30, n_restarts: int = 5, max_epochs: int = 300,
                     gamma: float = 1.0, comp_start: int = 2, comp_gamma: float = 0.99,
                     fired_only: bool = True,
                     progress: Callable[[str, dict], None] | None = None) -> MafSensor:
    """Train the sensor on campaign runs: ``MafSensor(**settings).fit(runs)`` (see
    :meth:`MafSensor.fit` for what each setting does)."""
    return MafSensor(displacement_m3=displacement_m3, seed=seed,
                     holdout_fraction=holdout_fraction, criterion=criterion, start=start,
                     max_hidden=max_hidden, n_restarts=n_restarts, max_epochs=max_epochs,
                     gamma=gamma, comp_start=comp_start, comp_gamma=comp_gamma,
                     fired_only=fired_only).fit(runs, progress=progress)


def plot_maf_figures(sensor: MafSensor, out_dir: str | Path, *, runs: dict | None = None,
                     prefix: str = "maf") -> list[Path]:
    """Figures of §3.6: Fig. 3-12 (air flow against speed, both CMV), Figs. 3-13/3-14
    (surfaces over ICL × ECL, unblocked/blocked), Figs. 3-15/3-16 (compensation surfaces over
    speed × Δp_amb); with ``runs`` also the parity plots of Figs. 3-10/3-11."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    rpm = np.linspace(800, 6400, 60)
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for map_kpa, ls in ((50.0, ":"), (75.0, "--"), (95.0, "-")):
        for cmv, color in (("unblocked", "tab:blue"), ("blocked", "tab:red")):
            c = sensor.components(rpm, 115.0, 111.0, map_kpa, cmv)
            y = np.where(c["in_domain"], c["air_flow_kg_per_h"], np.nan)
            ax.plot(rpm, y, ls, color=color, label=f"{cmv}, MAP {map_kpa:.0f} kPa")
    if runs is not None:
        for cmv, color in (("unblocked", "tab:blue"), ("blocked", "tab:red")):
            sel = ((np.asarray(runs["cmv"]) == cmv)
                   & (np.abs(np.asarray(runs["p_amb_kpa"], float) - P_REF_KPA) <= _REF_TOL_KPA)
                   & (np.abs(np.asarray(runs["map_kpa"], float) - 95.0) < 3.0))
            ax.plot(np.asarray(runs["rpm"])[sel], np.asarray(runs[OUTPUT])[sel], "o", ms=3,
                    color=color, alpha=0.5)
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel("cylinder air flow [kg/h]")
    ax.set_title("Fig. 3-12: virtual MAF, ICL 115 / ECL 111, reference ambient\n"
                 "(lines: sensor inside its domain; dots: simulated runs at MAP 95±3 kPa)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out / f"{prefix}_fig3-12_air_flow_vs_speed.png"))

    icl, ecl = np.meshgrid(np.linspace(95, 135, 25), np.linspace(91, 131, 25))
    for cmv, fig_no in (("unblocked", "3-13"), ("blocked", "3-14")):
        fig = plt.figure(figsize=(11, 4.5), constrained_layout=True)
        for k, (r, m) in enumerate(((2000.0, 60.0), (5000.0, 95.0))):
            ax = fig.add_subplot(1, 2, k + 1, projection="3d")
            c = sensor.components(r, icl, ecl, m, cmv)
            z = np.where(c["in_domain"], c["air_flow_kg_per_h"], np.nan).reshape(icl.shape)
            ax.plot_surface(icl, ecl, z, cmap="viridis")
            ax.set_xlabel("ICL [deg ATDC]")
            ax.set_ylabel("ECL [deg BTDC]")
            ax.set_zlabel("air flow [kg/h]")
            ax.set_title(f"{r:.0f} rpm, MAP {m:.0f} kPa")
        fig.suptitle(f"Fig. {fig_no}: air flow over ICL × ECL, CMV {cmv} (NaN: outside domain)")
        paths.append(_save(fig, out / f"{prefix}_fig{fig_no}_surface_{cmv}.png"))

    if sensor.compensation is not None:
        r, dp = np.meshgrid(np.linspace(800, 6400, 25), np.linspace(-30.0, 30.0, 25))
        for cmv, fig_no in (("unblocked", "3-15"), ("blocked", "3-16")):
            fig = plt.figure(figsize=(7, 5), constrained_layout=True)
            ax = fig.add_subplot(1, 1, 1, projection="3d")
            pamb = P_REF_KPA + dp
            c = sensor.components(r, 115.0, 111.0, 0.8 * pamb, cmv, pamb)
            ref = sensor.components(r, 115.0, 111.0, 0.8 * P_REF_KPA, cmv)
            dm = c["air_flow_kg_per_h"] - ref["air_flow_kg_per_h"]
            z = np.where(c["in_domain"], dm, np.nan).reshape(r.shape)
            ax.plot_surface(r, dp, z, cmap="coolwarm")
            ax.set_xlabel("speed [rpm]")
            ax.set_ylabel("Δp_amb [kPa]")
            ax.set_zlabel("Δ air flow [kg/h]")
            ax.set_title(f"Fig. {fig_no}: ambient-pressure compensation, CMV {cmv}\n"
                         "MAP = 0.8 p_amb, ICL 115 / ECL 111")
            paths.append(_save(fig, out / f"{prefix}_fig{fig_no}_compensation_{cmv}.png"))
    return paths


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def parity_figures(sensor: MafSensor, runs: dict, out_dir: str | Path, *, seed: int = 0,
                   prefix: str = "maf") -> list[Path]:
    """Parity plots (Figs. 3-10, 3-11) of both networks on their train/test split."""
    from enginecal.surrogate.plots import parity_plot

    out = Path(out_dir)
    paths = []
    for name, fig_no in (("reference", "3-10"), ("compensation", "3-11")):
        rep = sensor.report.get(name)
        model = getattr(sensor, name)
        if rep is None or model is None:
            continue
        paths.append(parity_plot(
            out / f"{prefix}_fig{fig_no}_parity_{name}.png",
            train=(np.asarray(rep["train_target"]), np.asarray(rep["train_pred"])),
            test=(np.asarray(rep["test_target"]), np.asarray(rep["test_pred"])),
            title=f"Fig. {fig_no}: {name} network {model.structure_} (air flow)",
            label="air flow [kg/h]"))
    return paths

