"""DoE plan files and sampling (docs/design.md §6.3; dissertation Table 3-2, chapter 5).

A plan (TOML) names its run kind, factors with ranges and kinds, constraints and a sampling
method::

    name = "maf"
    kind = "point"                      # the run kind (enginecal.doe.runners): point | testcell
    method = "lhs"                      # lhs | sobol | factorial
    [factors.rpm]
    kind = "continuous"                 # continuous | integer | categorical
    low = 600.0
    high = 6500.0
    [factors.cmv]
    kind = "categorical"
    levels = ["unblocked", "blocked"]
    [[constraints]]
    expr = "cmv == 'unblocked' or rpm <= 3000"   # a row is kept only if true
    [fixed]
    spark_btdc = "mbt"                  # constant inputs added to every row

Optional plan keys: ``split_by = "cmv"`` (a categorical factor: one design of ``n`` rows per
level, the level's design drawn with seed ``seed · 1000 + k`` for its index k — the
per-CMV designs of the stability collection), ``candidates`` (number of LHS candidates of the
maximin selection, default :data:`N_CANDIDATES`) and ``seed_column`` (a column of per-row
seeds, ``numpy.random.default_rng(seed).integers(0, 2**31 - 1, size=rows)``, for run kinds
with random perturbations). A continuous factor may give ``digits`` (sampled values rounded
to that many decimals).

Sampling. Every factor (categorical ones too) is one dimension of a unit design ``u`` in
[0, 1)^d, mapped per factor: continuous ``low + u (high - low)``; integer
``floor(low + u (high - low + 1))`` (each integer of ``low..high`` gets an equal share of the
strata); categorical ``levels[floor(u · n_levels)]`` (the LHS stratum picks the level).
A continuous factor with ``scale = "log"`` maps to ``low · (high/low)^u`` (log-uniform: equal
strata in ln x; used for the throttle diameter, whose effect on MAP is strongest at small
openings, so that the sampled loads are spread more evenly).

* ``lhs`` — maximin Latin hypercube: ``N_CANDIDATES`` LHS designs are drawn (candidate 0 is
  exactly ``qmc.LatinHypercube(d, seed=np.random.default_rng(seed))``, the others use
  generators seeded ``[seed, k]``) and the one with the largest minimum pairwise distance (in
  the unit cube, over the rows that are kept) wins. Candidate selection, not pair swaps: it
  keeps the exact LHS structure and is cheap (nearest neighbours by k-d tree).
* ``sobol`` — scrambled Sobol' (``qmc.Sobol(d, scramble=True)``), first n points of a 2^k block.
* ``factorial`` — full grid of the ``levels`` of every factor (continuous factors need
  ``levels`` or ``n_levels``; integer factors default to every integer in range); ``n`` is
  implied by the grid and the seed is unused.

Constraints (rejection). With constraints, a design of m ≥ n points is drawn, rows violating a
constraint are dropped and the first n kept rows are used; m grows deterministically until
enough rows survive, so the table is a pure function of (plan, n, seed). Effect on the LHS
property: the kept rows are a subset of an m-point LHS, so every factor still has at most one
point per 1/m stratum, but the "exactly one point in each of n strata" property holds only for
unconstrained plans (a constrained region is not a hypercube, so it cannot hold in general).

Constraint expressions are parsed with :mod:`ast` and evaluated by a small interpreter over
numpy arrays: only factor names, numbers, strings, comparisons, ``and``/``or``/``not`` and
``+ - * /`` are allowed; text compares only by ``==``/``!=`` and must be one of the levels of
the categorical factor it is compared to.

Load sampling (dissertation ch. 3.5/5.3): a ``load_fraction`` factor is sampled evenly and
:func:`load_fraction_to_bmep` turns it into ``bmep_kpa = load_fraction × full-load BMEP(rpm)``,
so BMEP is evenly spread in percent of full load at every speed.

Load options of a plan with a ``load_fraction`` factor (all optional; at their defaults they are
left out of the plan hash, so older plans keep theirs)::

    full_load = "row"        # "curve" (default) | "row"
    min_bmep_kpa = 0.0       # with "row": the smallest BMEP target a row may get [kPa]
    [[load_limits]]          # dissertation eq. 5-3: blocked CMV only up to 400 kPa BMEP
    when = "cmv == 'blocked'"
    max_bmep_kpa = 400.0

* ``full_load = "curve"``: ``bmep_kpa = load_fraction × full-load BMEP(rpm)`` of one WOT curve at
  MBT spark, default cams and unblocked CMV (the run kind's ``prepare``, before any run).
* ``full_load = "row"``: the full load is the row's own: the ``point`` run kind first runs the
  engine at wide-open throttle at the row's cams, spark, CMV and ambient, then solves for
  ``bmep_kpa = load_fraction × that WOT BMEP`` (outputs ``full_load_bmep_kpa`` and
  ``bmep_target_kpa`` record both). A row whose target is not above ``min_bmep_kpa`` (its WOT
  BMEP is too low at that spark and cams) is recorded as failed with that reason.
* ``load_limits``: a BMEP ceiling [kPa] for the rows where ``when`` (a constraint expression over
  the factors) holds. The ceiling is applied to the reference, not by rejection: the load
  fraction of such a row is of ``min(full load, max_bmep_kpa)``. BMEP is only known after the
  full load is resolved, so rejecting rows above the ceiling would drop a share of the rows
  that depends on the engine and leave the design no longer space-filling; scaling the
  reference keeps every row and spreads the limited rows evenly, in percent, over their own
  load range [0, min(full load, limit)] — the blocked-CMV region of eq. 5-3 at every speed.
  Sampling writes the ceiling of each row to a ``bmep_max_kpa`` column
  (:data:`MAX_BMEP_KPA`, the largest target the engine model takes, where no limit applies),
  the basis to a ``full_load`` column (with ``"row"``) and the floor to ``bmep_min_kpa``.

Cam authority. A plan is checked against an engine by :meth:`PlanSpec.check_engine` (and by
``sample(..., spec=spec)``): a cam factor (``icl_atdc``, ``ecl_btdc``) or fixed cam outside the
engine's ``valves.intake/exhaust.centreline_limits_deg`` is refused with one line naming the
factor, its range and the authority. The plan is not clipped to the engine: the plan's ranges
are the design space that the surrogates are trained on and that the calibration searches,
so a silently narrower sample would leave the two out of step.

Errors are :class:`PlanError` (a ``ValueError``) with one line ``<field>: <value>: <allowed>``.
"""

from __future__ import annotations

import ast
import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator
from scipy.spatial import cKDTree
from scipy.stats import qmc

from enginecal.doe.runners import DEFAULT_KIND, runner_names
from enginecal.errors import EnginecalError, bad, one_line
from enginecal.io import check_input_file, check_output_path, read_table, write_table

__all__ = [
    "BUNDLED_PLANS",
    "MAX_BMEP_KPA",
    "N_CANDIDATES",
    "Constraint",
    "Factor",
    "LoadLimit",
    "PlanError",
    "PlanSpec",
    "PlanTable",
    "load_fraction_to_bmep",
    "load_plan",
    "maximin_lhs",
    "parse_plan",
    "read_plan_table",
    "write_plan_table",
]

BUNDLED_PLANS = ("burn", "calibration", "maf", "maf_reference", "stability")
N_CANDIDATES = 50  # LHS candidates for the maximin selection
MAX_RUNS = 100_000
"""The most rows one plan may have (100 000 engine runs of seconds each are already days)."""
_MAX_GROW = 40  # rejection: at most this many enlargements of the oversampled design
_MAX_POINTS = 2_000_000
_META_PREFIX = "enginecal.plan."
_MAX_PLAN_BYTES = 1_000_000
MAX_BMEP_KPA = 2000.0
"""The largest BMEP target the engine model takes [kPa] (``OperatingPoint.bmep_kpa``): the
``bmep_max_kpa`` of a row that no load limit applies to."""
_LOAD_COLUMNS = ("full_load", "bmep_max_kpa", "bmep_min_kpa")
_CAM_AUTHORITY = (("icl_atdc", "intake", "deg ATDC"), ("ecl_btdc", "exhaust", "deg BTDC"))


class PlanError(EnginecalError):
    """A bad plan or sampling request; the message is one line ``<field>: <value>: <allowed>``.

    ``PlanError(line)`` takes an already formatted line; ``PlanError(field, value, allowed)``
    formats one as :class:`~enginecal.errors.EnginecalError` does.
    """

    def __init__(self, field: str, value: Any = None, allowed: Any = None, **kw: Any):
        if value is None and allowed is None:
            line = one_line(field, 600)
            f, _, rest = line.partition(": ")
            v, _, a = rest.partition(": ")
            self.field, self.value, self.allowed = f, v, a
            self.lines = [line]
            ValueError.__init__(self, line)
        else:
            super().__init__(field, value, allowed, **kw)


Scalar = str | int | float | bool


class Factor(BaseModel):
    """One factor: ``kind`` with ``low``/``high`` (continuous, integer) or ``levels``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["continuous", "integer", "categorical"]
    low: float | None = None
    high: float | None = None
    levels: list[Scalar] | None = None
    n_levels: int | None = None
    scale: Literal["linear", "log"] = "linear"
    digits: int | None = None


class Constraint(BaseModel):
    """A boolean expression over factor names; a row is kept only if it is true."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    expr: str


class LoadLimit(BaseModel):
    """A BMEP ceiling [kPa] for the rows where ``when`` (a constraint expression) holds."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    when: str
    max_bmep_kpa: float


class PlanSpec(BaseModel):
    """A validated DoE plan; :meth:`sample` draws a :class:`PlanTable`."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str = ""
    kind: str = DEFAULT_KIND
    method: Literal["lhs", "sobol", "factorial"] = "lhs"
    factors: dict[str, Factor]
    constraints: list[Constraint] = []
    fixed: dict[str, Scalar] = {}
    split_by: str | None = None
    candidates: int = N_CANDIDATES
    seed_column: str | None = None
    full_load: Literal["curve", "row"] = "curve"
    load_limits: list[LoadLimit] = []
    min_bmep_kpa: float = 0.0

    @model_validator(mode="after")
    def _check(self) -> PlanSpec:
        if not self.factors:
            raise ValueError("factors: {}: at least one factor is needed")
        if self.kind not in runner_names():
            raise ValueError(f"kind: {self.kind!r}: run kinds are {', '.join(runner_names())}")
        if len(self.name) > 200 or not self.name.isprintable():
            raise ValueError(f"name: {one_line(repr(self.name), 60)}: a printable name of at "
                             "most 200 characters")
        for name, f in self.factors.items():
            _check_factor(name, f, self.method)
        for name, v in self.fixed.items():
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"fixed.{name}: {v!r}: must be a finite number")
        if not 1 <= self.candidates <= 1000:
            raise ValueError(f"candidates: {self.candidates!r}: must be 1 to 1000")
        if self.split_by is not None:
            f = self.factors.get(self.split_by)
            if f is None or f.kind != "categorical":
                raise ValueError(f"split_by: {self.split_by!r}: must name a categorical factor")
            if self.method == "factorial":
                raise ValueError(f"split_by: {self.split_by!r}: not with a factorial plan "
                                 "(the grid already has every level)")
            if len(self.factors) < 2:
                raise ValueError(f"split_by: {self.split_by!r}: needs another factor to sample")
        if self.seed_column is not None and (
                self.seed_column in self.factors or self.seed_column in self.fixed
                or self.seed_column == "run_id" or not self.seed_column.isidentifier()):
            raise ValueError(f"seed_column: {self.seed_column!r}: a new column name (not a "
                             "factor, fixed input or 'run_id')")
        for name in self.fixed:
            if name in self.factors or name == "run_id":
                raise ValueError(
                    f"fixed.{name}: {self.fixed[name]!r}: a fixed input may not reuse a factor "
                    "name or 'run_id'")
        for i, c in enumerate(self.constraints):
            _compile(c.expr, self.factors, f"constraints[{i}].expr")
        self._check_load()
        return self

    # ------------------------------------------------------------------ public
    def canonical_json(self) -> str:
        """Order-preserving canonical JSON of the plan (factor order matters for sampling)."""
        d = self.model_dump(mode="json")
        for v in d["factors"].values():  # the default scale is left out: older plans keep
            if v.get("scale") == "linear":  # their hash
                del v["scale"]
            if v.get("digits") is None:
                del v["digits"]
        for key, default in (("kind", DEFAULT_KIND), ("split_by", None),
                             ("candidates", N_CANDIDATES), ("seed_column", None),
                             ("full_load", "curve"), ("load_limits", []),
                             ("min_bmep_kpa", 0.0)):
            if d.get(key) == default:  # defaults left out: older plans keep their hash
                del d[key]
        d["factors"] = [[k, v] for k, v in d["factors"].items()]
        d["fixed"] = sorted(d["fixed"].items())
        return json.dumps(d, sort_keys=True, separators=(",", ":"))

    def plan_hash(self, n: int, seed: int) -> str:
        """sha256 of the canonical plan JSON, n and seed."""
        payload = json.dumps({"plan": self.canonical_json(), "n": n, "seed": seed},
                             sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(payload.encode()).hexdigest()

    def check_engine(self, spec) -> PlanSpec:
        """Refuse cam factors or fixed cams outside the engine's cam authority; return self.

        ``icl_atdc`` / ``ecl_btdc`` (their ``low..high``, the levels of a factorial plan, or a
        fixed value) must lie
        within ``spec.valves.intake`` / ``exhaust.centreline_limits_deg`` [deg]; otherwise one
        line naming the factor, its range and the authority.
        """
        for name, valve, unit in _CAM_AUTHORITY:
            lo, hi = (float(x) for x in getattr(spec.valves, valve).centreline_limits_deg)
            f = self.factors.get(name)
            if f is not None and f.kind != "categorical":
                vals = [float(v) for v in f.levels] \
                    if f.levels is not None and self.method == "factorial" \
                    else [float(f.low), float(f.high)]
                where = f"factors.{name}"
            elif f is not None:
                vals = [float(v) for v in f.levels if isinstance(v, int | float)
                        and not isinstance(v, bool)]
                where = f"factors.{name}.levels"
            elif isinstance(self.fixed.get(name), int | float) \
                    and not isinstance(self.fixed.get(name), bool):
                vals, where = [float(self.fixed[name])], f"fixed.{name}"
            else:
                continue
            if vals and not (lo <= min(vals) and max(vals) <= hi):
                shown = f"{min(vals):g}..{max(vals):g}" if len(vals) > 1 else f"{vals[0]:g}"
                raise PlanError(where, shown, f"outside the engine's cam authority "
                                f"{lo:g}..{hi:g} {unit} (valves.{valve}.centreline_limits_deg);"
                                " give a range within it", raw=True)
        return self

    def sample(self, n: int | None = None, seed: int = 0, spec=None) -> PlanTable:
        """Draw n rows (``n`` may be None for a factorial plan: the full constrained grid).

        With ``spec`` (an EngineSpec) the plan is first checked against the engine's cam
        authority (:meth:`check_engine`)."""
        if spec is not None:
            self.check_engine(spec)
        if not _is_int(seed) or not 0 <= seed < 2**32:
            raise PlanError(f"seed: {seed!r}: a whole number, 0 to 2**32 - 1")
        if self.method == "factorial":
            cols = self._factorial()
            size = len(next(iter(cols.values())))
            if n is not None and (not _is_int(n) or n != size):
                raise PlanError(f"n: {n!r}: factorial plan {self.name!r} has {size} runs; "
                                f"pass n=None or n={size}")
            n = size
            total = n
        else:
            n_levels = len(self.factors[self.split_by].levels) if self.split_by else 1
            if not _is_int(n) or n <= 0:
                raise PlanError(f"n: {n!r}: must be a positive integer")
            if n > MAX_RUNS // n_levels:
                per = " per level of " + self.split_by if self.split_by else ""
                raise PlanError(f"n: {n!r}: at most {MAX_RUNS // n_levels}{per}")
            if self.split_by:
                parts = []
                sub = {k: f for k, f in self.factors.items() if k != self.split_by}
                for k, level in enumerate(self.factors[self.split_by].levels):
                    c = self._sample_qmc(n, seed * 1000 + k, sub, {self.split_by: level})
                    c[self.split_by] = np.full(n, level, dtype=object)
                    parts.append(c)
                cols = {k: np.concatenate([np.asarray(p[k], dtype=object) for p in parts])
                        for k in self.factors}
                total = n * n_levels
            else:
                cols = self._sample_qmc(n, seed)
                total = n
        names = list(self.factors)
        seeds = (np.random.default_rng(seed).integers(0, 2**31 - 1, size=total)
                 if self.seed_column else None)
        load = self._load_columns(cols, total)
        rows = []
        for i in range(total):
            row: dict[str, Any] = {"run_id": i}
            for k in names:
                v = _py(cols[k][i])
                digits = self.factors[k].digits
                row[k] = round(float(v), digits) if digits is not None else v
            row.update(self.fixed)
            if seeds is not None:
                row[self.seed_column] = int(seeds[i])
            for k, v in load.items():
                row[k] = v if isinstance(v, str) else float(v[i])
            rows.append(row)
        extra = ([self.seed_column] if self.seed_column else []) + list(load)
        return PlanTable(rows=rows, columns=["run_id", *names, *self.fixed, *extra],
                         plan_hash=self.plan_hash(n, seed), seed=seed, name=self.name,
                         plan_json=self.canonical_json(), kind=self.kind)

    # ------------------------------------------------------------------ private
    def _check_load(self) -> None:
        used = self.full_load != "curve" or self.load_limits or self.min_bmep_kpa != 0.0
        if not used:
            return
        what = ("full_load" if self.full_load != "curve" else
                "load_limits" if self.load_limits else "min_bmep_kpa")
        lf = self.factors.get("load_fraction")
        if lf is None or lf.kind != "continuous":
            raise bad(what, "no load_fraction factor", "needs a continuous 'load_fraction' "
                      "factor (the load as a fraction of full load)")
        if not (0.0 < lf.low and lf.high <= 1.0):
            raise bad("factors.load_fraction", f"{lf.low:g}..{lf.high:g}",
                      "a fraction of full load within (0, 1]")
        for name in _LOAD_COLUMNS:
            if name in self.factors or name in self.fixed or name == self.seed_column:
                raise bad(name, "a factor, fixed input or seed column",
                          f"reserved for the load options ({what})")
        if not (math.isfinite(self.min_bmep_kpa) and 0.0 <= self.min_bmep_kpa < MAX_BMEP_KPA):
            raise bad("min_bmep_kpa", f"{self.min_bmep_kpa!r}",
                      f"a BMEP in kPa, 0 to below {MAX_BMEP_KPA:g}")
        if self.min_bmep_kpa > 0.0 and self.full_load != "row":
            raise bad("min_bmep_kpa", f"{self.min_bmep_kpa:g}", "only with full_load = 'row' "
                      "(with the full-load curve the loads are known before any run)")
        for i, lim in enumerate(self.load_limits):
            v = lim.max_bmep_kpa
            if not (math.isfinite(v) and self.min_bmep_kpa < v <= MAX_BMEP_KPA):
                raise bad(f"load_limits[{i}].max_bmep_kpa", f"{v!r}",
                          f"a BMEP in kPa above min_bmep_kpa ({self.min_bmep_kpa:g}), at most "
                          f"{MAX_BMEP_KPA:g}")
            _compile(lim.when, self.factors, f"load_limits[{i}].when")

    def _load_columns(self, cols: Mapping[str, np.ndarray], total: int) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.full_load == "row":
            out["full_load"] = "row"
        if self.load_limits:
            cap = np.full(total, MAX_BMEP_KPA)
            for i, lim in enumerate(self.load_limits):
                tree = _compile(lim.when, self.factors, f"load_limits[{i}].when")
                with np.errstate(divide="ignore", invalid="ignore"):
                    hit = np.broadcast_to(np.asarray(_eval(tree, cols), dtype=bool), (total,))
                cap = np.where(hit, np.minimum(cap, lim.max_bmep_kpa), cap)
            out["bmep_max_kpa"] = cap
        if self.min_bmep_kpa > 0.0:
            out["bmep_min_kpa"] = np.full(total, self.min_bmep_kpa)
        return out

    def _map(self, u: np.ndarray, factors: Mapping[str, Factor] | None = None,
             const: Mapping[str, Any] | None = None) -> dict[str, np.ndarray]:
        out = {}
        factors = self.factors if factors is None else factors
        for k, v in (const or {}).items():
            out[k] = np.full(len(u), v, dtype=object)
        for j, (name, f) in enumerate(factors.items()):
            x = u[:, j]
            if f.kind == "continuous" and f.scale == "log":
                out[name] = f.low * (f.high / f.low) ** x
            elif f.kind == "continuous":
                out[name] = f.low + x * (f.high - f.low)
            elif f.kind == "integer":
                lo, hi = int(f.low), int(f.high)
                out[name] = np.clip(np.floor(lo + x * (hi - lo + 1)), lo, hi).astype(np.int64)
            else:
                lv = np.asarray(f.levels, dtype=object)
                out[name] = lv[np.clip((x * len(lv)).astype(np.int64), 0, len(lv) - 1)]
        return out

    def _keep(self, cols: Mapping[str, np.ndarray], m: int) -> np.ndarray:
        ok = np.ones(m, dtype=bool)
        for i, c in enumerate(self.constraints):
            tree = _compile(c.expr, self.factors, f"constraints[{i}].expr")
            with np.errstate(divide="ignore", invalid="ignore"):
                val = np.broadcast_to(np.asarray(_eval(tree, cols), dtype=bool), (m,))
            ok &= val
        return ok

    def _sample_qmc(self, n: int, seed: int, factors: Mapping[str, Factor] | None = None,
                    const: Mapping[str, Any] | None = None) -> dict[str, np.ndarray]:
        factors = self.factors if factors is None else factors
        d = len(factors)
        m = n
        for _ in range(_MAX_GROW):
            if self.method == "sobol":
                u = _sobol(d, m, seed)
                kept = self._kept_first(u, n, factors, const)
                if kept is not None:
                    return self._map(u[kept], factors, const)
                n_ok = int(self._keep(self._map(u, factors, const), len(u)).sum())
            else:
                best, best_d, n_ok = None, -1.0, 0
                for k in range(self.candidates):
                    u = _lhs(d, m, seed, k)
                    kept = self._kept_first(u, n, factors, const)
                    if kept is None:
                        if k == 0:  # candidate 0 decides whether m is large enough
                            n_ok = int(self._keep(self._map(u, factors, const), m).sum())
                            break
                        continue
                    dist = _min_distance(u[kept])
                    if dist > best_d:
                        best, best_d = u[kept], dist
                if best is not None:
                    return self._map(best, factors, const)
            if m >= _MAX_POINTS:
                break
            if n_ok == 0 and m >= 100_000:
                break
            m = min(_MAX_POINTS, math.ceil(m * min(100.0, max(1.25, 1.2 * n / max(n_ok, 1)))))
        raise PlanError(f"constraints: {[c.expr for c in self.constraints]!r}: too few sampled "
                        f"points satisfy the constraints for n={n}; relax them")

    def _kept_first(self, u: np.ndarray, n: int, factors: Mapping[str, Factor] | None = None,
                    const: Mapping[str, Any] | None = None) -> np.ndarray | None:
        if not self.constraints:
            return np.arange(n) if len(u) >= n else None
        idx = np.flatnonzero(self._keep(self._map(u, factors, const), len(u)))
        return idx[:n] if len(idx) >= n else None

    def _factorial(self) -> dict[str, np.ndarray]:
        grids = [_factor_levels(f) for f in self.factors.values()]
        combos = list(itertools.product(*grids))
        cols = {name: np.asarray([c[j] for c in combos], dtype=object)
                for j, name in enumerate(self.factors)}
        keep = self._keep(cols, len(combos)) if self.constraints else np.ones(len(combos), bool)
        if not keep.any():
            raise PlanError(f"constraints: {[c.expr for c in self.constraints]!r}: no grid point "
                            "satisfies the constraints")
        return {k: v[keep] for k, v in cols.items()}


@dataclass
class PlanTable:
    """Sampled runs: ``rows`` (dicts with ``run_id`` 0..n-1, factors and fixed inputs)."""

    rows: list[dict[str, Any]]
    columns: list[str]
    plan_hash: str
    seed: int
    name: str
    plan_json: str = field(default="", repr=False)
    kind: str = DEFAULT_KIND

    def __len__(self) -> int:
        return len(self.rows)

    def column(self, name: str) -> list[Any]:
        return [r[name] for r in self.rows]

    def subset(self, keep) -> PlanTable:
        """The rows for which ``keep(row)`` is true (same plan, hash and run ids)."""
        return PlanTable(rows=[r for r in self.rows if keep(r)], columns=list(self.columns),
                         plan_hash=self.plan_hash, seed=self.seed, name=self.name,
                         plan_json=self.plan_json, kind=self.kind)

    def to_parquet(self, path: str | os.PathLike[str]) -> Path:
        """Write the rows atomically; plan name, kind, hash, seed and plan JSON go in the
        schema metadata."""
        import pyarrow as pa

        table = pa.Table.from_pylist(self.rows).select(self.columns)
        meta = {_META_PREFIX + "name": self.name, _META_PREFIX + "hash": self.plan_hash,
                _META_PREFIX + "seed": str(self.seed), _META_PREFIX + "json": self.plan_json,
                _META_PREFIX + "kind": self.kind}
        return write_table(path, table, "out", metadata=meta)


def read_plan_table(path: str | os.PathLike[str], field: str = "plan") -> PlanTable:
    """Read a table written by :meth:`PlanTable.to_parquet` (one-line errors for a missing,
    empty, corrupt or foreign file, duplicate run ids and non-finite values)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = check_input_file(path, field)
    shown = one_line(repr(str(p)), 200)
    if p.suffix.lower() not in (".parquet", ".pq"):
        raise PlanError(f"{field}: {shown}: a plan table (.parquet) from 'doe plan' is needed")
    try:
        meta = pq.read_schema(p).metadata or {}
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise bad(field, shown, f"not a readable parquet file ({one_line(exc, 160)})") from None
    meta = {k.decode("utf-8", "replace"): v.decode("utf-8", "replace") for k, v in meta.items()}
    try:
        name = meta[_META_PREFIX + "name"]
        h = meta[_META_PREFIX + "hash"]
        seed = int(meta[_META_PREFIX + "seed"])
    except (KeyError, ValueError):
        raise PlanError(f"{field}: {shown}: not an enginecal plan table (no plan metadata)"
                        ) from None
    kind = meta.get(_META_PREFIX + "kind", DEFAULT_KIND)
    if kind not in runner_names():
        raise PlanError(f"{field}: {shown}: run kind {kind!r} unknown; run kinds are "
                        f"{', '.join(runner_names())}")
    cols = read_table(p, field, columns=["run_id"], allowed=("parquet",))
    names = list(cols)
    n = len(cols["run_id"])
    if n > MAX_RUNS:
        raise PlanError(f"{field}: {shown}: {n} rows: at most {MAX_RUNS}")
    lists = {}
    for k, v in cols.items():
        a = np.asarray(v)
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            i = int(np.argmax(~np.isfinite(a)))
            raise PlanError(f"{k}: row {i} = {a[i]}: plan values must be finite")
        lists[k] = a.tolist()
    ids = lists["run_id"]
    if not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in ids):
        raise PlanError(f"run_id: {field} {shown}: run ids must be whole numbers >= 0")
    if len(set(ids)) != len(ids):
        raise PlanError(f"run_id: {field} {shown}: run ids must be unique")
    rows = [{k: lists[k][i] for k in names} for i in range(n)]
    return PlanTable(rows=rows, columns=names, plan_hash=h, seed=seed, name=name,
                     plan_json=meta.get(_META_PREFIX + "json", ""), kind=kind)


def write_plan_table(table: PlanTable, path: str | os.PathLike[str]) -> Path:
    """Check ``path`` (a .parquet file in a writable folder) and write ``table`` atomically."""
    out = check_output_path(path, "out", suffixes=(".parquet",))
    return table.to_parquet(out)


def load_fraction_to_bmep(rows: Sequence[Mapping[str, Any]],
                          full_load_bmep_kpa: Callable[[float], float],
                          fraction_key: str = "load_fraction", rpm_key: str = "rpm",
                          max_key: str | None = None) -> list[dict[str, Any]]:
    """New rows with ``bmep_kpa = load_fraction × full_load_bmep_kpa(rpm)`` (ch. 3.5/5.3).

    With ``max_key`` (the ``bmep_max_kpa`` column that a plan's ``load_limits`` write), a row
    that has it gets ``load_fraction × min(full load, row[max_key])``: the fraction is of the
    row's own load range (the blocked-CMV region up to 400 kPa of eq. 5-3).
    """
    out = []
    for r in rows:
        for k in (fraction_key, rpm_key):
            if k not in r:
                raise PlanError(f"rows: {k!r}: every row needs {fraction_key!r} and {rpm_key!r}")
        new = dict(r)
        ref = float(full_load_bmep_kpa(float(r[rpm_key])))
        if max_key is not None and r.get(max_key) is not None:
            ref = min(ref, float(r[max_key]))
        new["bmep_kpa"] = float(r[fraction_key]) * ref
        out.append(new)
    return out


def parse_plan(data: Mapping[str, Any]) -> PlanSpec:
    """Validate a plan mapping (as read from TOML) into a :class:`PlanSpec`."""
    try:
        return PlanSpec.model_validate(dict(data))
    except ValidationError as e:
        raise PlanError(_one_line(e)) from None


def load_plan(name_or_path: str | Path) -> PlanSpec:
    """A bundled plan by name (``"maf"``, ``"calibration"``) or a TOML file path.

    Parameters
    ----------
    name_or_path : str or Path
        One of :data:`BUNDLED_PLANS` (``burn``, ``calibration``, ``maf``, ``maf_reference``,
        ``stability``), or a UTF-8 plan ``.toml`` file (a ``Path``, or a string ending in
        ``.toml`` or holding a path separator). Factors are given in the units of their names
        (``rpm`` [rev/min], ``throttle_dia_cm`` [cm], ``icl_atdc`` [deg ATDC], ``p_amb_kpa``
        [kPa], ...), with ``low``/``high`` or ``levels``.

    Returns
    -------
    PlanSpec
        The validated plan: ``name``, run ``kind`` (``point``, ``testcell``, ...),
        ``method`` (``lhs``, ``sobol``, ``factorial``), ``factors``, ``constraints``,
        ``fixed`` inputs; :meth:`PlanSpec.sample` draws its runs.

    Raises
    ------
    PlanError
        One line (an :class:`~enginecal.errors.EnginecalError`): unknown name, missing file, a
        directory, non-UTF-8 or invalid TOML, and every schema violation.

    Checked in tests/doe/test_plan.py: the bundled plans respect their constraints, maximin
    LHS has one sample per stratum and beats plain LHS, samples are reproducible per seed,
    bad plans give one-line errors (design in docs/design.md §6.3).

    Examples
    --------
    >>> import enginecal as ec
    >>> plan = ec.load_plan("maf")
    >>> plan.kind, plan.method, plan.factors["rpm"].low, plan.factors["rpm"].high
    ('point', 'lhs', 600.0, 6500.0)
    >>> table = plan.sample(20, seed=1)
    >>> len(table), "throttle_dia_cm" in table.columns
    (20, True)
    >>> try:
    ...     ec.load_plan("nope")
    ... except ec.EnginecalError as err:
    ...     print(err.field, "|", err.value)
    plan | 'nope'
    """
    s = str(name_or_path)
    if isinstance(name_or_path, Path) or s.endswith(".toml") or "/" in s or "\\" in s:
        shown = one_line(repr(s), 200)
        path = Path(s)
        try:
            if path.is_dir():
                raise PlanError(f"plan: {shown}: is a directory: a plan .toml file is needed")
            if not path.is_file():
                raise PlanError(f"plan: {shown}: no such file")
            if path.stat().st_size > _MAX_PLAN_BYTES:
                raise PlanError(f"plan: {shown}: larger than {_MAX_PLAN_BYTES} bytes: not a "
                                "plan file")
            text = path.read_bytes().decode("utf-8-sig")
        except UnicodeDecodeError:
            raise PlanError(f"plan: {shown}: not a text (UTF-8) TOML file") from None
        except OSError as exc:
            raise PlanError(f"plan: {shown}: cannot be read ({one_line(exc, 120)})") from None
    elif s in BUNDLED_PLANS:
        text = (resources.files("enginecal.doe") / "plans" / f"{s}.toml").read_text("utf-8")
    else:
        raise PlanError(f"plan: {one_line(repr(s), 200)}: bundled plans are "
                        f"{', '.join(BUNDLED_PLANS)}, or give a path to a .toml file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise PlanError(f"plan: {one_line(repr(s), 200)}: invalid TOML ({one_line(e, 160)})"
                        ) from None
    return parse_plan(data)


def maximin_lhs(n: int, d: int, seed: int = 0, n_candidates: int = N_CANDIDATES) -> np.ndarray:
    """The candidate LHS (of ``n_candidates``) with the largest minimum pairwise distance."""
    designs = [_lhs(d, n, seed, k) for k in range(n_candidates)]
    return max(designs, key=_min_distance)


# ---------------------------------------------------------------------- helpers
def _is_int(n: object) -> bool:
    return isinstance(n, int | np.integer) and not isinstance(n, bool)


def _py(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _lhs(d: int, m: int, seed: int, k: int) -> np.ndarray:
    rng = np.random.default_rng(seed if k == 0 else [seed, k])
    return qmc.LatinHypercube(d, seed=rng).random(m)


def _sobol(d: int, m: int, seed: int) -> np.ndarray:
    u = qmc.Sobol(d, scramble=True, seed=np.random.default_rng(seed)).random_base2(
        max(0, math.ceil(math.log2(m))))
    return u[:m] if len(u) > m else u


def _min_distance(u: np.ndarray) -> float:
    if len(u) < 2:
        return math.inf
    dist, _ = cKDTree(u).query(u, k=2)
    return float(dist[:, 1].min())


def _factor_levels(f: Factor) -> list[Any]:
    if f.levels is not None:
        return list(f.levels)
    if f.kind == "integer" and f.n_levels is None:
        return list(range(int(f.low), int(f.high) + 1))
    vals = np.linspace(f.low, f.high, f.n_levels)
    if f.kind == "integer":
        return sorted({round(float(v)) for v in vals})
    return [float(v) for v in vals]


def _check_factor(name: str, f: Factor, method: str) -> None:
    p = f"factors.{name}"
    if name == "run_id":
        raise ValueError(f"factors: {name!r}: 'run_id' is reserved")
    if f.kind == "categorical":
        if f.digits is not None:
            raise ValueError(f"{p}.digits: {f.digits!r}: only for a continuous factor")
        if not f.levels:
            raise ValueError(f"{p}.levels: {f.levels!r}: a categorical factor needs a non-empty "
                             "list of levels")
        if len(set(map(repr, f.levels))) != len(f.levels):
            raise ValueError(f"{p}.levels: {f.levels!r}: levels must be distinct")
        if f.scale != "linear":
            raise ValueError(f"{p}.scale: {f.scale!r}: not allowed for a categorical factor")
        for key in ("low", "high", "n_levels"):
            if getattr(f, key) is not None:
                raise ValueError(f"{p}.{key}: {getattr(f, key)!r}: not allowed for a "
                                 "categorical factor (use levels)")
        return
    for key in ("low", "high"):
        v = getattr(f, key)
        if v is None or not math.isfinite(v):
            raise ValueError(f"{p}.{key}: {v!r}: a {f.kind} factor needs a finite {key}")
    if f.low >= f.high:
        raise ValueError(f"{p}.low: {f.low!r}: must be < high ({f.high!r})")
    if f.scale == "log" and (f.kind != "continuous" or f.low <= 0.0):
        raise ValueError(f"{p}.scale: 'log': needs a continuous factor with low > 0 "
                         f"(kind {f.kind!r}, low {f.low!r})")
    if f.kind == "integer" and (f.low != int(f.low) or f.high != int(f.high)):
        raise ValueError(f"{p}.low: {f.low!r}: an integer factor needs whole low/high "
                         f"(high = {f.high!r})")
    if f.n_levels is not None and f.n_levels < 2:
        raise ValueError(f"{p}.n_levels: {f.n_levels!r}: must be >= 2")
    if f.levels is not None:
        if not f.levels:
            raise ValueError(f"{p}.levels: []: must be non-empty")
        for v in f.levels:
            if isinstance(v, bool | str) or not f.low <= v <= f.high:
                raise ValueError(f"{p}.levels: {v!r}: levels must be numbers in "
                                 f"[{f.low!r}, {f.high!r}]")
    if f.digits is not None and (f.kind != "continuous" or not 0 <= f.digits <= 12):
        raise ValueError(f"{p}.digits: {f.digits!r}: 0 to 12, for a continuous factor")
    if method == "factorial" and f.kind == "continuous" and f.levels is None \
            and f.n_levels is None:
        raise ValueError(f"{p}: {name!r}: a factorial plan needs levels or n_levels for "
                         "continuous factors")


_ALLOWED = (
    "Expression BoolOp And Or UnaryOp Not USub UAdd Compare Eq NotEq Lt LtE Gt GtE BinOp Add "
    "Sub Mult Div Name Load Constant").split()
_WHAT = "only factor names, numbers, strings, comparisons, and/or/not and + - * / are allowed"


def _compile(expr: str, factors: Mapping[str, Factor], where: str) -> ast.Expression:
    """Parse and type-check a constraint; raises ValueError (one line) when it is not allowed."""
    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError:
        raise ValueError(f"{where}: {expr!r}: not a valid expression; {_WHAT}") from None
    for node in ast.walk(tree):
        if type(node).__name__ not in _ALLOWED:
            raise ValueError(f"{where}: {expr!r}: {type(node).__name__} is not allowed; {_WHAT}")
        if isinstance(node, ast.Name) and node.id not in factors:
            raise ValueError(f"{where}: {expr!r}: {node.id!r} is not a factor; factors are "
                             f"{', '.join(factors)}")
        if isinstance(node, ast.Constant) and not isinstance(node.value, int | float | str):
            raise ValueError(f"{where}: {expr!r}: constant {node.value!r} is not allowed; {_WHAT}")
    if _type(tree.body, factors, expr, where) != "bool":
        raise ValueError(f"{where}: {expr!r}: must be a condition (a comparison or and/or/not)")
    return tree


def _type(node: ast.AST, factors: Mapping[str, Factor], expr: str, where: str) -> str:
    def bad(what: str) -> ValueError:
        return ValueError(f"{where}: {expr!r}: {what}")

    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool):
            return "bool"
        return "str" if isinstance(node.value, str) else "num"
    if isinstance(node, ast.Name):
        f = factors[node.id]
        if f.kind == "categorical":
            return "str" if all(isinstance(v, str) for v in f.levels) else "cat"
        return "num"
    if isinstance(node, ast.BoolOp):
        if any(_type(v, factors, expr, where) != "bool" for v in node.values):
            raise bad("and/or need conditions on both sides")
        return "bool"
    if isinstance(node, ast.UnaryOp):
        t = _type(node.operand, factors, expr, where)
        if isinstance(node.op, ast.Not):
            if t != "bool":
                raise bad("not needs a condition")
            return "bool"
        if t != "num":
            raise bad("unary +/- needs a number")
        return "num"
    if isinstance(node, ast.BinOp):
        if _type(node.left, factors, expr, where) != "num" or \
                _type(node.right, factors, expr, where) != "num":
            raise bad("+ - * / need numbers on both sides")
        return "num"
    if isinstance(node, ast.Compare):
        operands = [node.left, *node.comparators]
        for op, a, b in zip(node.ops, operands[:-1], operands[1:], strict=True):
            ta, tb = _type(a, factors, expr, where), _type(b, factors, expr, where)
            if "bool" in (ta, tb):
                raise bad("cannot compare conditions")
            if "num" in (ta, tb) and ta != tb:
                if "cat" not in (ta, tb):
                    raise bad("compares text with a number")
            if "num" not in (ta, tb) and not isinstance(op, ast.Eq | ast.NotEq):
                raise bad("text compares only with == or !=")
            for x, y in ((a, b), (b, a)):
                if isinstance(x, ast.Name) and isinstance(y, ast.Constant) and \
                        factors[x.id].kind == "categorical" and y.value not in factors[x.id].levels:
                    raise bad(f"{y.value!r} is not a level of {x.id!r} "
                              f"(levels: {factors[x.id].levels!r})")
        return "bool"
    raise bad(f"{type(node).__name__} is not allowed; {_WHAT}")  # pragma: no cover


_BIN = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.true_divide}
_CMP = {ast.Eq: np.equal, ast.NotEq: np.not_equal, ast.Lt: np.less, ast.LtE: np.less_equal,
        ast.Gt: np.greater, ast.GtE: np.greater_equal}


def _eval(node: ast.AST, cols: Mapping[str, np.ndarray]) -> Any:
    if isinstance(node, ast.Expression):
        return _eval(node.body, cols)
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        return cols[node.id]
    if isinstance(node, ast.BoolOp):
        fn = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
        vals = [_eval(v, cols) for v in node.values]
        out = vals[0]
        for v in vals[1:]:
            out = fn(out, v)
        return out
    if isinstance(node, ast.UnaryOp):
        v = _eval(node.operand, cols)
        if isinstance(node.op, ast.Not):
            return np.logical_not(v)
        return np.negative(v) if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.BinOp):
        return _BIN[type(node.op)](_eval(node.left, cols), _eval(node.right, cols))
    if isinstance(node, ast.Compare):
        operands = [_eval(x, cols) for x in [node.left, *node.comparators]]
        out = True
        for op, a, b in zip(node.ops, operands[:-1], operands[1:], strict=True):
            out = np.logical_and(out, _CMP[type(op)](a, b))
        return out
    raise PlanError(f"constraint: {ast.dump(node)!r}: not allowed")  # pragma: no cover


def _one_line(e: ValidationError) -> str:
    err = e.errors()[0]
    loc = err["loc"]
    if err["type"] == "value_error":
        return str(err["ctx"]["error"])
    where = ""
    for part in loc:
        where += f"[{part}]" if isinstance(part, int) else (f".{part}" if where else str(part))
    where = where or "plan"
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        model = (Factor if len(loc) == 3 and loc[0] == "factors" else
                 Constraint if len(loc) == 3 and loc[0] == "constraints" else
                 LoadLimit if len(loc) == 3 and loc[0] == "load_limits" else PlanSpec)
        msg = f"unknown key; allowed keys are {', '.join(model.model_fields)}"
    elif err["type"] == "missing":
        return f"{where}: (missing): required"
    return f"{where}: {err.get('input')!r}: {msg}"
