"""Feed-forward MLP surrogate trained by Levenberg–Marquardt (dissertation §3.3, (3-1)–(3-2)).

:class:`MLPSurrogate` is an :class:`enginecal.estimator.Estimator` (``fit`` returns self,
``predict``, ``predict_gradient``, ``in_domain``, ``save``/``load``, ``score``; learned
attributes end in ``_``) for the networks of docs/design.md §6.4: two tanh hidden layers and a
linear output, inputs and output mapped to [-1, 1] (MATLAB ``mapminmax``).

Training minimises the dissertation's regularised performance (3-2)::

    msereg = γ·mse + (1 − γ)·msw,   mse = mean(e²) over samples,  msw = mean(w²) over all
                                    weights and biases

with γ = 1 giving plain mse. The trainer is a Levenberg–Marquardt loop written here (in the
manner of MATLAB ``trainlm``: μ₀ = 1e-3, μ·0.1 after a successful step, μ·10 after a failed
one, stop at μ > 1e10) because no maintained Python library offers LM with the msereg
performance, a validation stop and restarts: scikit-learn has no LM solver and scipy's
``least_squares(method='lm')`` (MINPACK) cannot stop on a validation set. Each epoch forms
the Gauss–Newton matrix γJᵀJ + (1−γ)(N/P)·I once and tries μ values on its Cholesky
factors, so an epoch costs one Jacobian (N×P) and one P×P product.

Checked against: the weight Jacobian and the input gradient are compared with finite
differences in the tests; the trainer is compared with scikit-learn's ``MLPRegressor``
(lbfgs) on the same data and structure in tests and in ``benchmarks/bench_surrogate.py``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import LinAlgError, blas, cho_factor, cho_solve
from threadpoolctl import threadpool_limits

from enginecal.errors import EnginecalError, bad
from enginecal.estimator import Estimator
from enginecal.surrogate import network as net
from enginecal.surrogate.data import as_matrix, check_training_data, structure_string
from enginecal.surrogate.domain import ValidityDomain

__all__ = ["MLPSurrogate", "TrainingRecord"]


@dataclass
class TrainingRecord:
    """What one restart did: epochs, final msereg, why it stopped, validation mse (normalised)."""

    restart: int
    epochs: int
    performance: float
    stop_reason: str
    validation_mse: float | None
    seconds: float
    perf_history: list[float] = field(default_factory=list, repr=False)


class MLPSurrogate(Estimator):
    """``i-h1-h2-1`` tanh–tanh–linear network with Levenberg–Marquardt training.

    Parameters
    ----------
    hidden : (h1, h2) hidden-layer sizes (the dissertation uses h1 = h2).
    gamma : performance ratio γ of msereg (3-2), 0 < γ ≤ 1; 1 = plain mse.
    n_restarts : independent trainings from Nguyen–Widrow initial weights; the best is kept
        (lowest validation mse with early stopping, else lowest msereg).
    max_epochs : LM iterations per restart.
    early_stopping : hold out ``validation_fraction`` of the training rows and stop after
        ``max_fail`` epochs without validation improvement, keeping the best weights.
    seed : seed of the initial weights and of the validation split (reproducible).
    mu, mu_dec, mu_inc, mu_max, min_grad : LM settings (MATLAB trainlm defaults).
    output_transform : "identity" (default) or "log": the network learns ln(y) and predicts
        exp(network), so its least squares weighs relative errors alike over the range, as
        the ±5 % criterion does; for a positive, right-skewed output such as a burn duration
        (tens of degrees at light load beside ~10 at full load) or a fuel flow spanning
        two decades. ``y_lo_``/``y_hi_`` are then the range of ln(y), and ln(y) is held
        within it widened by :attr:`LOG_MARGIN` at each end.

    Learned attributes
    ------------------
    ``weights_`` (flat vector, layout in :mod:`enginecal.surrogate.network`), ``x_lo_``,
    ``x_hi_``, ``y_lo_``, ``y_hi_`` (normalisation ranges, physical units),
    ``n_features_in_``, ``feature_names_in_``, ``categories_`` (text levels of categorical
    inputs, coded 0, 1, …), ``output_name_``, ``structure_`` ("5-18-18-1"), ``domain_``
    (:class:`ValidityDomain`), ``train_rmse_`` (physical units), ``records_``
    (:class:`TrainingRecord` per restart), ``fit_seconds_``; ``input_names_`` is
    ``feature_names_in_`` (the column order of :meth:`predict_gradient`).

    Saved files (:meth:`save` / :meth:`load`, or :func:`enginecal.surrogate.save_model`)
    have the header ``format = "enginecal.surrogate.mlp"``, ``version = 2``; files of
    version 1 (earlier enginecal) are still read.

    Returns of the main methods: :meth:`fit` returns ``self``; :meth:`predict` an array of
    shape (N,) in the output column's unit (``air_flow_kg_per_h`` [kg/h], ...);
    :meth:`predict_gradient` shape (N, i), output unit per input unit (zero columns for
    categorical inputs); :meth:`in_domain` a bool array; :meth:`score` R² [-].

    Checked in tests/surrogate/test_surrogate.py and the estimator conformance test
    tests/test_estimators.py (analytic gradients against central differences, exact save /
    load round trip); the method is described in docs/design.md §6.4 and docs/estimators.md.

    Examples
    --------
    >>> import numpy as np
    >>> import enginecal as ec
    >>> model = ec.MLPSurrogate(hidden=(3, 3), n_restarts=1, max_epochs=50, seed=0)
    >>> model.get_params()["hidden"], model.is_fitted()
    ((3, 3), False)
    >>> rpm = np.linspace(1000.0, 5000.0, 40)
    >>> map_kpa = np.tile([30.0, 55.0, 80.0, 100.0], 10)
    >>> table = {"rpm": rpm, "map_kpa": map_kpa, "air_flow_kg_per_h": 3.45e-4 * rpm * map_kpa}
    >>> model = model.fit(table, "air_flow_kg_per_h", inputs=["rpm", "map_kpa"])  # doctest: +SKIP
    >>> model.structure_, model.score(table, table["air_flow_kg_per_h"]) > 0.99  # doctest: +SKIP
    ('2-3-3-1', True)
    """

    _format = "enginecal.surrogate.mlp"
    _version = 2
    _fitted_attr = "weights_"

    def __init__(self, hidden: tuple[int, int] = (10, 10), *, gamma: float = 1.0,
                 n_restarts: int = 3, max_epochs: int = 300, early_stopping: bool = False,
                 validation_fraction: float = 0.15, max_fail: int = 6, seed: int = 0,
                 mu: float = 1e-3, mu_dec: float = 0.1, mu_inc: float = 10.0,
                 mu_max: float = 1e10, min_grad: float = 1e-9,
                 inputs: Sequence[str] | None = None, output: str | None = None,
                 output_transform: str = "identity"):
        self.hidden = hidden
        self.gamma = gamma
        self.n_restarts = n_restarts
        self.max_epochs = max_epochs
        self.early_stopping = early_stopping
        self.validation_fraction = validation_fraction
        self.max_fail = max_fail
        self.seed = seed
        self.mu = mu
        self.mu_dec = mu_dec
        self.mu_inc = mu_inc
        self.mu_max = mu_max
        self.min_grad = min_grad
        self.inputs = inputs
        self.output = output
        self.output_transform = output_transform

    # ---------------------------------------------------------------- estimator API
    def fit(self, X, y=None, *, inputs: Sequence[str] | None = None,
            output: str | None = None) -> MLPSurrogate:
        """Train on inputs ``X`` and output ``y``.

        ``X`` is an (N, i) array, or a table (dict of columns, pyarrow Table, pandas
        DataFrame) from which ``inputs`` are taken; text columns (e.g. ``cmv``) are coded as
        category indices. With a table, ``y`` may be the name of the output column (or pass
        ``output``). ``inputs`` / ``output`` default to the constructor's, so that
        ``MLPSurrogate(inputs=[...], output="y").fit(table)`` works. Bad data raises
        ValueError with one line naming the column and row.

        Returns
        -------
        MLPSurrogate
            ``self``, fitted (``weights_``, normalisation ranges in physical units,
            ``domain_``, ``train_rmse_`` in the output's unit, ...).
        """
        self._check_params()
        self._vg = None
        h1, h2 = (int(h) for h in self.hidden)
        inputs = self.inputs if inputs is None else inputs
        if y is None and output is None:
            output = self.output
        Xm, yv, names, cats, out_name = check_training_data(X, y, inputs=inputs, output=output,
                                                            n_params=None)
        y_phys = yv
        if self.output_transform == "log":
            if not (yv > 0.0).all():
                i = int(np.argmin(yv))
                raise bad(out_name or "y", f"{yv[i]:g} (row {i})",
                          'output_transform = "log" needs a positive output')
            yv = np.log(yv)
        n_in = Xm.shape[1]
        n_p = net.n_parameters(n_in, h1, h2)
        rng = np.random.default_rng(self.seed)
        train_idx = np.arange(len(yv))
        val_idx = np.empty(0, dtype=np.int64)
        if self.early_stopping:
            perm = rng.permutation(len(yv))
            n_val = max(1, round(self.validation_fraction * len(yv)))
            val_idx, train_idx = np.sort(perm[:n_val]), np.sort(perm[n_val:])
        if len(train_idx) < n_p:
            raise ValueError(
                f"data: {len(train_idx)} training rows: a {structure_string(n_in, h1, h2)} "
                f"network has {n_p} parameters; at least {n_p} rows are needed (or a smaller "
                "structure)")
        self.feature_names_in_ = list(names)
        self.categories_ = cats
        self.output_name_ = out_name
        self.n_features_in_ = n_in
        self.structure_ = structure_string(n_in, h1, h2)
        self.x_lo_ = Xm.min(axis=0)
        self.x_hi_ = Xm.max(axis=0)
        self.y_lo_ = float(yv.min())
        self.y_hi_ = float(yv.max())
        xn = self._normalise_x(Xm)
        yn = (yv - self.y_lo_) * (2.0 / (self.y_hi_ - self.y_lo_)) - 1.0

        t0 = time.perf_counter()
        best = None
        self.records_ = []
        for r in range(int(self.n_restarts)):
            w0 = net.init_nguyen_widrow(rng, n_in, h1, h2)
            # One BLAS thread: the matrices are small (P ≤ ~1000), and threaded BLAS next to
            # busy campaign workers was measured 10–100× slower, not faster.
            with threadpool_limits(limits=1, user_api="blas"):
                w, rec = self._train_lm(w0, xn[train_idx], yn[train_idx], xn[val_idx],
                                        yn[val_idx], h1, h2, r)
            self.records_.append(rec)
            key = rec.validation_mse if rec.validation_mse is not None else rec.performance
            if best is None or key < best[0]:
                best = (key, w)
        self.weights_ = best[1]
        self.fit_seconds_ = time.perf_counter() - t0
        self.domain_ = ValidityDomain.from_training(Xm, self.x_lo_, self.x_hi_,
                                                    categorical=self._categorical_mask())
        pred = self.predict(Xm)
        self.train_rmse_ = float(np.sqrt(np.mean((pred - y_phys) ** 2)))
        return self

    @property
    def input_names_(self) -> list[str]:
        """The inputs in column order (``feature_names_in_``)."""
        if "feature_names_in_" not in self.__dict__:
            raise AttributeError("input_names_")
        return self.feature_names_in_

    def predict(self, X) -> np.ndarray:
        """Output in physical units, shape (N,).

        ``X``: a table (dict of columns, pyarrow Table, pandas DataFrame), a mapping of one
        point, or an (N, i) array in ``feature_names_in_`` order (categorical inputs as their
        codes). A non-finite input or an unknown category is a one-line error.
        """
        self._check_fitted("predict")
        return self._predict_matrix(self._matrix(X))

    def _predict_matrix(self, Xm: np.ndarray) -> np.ndarray:
        z = self._network_output(self._normalise_x(Xm))
        if self.output_transform != "log":
            return z
        return np.exp(np.clip(z, *self._log_bounds()))

    def _network_output(self, xn: np.ndarray) -> np.ndarray:
        """The network's output in physical units of the learned quantity (ln y for a log
        output), from normalised inputs."""
        yn = net.forward(self.weights_, xn, *self._hidden())
        return (yn + 1.0) * ((self.y_hi_ - self.y_lo_) / 2.0) + self.y_lo_

    LOG_MARGIN = 0.1
    """A log-output network's ln(y) is held within its training range widened by this share
    of the range at each end (exp turns an extrapolated ln(y) into a wild value: a burn
    network in a sparse corner of its domain gave 1285° CA for 65°); the gradient is zero
    where it is held."""

    def _log_bounds(self) -> tuple[float, float]:
        m = self.LOG_MARGIN * (self.y_hi_ - self.y_lo_)
        return self.y_lo_ - m, self.y_hi_ + m


    def predict_gradient(self, X) -> np.ndarray:
        """d(output)/d(input) in physical units per input unit, shape (N, i), analytic
        (back-propagation); the columns of categorical inputs are zero (a position switch
        has no derivative). :meth:`gradient` keeps the derivative w.r.t. the codes."""
        self._check_fitted("predict_gradient")
        g = self.gradient(X)
        g[:, self._categorical_mask()] = 0.0
        return g

    def _predict(self, cols):  # the Estimator hooks (the public methods above are direct)
        return self._predict_matrix(self._matrix(cols))

    def _predict_gradient(self, cols):
        return self.predict_gradient(cols)

    def _in_domain(self, cols):
        return self.in_domain(cols)

    def score(self, X, y) -> float:
        """Coefficient of determination R² of ``predict(X)`` against ``y``."""
        y = np.asarray(y, dtype=float).ravel()
        r = y - self.predict(X)
        return float(1.0 - np.sum(r * r) / np.sum((y - y.mean()) ** 2))

    def gradient(self, X) -> np.ndarray:
        """d(output)/d(input) in physical units, shape (N, i) (analytic back-propagation);
        categorical inputs are differentiated w.r.t. their codes."""
        self._check_fitted("gradient")
        Xm = self._matrix(X)
        xn = self._normalise_x(Xm)
        g = net.input_gradient(self.weights_, xn, *self._hidden())
        g = g * (2.0 / self._x_span()) * ((self.y_hi_ - self.y_lo_) / 2.0)
        if self.output_transform == "log":  # d exp(z)/dx = exp(z)·dz/dx, 0 where z is held
            lo, hi = self._log_bounds()
            z = self._network_output(xn)
            g = g * (np.exp(np.clip(z, lo, hi)) * ((z >= lo) & (z <= hi)))[:, None]
        return g

    def value_and_gradient(self, x) -> tuple[float, np.ndarray]:
        """One point (length-i vector, physical units): output and its input gradient.

        Compiled (numba) for use inside optimisers and the NMPC: a few µs per call.
        """
        c = self.__dict__.get("_vg")
        if c is None:  # arguments of the compiled kernel, prepared once per fitted model
            c = self._vg = (self.n_features_in_, np.ascontiguousarray(self.weights_),
                            *self._hidden(), np.ascontiguousarray(self.x_lo_), self._x_gain,
                            self.y_lo_, (self.y_hi_ - self.y_lo_) / 2.0)
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (c[0],):
            raise ValueError(f"x: shape {x.shape}: expected ({c[0]},)")
        g = np.empty(c[0])
        v = net.value_and_gradient_one(x, c[1], c[0], c[2], c[3], c[4], c[5], c[6], c[7], g)
        if self.output_transform == "log":
            lo, hi = self._log_bounds()
            held = not lo <= v <= hi
            v = float(np.exp(min(max(v, lo), hi)))
            g *= 0.0 if held else v
        return v, g

    def in_domain(self, X) -> np.ndarray:
        """True for each row inside the training domain (see :class:`ValidityDomain`); a row
        with a non-finite input or an unknown category is outside."""
        self._check_fitted("in_domain")
        return self.domain_.contains(self._matrix(X, strict=False))

    def domain_reasons(self, X) -> list[str]:
        """Why each row is outside the domain ('' for rows inside)."""
        self._check_fitted("in_domain")
        return self.domain_.reasons(self._matrix(X, strict=False), self.feature_names_in_)

    def check_domain(self, X) -> None:
        """Raise ValueError (one line: row, input, value, range) for the first row outside."""
        self._check_fitted("check_domain")
        self.domain_.check(self._matrix(X, strict=False), self.feature_names_in_)

    @property
    def n_parameters_(self) -> int:
        return net.n_parameters(self.n_features_in_, *self._hidden())

    # ---------------------------------------------------------------- internals
    def _check_params(self) -> None:
        h = self.hidden
        if (not isinstance(h, Sequence) or len(h) != 2
                or not all(isinstance(v, int | np.integer) and v >= 1 for v in h)):
            raise ValueError(f"hidden: {h!r}: two positive integers (h1, h2) are needed")
        if not (isinstance(self.gamma, int | float) and 0.0 < self.gamma <= 1.0):
            raise ValueError(f"gamma: {self.gamma!r}: must be within (0, 1]")
        if not (isinstance(self.n_restarts, int) and self.n_restarts >= 1):
            raise ValueError(f"n_restarts: {self.n_restarts!r}: must be an integer >= 1")
        if not (isinstance(self.max_epochs, int) and self.max_epochs >= 1):
            raise ValueError(f"max_epochs: {self.max_epochs!r}: must be an integer >= 1")
        if self.output_transform not in ("identity", "log"):
            raise bad("output_transform", repr(self.output_transform), "'identity' or 'log'")
        if self.early_stopping and not 0.0 < self.validation_fraction < 0.5:
            raise ValueError(f"validation_fraction: {self.validation_fraction!r}: must be "
                             "within (0, 0.5)")

    def _hidden(self) -> tuple[int, int]:
        return int(self.hidden[0]), int(self.hidden[1])

    def _x_span(self) -> np.ndarray:
        span = self.x_hi_ - self.x_lo_
        return np.where(span > 0.0, span, 1.0)

    @property
    def _x_gain(self) -> np.ndarray:
        return np.ascontiguousarray(2.0 / self._x_span())

    def _normalise_x(self, X: np.ndarray) -> np.ndarray:
        return (X - self.x_lo_) * (2.0 / self._x_span()) - 1.0

    def _categorical_mask(self) -> np.ndarray:
        return np.array([n in self.categories_ for n in self.feature_names_in_], dtype=bool)

    def _matrix(self, X, strict: bool = True) -> np.ndarray:
        return as_matrix(X, self.feature_names_in_, self.categories_, self.n_features_in_,
                         strict=strict)

    # ---------------------------------------------------------------- files
    def _to_state(self) -> dict[str, Any]:
        w = np.asarray(self.weights_, dtype=float)
        if not np.isfinite(w).all():
            raise bad("model", f"{int(np.sum(~np.isfinite(w)))} non-finite weights",
                      "a diverged network (NaN or inf weights) is not saved")
        from enginecal.io import json_safe

        return {"structure": self.structure_, "inputs": list(self.feature_names_in_),
                "output": self.output_name_,
                "categories": {k: list(v) for k, v in self.categories_.items()},
                "x_lo": self.x_lo_.tolist(), "x_hi": self.x_hi_.tolist(),
                "y_lo": float(self.y_lo_), "y_hi": float(self.y_hi_), "weights": w.tolist(),
                "train_rmse": float(self.train_rmse_), "domain": self.domain_.to_dict(),
                "extra": json_safe(getattr(self, "extra_", None) or {})}

    @classmethod
    def _from_state(cls, state: dict[str, Any], params: dict[str, Any],
                    source: str) -> MLPSurrogate:
        return _rebuild(cls, state, params, source)

    @classmethod
    def from_dict(cls, d, source: str = "model") -> MLPSurrogate:
        """Rebuild from :meth:`to_dict` data, or from a version-1 file's content."""
        if not isinstance(d, dict) or d.get("format") != cls._format:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise bad(source, f"format {got!r}", f"not an enginecal surrogate ({cls._format!r})")
        if d.get("version") not in (1, cls._version):
            raise bad(source, f"version {d.get('version')!r}",
                      f"this enginecal reads versions 1 and {cls._version}")
        if isinstance(d, dict) and d.get("format") == cls._format and d.get("version") == 1:
            state = {k: v for k, v in d.items() if k not in ("params", "hidden")}
            params = dict(d.get("params") or {})
            if "hidden" in d:
                params["hidden"] = d["hidden"]
            return _guarded(lambda: _rebuild(cls, state, params, source), source)
        return super().from_dict(d, source)

    @classmethod
    def load(cls, path, field: str = "model") -> MLPSurrogate:
        """Read a model file written by :meth:`save` (JSON; version 2, or 1 of earlier
        enginecal)."""
        from enginecal.io import read_json

        d = read_json(path, field)
        return cls.from_dict(d, f"{field} {str(path)!r}")

    def _train_lm(self, w, x, y, xv, yv, h1, h2, restart):
        """One Levenberg–Marquardt run on msereg (sse units: γΣe² + (1−γ)(N/P)Σw²)."""
        t0 = time.perf_counter()
        g_ = float(self.gamma)
        n, p = len(y), len(w)
        lam = (1.0 - g_) * n / p
        mu = float(self.mu)

        def perf(wv, e=None):
            if e is None:
                e = net.forward(wv, x, h1, h2) - y
            return g_ * float(e @ e) + lam * float(wv @ wv)

        def val_mse(wv):
            ev = net.forward(wv, xv, h1, h2) - yv
            return float(ev @ ev) / len(yv)

        use_val = len(yv) > 0
        best_val, best_w, fails = (val_mse(w), w.copy(), 0) if use_val else (None, None, 0)
        stop = "max_epochs"
        hist = []
        yhat, J = net.weight_jacobian(w, x, h1, h2)
        e = yhat - y
        F = perf(w, e)
        n_epochs = 0  # accepted LM steps
        eye = np.eye(p)
        for epoch in range(1, int(self.max_epochs) + 1):
            # upper triangle of γJᵀJ (syrk: half the flops of J.T @ J; cho_factor reads it)
            A = blas.dsyrk(g_, J.T, trans=0, lower=0)
            if lam:
                A[np.diag_indices(p)] += lam
            grad = g_ * (J.T @ e) + lam * w
            if float(np.max(np.abs(grad))) / n < self.min_grad:
                stop = "min_grad"
                break
            stepped = False
            while mu <= self.mu_max:
                try:
                    dw = cho_solve(cho_factor(A + mu * eye, lower=False, check_finite=False),
                                   grad, check_finite=False)
                except LinAlgError:
                    mu *= self.mu_inc
                    continue
                w_try = w - dw
                F_try = perf(w_try)
                if F_try < F:
                    w, F = w_try, F_try
                    mu = max(mu * self.mu_dec, 1e-20)
                    stepped = True
                    break
                mu *= self.mu_inc
            if not stepped:
                stop = "mu_max"
                break
            n_epochs = epoch
            hist.append(F / n)
            if use_val:
                v = val_mse(w)
                if v < best_val:
                    best_val, best_w, fails = v, w.copy(), 0
                else:
                    fails += 1
                    if fails >= self.max_fail:
                        stop = "validation"
                        break
            # stall: less than 1e-9 relative improvement over the last 25 epochs
            if len(hist) > 25 and hist[-26] - hist[-1] <= 1e-9 * hist[-26]:
                stop = "stalled"
                break
            yhat, J = net.weight_jacobian(w, x, h1, h2)
            e = yhat - y
        if use_val:
            w = best_w
            F = perf(w)
        rec = TrainingRecord(restart=restart, epochs=n_epochs, performance=F / n,
                             stop_reason=stop, validation_mse=best_val,
                             seconds=time.perf_counter() - t0, perf_history=hist)
        return w, rec

    def __repr__(self) -> str:
        s = getattr(self, "structure_", None)
        return f"MLPSurrogate(hidden={tuple(self.hidden)}, gamma={self.gamma}" + (
            f", structure_={s!r})" if s else ")")


def committee_network(members: Sequence[MLPSurrogate], X=None, y=None) -> MLPSurrogate:
    """One network whose output is the mean of ``members``' outputs, exactly.

    A committee of K networks trained on the same table (same inputs, categories,
    normalisation ranges and output transform; different initial weights) averages away the
    restart-to-restart scatter of single networks. Its mean is itself a two-hidden-layer
    network: the first layers stacked (Σh₁ neurons), the second block-diagonal (Σh₂), the
    output weights and bias divided by K. The mean is taken in the learned quantity
    (ln y for a log output, as a log committee averages ln y), so the result is exact to
    rounding, and everything downstream of one network (gradients, the compiled kernels,
    save/load, ONNX) takes it unchanged. Checked in tests/surrogate/test_cascade.py against
    the members' mean and their gradients.

    The price is the dense second layer: (Σh₂ × Σh₁) weights where the members hold
    K·h₂·h₁, i.e. K times the multiplications of that layer.
    """
    ms = list(members)
    if not ms:
        raise bad("members", "none", "at least one fitted MLPSurrogate")
    m0 = ms[0]
    for k, m in enumerate(ms):
        m._check_fitted("committee_network")
        same = (m.feature_names_in_ == m0.feature_names_in_ and m.categories_ == m0.categories_
                and m.output_transform == m0.output_transform
                and np.array_equal(m.x_lo_, m0.x_lo_) and np.array_equal(m.x_hi_, m0.x_hi_)
                and m.y_lo_ == m0.y_lo_ and m.y_hi_ == m0.y_hi_)
        if not same:
            raise bad(f"members[{k}]", "trained on another table or transform",
                      "committee members share inputs, categories, ranges and transform")
    if len(ms) == 1:
        return m0
    K = len(ms)
    n_in = int(m0.n_features_in_)
    hs = [m._hidden() for m in ms]
    H1, H2 = sum(h[0] for h in hs), sum(h[1] for h in hs)
    W1 = np.zeros((H1, n_in))
    B1 = np.zeros(H1)
    W2 = np.zeros((H2, H1))
    B2 = np.zeros(H2)
    W3 = np.zeros(H2)
    b3 = 0.0
    o1 = o2 = 0
    for m, (h1, h2) in zip(ms, hs, strict=True):
        w1, c1, w2, c2, w3, c3 = net.unpack(np.asarray(m.weights_, dtype=float), n_in, h1, h2)
        W1[o1:o1 + h1] = w1
        B1[o1:o1 + h1] = c1
        W2[o2:o2 + h2, o1:o1 + h1] = w2
        B2[o2:o2 + h2] = c2
        W3[o2:o2 + h2] = w3 / K
        b3 += float(c3[0]) / K
        o1 += h1
        o2 += h2
    params = {k: getattr(m0, k) for k in m0._param_names()}
    params["hidden"] = (H1, H2)
    c = type(m0)(**params)
    for k, v in m0.__dict__.items():  # learned attributes: ranges, names, domain
        if k.endswith("_") and not k.startswith("_"):
            setattr(c, k, v)
    c.weights_ = np.concatenate([W1.ravel(), B1, W2.ravel(), B2, W3, [b3]])
    c.structure_ = structure_string(n_in, H1, H2)
    c.records_ = [r for m in ms for r in m.records_]
    c.fit_seconds_ = float(sum(m.fit_seconds_ for m in ms))
    c._vg = None
    if X is not None:
        yv = np.asarray(X[y] if isinstance(y, str) else y, dtype=float)
        c.train_rmse_ = float(np.sqrt(np.mean((c.predict(X) - yv) ** 2)))
    else:
        c.train_rmse_ = float(np.mean([m.train_rmse_ for m in ms]))
    return c


def _guarded(build, source: str):
    """``build()``, with the errors of a malformed file turned into one line."""
    try:
        return build()
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        if isinstance(exc, ValueError) and hasattr(exc, "field"):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else ""
        raise bad(source, "malformed model file", f"{type(exc).__name__}: {msg}") from None


def _rebuild(cls, state: dict, params: dict, source: str) -> MLPSurrogate:
    """A fitted :class:`MLPSurrogate` from its saved state; every array's shape is checked
    against the structure, and the numbers must be finite."""
    valid = cls._param_names()
    params = {k: (list(v) if k == "inputs" and v is not None else v) for k, v in params.items()}
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise bad(f"{source}: params.{unknown[0]}", "unknown parameter",
                  f"allowed: {', '.join(valid)}")
    params = dict(params)
    h1, h2 = (int(v) for v in params.get("hidden", (10, 10)))
    params["hidden"] = (h1, h2)
    m = cls(**params)
    names = [str(n) for n in state["inputs"]]
    n_in = len(names)
    if n_in == 0:
        raise bad(f"{source}: inputs", "none", "a model has at least one input")
    m.feature_names_in_ = names
    m.n_features_in_ = n_in
    m.categories_ = {str(k): [str(x) for x in v] for k, v in state["categories"].items()}
    m.output_name_ = str(state["output"])
    m.structure_ = structure_string(n_in, h1, h2)
    if str(state["structure"]) != m.structure_:
        raise bad(f"{source}: structure", repr(state["structure"]),
                  f"{n_in} inputs and hidden {h1}, {h2} make {m.structure_}")
    arrays = {"x_lo": (n_in,), "x_hi": (n_in,), "weights": (net.n_parameters(n_in, h1, h2),)}
    for key, shape in arrays.items():
        a = np.ascontiguousarray(state[key], dtype=float)
        if a.shape != shape:
            raise bad(f"{source}: {key}", f"{a.size} values",
                      f"a {m.structure_} network has {shape[0]}")
        if not np.isfinite(a).all():
            raise bad(f"{source}: {key}", "non-finite values", "finite numbers are needed")
        setattr(m, f"{key}_", a)
    m.y_lo_ = float(state["y_lo"])
    m.y_hi_ = float(state["y_hi"])
    if not (np.isfinite(m.y_lo_) and np.isfinite(m.y_hi_) and m.y_hi_ > m.y_lo_):
        raise bad(f"{source}: y_lo/y_hi", f"{m.y_lo_:g}/{m.y_hi_:g}",
                  "finite, with y_hi > y_lo")
    rmse = state.get("train_rmse")
    m.train_rmse_ = float("nan") if rmse is None else float(rmse)
    try:
        m.domain_ = ValidityDomain.from_dict(state["domain"], n_in)
    except EnginecalError as exc:  # name the file, as every other problem of it
        raise bad(f"{source}: {exc.field}", exc.value, exc.allowed) from None
    m.records_ = []
    m.extra_ = dict(state.get("extra") or {})
    return m

