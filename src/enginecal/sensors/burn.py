"""Virtual sensor of the 10–90 % burn duration (dissertation §4.3, Fig. 4-2).

A network ``Δθ_10-90(rpm, ICL, ECL, MAP, spark, CMV)`` [deg CA] found by the structure search
of Fig. 3-6 on reference-ambient campaigns: the spark sweep of plan ``burn`` together with
the MBT-spark runs of the MAF campaigns (plan ``maf_reference``), which carry the same six
inputs and the burn duration; the speed enters as ln(rpm). Runs without a 90 % burn point
before EVO (misfires at late spark and low load) and motored runs are left out and counted.
It feeds the COV_IMEP estimator of chapter 4
(:class:`enginecal.sensors.stability.CovEstimator`) when only speed, cams, MAP and spark are
known: ``burn_sensor.predict(inputs)`` takes a table or a mapping of one point (``rpm``,
``icl_atdc``, ``ecl_btdc``, ``map_kpa``, ``spark_btdc``, ``cmv``) and returns the burn duration
per row. :class:`BurnDurationSensor` is an :class:`enginecal.estimator.Estimator`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from enginecal.errors import bad
from enginecal.estimator import Estimator, as_columns
from enginecal.io import json_safe, read_json
from enginecal.surrogate import (
    ErrorCriterion,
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

__all__ = ["BURN_INPUTS", "BurnDurationSensor", "build_burn_sensor", "plot_burn_figures"]

BURN_INPUTS = ("rpm", "icl_atdc", "ecl_btdc", "map_kpa", "spark_btdc", "cmv")
FEATURES = ("ln_rpm", "icl_atdc", "ecl_btdc", "map_kpa", "spark_btdc", "cmv")
CASCADE_SETTINGS = {"states": ("residual_fraction",), "start": 8, "max_hidden": 12,
                    "n_members": 6, "state_hidden": (22, 22), "state_members": 4,
                    "max_epochs": 1000}
"""The bundled sensor's cascade (``enginecal sensor burn build --cascade``): the residual
fraction as the mean of four 22-22 networks, then a committee of six burn networks from 8 to 12
neurons per layer, every network trained for 1000 LM epochs. On the default engine's 393
held-out runs the residual state held out 93 % within ±5 % as one network of 300 epochs, 95 %
at 1000 epochs (94 % at 2500: over-fitted) and 96 % as four of them; on that state the burn
committee held out 94.4 % at 300 epochs per member and 95.2–95.7 % at 1000 (8, 10, 12 neurons;
the members stopped at their epoch limit at 300). On the true residual it holds out 97.5 %."""
OUTPUT = "burn_10_90_deg"


def _features(inputs, strict: bool = True) -> dict:
    """Network features: the speed as ln(rpm) (stretches the low speeds, as the MAF sensor).

    ``strict``: a non-finite or non-positive speed is a one-line error (else ln(rpm) is NaN
    and the domain test rejects the row)."""
    missing = [k for k in BURN_INPUTS if k not in inputs]
    if missing:
        raise bad(missing[0], "missing column",
                  f"the burn-duration sensor needs {', '.join(BURN_INPUTS)}")
    f = {k: np.atleast_1d(np.asarray(inputs[k])) for k in BURN_INPUTS}
    rpm = f.pop("rpm")
    if strict:
        try:
            rpm = rpm.astype(float)
        except (TypeError, ValueError):
            raise bad("rpm", "text", "a number is needed") from None
        badrow = ~(np.isfinite(rpm) & (rpm > 0.0))
        if badrow.any():
            i = int(np.argmax(badrow))
            raise bad("rpm", f"row {i} = {rpm[i]!r}", "a finite speed > 0 is needed")
        f["ln_rpm"] = np.log(rpm)
    else:
        try:
            f["ln_rpm"] = ln_rpm(rpm.astype(float))
        except (TypeError, ValueError):
            f["ln_rpm"] = np.full(rpm.shape, np.nan)
    return f


class BurnDurationSensor(Estimator):
    """The burn-duration network and the report of how it was found.

    ``BurnDurationSensor(**settings).fit(runs)`` runs the structure search on campaign runs
    (columns rpm, icl_atdc, ecl_btdc, map_kpa, spark_btdc, cmv, burn_10_90_deg;
    imep_net_kpa if present); ``holdout_fraction`` (stratified by CMV) is kept out of the
    search and reported as the validation in ``report['holdout']``.

    Parameters
    ----------
    seed, holdout_fraction, criterion, start, max_hidden, n_restarts, max_epochs, gamma :
        Structure search (Fig. 3-6): seed of split and weights, held-out share, acceptance
        criterion (default ±5 % for 95 % of the test runs), first and largest hidden size,
        trainings per structure, LM epochs, msereg γ.
    output_transform : "log" (default): the network learns ln(Δθ₁₀₋₉₀). The burn duration is
        right-skewed (7–150° CA: ~10° at full load, tens of degrees at light load with early
        spark); on the duration itself the least squares is dominated by the few slow burns
        and the ±5 % criterion reached 80 % of test runs, on its logarithm it weighs the
        relative error evenly (see the build report of scripts/build_calibration_data.py).
        "identity" is what sensors saved before this option were trained with.
    states, n_members, state_hidden : with ``states`` (e.g. ``("residual_fraction",)``) the
        network is a :class:`enginecal.surrogate.CascadeEnsemble`: a network of each state
        from the six features (``state_hidden``), then a committee of ``n_members`` burn
        networks on the features and the predicted states, the committee judged by the
        search. The MAP is measured, but the residual fraction it leaves open (cams, back
        pressure) is what the burn depends on: on the default engine's runs the true residual
        as a seventh input held out 97.5 % within ±5 % against 85–87 % without it. Empty
        (default): one network, as sensors saved before this option.
    state_members, state_max_epochs : networks averaged per state and their LM epochs
        (None: ``max_epochs``); the residual state is the cascade's limit (see
        :class:`enginecal.surrogate.CascadeEnsemble`'s ``feature_members``).

    Learned attributes
    ------------------
    ``model_`` (:class:`MLPSurrogate` on ln rpm, ICL, ECL, MAP, spark, CMV) and ``report_``;
    ``model`` and ``report`` read them.

    Returns of the main methods: :meth:`fit` returns ``self``; :meth:`predict` the 10–90 %
    burn duration [deg CA], shape (N,), from ``rpm`` [rev/min], ``icl_atdc``, ``ecl_btdc``
    [deg], ``map_kpa`` [kPa], ``spark_btdc`` [deg BTDC] and ``cmv``; ``predict_gradient``
    [deg CA per input unit], shape (N, 6), analytic; ``in_domain`` a bool array.

    Checked in tests/sensors/test_burn_sensor.py (the bundled sensor fits its held-out runs,
    keeps the physics trends, feeds the COV estimator) and tests/test_estimators.py; design
    in docs/design.md §6.4.

    Examples
    --------
    >>> from importlib import resources
    >>> import enginecal as ec
    >>> path = str(resources.files("enginecal.sensors") / "data" / "burn_sensor.json")
    >>> burn = ec.BurnDurationSensor.load(path)
    >>> burn.input_names_
    ('rpm', 'icl_atdc', 'ecl_btdc', 'map_kpa', 'spark_btdc', 'cmv')
    >>> point = {"rpm": 2000.0, "icl_atdc": 115.0, "ecl_btdc": 111.0, "map_kpa": 60.0,
    ...          "spark_btdc": 30.0, "cmv": "unblocked"}
    >>> 10.0 < float(burn.predict(point)[0]) < 40.0  # [deg CA]
    True
    >>> ec.BurnDurationSensor().fit(runs)  # campaign runs; trains networks  # doctest: +SKIP
    """

    _format = "enginecal.sensor.burn"
    _version = 2
    _fitted_attr = "model_"

    def __init__(self, *, seed: int = 0, holdout_fraction: float = 0.1,
                 criterion: ErrorCriterion | None = None, start: int = 4, max_hidden: int = 30,
                 n_restarts: int = 5, max_epochs: int = 300, gamma: float = 1.0,
                 output_transform: str = "log", states: tuple[str, ...] = (),
                 n_members: int = 6, state_hidden: tuple[int, int] = (22, 22),
                 state_members: int = 1, state_max_epochs: int | None = None):
        self.states = states
        self.state_members = state_members
        self.state_max_epochs = state_max_epochs
        self.n_members = n_members
        self.state_hidden = state_hidden
        self.seed = seed
        self.holdout_fraction = holdout_fraction
        self.criterion = criterion
        self.start = start
        self.max_hidden = max_hidden
        self.n_restarts = n_restarts
        self.max_epochs = max_epochs
        self.gamma = gamma
        self.output_transform = output_transform

    @classmethod
    def from_network(cls, model: Any, *, report: dict | None = None,
                     **params: Any) -> BurnDurationSensor:
        """A fitted sensor around a trained network or cascade (inputs :data:`FEATURES`)."""
        if list(model.feature_names_in_) != list(FEATURES):
            raise bad("model.inputs", ",".join(model.feature_names_in_),
                      f"the burn-duration network takes {','.join(FEATURES)}")
        s = cls(**params)
        s.model_ = model
        s.report_ = dict(report or {})
        return s

    @property
    def model(self) -> Any:
        """The network (``model_``: an :class:`MLPSurrogate`, or a ``CascadeEnsemble`` with
        ``states``)."""
        self._check_fitted("model")
        return self.model_

    @property
    def report(self) -> dict:
        """How the sensor was found (search, hold-out errors, counts)."""
        self._check_fitted("report")
        return self.report_

    @property
    def input_names_(self) -> tuple[str, ...]:
        """The inputs, in the column order of :meth:`predict_gradient`."""
        if "model_" not in self.__dict__:
            raise AttributeError("input_names_")
        return BURN_INPUTS

    def fit(self, table: Any, y: Any = None, *,
            progress: Callable[[dict], None] | None = None) -> BurnDurationSensor:
        """Structure search on campaign runs; returns ``self`` (see the class docstring).
        ``progress`` receives each try of the search."""
        if y is not None:
            raise bad("y", type(y).__name__, f"the runs table carries the output {OUTPUT}")
        runs = as_columns(table, field="runs")
        need = [*BURN_INPUTS, OUTPUT]
        missing = [c for c in need if c not in runs]
        if missing:
            raise ValueError(f"columns: {missing[0]!r} missing: the burn sensor needs "
                             f"{', '.join(need)}")
        for k in list(self.__dict__):
            if k.endswith("_") and not k.startswith("_"):
                delattr(self, k)
        burned = np.isfinite(np.asarray(runs[OUTPUT], dtype=float))
        n_misfired = int(np.sum(~burned))  # no 90 % burn point before EVO: left out, counted
        if "imep_net_kpa" in runs:  # motored points (closed throttle), as for the MAF sensor
            burned &= np.asarray(runs["imep_net_kpa"], dtype=float) > 0.0
        runs = {k: np.asarray(v)[burned] for k, v in runs.items()}
        n = len(runs["rpm"])
        groups = (np.asarray(runs["cmv"]) == "blocked").astype(int)
        fit_i, hold_i = split_indices(n, self.holdout_fraction, self.seed + 303, groups)
        fit = {k: np.asarray(v)[fit_i] for k, v in runs.items()}
        hold = {k: np.asarray(v)[hold_i] for k, v in runs.items()}
        fit_t = _features(fit) | {OUTPUT: np.asarray(fit[OUTPUT], dtype=float)}
        crit = self.criterion or ErrorCriterion()
        states = tuple(self.states or ())
        if states:
            from enginecal.surrogate import CascadeEnsemble

            missing = [c for c in states if c not in fit]
            if missing:
                raise bad(missing[0], "missing column",
                          "the burn sensor's cascade learns it from the runs")
            model = CascadeEnsemble(
                states, feature_transforms={c: "log" for c in states
                                            if c == "residual_fraction"},
                feature_hidden=tuple(self.state_hidden), feature_members=self.state_members,
                feature_max_epochs=self.state_max_epochs, n_members=self.n_members,
                start=self.start, max_hidden=self.max_hidden, n_restarts=self.n_restarts,
                max_epochs=self.max_epochs, criterion=crit, seed=self.seed,
                output_transform=self.output_transform)
            model.fit(fit_t | {c: np.asarray(fit[c], dtype=float) for c in states}, OUTPUT,
                      inputs=list(FEATURES), progress=progress)
            best = max(model.search_["history"],
                       key=lambda h: (h["test_within"], -h["test_rmse"]))
            rep = {"structure": model.structure_, "criterion_met": model.search_["met"],
                   "criterion": crit.describe(), "test_within_5pct": best["test_within"],
                   "train_rmse": best["train_rmse"], "test_rmse": best["test_rmse"],
                   "history": model.search_["history"]}
        else:
            res = structure_search(fit_t, OUTPUT, inputs=list(FEATURES), start=self.start,
                                   max_hidden=self.max_hidden, n_restarts=self.n_restarts,
                                   max_epochs=self.max_epochs, gamma=self.gamma,
                                   criterion=crit, seed=self.seed, stratify="cmv",
                                   output_transform=self.output_transform, progress=progress)
            rep = res.report(fit_t, OUTPUT)
            model = res.model
        rep["holdout"] = error_metrics(np.asarray(hold[OUTPUT], dtype=float),
                                       model.predict(_features(hold)), crit.tolerance)
        rep["holdout_index"] = hold_i.tolist()
        rep["criterion"] = crit.describe()
        rep["runs_without_90pct_burn_left_out"] = n_misfired
        self.model_ = model
        self.report_ = rep
        return self

    # ------------------------------------------------------------------ predict
    def predict(self, X: Any) -> np.ndarray:
        """10–90 % burn duration [deg CA], shape (N,).

        ``X``: a table (dict of columns, pyarrow Table, pandas DataFrame) or a mapping of one
        point with ``rpm`` [rev/min], ``icl_atdc``, ``ecl_btdc`` [deg], ``map_kpa`` [kPa],
        ``spark_btdc`` [deg BTDC] and ``cmv``; scalars are broadcast.
        """
        return super().predict(X)

    def _predict(self, cols: dict) -> np.ndarray:
        """10–90 % burn duration [deg CA] for the six inputs (rpm [rev/min], cams [deg], MAP
        [kPa], spark [deg BTDC], cmv)."""
        return self.model_.predict(_features(cols))

    def _in_domain(self, cols: dict) -> np.ndarray:
        return self.model_.in_domain(_features(cols, strict=False))

    def _predict_gradient(self, cols: dict) -> np.ndarray:
        """Analytic: the network's gradient, with d/d rpm = d/d ln(rpm) / rpm."""
        f = _features(cols)
        g = self.model_.gradient(f)
        g[:, 0] = g[:, 0] / np.broadcast_to(np.asarray(cols["rpm"], dtype=float), len(g))
        g[:, FEATURES.index("cmv")] = 0.0
        return g

    # ------------------------------------------------------------------ files
    def _to_state(self) -> dict[str, Any]:
        return {"model": self.model_.to_dict(), "report": json_safe(self.report_)}

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d["params"] = params_to_json(self)
        return d

    @classmethod
    def _from_state(cls, state: dict[str, Any], params: dict[str, Any],
                    source: str) -> BurnDurationSensor:
        # files saved before output_transform existed were trained on the burn duration itself
        p = params_from_json(cls, {"output_transform": "identity", **params}, source)
        for k in ("states", "state_hidden"):
            if p.get(k) is not None:
                p[k] = tuple(p[k]) if k == "states" else tuple(int(v) for v in p[k])
        m = state["model"]
        if isinstance(m, dict) and m.get("format") == "enginecal.surrogate.cascade":
            from enginecal.surrogate import CascadeEnsemble

            net = CascadeEnsemble.from_dict(m, f"{source}: model")
        else:
            net = nested_network(m, f"{source}: model", FEATURES)
        return cls.from_network(net, report=dict(state.get("report") or {}), **p)

    @classmethod
    def from_dict(cls, d, source: str = "sensor") -> BurnDurationSensor:
        """Rebuild from :meth:`to_dict` data (or a version-1 file of earlier enginecal)."""
        if isinstance(d, dict) and d.get("format") == cls._format and d.get("version") == 1:
            from enginecal.surrogate.mlp import _guarded

            return _guarded(lambda: cls.from_network(
                nested_network(d["model"], f"{source}: model", FEATURES),
                report=dict(d.get("report") or {})), source)
        return super().from_dict(d, source)

    @classmethod
    def load(cls, path: str | Path, field: str = "sensor") -> BurnDurationSensor:
        """Read a sensor file written by :meth:`save` (or by earlier enginecal)."""
        d = read_json(path, field, format=cls._format, version=(cls._version, 1),
                      what="burn-duration sensor")
        return cls.from_dict(d, f"{field} {str(path)!r}")


def build_burn_sensor(runs: dict, *, seed: int = 0, holdout_fraction: float = 0.1,
                      criterion: ErrorCriterion | None = None, start: int = 4,
                      max_hidden: int = 30, n_restarts: int = 5, max_epochs: int = 300,
                      gamma: float = 1.0, output_transform: str = "log",
                      states: tuple[str, ...] = (), n_members: int = 6,
                      state_hidden: tuple[int, int] = (22, 22), state_members: int = 1,
                      state_max_epochs: int | None = None,
                      progress: Callable[[dict], None] | None = None) -> BurnDurationSensor:
    """Structure search on campaign runs: ``BurnDurationSensor(**settings).fit(runs)``."""
    return BurnDurationSensor(seed=seed, holdout_fraction=holdout_fraction,
                              criterion=criterion, start=start, max_hidden=max_hidden,
                              n_restarts=n_restarts, max_epochs=max_epochs, gamma=gamma,
                              output_transform=output_transform, states=states,
                              n_members=n_members, state_hidden=state_hidden,
                              state_members=state_members, state_max_epochs=state_max_epochs,
                              ).fit(runs, progress=progress)


def _usable_runs(runs: Any) -> dict[str, np.ndarray]:
    """The rows of ``runs`` a parity plot can use: finished/ok (where there is a status),
    fired (``imep_net_kpa`` > 0 where present) and with a 90 % burn point, as :meth:`fit`."""
    cols = as_columns(runs, field="runs")
    if OUTPUT not in cols:
        raise bad(OUTPUT, "missing column",
                  f"the burn-sensor figures need the simulated {OUTPUT} of the runs")
    y = np.asarray(cols[OUTPUT], dtype=float)
    keep = np.isfinite(y) & (y > 0.0)
    if "status" in cols:
        keep &= np.asarray(cols["status"]).astype(str) == "finished"
    if "ok" in cols:
        keep &= np.asarray(cols["ok"]).astype(bool)
    if "imep_net_kpa" in cols:
        keep &= np.asarray(cols["imep_net_kpa"], dtype=float) > 0.0
    return {k: np.asarray(v)[keep] for k, v in cols.items()}


def plot_burn_figures(sensor: BurnDurationSensor, runs: Any, out_dir: str | Path, *,
                      tolerance: float = 0.05, prefix: str = "burn") -> list[Path]:
    """Figures of the burn-duration sensor on ``runs`` in ``out_dir``; returns the paths.

    ``runs``: campaign runs as columns (``enginecal.sensors.runs.read_runs([...])[0]``) with
    the sensor inputs and ``burn_10_90_deg``; only finished, fired runs with a 90 % burn
    point are used (as :meth:`BurnDurationSensor.fit`). Writes ``<prefix>_parity.png`` (sensor
    against simulated 10–90 % burn duration [deg CA], the ±``tolerance`` lines and the share
    within them, as Figs. 3-10/3-11; runs outside the sensor's domain drawn apart and left
    out of the share) and ``<prefix>_vs_speed.png`` (burn duration against speed coloured by
    MAP, simulated and sensor). Each PNG is written atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from enginecal.io import save_figure
    from enginecal.surrogate.plots import parity_panel

    t = _usable_runs(runs)
    y = np.asarray(t[OUTPUT], dtype=float)
    if y.size == 0:
        raise bad("runs", "no finished, fired run with a 10-90 % burn duration",
                  "campaign runs of plan burn or maf_reference")
    pred = sensor.predict(t)
    dom = sensor.in_domain(t) & np.isfinite(pred)
    out = Path(out_dir)
    paths: list[Path] = []


    both = np.concatenate([y, pred[np.isfinite(pred)]])
    lo, hi = float(np.min(both)), float(np.max(both))
    pad = 0.03 * (hi - lo) if hi > lo else 1.0
    line = np.array([lo - pad, hi + pad])
    fig, ax = plt.subplots(figsize=(6.2, 5.8), constrained_layout=True)
    share = parity_panel(ax, y, pred, line, tolerance, mask=dom)
    ax.set_xlabel("simulated 10–90 % burn duration [deg CA]")
    ax.set_ylabel("sensor 10–90 % burn duration [deg CA]")
    ax.set_title(f"burn-duration sensor {sensor.model.structure_}: {share:.1%} within "
                 f"±{tolerance:.0%}, n = {int(np.sum(dom))}", fontsize=10)
    paths.append(save_figure(fig, out / f"{prefix}_parity.png"))

    rpm = np.asarray(t["rpm"], dtype=float)
    map_kpa = np.asarray(t["map_kpa"], dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True, constrained_layout=True)
    vmin, vmax = float(np.nanmin(map_kpa)), float(np.nanmax(map_kpa))
    for ax, vals, sel, name in ((axes[0], y, np.ones(y.size, bool), "simulated"),
                                (axes[1], pred, dom, "sensor (inside its domain)")):
        sc = ax.scatter(rpm[sel], vals[sel], c=map_kpa[sel], s=6, cmap="viridis",
                        vmin=vmin, vmax=vmax)
        ax.set_xlabel("engine speed [rpm]")
        ax.set_title(f"{name}, n = {int(np.sum(sel))}", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("10–90 % burn duration [deg CA]")
    fig.colorbar(sc, ax=axes, label="MAP [kPa]")
    fig.suptitle("10–90 % burn duration against speed, coloured by MAP")
    paths.append(save_figure(fig, out / f"{prefix}_vs_speed.png"))
    return paths
