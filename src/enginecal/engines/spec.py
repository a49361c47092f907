"""EngineSpec: the validated description of one engine — the facade of ``enginecal.engines``.

An engine is described by a TOML file whose tables mirror the section models
(``[geometry]``, ``[chamber]``, ``[valves.intake]``, ``[valves.exhaust]``, ``[intake]``,
``[exhaust]``, ``[fuel]``, ``[heat_transfer]``, ``[friction]``, ``[combustion]``,
``[variability]``). TOML values carry the unit in their name (``bore_mm``,
``plenum_volume_l``, ``wall_temperature_k``); every section offers SI attributes for solvers
(``spec.geometry.bore_m`` [m], ``spec.intake.plenum_volume_m3`` [m³]).

The code lives in three modules, re-exported here so ``from enginecal.engines.spec import ...``
keeps working:

* :mod:`enginecal.engines.sections` — the pydantic models (one per TOML table) and their
  checks; :mod:`enginecal.engines.fields` — their building blocks (strict types, ``spec_field``
  with unit and plausible range, the ``converted`` SI descriptor, the base models);
* :mod:`enginecal.engines.errors` — :class:`EngineSpecError` and the one-line formatting;
* :mod:`enginecal.engines.loader` — :func:`load_engine`, :func:`engine_from_dict`, the bundled
  default engine.

Rules enforced (the one validation layer for engine data):

* unknown keys are errors (``extra="forbid"``), numbers are strict (a string where a number
  belongs is an error, never coerced; an integer where a float belongs is accepted), NaN and
  infinity are refused, strings and tables have length caps;
* every number has a physical range and, where it matters, a plausible range for car,
  motorcycle and small industrial SI engines; cross-field checks (lift below the valve
  diameter, tables of equal length with a strictly increasing abscissa, a firing order that is
  a permutation of the cylinders, centreline limits ordered and containing the default, ...);
* each section may carry ``sources = {field: "note"}`` whose keys must be fields of that
  section, so every value can say where it comes from.

Bad input raises :class:`EngineSpecError` (an :class:`enginecal.errors.EnginecalError`, hence a
``ValueError``) with one line per problem, ``<dotted.field.path>: <value>: <what is allowed>``.

Crank-angle conventions (docs/conventions.md): θ = 0 at firing TDC of cylinder 1, cycle
0..720 deg, gas-exchange TDC at 360 deg. ``icl_atdc`` is the intake lobe centreline in deg
after gas-exchange TDC, ``ecl_btdc`` the exhaust lobe centreline in deg before it.

>>> spec = load_engine()
>>> spec.updated({"geometry.bore_mm": 10_000.0})
Traceback (most recent call last):
...
enginecal.engines.errors.EngineSpecError: geometry.bore_mm: 10000.0: must be >= 25 and <= 200, \
plausible for car, motorcycle and small industrial SI engines (tool engines ~35 mm to large gas \
engines ~200 mm) [mm]
"""

from __future__ import annotations

from enginecal.constants import M3_PER_L as _L
from enginecal.constants import M_PER_MM as _MM
from enginecal.constants import PA_PER_KPA as _KPA
from enginecal.engines.errors import EngineSpecError
from enginecal.engines.errors import Issue as _Issue
from enginecal.engines.errors import SpecIssues as _SpecIssues
from enginecal.engines.errors import issue as _issue
from enginecal.engines.errors import num_text as _num_text
from enginecal.engines.errors import raise_if as _raise_if
from enginecal.engines.errors import unit_of as _unit_of
from enginecal.engines.errors import value_text as _value_text
from enginecal.engines.fields import FloatArray, IntArray, converted, spec_field
from enginecal.engines.fields import Section as _Section
from enginecal.engines.fields import SourcedSection as _SourcedSection
from enginecal.engines.fields import canonical_json as _canonical_json
from enginecal.engines.fields import check_same_length as _check_same_length
from enginecal.engines.fields import check_strictly_increasing as _check_strictly_increasing
from enginecal.engines.fields import interp as _interp
from enginecal.engines.fields import spec_field as _field
from enginecal.engines.loader import (
    DEFAULT_ENGINE_FILE,
    default_engine_text,
    engine_from_dict,
    format_validation_error,
    load_engine,
)
from enginecal.engines.sections import (
    Chamber,
    Combustion,
    EngineSpec,
    Exhaust,
    ExhaustValves,
    Friction,
    Fuel,
    Geometry,
    HeatTransfer,
    Intake,
    IntakeValves,
    Valves,
    Variability,
)

__all__ = [
    "DEFAULT_ENGINE_FILE",
    "Chamber",
    "Combustion",
    "EngineSpec",
    "EngineSpecError",
    "Exhaust",
    "ExhaustValves",
    "FloatArray",
    "Friction",
    "Fuel",
    "Geometry",
    "HeatTransfer",
    "IntArray",
    "Intake",
    "IntakeValves",
    "Valves",
    "Variability",
    "converted",
    "default_engine_text",
    "engine_from_dict",
    "format_validation_error",
    "load_engine",
    "spec_field",
]

# Names of the single-module version kept for code written against it (e.g. new sections).
_COMPAT = (
    _L,
    _MM,
    _KPA,
    _Issue,
    _SpecIssues,
    _issue,
    _num_text,
    _raise_if,
    _unit_of,
    _value_text,
    _Section,
    _SourcedSection,
    _canonical_json,
    _check_same_length,
    _check_strictly_increasing,
    _interp,
    _field,
)
