"""Validity domain of a learned model: input ranges plus a distance-to-data test.

A surrogate cannot be trusted outside the data it was trained on (dissertation §3.5.1: "the
ANNs cannot guarantee the extrapolation of the range of training data sets"). A query is in
the domain when

1. every continuous input lies within its training range and every categorical input is a
   level seen in training, and
2. its nearest training point, in inputs scaled to [0, 1] by the training ranges, is no
   farther than ``threshold``: ``margin`` × the 99th percentile of the leave-one-out
   nearest-neighbour distances of the training points themselves. This catches holes inside
   the bounding box (e.g. blocked CMV above 3000 rpm, where the DoE has no runs) that a
   range test misses. Categorical inputs are scaled by a large factor so the nearest point
   is always one with the same levels.

A convex-hull test was considered and not used: in 5–6 dimensions the Delaunay hull of a
thousand points is slow to build, and a hull still accepts empty regions inside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["ValidityDomain"]

_CATEGORY_SCALE = 100.0  # a different category is "infinitely" far in the distance test


@dataclass
class ValidityDomain:
    """Training ranges, categorical levels and the scaled training points."""

    lower: np.ndarray
    upper: np.ndarray
    categorical: np.ndarray  # bool per input
    levels: list[list[float]]  # codes seen per input (empty for continuous inputs)
    points: np.ndarray  # training inputs scaled to [0, 1] (categorical × _CATEGORY_SCALE)
    threshold: float
    margin: float = 1.5

    @classmethod
    def from_training(cls, X: np.ndarray, lower, upper, *, categorical=None,
                      margin: float = 1.5) -> ValidityDomain:
        """Domain of the training inputs ``X`` (physical units)."""
        X = np.asarray(X, dtype=float)
        cat = (np.zeros(X.shape[1], dtype=bool) if categorical is None
               else np.asarray(categorical, dtype=bool))
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        levels = [sorted({float(v) for v in X[:, j]}) if cat[j] else [] for j in range(X.shape[1])]
        dom = cls(lower=lower, upper=upper, categorical=cat, levels=levels,
                  points=np.empty((0, X.shape[1])), threshold=np.inf, margin=margin)
        pts = dom._scale(X)
        dom.points = pts
        if len(pts) > 1:
            d, _ = cKDTree(pts).query(pts, k=2)
            dom.threshold = float(margin * np.quantile(d[:, 1], 0.99))
        return dom

    def _scale(self, X: np.ndarray) -> np.ndarray:
        span = np.where(self.upper > self.lower, self.upper - self.lower, 1.0)
        s = (X - self.lower) / span
        return np.where(self.categorical, X * _CATEGORY_SCALE, s)

    def distance(self, X: np.ndarray) -> np.ndarray:
        """Distance of each row to the nearest training point (scaled inputs); ``inf`` for a
        row with a non-finite value."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        finite = np.isfinite(X).all(axis=1)
        out = np.full(len(X), np.inf)
        if finite.any() and len(self.points):
            tree = self.__dict__.get("_tree")
            if tree is None:
                tree = self.__dict__["_tree"] = cKDTree(self.points)
            d, _ = tree.query(self._scale(X[finite]), k=1)
            out[finite] = d
        return out

    def _in_range(self, X: np.ndarray) -> np.ndarray:
        tol = 1e-9 * np.maximum(np.abs(self.upper - self.lower), 1.0)
        ok = (X >= self.lower - tol) & (X <= self.upper + tol)  # False for NaN
        for j in np.flatnonzero(self.categorical):
            ok[:, j] = np.isin(X[:, j], self.levels[j])
        return ok

    def contains(self, X: np.ndarray) -> np.ndarray:
        """True per row inside the domain (ranges and distance to data)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        return self._in_range(X).all(axis=1) & (self.distance(X) <= self.threshold)

    def reasons(self, X: np.ndarray, names: Sequence[str]) -> list[str]:
        """Why each row is outside ('' for rows inside)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        ok = self._in_range(X)
        dist = self.distance(X)
        out = []
        for i in range(len(X)):
            bad = np.flatnonzero(~ok[i])
            if bad.size:
                j = int(bad[0])
                allowed = (f"levels {self.levels[j]}" if self.categorical[j]
                           else f"training range {self.lower[j]:g}..{self.upper[j]:g}")
                if not np.isfinite(X[i, j]):
                    what = "not a known level" if self.categorical[j] else "not finite"
                    out.append(f"{names[j]} = {X[i, j]:g} {what}: outside the {allowed}")
                else:
                    out.append(f"{names[j]} = {X[i, j]:g} outside the {allowed}")
            elif dist[i] > self.threshold:
                out.append(f"{dist[i]:.3g} from the nearest training point (limit "
                           f"{self.threshold:.3g} in range-scaled inputs)")
            else:
                out.append("")
        return out

    def check(self, X: np.ndarray, names: Sequence[str]) -> None:
        """Raise ValueError (one line) for the first row outside the domain."""
        for i, r in enumerate(self.reasons(X, names)):
            if r:
                raise ValueError(f"row {i}: {r}: outside the model's validity domain")

    def to_dict(self) -> dict:
        return {"lower": self.lower.tolist(), "upper": self.upper.tolist(),
                "categorical": self.categorical.tolist(), "levels": self.levels,
                "points": self.points.tolist(), "threshold": self.threshold,
                "margin": self.margin}

    @classmethod
    def from_dict(cls, d: dict, n_in: int | None = None) -> ValidityDomain:
        """Rebuild from :meth:`to_dict`; with ``n_in`` every array must have that many inputs
        (a file whose shapes disagree is a one-line error naming the array)."""
        from enginecal.errors import bad

        lower = np.asarray(d["lower"], dtype=float)
        n = len(lower) if n_in is None else int(n_in)
        upper = np.asarray(d["upper"], dtype=float)
        cat = np.asarray(d["categorical"], dtype=bool)
        for name, a in (("lower", lower), ("upper", upper), ("categorical", cat)):
            if a.shape != (n,):
                raise bad(f"domain.{name}", f"shape {a.shape}", f"{n} values, one per input")
        levels = [list(map(float, v)) for v in d["levels"]]
        if len(levels) != n:
            raise bad("domain.levels", f"{len(levels)} lists", f"{n}, one per input")
        pts = np.asarray(d["points"], dtype=float)
        if pts.ndim != 2 or pts.shape[1] != n or len(pts) == 0:
            raise bad("domain.points", f"shape {pts.shape}", f"(N, {n}) training points")
        if not (np.isfinite(lower).all() and np.isfinite(upper).all()
                and np.isfinite(pts).all()):
            raise bad("domain", "non-finite values", "finite ranges and training points")
        return cls(lower=lower, upper=upper, categorical=cat, levels=levels, points=pts,
                   threshold=(np.inf if d["threshold"] is None else float(d["threshold"])),
                   margin=float(d["margin"]))
