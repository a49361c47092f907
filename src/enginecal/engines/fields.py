"""Building blocks of the engine-description models: strict types, fields, SI views, base models.

* :func:`spec_field` — a pydantic ``Field`` that records its unit and, optionally, the
  *plausible* range of an SI engine of the toolkit's scope (passenger cars, motorcycles, small
  industrial engines) with the reason; the hard bounds (``gt``, ``le``, ...) say what is
  physically possible at all, the plausible range what such an engine can have.
* :class:`converted` — the one descriptor deriving an SI attribute from a field in the TOML
  unit (``bore_m = converted("bore_mm", M_PER_MM, "m")``) instead of one hand-written property
  per attribute.
* :class:`Section` / :class:`SourcedSection` — strict, closed, immutable base models; the
  latter with the ``sources = {field: "note"}`` table. Every section collects its cross-field
  problems (``_cross_issues``) and the plausibility problems of its fields in one validator,
  so one bad value gives one line.

>>> from enginecal.constants import M_PER_MM
>>> class Pipe(SourcedSection):
...     length_mm: float = spec_field("pipe length", "mm", gt=0, plausible=(1, 10_000, "a pipe"))
...     length_m = converted("length_mm", M_PER_MM, "m")
>>> Pipe(length_mm=450.0).length_m
0.45
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, Strict, field_validator, model_validator

from enginecal.engines.errors import Issue, issue, num_text, raise_if

__all__ = [
    "MAX_ARRAY_LENGTH",
    "MAX_NAME_CHARS",
    "MAX_NOTE_CHARS",
    "MAX_TEXT_CHARS",
    "FloatArray",
    "IntArray",
    "Section",
    "SourcedSection",
    "canonical_json",
    "check_same_length",
    "check_strictly_increasing",
    "converted",
    "interp",
    "spec_field",
]

MAX_NAME_CHARS = 200
"""Longest engine or fuel name [characters] (a 100 kB name is refused, not printed)."""
MAX_TEXT_CHARS = 10_000
"""Longest free-text description [characters]."""
MAX_NOTE_CHARS = 2_000
"""Longest ``sources`` note [characters]."""
MAX_ARRAY_LENGTH = 1_000
"""Longest table (Cd, throttle, lift tables) [entries]; real tables have tens."""

_StrictFloat = Annotated[float, Strict()]
_StrictInt = Annotated[int, Strict()]
# A TOML array arrives as a list; it is stored as an immutable tuple. The container accepts a
# list or a tuple, the items stay strict (no "1.5" -> 1.5 coercion).
FloatArray = Annotated[tuple[_StrictFloat, ...], Strict(False)]
IntArray = Annotated[tuple[_StrictInt, ...], Strict(False)]

SCOPE = "plausible for car, motorcycle and small industrial SI engines"
"""Wording of the plausibility messages."""


def spec_field(
    description: str,
    unit: str = "",
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    default: Any = ...,
    min_length: int | None = None,
    max_length: int | None = None,
    plausible: tuple[float, float, str] | None = None,
) -> Any:
    """A pydantic ``Field`` that records its unit (shown in error messages and tables).

    Parameters
    ----------
    description : str
        What the value is (shown by ``engine show``).
    unit : str
        Unit of the value as written in the TOML (``mm``, ``l``, ``K``); '' if dimensionless.
    gt, ge, lt, le : float, optional
        Hard bounds: outside them the value is physically impossible.
    default : Any
        Default value (``...`` = required).
    min_length, max_length : int, optional
        Length limits of an array or a string.
    plausible : (lo, hi, why), optional
        Closed range ``lo <= value <= hi`` an engine of the toolkit's scope can have, and where
        the range comes from; checked after the hard bounds, one line when outside.
    """
    extra: dict[str, Any] = {}
    if unit:
        extra["unit"] = unit
    if plausible is not None:
        lo, hi, why = plausible
        extra["plausible"] = [float(lo), float(hi)]
        extra["plausible_source"] = why
    return Field(
        default,
        description=description,
        gt=gt,
        ge=ge,
        lt=lt,
        le=le,
        min_length=min_length,
        max_length=max_length,
        json_schema_extra=extra or None,
    )


class converted(property):
    """A read-only attribute in SI units derived from one or more fields in TOML units.

    ``bore_m = converted("bore_mm", M_PER_MM, "m")`` gives ``spec.geometry.bore_m ==
    spec.geometry.bore_mm * M_PER_MM``. A tuple-valued field gives a tuple, a field that is
    None gives None; several source names give a tuple of the converted values.

    Parameters
    ----------
    source : str or tuple of str
        Field name(s) holding the value(s) in the TOML unit.
    factor : float
        SI units per TOML unit (a factor of :mod:`enginecal.constants`, e.g. ``M_PER_MM``).
    unit : str
        The SI unit of the result (for the docstring).
    doc : str, optional
        Docstring; default "``<source>`` in <unit>".
    """

    def __init__(
        self, source: str | tuple[str, ...], factor: float, unit: str, doc: str | None = None
    ):
        self.source = source
        self.factor = factor
        self.unit = unit
        names = (source,) if isinstance(source, str) else tuple(source)
        text = doc or (", ".join(f"``{n}``" for n in names) + f" in SI [{unit}].")

        def one(value: Any) -> Any:
            if value is None:
                return None
            if isinstance(value, tuple):
                return tuple(v * factor for v in value)
            return value * factor

        if isinstance(source, str):

            def fget(obj: Any) -> Any:
                return one(getattr(obj, source))
        else:

            def fget(obj: Any) -> Any:
                return tuple(one(getattr(obj, n)) for n in names)

        super().__init__(fget, doc=text)
        self.__doc__ = text  # a property subclass keeps its class docstring otherwise


def canonical_json(model: BaseModel, omit: Sequence[str] = ()) -> str:
    """Canonical JSON of a validated model (sorted keys, no spaces): the spec-hash input.

    ``omit`` names top-level fields left out of the text.
    """
    data = model.model_dump(mode="json")
    for name in omit:
        data.pop(name, None)
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def interp(x: float, xp: Sequence[float], fp: Sequence[float]) -> float:
    """Linear interpolation in a strictly increasing table, clipped at both ends.

    >>> interp(5.0, (0.0, 10.0), (0.0, 1.0)), interp(20.0, (0.0, 10.0), (0.0, 1.0))
    (0.5, 1.0)
    """
    if x <= xp[0]:
        return float(fp[0])
    if x >= xp[-1]:
        return float(fp[-1])
    for i in range(1, len(xp)):
        if x <= xp[i]:
            w = (x - xp[i - 1]) / (xp[i] - xp[i - 1])
            return float(fp[i - 1] + w * (fp[i] - fp[i - 1]))
    return float(fp[-1])  # unreachable for a valid table


def check_strictly_increasing(name: str, values: Sequence[float]) -> list[Issue]:
    """One issue when ``values`` is not strictly increasing (naming the first bad entry)."""
    for i in range(1, len(values)):
        if not values[i] > values[i - 1]:
            return [
                issue(
                    name,
                    values,
                    f"must be strictly increasing (entry {i} = {num_text(values[i])} "
                    f"is not > entry {i - 1} = {num_text(values[i - 1])})",
                )
            ]
    return []


def check_same_length(name: str, values: Sequence[Any], ref_name: str, n_ref: int) -> list[Issue]:
    """One issue when ``values`` does not have ``n_ref`` entries."""
    if len(values) != n_ref:
        return [issue(name, values, f"must have the same length as {ref_name} ({n_ref} values)")]
    return []


def check_one_line_name(value: str) -> list[Issue]:
    """Issues of a name: blank, or containing control characters (names are one plain line).

    Unicode and characters such as ``[bold]`` are kept as given: a name is plain text, and
    whoever prints it must not interpret it as markup.
    """
    if not value.strip():
        return [issue("", value, "must be a non-empty string")]
    if not value.isprintable():
        return [issue("", value, "must be printable text on one line (no control characters)")]
    return []


class Section(BaseModel):
    """Common configuration of every EngineSpec model (strict, closed, immutable).

    Subclasses return their cross-field problems from :meth:`_cross_issues`; the one
    validator adds the plausibility problems of fields not already reported.
    """

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        frozen=True,
        allow_inf_nan=False,
        validate_default=True,
    )

    def __hash__(self) -> int:  # dict-valued `sources` would make pydantic's default unhashable
        return hash(canonical_json(self))

    def _cross_issues(self) -> list[Issue]:
        """Problems involving several fields (overridden by the sections)."""
        return []

    def _plausible(self, *names: str) -> bool:
        """True when every named field is inside its plausible range (or has none)."""
        fields = type(self).model_fields
        for name in names:
            extra = fields[name].json_schema_extra
            if isinstance(extra, dict) and "plausible" in extra:
                lo, hi = extra["plausible"]
                value = getattr(self, name)
                if value is not None and not lo <= value <= hi:
                    return False
        return True

    def _plausibility_issues(self) -> list[Issue]:
        out = []
        for name, info in type(self).model_fields.items():
            extra = info.json_schema_extra
            if not isinstance(extra, dict) or "plausible" not in extra:
                continue
            value = getattr(self, name)
            lo, hi = extra["plausible"]
            if value is not None and not lo <= value <= hi:
                unit = str(extra.get("unit", ""))
                out.append(
                    issue(
                        name,
                        value,
                        f"must be >= {num_text(lo)} and <= {num_text(hi)}, {SCOPE} "
                        f"({extra['plausible_source']})",
                        unit,
                    )
                )
        return out

    @model_validator(mode="after")
    def _validate_section(self) -> Section:
        issues = self._cross_issues()
        named = {i.field.split("[")[0] for i in issues}
        issues += [i for i in self._plausibility_issues() if i.field not in named]
        raise_if(issues)
        return self


class SourcedSection(Section):
    """A section with an optional ``sources`` table: {field name: where the value comes from}."""

    sources: dict[str, str] | None = Field(
        None,
        description="Provenance note per field of this section (keys must be field names).",
    )

    @field_validator("sources")
    @classmethod
    def _sources_name_fields(cls, value: dict[str, str] | None) -> dict[str, str] | None:
        if value is None:
            return value
        allowed = [name for name in cls.model_fields if name != "sources"]
        issues = []
        for key, note in value.items():
            if key not in allowed:
                issues.append(
                    Issue(
                        key[:80],
                        "unknown key",
                        "sources keys must be fields of this section: " + ", ".join(allowed),
                    )
                )
            elif not note.strip():
                issues.append(issue(key, note, "must be a non-empty note"))
            elif len(note) > MAX_NOTE_CHARS:
                issues.append(issue(key, note, f"must be at most {MAX_NOTE_CHARS} characters"))
        raise_if(issues)
        return value
