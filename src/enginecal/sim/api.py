"""One-call simulation for the public API: ``enginecal.simulate(rpm=2000, bmep_kpa=200)``.

Building an :class:`~enginecal.sim.engine.Engine` (1-D network, flame-front tables, compiled
kernels) takes seconds; :func:`engine_for` keeps one per engine (keyed by its spec hash) so
repeated calls from a notebook or a script pay it once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from enginecal.engines.spec import EngineSpec
    from enginecal.sim.engine import Engine, EngineSolution
    from enginecal.sim.operating_point import OperatingPoint

__all__ = ["engine_for", "simulate"]

_ENGINES: dict[str, Engine] = {}
_MAX_CACHED = 4


def engine_for(spec: EngineSpec | str | None = None) -> Engine:
    """The simulation engine of ``spec`` (an :class:`EngineSpec`, a TOML path, or None for the
    bundled default engine), built once per spec hash and reused.

    Parameters
    ----------
    spec : EngineSpec, path or None
        The engine; a path is read with :func:`enginecal.load_engine` (validated before
        anything is built); None for the bundled 2.4 L I4.

    Returns
    -------
    Engine
        The built :class:`~enginecal.sim.engine.Engine`; the same object for the same spec
        hash (up to four engines are kept, the oldest dropped first).

    Raises
    ------
    EngineSpecError
        A missing, unreadable or invalid engine file (one line per problem).

    The engine it builds is checked in tests/sim/test_engine.py against the textbook ranges of
    docs/physics.md §12.2.

    Examples
    --------
    >>> import enginecal as ec
    >>> ec.engine_for("no_such_engine.toml")
    Traceback (most recent call last):
    enginecal.engines.errors.EngineSpecError: no_such_engine.toml: file not found
    >>> ec.engine_for() is ec.engine_for()  # doctest: +SKIP
    True
    """
    from enginecal.engines.spec import EngineSpec, load_engine
    from enginecal.sim.engine import Engine

    if not isinstance(spec, EngineSpec):
        spec = load_engine(spec)
    key = spec.spec_hash()
    eng = _ENGINES.get(key)
    if eng is None:
        if len(_ENGINES) >= _MAX_CACHED:
            _ENGINES.pop(next(iter(_ENGINES)))
        eng = _ENGINES[key] = Engine(spec)
    return eng


def simulate(point: OperatingPoint | dict[str, Any] | None = None, *,
             engine: Engine | EngineSpec | str | None = None,
             warm_start: dict | None = None, record_traces: bool = False,
             **fields: Any) -> EngineSolution:
    """Simulate one converged steady operating point of the high-fidelity engine.

    Parameters
    ----------
    point : OperatingPoint or dict, optional
        The operating point; or give its fields as keywords (``rpm`` [rev/min],
        ``throttle_dia_cm`` [cm] or ``bmep_kpa`` [kPa], ``icl_atdc`` / ``ecl_btdc`` [deg],
        ``spark_btdc`` [deg BTDC] or ``"mbt"``, ``cmv``, ``p_amb_kpa`` [kPa], ``t_amb_k`` [K],
        ``phi`` [-]).
    engine : Engine, EngineSpec or path, optional
        A built engine, a spec, or an engine TOML; default the bundled engine.
    warm_start : dict, optional
        ``EngineSolution.warm_start`` of a neighbouring point (fewer cycles to converge).
    record_traces : bool
        Keep crank-angle traces of the last cycle in the solution.

    Returns
    -------
    EngineSolution
        ``outputs`` holds the docs/design.md §6.1 keys (``bmep_kpa`` [kPa],
        ``bsfc_g_per_kwh`` [g/kWh], ``residual_fraction`` [-], ...) plus ``spark_btdc``
        [deg BTDC] and ``throttle_dia_cm`` [cm].

    Raises
    ------
    ValueError
        A point out of range (pydantic's ``ValidationError``, naming the field) before any
        engine is built; the one-line errors of :func:`enginecal.run_operating_point`.

    The early refusal is checked in tests/test_public_api.py, the engine's outputs in
    tests/sim/test_engine.py against the textbook ranges of docs/physics.md §12.2.

    Examples
    --------
    >>> import enginecal as ec
    >>> sol = ec.simulate(rpm=2000, throttle_dia_cm=1.6, spark_btdc=25)  # doctest: +SKIP
    >>> round(sol.outputs["bmep_kpa"])  # doctest: +SKIP
    >>> ec.simulate(rpm=90000, throttle_dia_cm=2.0)
    Traceback (most recent call last):
    enginecal.errors.EnginecalError: rpm: 90000: must be <= 7000
    """
    from pydantic import ValidationError

    from enginecal.engines.loader import format_validation_error
    from enginecal.errors import EnginecalError
    from enginecal.sim.engine import Engine, run_operating_point
    from enginecal.sim.operating_point import OperatingPoint

    try:
        if point is None:
            point = OperatingPoint(**fields)
        elif isinstance(point, dict):
            point = OperatingPoint(**{**point, **fields})
        elif fields:
            point = OperatingPoint(**{**point.model_dump(), **fields})
    except ValidationError as exc:  # one line per problem, as everywhere else
        raise EnginecalError.many(format_validation_error(exc)) from None
    eng = engine if isinstance(engine, Engine) else engine_for(engine)
    return run_operating_point(eng, point, warm_start, record_traces=record_traces)
