"""Run kinds of the DoE campaigns: how one plan row becomes one run and one flat row of outputs.

A plan names its run kind (``kind = "point"`` by default, ``"testcell"``, and the kinds later
stages register: transient manoeuvres, model identification). Every kind is a :class:`Runner`
in one registry, and :func:`enginecal.doe.campaign.run_campaign` gives every kind the same
machinery: the crash-safe SQLite store, kill/resume, the local process pool, Dask scale-out,
the progress bar and the per-run timeout.

A runner is four functions and two settings:

``setup(spec) -> context``
    Runs once per worker process (builds the engine model: flame tables, 1-D network). The
    context is passed to every ``run`` call of that worker.
``run(context, row, warm) -> RunResult | Mapping``
    One run: ``row`` is the plan row (a dict of plain Python values, ``run_id`` included);
    ``warm`` the warm start of the nearest finished run (None when the kind has
    ``warm_start=False`` or nothing is finished yet). Returns the flat outputs (str → number,
    text or bool), optionally with a warm start for later runs (:class:`RunResult`). Raising
    any ``Exception`` records the run as ``failed`` with the one-line reason; the campaign
    goes on.
``prepare(rows, spec, options) -> rows`` (optional)
    Runs once in the main process before any run, on the pending rows: e.g. the ``point``
    kind turns ``load_fraction`` into ``bmep_kpa`` from a full-load curve. ``options`` is the
    dict of campaign options (``full_load_bmep``).
``check(row, spec)`` (optional)
    Validates one row in the main process before any work; raising
    :class:`~enginecal.errors.EnginecalError` fails the whole campaign up front (a plan that
    cannot run is refused before the first engine build).
``default_timeout_s``
    The per-run wall-clock limit [s] when the campaign gives none (``None``: no limit).
``warm_start``
    Whether runs take the warm start of the nearest finished run.

Registering a kind (the next stages do this in their own modules)::

    from enginecal.doe.runners import RunResult, register_runner

    def _run_manoeuvre(engine, row, warm):
        ...
        return RunResult({"torque_rise_time_s": t, ...})

    register_runner("transient", _run_manoeuvre, default_timeout_s=1800.0,
                    description="throttle tip-in manoeuvre")

Worker processes look a runner up by name; they import the module that registered it
(``Runner.module``, the module of ``run``) first, so a kind registered at import time of an
importable module works with every start method and on Dask workers.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from enginecal.errors import bad

__all__ = [
    "DEFAULT_KIND",
    "RunResult",
    "Runner",
    "build_engine",
    "check_cams",
    "get_runner",
    "register_runner",
    "runner_names",
]

DEFAULT_KIND = "point"
"""The run kind of a plan that names none."""


@dataclass
class RunResult:
    """What one run returns: flat ``outputs`` and an optional ``warm_start`` for later runs."""

    outputs: dict[str, Any]
    warm_start: Any = None


@dataclass(frozen=True)
class Runner:
    """One run kind (see the module docstring for the contract of each function)."""

    name: str
    run: Callable[[Any, dict, Any], RunResult | Mapping[str, Any]]
    setup: Callable[[Any], Any]
    prepare: Callable[[list[dict], Any, dict], list[dict]] | None = None
    check: Callable[[dict, Any], None] | None = None
    default_timeout_s: float | None = None
    warm_start: bool = False
    description: str = ""
    module: str = field(default="", compare=False)


_REGISTRY: dict[str, Runner] = {}


def build_engine(spec):
    """The default ``setup``: the high-fidelity engine model of ``spec`` (built once per
    worker process)."""
    from enginecal.sim.engine import Engine

    return Engine(spec)


def register_runner(name: str, run: Callable[[Any, dict, Any], RunResult | Mapping[str, Any]],
                    *, setup: Callable[[Any], Any] = build_engine,
                    prepare: Callable[[list[dict], Any, dict], list[dict]] | None = None,
                    check: Callable[[dict, Any], None] | None = None,
                    default_timeout_s: float | None = None, warm_start: bool = False,
                    description: str = "", replace: bool = False) -> Runner:
    """Register a run kind under ``name`` and return its :class:`Runner`.

    Parameters
    ----------
    name : str
        The plan's ``kind`` value (lower case letters, digits, ``_``).
    run, setup, prepare, check
        See the module docstring. ``run`` and ``setup`` must be module-level functions (they
        are looked up by name in worker processes).
    default_timeout_s : float, optional
        Per-run limit [s] when the campaign gives none; None for no limit.
    warm_start : bool
        Runs take the warm start of the nearest finished run.
    replace : bool
        Allow re-registering an existing name (otherwise a one-line error).
    """
    if not isinstance(name, str) or not name or not all(c.isalnum() or c == "_" for c in name) \
            or name != name.lower():
        raise bad("kind", repr(name), "a lower-case name of letters, digits and _")
    if name in _REGISTRY and not replace and _REGISTRY[name].run is not run:
        raise bad("kind", repr(name), "already registered (pass replace=True)")
    if default_timeout_s is not None and not (math.isfinite(default_timeout_s)
                                              and default_timeout_s > 0):
        raise bad("default_timeout_s", f"{default_timeout_s!r}", "a finite number > 0 or None")
    runner = Runner(name=name, run=run, setup=setup, prepare=prepare, check=check,
                    default_timeout_s=default_timeout_s, warm_start=warm_start,
                    description=description, module=getattr(run, "__module__", "") or "")
    _REGISTRY[name] = runner
    return runner


def runner_names() -> tuple[str, ...]:
    """The registered run kinds, in registration order."""
    return tuple(_REGISTRY)


def get_runner(name: str, module: str | None = None) -> Runner:
    """The runner registered as ``name`` (importing ``module`` first when given, as worker
    processes do); an unknown kind is a one-line error."""
    if name not in _REGISTRY and module:
        importlib.import_module(module)
    try:
        return _REGISTRY[name]
    except KeyError:
        raise bad("kind", repr(name), "run kinds are " + ", ".join(_REGISTRY)) from None


# =============================================================================================
# Bundled kinds
# =============================================================================================

_POINT_EXTRA = ("spark_btdc", "throttle_dia_cm")


def operating_point_from_row(row: Mapping[str, Any]):
    """The OperatingPoint of a plan row (plan bookkeeping columns are ignored)."""
    from enginecal.sim.operating_point import OperatingPoint

    fields = set(OperatingPoint.model_fields)
    kw = {k: v for k, v in row.items() if k in fields and v is not None}
    if isinstance(kw.get("spark_btdc"), int):
        kw["spark_btdc"] = float(kw["spark_btdc"])
    return OperatingPoint(**kw)


def _finite(out: Mapping[str, Any], keys: Sequence[str], what: str) -> None:
    for k in keys:
        v = out.get(k)
        if v is None or not math.isfinite(float(v)):
            raise FloatingPointError(f"diverged: non-finite {what}")


WOT_DIA_CM = 4.2
"""The wide-open throttle of the engine model [cm] (the full load of a ``full_load = "row"``
row)."""


ROW_BMEP_TOL = 0.02
"""Placement tolerance of a ``full_load = "row"`` row's BMEP target [-]: the load fraction
places a DoE row, the BMEP the engine reached is the one recorded (``bmep_kpa``, beside
``bmep_target_kpa``); 2 % is above the ~1.5 % by which a light-load point converged to the
cycle tolerance moves with its warm start, so the secant does not chase that noise (a
row's BMEP is never above its ``bmep_max_kpa``)."""


def _run_point(engine, row: dict, warm: Any) -> RunResult:
    """Kind ``point``: one converged operating point (outputs: the operating-point keys plus
    the applied spark and throttle). A row with ``full_load = "row"`` (plan option) is first
    run at WOT at its own cams, spark and CMV (:func:`row_full_load_target`)."""
    from enginecal.sim.engine import run_operating_point
    from enginecal.sim.operating_point import OUTPUT_KEYS

    extra: dict[str, Any] = {}
    if row.get("full_load") == "row":
        sol, extra = row_full_load_target(engine, row, warm)
    else:
        op = operating_point_from_row(row).check_against(engine.spec)
        sol = run_operating_point(engine, op, warm)
    out = {k: sol.outputs[k] for k in OUTPUT_KEYS}
    for k in _POINT_EXTRA:
        out[k] = sol.outputs.get(k)
    out.update(extra)
    _finite(out, ("bmep_kpa", "air_flow_kg_per_h"), "BMEP or air flow")
    return RunResult(out, sol.warm_start)


def row_full_load_target(engine, row: Mapping[str, Any], warm: Any = None,
                         run=None) -> tuple[Any, dict[str, float]]:
    """A ``full_load = "row"`` row: WOT at the row's settings, then its BMEP target.

    The engine is run at wide-open throttle (:data:`WOT_DIA_CM`) at the row's speed, cams,
    spark (a number or ``"mbt"``), CMV and ambient; the target is ``load_fraction ×
    min(WOT BMEP, bmep_max_kpa)`` and the point is solved for it from the WOT run
    (:func:`enginecal.sim.engine.solve_bmep_from_wot`: a choked-orifice first guess and secant
    steps, 2–3 runs where the bracket search took ~10, to within :data:`ROW_BMEP_TOL`). A
    target within the BMEP solver's tolerance of WOT (0.5 %, or 1 kPa) is the WOT run itself
    (a fresh solve could land a cycle-tolerance above or below it).

    Returns the solution and ``{"full_load_bmep_kpa", "bmep_target_kpa"}`` [kPa]. Raises a
    one-line ValueError (the campaign records the row as failed with it) when the target is
    not above the row's ``bmep_min_kpa`` (default 0): the row's WOT BMEP is too low at that
    spark and cams for its load fraction. ``run`` replaces
    :func:`enginecal.sim.engine.run_operating_point` (tests).
    """
    from_wot = run is None  # the engine's own solver from the WOT run (tests pass ``run``)
    if run is None:
        from enginecal.sim.engine import run_operating_point as run
    base = {k: v for k, v in row.items() if k not in ("bmep_kpa", "throttle_dia_cm")}
    wot_op = operating_point_from_row({**base, "throttle_dia_cm": WOT_DIA_CM})
    wot_op.check_against(engine.spec)
    wot = run(engine, wot_op, warm)
    wot_bmep = float(wot.outputs["bmep_kpa"])
    lf = float(row["load_fraction"])
    cap = float(row.get("bmep_max_kpa", math.inf))
    floor = float(row.get("bmep_min_kpa", 0.0))
    if not math.isfinite(wot_bmep):
        raise FloatingPointError("diverged: non-finite BMEP at wide-open throttle")
    ref = min(wot_bmep, cap)
    target = lf * ref
    if not target > floor:
        raise ValueError(
            f"bmep_kpa: {target:.0f}: below the minimum load {floor:g} kPa: load fraction "
            f"{lf:g} of the row's full load {ref:.0f} kPa (WOT at its cams, spark and CMV gives "
            f"{wot_bmep:.0f} kPa at {wot_op.rpm:g} rpm)")
    extra = {"full_load_bmep_kpa": wot_bmep, "bmep_target_kpa": target}
    if wot_bmep - target <= max(0.005 * target, 1.0):
        wot.outputs["throttle_dia_cm"] = WOT_DIA_CM
        return wot, extra
    op = wot_op.model_copy(update={"throttle_dia_cm": None, "bmep_kpa": target})
    if from_wot:
        from enginecal.sim.engine import solve_bmep_from_wot

        return solve_bmep_from_wot(engine, op, wot, WOT_DIA_CM, rel_tol=ROW_BMEP_TOL,
                                   bmep_max_kpa=cap), extra
    return run(engine, op, wot.warm_start), extra


def check_cams(row: Mapping[str, Any], spec) -> None:
    """Refuse a row whose cams lie outside the engine's cam authority (one line)."""
    for key, valve, unit in (("icl_atdc", "intake", "deg ATDC"),
                             ("ecl_btdc", "exhaust", "deg BTDC")):
        v = row.get(key)
        if v is None or isinstance(v, bool | str) or not isinstance(v, int | float):
            continue
        lo, hi = (float(x) for x in getattr(spec.valves, valve).centreline_limits_deg)
        if not lo <= float(v) <= hi:
            raise bad(key, f"{float(v):g} (run {row.get('run_id')})",
                      f"outside the engine's cam authority {lo:g}..{hi:g} {unit} "
                      f"(valves.{valve}.centreline_limits_deg)")


def _check_point(row: dict, spec) -> None:
    check_cams(row, spec)
    basis = row.get("full_load")
    if basis is not None and basis not in ("curve", "row"):
        raise bad("full_load", f"{basis!r} (run {row.get('run_id')})", "'curve' or 'row'")
    if basis == "row" and not isinstance(row.get("load_fraction"), int | float):
        raise bad("load_fraction", f"{row.get('load_fraction')!r} (run {row.get('run_id')})",
                  "a full_load = 'row' row needs a load fraction")


def _prepare_point(rows: list[dict], spec, options: dict) -> list[dict]:
    """Rows with ``load_fraction`` get ``bmep_kpa`` = fraction × full-load BMEP(rpm) (of at most
    the row's ``bmep_max_kpa``); ``full_load = "row"`` rows are left to the run."""
    if not any("load_fraction" in r and r.get("full_load") != "row" for r in rows):
        return rows
    from enginecal.doe.campaign import full_load_bmep_function
    from enginecal.doe.plan import load_fraction_to_bmep

    curve = [i for i, r in enumerate(rows) if r.get("full_load") != "row"]
    rpms = [float(r["rpm"]) for r in options.get("all_rows", rows)]
    fl = options.get("full_load_bmep") or full_load_bmep_function(spec, min(rpms), max(rpms))
    done = load_fraction_to_bmep([rows[i] for i in curve], fl, max_key="bmep_max_kpa")
    out = list(rows)
    for i, r in zip(curve, done, strict=True):
        out[i] = r
    return out


TESTCELL_OUTPUTS = (
    "cov_imep_pct", "imep_mean_kpa", "lnv_imep", "burn_10_90_deg", "burn_10_90_std_deg",
    "dpdtheta_max_bar_per_deg", "spark_btdc", "map_kpa", "bmep_kpa", "throttle_dia_cm",
    "residual_fraction", "overlap_deg", "cycles",
)
"""Outputs of a ``testcell`` run (means over the cycles where a quantity varies per cycle)."""


def overlap_from_cams(spec, icl_atdc: float, ecl_btdc: float) -> float:
    """Valve overlap at event lift [deg CA] at a cam setting: the spec's overlap at the default
    centrelines minus the intake retard and the exhaust advance (negative: a gap)."""
    v = spec.valves
    return float(v.overlap_deg - (icl_atdc - v.intake.default_centreline)
                 - (ecl_btdc - v.exhaust.default_centreline))


def _run_testcell(engine, row: dict, warm: Any) -> RunResult:
    """Kind ``testcell``: ``cycles`` consecutive cycles of the virtual test cell (row columns
    ``cycles``, default 84, and ``cycle_seed``, default 0, besides the operating point)."""
    import numpy as np

    from enginecal.sim.variability import run_test_cell

    op = operating_point_from_row(row).check_against(engine.spec)
    cycles = int(row.get("cycles", 84))
    seed = int(row.get("cycle_seed", 0))
    res = run_test_cell(engine, op, cycles=cycles, seed=seed)
    sm, opr = res.summary, res.operating_point
    dp = np.array([c.get("dpdtheta_max_bar_per_deg", np.nan) for c in res.per_cycle],
                  dtype=float)
    icl, ecl = op.cams(engine.spec)
    out = {
        "cov_imep_pct": float(sm["cov_imep_pct"]),
        "imep_mean_kpa": float(sm["imep_mean_kpa"]),
        "lnv_imep": float(sm["lnv_imep"]),
        "burn_10_90_deg": float(sm["burn_10_90_mean_deg"]),
        "burn_10_90_std_deg": float(sm["burn_10_90_std_deg"]),
        "dpdtheta_max_bar_per_deg": float(np.nanmean(dp)) if np.isfinite(dp).any()
        else math.nan,
        "spark_btdc": float(opr["spark_btdc"]),
        "map_kpa": float(opr["map_kpa"]),
        "bmep_kpa": float(opr["bmep_kpa"]),
        "throttle_dia_cm": float(opr["throttle_dia_cm"] or math.nan),
        "residual_fraction": float(opr["residual_fraction"]),
        "overlap_deg": overlap_from_cams(engine.spec, icl, ecl),
        "cycles": cycles,
    }
    _finite(out, ("imep_mean_kpa",), "mean IMEP")
    return RunResult(out)


def _check_testcell(row: dict, spec) -> None:
    cycles = row.get("cycles", 84)
    if isinstance(cycles, bool) or not isinstance(cycles, int | float) \
            or not math.isfinite(cycles) or cycles != int(cycles) or not 2 <= cycles <= 10_000:
        raise bad("cycles", f"{cycles!r}", "a whole number of cycles, 2 to 10000")


register_runner("point", _run_point, prepare=_prepare_point, check=_check_point,
                default_timeout_s=900.0,
                warm_start=True, description="one converged steady operating point")
register_runner("testcell", _run_testcell, check=_check_testcell, default_timeout_s=3600.0,
                description="N consecutive cycles of the virtual test cell (COV, LNV, burn "
                            "statistics)")
