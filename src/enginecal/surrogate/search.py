"""Systematic structure search of the dissertation's Figure 3-6 (§3.3, §3.5.2).

Start with a small network, train it several times from random initial weights, and check
the error criterion on the test set; if no training meets it, grow both hidden layers by one
neuron and repeat. Trainings whose test error is much larger than their training error are
rejected as overfitted. The first structure that meets the criterion is the answer, written
``i-h1-h2-o`` (the dissertation found 5-18-18-1 for the MAF at reference ambient and
6-10-10-1 for its ambient-pressure compensation).

Default criterion (issue 6): at least 95 % of the test points within ±5 % relative error,
and test RMSE ≤ 1.5 × train RMSE.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from enginecal.surrogate.data import check_training_data
from enginecal.surrogate.mlp import MLPSurrogate

__all__ = [
    "ErrorCriterion",
    "SearchResult",
    "error_metrics",
    "split_indices",
    "structure_search",
]


@dataclass(frozen=True)
class ErrorCriterion:
    """Accept a trained network when ``fraction`` of test points are within ±``tolerance``
    relative error and test RMSE ≤ ``overfit_ratio`` × train RMSE."""

    tolerance: float = 0.05
    fraction: float = 0.95
    overfit_ratio: float = 1.5

    def __post_init__(self):
        if not 0.0 < self.tolerance < 1.0:
            raise ValueError(f"tolerance: {self.tolerance!r}: must be within (0, 1)")
        if not 0.0 < self.fraction <= 1.0:
            raise ValueError(f"fraction: {self.fraction!r}: must be within (0, 1]")
        if not self.overfit_ratio >= 1.0:
            raise ValueError(f"overfit_ratio: {self.overfit_ratio!r}: must be >= 1")

    def describe(self) -> str:
        return (f">= {self.fraction:.0%} of test points within ±{self.tolerance:.0%} and "
                f"test RMSE <= {self.overfit_ratio:g} x train RMSE")

    def accepts(self, train: dict, test: dict) -> tuple[bool, str]:
        """(accepted, reason) for a training's train/test metrics from :func:`test_metrics`."""
        if test["within"] < self.fraction:
            return False, f"{test['within']:.1%} of test points within ±{self.tolerance:.0%}"
        if test["rmse"] > self.overfit_ratio * train["rmse"]:
            return False, (f"overfitted: test RMSE {test['rmse']:.4g} > {self.overfit_ratio:g}"
                           f" x train RMSE {train['rmse']:.4g}")
        return True, "criterion met"


def error_metrics(y, pred, tolerance: float = 0.05) -> dict:
    """RMSE (output units), RMS relative error, fraction within ±tolerance, max |rel. error|.

    Relative errors are taken against |y|; rows with y = 0 count as outside unless exact.
    """
    y = np.asarray(y, dtype=float)
    pred = np.asarray(pred, dtype=float)
    err = pred - y
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(y != 0.0, err / np.abs(y), np.where(err == 0.0, 0.0, np.inf))
    return {"n": len(y), "rmse": float(np.sqrt(np.mean(err * err))),
            "rel_rmse": float(np.sqrt(np.mean(rel * rel))),
            "within": float(np.mean(np.abs(rel) <= tolerance)),
            "max_rel_err": float(np.max(np.abs(rel)))}


def split_indices(n: int, test_fraction: float, seed: int,
                  groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Reproducible (train, test) row indices; with ``groups`` the split is stratified."""
    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"test_fraction: {test_fraction!r}: must be within (0, 1)")
    rng = np.random.default_rng(seed)
    g = np.zeros(n) if groups is None else np.asarray(groups)
    test = []
    for level in np.unique(g):
        idx = np.flatnonzero(g == level)
        idx = idx[rng.permutation(len(idx))]
        test.extend(idx[:max(1, round(test_fraction * len(idx)))])
    test = np.sort(np.asarray(test, dtype=np.int64))
    train = np.setdiff1d(np.arange(n), test)
    return train, test


@dataclass
class SearchResult:
    """Outcome of :func:`structure_search`: the accepted (or best) model and every try."""

    model: MLPSurrogate
    structure: str
    met: bool
    criterion: ErrorCriterion
    train_metrics: dict
    test_metrics: dict
    history: list[dict] = field(default_factory=list)
    train_index: np.ndarray | None = None
    test_index: np.ndarray | None = None
    seconds: float = 0.0

    def report(self, table: dict, output: str, scale=None) -> dict:
        """:meth:`summary`, every try, and the train/test targets and predictions on
        ``table`` (the searched data; for parity plots). With ``scale`` (per row) targets
        and predictions are multiplied by it (e.g. η_sd back to air flow)."""
        s = self.summary()
        s["history"] = [dict(h) for h in self.history]
        s["train"] = self.train_metrics
        s["test"] = self.test_metrics
        y = np.asarray(table[output], dtype=float)
        f = np.ones_like(y) if scale is None else np.asarray(scale, dtype=float)
        for part, idx in (("train", self.train_index), ("test", self.test_index)):
            sub = {k: np.asarray(v)[idx] for k, v in table.items()}
            s[f"{part}_target"] = (y[idx] * f[idx]).tolist()
            s[f"{part}_pred"] = (self.model.predict(sub) * f[idx]).tolist()
        return s

    def summary(self) -> dict:
        return {"structure": self.structure, "criterion_met": self.met,
                "criterion": self.criterion.describe(),
                "train_rmse": self.train_metrics["rmse"], "test_rmse": self.test_metrics["rmse"],
                "test_within_5pct": self.test_metrics["within"],
                "test_rel_rmse": self.test_metrics["rel_rmse"],
                "n_train": self.train_metrics["n"], "n_test": self.test_metrics["n"],
                "structures_tried": len({h["structure"] for h in self.history}),
                "seconds": self.seconds}


def structure_search(X, y=None, *, inputs: Sequence[str] | None = None,
                     output: str | None = None, start: int = 2, max_hidden: int = 30,
                     step: int = 1, n_restarts: int = 3, test_fraction: float = 0.2,
                     criterion: ErrorCriterion | None = None, gamma: float = 1.0,
                     max_epochs: int = 300, early_stopping: bool = False, seed: int = 0,
                     stratify: str | None = None, output_transform: str = "identity",
                     test_index: Sequence[int] | None = None,
                     progress: Callable[[dict], None] | None = None) -> SearchResult:
    """Grow h1 = h2 = h from ``start`` by ``step`` until a training meets ``criterion``.

    The data are split once (``test_fraction``, ``seed``; stratified by the categorical input
    ``stratify`` if given). For each structure, ``n_restarts`` trainings from independent
    initial weights are made; if any meets the criterion the search ends with the accepted
    training of lowest test RMSE ("train several times and keep the best", §3.5.2). If none
    is accepted up to ``max_hidden`` the training with the largest share of test points
    within the criterion's tolerance (then the lowest test RMSE) is returned with
    ``met = False`` (its history row says why it failed, e.g. overfitted). ``progress``
    receives each history row. ``test_index`` (row indices) replaces the random split: the
    structure is then judged on those rows only (e.g. the rows of the campaign the network is
    for, when other campaigns' rows only add training data).
    """
    crit = criterion or ErrorCriterion()
    if not (isinstance(start, int) and start >= 1 and isinstance(max_hidden, int)
            and max_hidden >= start and isinstance(step, int) and step >= 1):
        raise ValueError(f"start/max_hidden/step: {start}/{max_hidden}/{step}: need "
                         "1 <= start <= max_hidden and step >= 1")
    Xm, yv, names, cats, out_name = check_training_data(X, y, inputs=inputs, output=output)
    groups = None
    if stratify is not None:
        if stratify not in names:
            raise ValueError(f"stratify: {stratify!r}: not one of the inputs {names}")
        groups = Xm[:, names.index(stratify)]
    if test_index is None:
        tr, te = split_indices(len(yv), test_fraction, seed, groups)
    else:
        te = np.unique(np.asarray(test_index, dtype=np.int64))
        if te.size == 0 or te[0] < 0 or te[-1] >= len(yv) or te.size >= len(yv):
            raise ValueError(f"test_index: {te.size} rows: need 1 .. {len(yv) - 1} distinct "
                             f"indices within 0 .. {len(yv) - 1}")
        tr = np.setdiff1d(np.arange(len(yv)), te)
    table_tr = {n: _decode(Xm[tr, j], cats.get(n)) for j, n in enumerate(names)}
    t0 = time.perf_counter()
    history: list[dict] = []
    best = None
    for h in range(start, max_hidden + 1, step):
        accepted = None
        for r in range(n_restarts):
            m = MLPSurrogate((h, h), gamma=gamma, n_restarts=1, max_epochs=max_epochs,
                             early_stopping=early_stopping, seed=seed * 1000 + h * 37 + r,
                             output_transform=output_transform)
            try:
                m.fit(table_tr, yv[tr], inputs=names, output=out_name)
            except ValueError as exc:
                if "parameters" in str(exc):  # more weights than rows: stop growing
                    return _finish(best, crit, history, tr, te, t0, stop=str(exc))
                raise
            mtr = error_metrics(yv[tr], m.predict(Xm[tr]), crit.tolerance)
            mte = error_metrics(yv[te], m.predict(Xm[te]), crit.tolerance)
            ok, why = crit.accepts(mtr, mte)
            row = {"structure": m.structure_, "restart": r, "train_rmse": mtr["rmse"],
                   "test_rmse": mte["rmse"], "test_within": mte["within"],
                   "epochs": m.records_[0].epochs, "seconds": m.fit_seconds_,
                   "accepted": ok, "reason": why}
            history.append(row)
            if progress:
                progress(row)
            # the criterion's own measure first: on a long-tailed output the lowest RMSE
            # picked a 6-6-6-1 burn network at 73 % within ±5 % over a 6-16-16-1 at 82 %
            key = (mte["within"], -mte["rmse"])
            if best is None or key > best[0]:
                best = (key, m, mtr, mte, ok)
            if ok and (accepted is None or mte["rmse"] < accepted[3]["rmse"]):
                accepted = (key, m, mtr, mte, True)
        if accepted is not None:  # the best accepted training of the smallest structure
            return _finish(accepted, crit, history, tr, te, t0)
    return _finish(best, crit, history, tr, te, t0)


def _decode(codes: np.ndarray, levels):
    if levels is None:
        return codes
    return np.asarray([levels[int(c)] for c in codes], dtype=object)


def _finish(best, crit, history, tr, te, t0, stop: str | None = None) -> SearchResult:
    if best is None:
        raise ValueError(f"data: {stop}") if stop else ValueError("search: nothing was trained")
    _key, m, mtr, mte, ok = best
    return SearchResult(model=m, structure=m.structure_, met=bool(ok), criterion=crit,
                        train_metrics=mtr, test_metrics=mte, history=history,
                        train_index=tr, test_index=te, seconds=time.perf_counter() - t0)
