"""A state cascade with a committee: ``y(x) = mean_k G_k(x, f_1(x), …, f_m(x))``.

Why (docs/design.md §6.4, measured on the default engine's calibration runs): the 10–90 %
burn duration is a smooth function of the trapped charge — with the true manifold pressure
and residual fraction as two more inputs, one network holds out 98 % of runs within ±5 %,
against 84–88 % from the six calibration inputs alone. The six inputs decide that state only
through the air path, which a single network has to learn again inside the burn model from
too few rows (its training fit is 99–100 %: the error is variance, not bias). So the cascade

1. learns the state quantities ``f_j`` (MAP, residual fraction) from the same inputs, each
   by its own network, where every run of the campaign carries them; then
2. learns ``G_k(x, f(x))`` — the output from the inputs and the *predicted* state, so the
   whole model stays a function of ``x`` — by a committee of K networks of one structure
   (found by :func:`enginecal.surrogate.structure_search`) from independent initial weights,
   averaged (in ln y for a log output: the geometric mean). Averaging K trainings cancels
   much of their independent variance (Bishop, *Neural Networks for Pattern Recognition*,
   §9.6, committees of networks).

The committee's spread (standard deviation of the members' ln y, or of y scaled by its range)
is also a validity test: members agree where data constrained them and scatter where they
extrapolate (query by committee). A point whose spread exceeds ``spread_margin`` × the 99th
percentile of the training rows' spread is outside the domain, on top of the range and
distance test of :class:`~enginecal.surrogate.domain.ValidityDomain`. On the default engine
this is what keeps the optimiser out of the light-load, maximum-overlap corner, where the
engine stops burning and the members' burn durations range from 6° to 263° CA.

Gradients are exact: ``dy/dx = Σ_k w_k (∂G_k/∂x + Σ_j ∂G_k/∂f_j · df_j/dx)`` by the chain
rule through the analytic gradients of every network (checked against central differences in
tests/surrogate/test_cascade.py, with the save/load round trip and the domain test).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numba
import numpy as np

from enginecal.errors import bad
from enginecal.estimator import Estimator
from enginecal.io import json_safe
from enginecal.surrogate import network as net
from enginecal.surrogate.data import as_matrix
from enginecal.surrogate.domain import ValidityDomain
from enginecal.surrogate.mlp import MLPSurrogate, committee_network
from enginecal.surrogate.network import n_parameters, value_and_gradient_one
from enginecal.surrogate.search import ErrorCriterion

__all__ = ["CascadeEnsemble", "feature_column"]


@numba.njit(cache=True)
def _cascade_one(x, n_feat, W, w_off, h1s, h2s, x_lo, x_gain, ylo, yhalf, is_log, lb_lo,
                 lb_hi, out_log, grad):  # pragma: no cover - compiled
    """One point through the whole cascade (state networks, then the committee) with its
    input gradient in ``grad``: one compiled call instead of 2 + K (each ~20 µs from Python
    with its argument checks), so that the calibration's SQP pays a few µs per evaluation."""
    n_in = x.shape[0]
    n_net = h1s.shape[0]
    a = np.empty(n_in + n_feat)
    a[:n_in] = x
    dF = np.empty((n_feat, n_in))
    g = np.empty(n_in + n_feat)
    io = 0
    for j in range(n_feat):
        v = value_and_gradient_one(x, W[w_off[j]:w_off[j + 1]], n_in, h1s[j], h2s[j],
                                   x_lo[io:io + n_in], x_gain[io:io + n_in], ylo[j],
                                   yhalf[j], g[:n_in])
        io += n_in
        if is_log[j]:
            held = v < lb_lo[j] or v > lb_hi[j]
            v = math.exp(min(max(v, lb_lo[j]), lb_hi[j]))
            for i in range(n_in):
                g[i] = 0.0 if held else g[i] * v
        a[n_in + j] = v
        for i in range(n_in):
            dF[j, i] = g[i]
    m_in = n_in + n_feat
    for i in range(n_in):
        grad[i] = 0.0
    zsum = 0.0
    for k in range(n_feat, n_net):
        v = value_and_gradient_one(a, W[w_off[k]:w_off[k + 1]], m_in, h1s[k], h2s[k],
                                   x_lo[io:io + m_in], x_gain[io:io + m_in], ylo[k],
                                   yhalf[k], g)
        io += m_in
        held = False
        if is_log[k]:
            held = v < lb_lo[k] or v > lb_hi[k]
            v = math.exp(min(max(v, lb_lo[k]), lb_hi[k]))
        for i in range(n_in):
            gi = g[i]
            for j in range(n_feat):
                gi += g[n_in + j] * dF[j, i]
            if is_log[k]:
                gi = 0.0 if held else gi * v
            grad[i] += gi / v if out_log else gi
        zsum += math.log(v) if out_log else v
    n_mem = n_net - n_feat
    if out_log:
        val = math.exp(zsum / n_mem)
        for i in range(n_in):
            grad[i] *= val / n_mem
        return val
    for i in range(n_in):
        grad[i] /= n_mem
    return zsum / n_mem


def feature_column(name: str) -> str:
    """The member networks' input that carries the predicted state ``name``."""
    return f"{name}_net"


class CascadeEnsemble(Estimator):
    """State networks feeding a committee of output networks (see the module docstring).

    Parameters
    ----------
    features : sequence of str
        State columns of the training table learned first (e.g. ``("map_kpa",
        "residual_fraction")``), each from the inputs by its own network.
    feature_transforms : mapping of str to str
        Output transform per state network (``"log"`` for a positive, skewed quantity such
        as a residual fraction; default ``"identity"``).
    feature_hidden : (int, int)
        Hidden layers of the state networks.
    feature_members : int
        Networks averaged per state (≥ 1; :func:`enginecal.surrogate.committee_network`
        makes their mean one network). 1 (default): one network per state.
    feature_max_epochs : int or None
        LM epochs of the state networks (None: ``max_epochs``). The burn sensor's residual
        state held out 93 % within ±5 % at 300 epochs, 95 % at 1000, 94 % at 2500 (one
        network each), and 96 % as the mean of four at 1000.
    n_members : int
        Networks in the committee (≥ 1).
    hidden : (int, int) or None
        The members' structure; None = the structure search from ``start`` to
        ``max_hidden`` with ``criterion`` on ``test_index`` (or a random 20 %).
    start, max_hidden, n_restarts, max_epochs, criterion, seed
        Structure-search and training settings (:func:`structure_search`).
    output_transform : {"identity", "log"}
        The members' output transform; a log committee averages ln y.
    spread_margin : float
        A point is outside when the committee's spread exceeds this × its 99th percentile
        over the training rows (> 0; ``inf`` switches the test off).
    inputs, output : optional
        Default input columns and output column of :meth:`fit`.

    Learned attributes
    ------------------
    ``feature_networks_`` (state name → :class:`MLPSurrogate`), ``members_`` (list of
    :class:`MLPSurrogate`, inputs = ``feature_names_in_`` + the ``*_net`` state columns),
    ``feature_names_in_`` / ``input_names_``, ``categories_``, ``output_name_``,
    ``structure_``, ``domain_`` (:class:`ValidityDomain` of the members' training inputs),
    ``spread_limit_``, ``extra_`` (reports, set by the caller).
    """

    _format = "enginecal.surrogate.cascade"
    _version = 1
    _fitted_attr = "members_"

    def __init__(self, features: Sequence[str] = ("map_kpa",), *,
                 feature_transforms: Mapping[str, str] | None = None,
                 feature_hidden: tuple[int, int] = (12, 12), feature_members: int = 1,
                 feature_max_epochs: int | None = None, n_members: int = 6,
                 hidden: tuple[int, int] | None = None, start: int = 4, max_hidden: int = 20,
                 n_restarts: int = 3, max_epochs: int = 300,
                 criterion: ErrorCriterion | None = None, seed: int = 0,
                 output_transform: str = "log", spread_margin: float = 2.0,
                 inputs: Sequence[str] | None = None, output: str | None = None):
        self.inputs = inputs
        self.output = output
        self.features = features
        self.feature_transforms = feature_transforms
        self.feature_hidden = feature_hidden
        self.feature_members = feature_members
        self.feature_max_epochs = feature_max_epochs
        self.n_members = n_members
        self.hidden = hidden
        self.start = start
        self.max_hidden = max_hidden
        self.n_restarts = n_restarts
        self.max_epochs = max_epochs
        self.criterion = criterion
        self.seed = seed
        self.output_transform = output_transform
        self.spread_margin = spread_margin

    # ---------------------------------------------------------------- fit
    def _check_params(self) -> None:
        if isinstance(self.features, str) or not self.features or not all(
                isinstance(f, str) and f for f in self.features):
            raise bad("features", repr(self.features), "a non-empty list of column names")
        if not (isinstance(self.n_members, int) and self.n_members >= 1):
            raise bad("n_members", repr(self.n_members), "an integer >= 1")
        if not (isinstance(self.feature_members, int) and self.feature_members >= 1):
            raise bad("feature_members", repr(self.feature_members), "an integer >= 1")
        fe = self.feature_max_epochs
        if fe is not None and not (isinstance(fe, int) and fe >= 1):
            raise bad("feature_max_epochs", repr(fe), "an integer >= 1, or None")
        if self.output_transform not in ("identity", "log"):
            raise bad("output_transform", repr(self.output_transform), "'identity' or 'log'")
        for f, tr in dict(self.feature_transforms or {}).items():
            if f not in self.features or tr not in ("identity", "log"):
                raise bad(f"feature_transforms.{f}", repr(tr),
                          "'identity' or 'log' for one of the features")
        if not (isinstance(self.spread_margin, int | float) and self.spread_margin > 0):
            raise bad("spread_margin", repr(self.spread_margin), "a number > 0 (inf: off)")

    def fit(self, X: Any, y: Any = None, *, inputs: Sequence[str] | None = None,
            output: str | None = None, test_index: Sequence[int] | None = None,
            progress: Callable[[dict], None] | None = None) -> CascadeEnsemble:
        """Learn the state networks, then the committee, from one table.

        ``X`` is a table holding ``inputs``, the ``features`` columns and the output column
        (``output``, or ``y`` as its name). Rows with a non-finite output (or, for a log
        output, a non-positive one) are left out of the committee; a state network uses
        every row where its column is finite. ``test_index`` (indices among the usable
        output rows) is the structure search's test set. Returns ``self``.
        """
        from enginecal.io import columns_of

        self._check_params()
        inputs = self.inputs if inputs is None else inputs
        if inputs is None:
            raise bad("inputs", "not given", "the input columns are needed")
        out = output if output is not None else y if y is not None else self.output
        if not isinstance(out, str):
            raise bad("output", repr(out), "the name of the output column")
        cols = {k: np.asarray(v) for k, v in columns_of(X, "X").items()}
        for c in (*inputs, *self.features, out):
            if c not in cols:
                raise bad(c, "missing column", "the cascade needs its inputs, features and "
                          "output in one table")
        inputs = [str(c) for c in inputs]
        transforms = dict(self.feature_transforms or {})
        nets: dict[str, MLPSurrogate] = {}
        rows: dict[str, np.ndarray] = {}
        epochs = self.max_epochs if self.feature_max_epochs is None else self.feature_max_epochs
        for j, f in enumerate(self.features):
            v = np.asarray(cols[f], dtype=float)
            ok = np.isfinite(v) & ((v > 0) if transforms.get(f) == "log" else True)
            t = {c: cols[c][ok] for c in inputs}
            t[f] = v[ok]
            rows[f] = ok
            h1, h2 = (int(v) for v in self.feature_hidden)
            # a campaign too small for the state network's structure gets the largest one
            # its rows can fit (as the search stops growing), not an error
            while n_parameters(len(inputs), h1, h2) > int(ok.sum()) and max(h1, h2) > 1:
                h1, h2 = max(h1 - 1, 1), max(h2 - 1, 1)
            group = [MLPSurrogate((h1, h2), n_restarts=1, max_epochs=epochs,
                                  seed=self.seed * 1000 + 11 + j + 50 * k,
                                  output_transform=transforms.get(f, "identity")
                                  ).fit(t, f, inputs=inputs)
                     for k in range(self.feature_members)]
            nets[f] = committee_network(group, t, f)
        first = nets[self.features[0]]
        for f, m in nets.items():
            if m.categories_ != first.categories_:
                raise bad(f, "category levels differ between state networks",
                          "every state column needs rows of every category")
        self.feature_networks_ = nets
        self.feature_names_in_ = inputs
        self.categories_ = first.categories_
        self.n_features_in_ = len(inputs)
        self.output_name_ = out

        yv = np.asarray(cols[out], dtype=float)
        ok = np.isfinite(yv) & ((yv > 0) if self.output_transform == "log" else True)
        Xm = first._matrix({c: cols[c][ok] for c in inputs})
        A = self._augment(Xm)
        names = self._member_inputs()
        table = {n: A[:, j] for j, n in enumerate(names)}
        for c in self.categories_:  # members see the same category codes as text
            table[c] = np.asarray(cols[c][ok]).astype(str).astype(object)
        if self.hidden is None:
            h = self._search(table, yv[ok], names, out, test_index, progress)
        else:
            h = tuple(int(v) for v in self.hidden)
            self.search_ = None
        members = self._committee(h, table, yv[ok], names, out)
        self.members_ = members
        self.domain_ = ValidityDomain.from_training(Xm, Xm.min(axis=0), Xm.max(axis=0),
                                                    categorical=self._categorical_mask())
        # the training inputs, once: the saved file rebuilds every network's domain from them
        full = first._matrix({c: cols[c] for c in inputs}, strict=False)
        self.training_rows_ = {"output": Xm, **{f: full[m] for f, m in rows.items()}}
        s = self._spread(A)
        self.spread_limit_ = float(self.spread_margin * np.quantile(s, 0.99))
        self.structure_ = (" + ".join(f"{f}:{n.structure_}" for f, n in nets.items())
                           + f" → {self.n_members}×{members[0].structure_}")
        return self

    def _committee(self, h, table, y, names, out) -> list[MLPSurrogate]:
        members = []
        for k in range(self.n_members):
            m = MLPSurrogate(tuple(h), n_restarts=1, max_epochs=self.max_epochs,
                             seed=self.seed * 1000 + 500 + k,
                             output_transform=self.output_transform)
            members.append(m.fit(table, y, inputs=names, output=out))
            if m.categories_ != self.categories_:
                raise bad(out, "category levels of the committee differ from the state "
                          "networks'", "every category needs rows with an output")
        return members

    def _search(self, table, y, names, out, test_index, progress) -> tuple[int, int]:
        """The structure search of Fig. 3-6 with the committee as the unit judged: h1 = h2
        grows from ``start`` until the committee trained on the search's training rows
        meets ``criterion`` on its test rows (else the best share within the tolerance).
        Judging single networks instead picked by restart noise: on the default engine's
        burn duration their test shares scatter by ±2 % at one structure."""
        from enginecal.surrogate.search import error_metrics, split_indices

        crit = self.criterion or ErrorCriterion()
        n = len(y)
        if test_index is None:
            tr, te = split_indices(n, 0.2, self.seed)
        else:
            te = np.unique(np.asarray(test_index, dtype=np.int64))
            tr = np.setdiff1d(np.arange(n), te)
        sub = {k: np.asarray(v)[tr] for k, v in table.items()}
        rows = {k: np.asarray(v)[te] for k, v in table.items()}
        history, best = [], None
        for hh in range(int(self.start), int(self.max_hidden) + 1):
            try:
                com = self._committee((hh, hh), sub, y[tr], names, out)
            except ValueError as exc:
                if "parameters" in str(exc):  # more weights than rows: stop growing
                    break
                raise
            self.members_ = com
            mtr = error_metrics(y[tr], self._mean(com, sub), crit.tolerance)
            mte = error_metrics(y[te], self._mean(com, rows), crit.tolerance)
            ok, why = crit.accepts(mtr, mte)
            row = {"structure": com[0].structure_, "restart": f"{len(com)} members",
                   "train_rmse": mtr["rmse"], "test_rmse": mte["rmse"],
                   "test_within": mte["within"], "accepted": ok, "reason": why}
            history.append(row)
            if progress:
                progress(row)
            key = (mte["within"], -mte["rmse"])
            if best is None or key > best[0]:
                best = (key, hh)
            if ok:
                best = (key, hh)
                break
        if best is None:
            raise ValueError(f"data: {n} rows are too few for a {self.start}-neuron committee")
        self.search_ = {"history": history, "criterion": crit.describe(),
                        "met": bool(history and history[-1]["accepted"]),
                        "train_rows": len(tr), "test_rows": len(te)}
        return (best[1], best[1])

    def _mean(self, members, table) -> np.ndarray:
        Z = np.array([m.predict(table) for m in members])
        return np.exp(np.log(Z).mean(axis=0)) if self.output_transform == "log" else Z.mean(0)

    # ---------------------------------------------------------------- internals
    def _member_inputs(self) -> list[str]:
        return [*self.feature_names_in_, *(feature_column(f) for f in self.features)]

    def _categorical_mask(self) -> np.ndarray:
        return np.array([n in self.categories_ for n in self.feature_names_in_], dtype=bool)

    def _matrix(self, X: Any, strict: bool = True) -> np.ndarray:
        return as_matrix(X, self.feature_names_in_, self.categories_, self.n_features_in_,
                         strict=strict)

    def _augment(self, Xm: np.ndarray) -> np.ndarray:
        """The members' inputs: ``Xm`` and the predicted states (the last result is kept, as
        the calibration asks for values, gradients and the domain of the same rows)."""
        key = (Xm.shape, Xm.tobytes())
        memo = self.__dict__.get("_aug_memo")
        if memo is not None and memo[0] == key:
            return memo[1]
        F = [n._predict_matrix(Xm) for n in self.feature_networks_.values()]
        A = np.column_stack([Xm, *F])
        self.__dict__["_aug_memo"] = (key, A)
        return A

    def _member_outputs(self, A: np.ndarray) -> np.ndarray:
        """(K, N): each member's ln y (log committee) or y. The last result is kept: the
        calibration asks for the value and then the domain (the spread) of the same rows."""
        key = (A.shape, A.tobytes())
        memo = self.__dict__.get("_memo")
        if memo is not None and memo[0] == key:
            return memo[1]
        Z = np.array([m._predict_matrix(A) for m in self.members_])
        Z = np.log(Z) if self.output_transform == "log" else Z
        self.__dict__["_memo"] = (key, Z)
        return Z

    def _spread(self, A: np.ndarray) -> np.ndarray:
        Z = self._member_outputs(A)
        if len(self.members_) < 2:
            return np.zeros(A.shape[0])
        s = Z.std(axis=0, ddof=1)
        if self.output_transform != "log":  # scaled by the output's training range
            m = self.members_[0]
            s = s / max(m.y_hi_ - m.y_lo_, 1e-300)
        return s

    # ---------------------------------------------------------------- estimator API
    @property
    def input_names_(self) -> list[str]:
        """The inputs in column order (``feature_names_in_``)."""
        if "feature_names_in_" not in self.__dict__:
            raise AttributeError("input_names_")
        return self.feature_names_in_

    def predict(self, X: Any) -> np.ndarray:
        """The committee's output (geometric mean for a log output), shape (N,); ``X`` as for
        :meth:`MLPSurrogate.predict` (a table, a mapping of one point, or an (N, i) matrix
        with category codes)."""
        self._check_fitted("predict")
        Z = self._member_outputs(self._augment(self._matrix(X)))
        z = Z.mean(axis=0)
        return np.exp(z) if self.output_transform == "log" else z

    def gradient(self, X: Any) -> np.ndarray:
        """d(output)/d(input), shape (N, i), by the chain rule through every network;
        categorical inputs are differentiated w.r.t. their codes."""
        self._check_fitted("gradient")
        Xm = self._matrix(X)
        A = self._augment(Xm)
        n_in = self.n_features_in_
        dF = [n.gradient(Xm) for n in self.feature_networks_.values()]  # each (N, i)
        acc = np.zeros_like(Xm, dtype=float)
        zsum = np.zeros(Xm.shape[0])
        for m in self.members_:
            if self.output_transform == "log":
                # d ln y_k / d(inputs, states) straight from the network (one forward and
                # backward pass; zero where ln y_k is held at its bounds, as MLPSurrogate)
                xn = m._normalise_x(A)
                z = m._network_output(xn)
                lo, hi = m._log_bounds()
                g = net.input_gradient(m.weights_, xn, *m._hidden())
                g = g * ((2.0 / m._x_span()) * ((m.y_hi_ - m.y_lo_) / 2.0))
                g *= ((z >= lo) & (z <= hi))[:, None]
                zsum += np.clip(z, lo, hi)
            else:
                g = m.gradient(A)  # d y_k / d(inputs, states)
            gk = g[:, :n_in].copy()
            for j, d in enumerate(dF):
                gk += g[:, n_in + j][:, None] * d
            acc += gk
        acc /= len(self.members_)
        if self.output_transform == "log":
            acc *= np.exp(zsum / len(self.members_))[:, None]
        return acc

    def predict_gradient(self, X: Any) -> np.ndarray:
        """d(output)/d(input) in physical units per input unit, shape (N, i); zero columns
        for categorical inputs."""
        self._check_fitted("predict_gradient")
        g = self.gradient(X)
        g[:, self._categorical_mask()] = 0.0
        return g

    def value_and_gradient(self, x: Any) -> tuple[float, np.ndarray]:
        """One point (length-i vector, category codes): output and input gradient in one
        compiled call (the same chain rule as :meth:`gradient`)."""
        self._check_fitted("value_and_gradient")
        c = self.__dict__.get("_vg")
        if c is None:  # the kernel's arguments, packed once per fitted cascade
            nets = [*self.feature_networks_.values(), *self.members_]
            W = [np.asarray(n.weights_, float) for n in nets]
            off = np.concatenate([[0], np.cumsum([len(w) for w in W])]).astype(np.int64)
            bounds = [n._log_bounds() if n.output_transform == "log" else (0.0, 0.0)
                      for n in nets]
            c = self._vg = (
                len(self.features), np.ascontiguousarray(np.concatenate(W)), off,
                np.array([n._hidden()[0] for n in nets], np.int64),
                np.array([n._hidden()[1] for n in nets], np.int64),
                np.ascontiguousarray(np.concatenate([n.x_lo_ for n in nets])),
                np.ascontiguousarray(np.concatenate([n._x_gain for n in nets])),
                np.array([n.y_lo_ for n in nets]),
                np.array([(n.y_hi_ - n.y_lo_) / 2.0 for n in nets]),
                np.array([n.output_transform == "log" for n in nets]),
                np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds]),
                self.output_transform == "log")
        x = np.asarray(x, dtype=np.float64)
        n_in = self.n_features_in_
        if x.shape != (n_in,):
            raise ValueError(f"x: shape {x.shape}: expected ({n_in},)")
        g = np.empty(n_in)
        v = _cascade_one(np.ascontiguousarray(x), *c, g)
        return float(v), g

    def spread(self, X: Any) -> np.ndarray:
        """The committee's spread per row (std of the members' ln y, or of y over its
        training range): small where the data constrained the members."""
        self._check_fitted("spread")
        return self._spread(self._augment(self._matrix(X)))

    def in_domain(self, X: Any) -> np.ndarray:
        """True per row inside the committee's training domain (ranges and distance to the
        rows with an output, which the state networks were trained on too) and where the
        committee agrees (spread ≤ ``spread_limit_``)."""
        self._check_fitted("in_domain")
        Xm = self._matrix(X, strict=False)
        ok = self.domain_.contains(Xm)
        if ok.all():
            ok = self._spread(self._augment(Xm)) <= self.spread_limit_
        elif ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = self._spread(self._augment(Xm[idx])) <= self.spread_limit_
        return ok

    def _predict(self, cols):  # the Estimator hooks (the public methods above are direct)
        return self.predict(cols)

    def _predict_gradient(self, cols):
        return self.predict_gradient(cols)

    def _in_domain(self, cols):
        return self.in_domain(cols)

    # ---------------------------------------------------------------- files
    def to_dict(self) -> dict[str, Any]:
        from enginecal.surrogate.composite import params_to_json

        d = super().to_dict()
        d["params"] = params_to_json(self)
        return d

    def _to_state(self) -> dict[str, Any]:
        # Every network's validity domain holds its scaled training points; nine copies of
        # them made the file 20× the size of its weights. The training inputs are kept once
        # instead (a state network's rows as "output" when they are the same) and the domains
        # are rebuilt from them on load (ValidityDomain.from_training is deterministic).
        def bare(net):
            d = net.to_dict()
            d["state"].pop("domain")
            return d

        out = self.training_rows_["output"]
        rows = {"output": out.tolist()}
        for f in self.features:
            r = self.training_rows_[f]
            same = r.shape == out.shape and np.allclose(r, out, rtol=1e-12, atol=1e-12)
            rows[f] = "output" if same else r.tolist()
        return {"inputs": list(self.feature_names_in_), "output": self.output_name_,
                "features": {f: bare(n) for f, n in self.feature_networks_.items()},
                "members": [bare(m) for m in self.members_], "training_rows": rows,
                "spread_limit": float(self.spread_limit_),
                "structure": self.structure_, "search": json_safe(self.search_),
                "extra": json_safe(getattr(self, "extra_", None) or {})}

    @classmethod
    def _from_state(cls, state: dict[str, Any], params: dict[str, Any],
                    source: str) -> CascadeEnsemble:
        from enginecal.surrogate.composite import nested_network, params_from_json

        p = params_from_json(cls, params, source, tuples=())
        for k in ("feature_hidden", "hidden"):
            if p.get(k) is not None:
                p[k] = tuple(int(v) for v in p[k])
        if p.get("features") is not None:
            p["features"] = tuple(p["features"])
        self = cls(**p)
        inputs = [str(c) for c in state["inputs"]]
        if list(state["features"]) != list(self.features):
            raise bad(f"{source}: state.features", ",".join(state["features"]),
                      f"the parameters name {','.join(self.features)}")
        n_in = len(inputs)
        saved = dict(state["training_rows"])
        out = np.asarray(saved["output"], dtype=float)
        if out.ndim != 2 or out.shape[1] != n_in or not np.isfinite(out).all():
            raise bad(f"{source}: training_rows.output", f"shape {out.shape}",
                      f"(N, {n_in}) finite training inputs")
        rows = {"output": out}
        for f in self.features:
            r = saved[f]
            rows[f] = out if isinstance(r, str) and r == "output" else np.asarray(r, float)

        def with_domain(d, X, where):
            d = {**d, "state": dict(d["state"])}
            st = d["state"]
            names = [str(n) for n in st["inputs"]]
            cat = np.array([n in st["categories"] for n in names], dtype=bool)
            if X.ndim != 2 or X.shape[1] != len(names):
                raise bad(f"{source}: {where}", f"shape {X.shape}",
                          f"(N, {len(names)}) training inputs")
            st["domain"] = ValidityDomain.from_training(
                X, np.asarray(st["x_lo"], float), np.asarray(st["x_hi"], float),
                categorical=cat).to_dict()
            return d

        self.feature_networks_ = {
            f: nested_network(with_domain(d, rows[f], f"training_rows.{f}"),
                              f"{source}: features.{f}", inputs)
            for f, d in state["features"].items()}
        self.feature_names_in_ = inputs
        self.n_features_in_ = n_in
        self.categories_ = self.feature_networks_[self.features[0]].categories_
        A = self._augment(out)
        names = self._member_inputs()
        self.members_ = [nested_network(with_domain(d, A, "training_rows.output"),
                                        f"{source}: members[{k}]", names)
                         for k, d in enumerate(state["members"])]
        if not self.members_:
            raise bad(f"{source}: state.members", "empty", "at least one network")
        self.training_rows_ = rows
        self.domain_ = ValidityDomain.from_training(out, out.min(axis=0), out.max(axis=0),
                                                    categorical=self._categorical_mask())
        self.output_name_ = str(state["output"])
        self.spread_limit_ = float(state["spread_limit"])
        self.structure_ = str(state["structure"])
        self.search_ = state.get("search")
        self.extra_ = dict(state.get("extra") or {})
        return self

