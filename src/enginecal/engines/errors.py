"""Errors of engine descriptions: one line per problem, ``<field.path>: <value>: <allowed>``.

:class:`EngineSpecError` is an :class:`enginecal.errors.EnginecalError` (hence a ``ValueError``)
whose ``lines`` hold one problem each. Validators inside the section models raise
:class:`SpecIssues` (a bundle of :class:`Issue`); :func:`validation_error_lines` turns a pydantic
``ValidationError`` into the lines, naming the field path, the value the user gave (shortened
to one line) and what the field accepts, with its unit.

>>> err = EngineSpecError(["geometry.bore_mm: -87.5: must be > 0 [mm]"])
>>> err.field, err.value, err.allowed
('geometry.bore_mm', '-87.5', 'must be > 0 [mm]')
>>> isinstance(err, ValueError)
True
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin

import annotated_types
from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from enginecal.errors import EnginecalError

__all__ = [
    "EngineSpecError",
    "Issue",
    "SpecIssues",
    "issue",
    "num_text",
    "raise_if",
    "validation_error_lines",
    "value_text",
]

_LINE_LIMIT = 2000
"""Longest error line kept (the unknown-key line lists every allowed key of a section)."""


def _clean(line: str) -> str:
    """One line: control characters (newlines included) become spaces, length capped."""
    text = "".join(ch if ch.isprintable() else " " for ch in str(line))
    return text if len(text) <= _LINE_LIMIT else text[: _LINE_LIMIT - 1] + "…"


class EngineSpecError(EnginecalError):
    """Invalid engine description. ``lines``: one ``<path>: <value>: <allowed>`` per problem.

    Parameters
    ----------
    lines : sequence of str
        The problems, one line each (newlines inside a line become spaces).
    path : path-like, optional
        The engine file the problems were found in.

    ``field`` / ``value`` / ``allowed`` are those of the first line (as for every
    :class:`~enginecal.errors.EnginecalError`).
    """

    def __init__(self, lines: Sequence[str], path: str | os.PathLike[str] | None = None):
        self.lines = [_clean(line) for line in lines] or ["engine: invalid"]
        field, _, rest = self.lines[0].partition(": ")
        value, _, allowed = rest.partition(": ")
        self.field, self.value, self.allowed = field, value, allowed
        self.path = None if path is None else Path(path)
        ValueError.__init__(self, "\n".join(self.lines))


# ---------------------------------------------------------------------------------------------
# Issues raised by validators
# ---------------------------------------------------------------------------------------------


def num_text(x: Any) -> str:
    """Short text for a number in a message: 0 for 0.0, 1.2 for 1.2, otherwise repr.

    >>> num_text(34.0), num_text(0.2426), num_text(float("inf"))
    ('34', '0.2426', 'inf')
    """
    if isinstance(x, float) and math.isfinite(x) and x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def value_text(value: Any, max_len: int = 72) -> str:
    """repr() of a user value, shortened for long arrays and strings so an error stays one line.

    >>> value_text([0.0, 0.2, 0.4])
    '[0.0, 0.2, 0.4] (3 values)'
    >>> len(value_text("x" * 100_000)) <= 72
    True
    """
    if isinstance(value, (list, tuple)):
        parts: list[str] = []
        size = 1
        for v in value:  # stop early: a million-entry array must not build a huge string
            parts.append(repr(v) if isinstance(v, (int, float)) else value_text(v, max_len))
            size += len(parts[-1]) + 2
            if size > max_len:
                break
        complete = len(parts) == len(value)
        text = "[" + ", ".join(parts) + ("]" if complete else "")
        if len(text) > max_len or not complete:
            head = text[: max_len - 5]
            cut = head.rfind(", ")  # end on a complete item
            text = (head[:cut] if cut > 0 else head.rstrip(", ")) + ", ...]"
        return f"{text} ({len(value)} value{'' if len(value) == 1 else 's'})"
    if isinstance(value, str) and len(value) > 4 * max_len:
        value = value[: 4 * max_len]  # repr of the head only (a 100 kB name stays cheap)
        text = repr(value)[: max_len - 3] + "..."
    else:
        try:
            text = repr(value)
        except ValueError:  # an int beyond Python's 4300-digit str limit
            text = f"<integer of about {value.bit_length() * 0.30103:.0f} digits>"
    if len(text) > max_len:
        text = text[: max_len - 3] + "..."
    return _clean(text)


@dataclass(frozen=True)
class Issue:
    """One cross-field problem: ``field`` relative to the model that found it."""

    field: str
    value: str
    allowed: str


class SpecIssues(ValueError):
    """Raised inside validators; carries one or more field-level issues for the formatter."""

    def __init__(self, issues: Sequence[Issue]):
        self.issues = list(issues)
        super().__init__("; ".join(f"{i.field}: {i.value}: {i.allowed}" for i in self.issues))


def issue(field: str, value: Any, allowed: str, unit: str = "") -> Issue:
    """An :class:`Issue` with the value shown as :func:`value_text` and the unit appended."""
    return Issue(field, value_text(value), f"{allowed} [{unit}]" if unit else allowed)


def raise_if(issues: Sequence[Issue]) -> None:
    """Raise :class:`SpecIssues` when there is at least one issue."""
    if issues:
        raise SpecIssues(issues)


# ---------------------------------------------------------------------------------------------
# pydantic ValidationError -> one line per problem
# ---------------------------------------------------------------------------------------------


def unit_of(info: FieldInfo | None) -> str:
    """The unit recorded on a field by ``spec_field`` ('' when none)."""
    extra = info.json_schema_extra if info is not None else None
    if isinstance(extra, dict):
        unit = extra.get("unit", "")
        return str(unit) if unit else ""
    return ""


def _loc_text(loc: Sequence[str | int]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part:
            out += f".{part}" if out else str(part)
    return out or "(engine)"


def _join_path(base: str, rel: str) -> str:
    if not rel:
        return base or "(engine)"
    if not base:
        return rel
    return f"{base}{rel}" if rel.startswith("[") else f"{base}.{rel}"


def _strip_annotated(tp: Any) -> Any:
    while get_origin(tp) is Annotated:
        tp = get_args(tp)[0]
    return tp


def _model_of(tp: Any) -> type[BaseModel] | None:
    tp = _strip_annotated(tp)
    for cand in (tp, *get_args(tp)):
        cand = _strip_annotated(cand)
        if isinstance(cand, type) and issubclass(cand, BaseModel):
            return cand
    return None


def _model_at(root: type[BaseModel], loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The model class at a location (``root`` for ()), None where loc leaves the schema."""
    model: type[BaseModel] | None = root
    for part in loc:
        if isinstance(part, int):
            continue
        if model is None or part not in model.model_fields:
            return None
        model = _model_of(model.model_fields[part].annotation)
    return model


def _field_info(root: type[BaseModel], loc: Sequence[str | int]) -> FieldInfo | None:
    """FieldInfo of the last named field in loc (array indices are skipped), or None."""
    names = [p for p in loc if isinstance(p, str)]
    if not names:
        return None
    owner = _model_at(root, names[:-1])
    if owner is None:
        return None
    return owner.model_fields.get(names[-1])


def _range_text(info: FieldInfo | None) -> str:
    if info is None:
        return ""
    lower = upper = ""
    for m in info.metadata:
        if isinstance(m, annotated_types.Gt):
            lower = f"> {num_text(m.gt)}"
        elif isinstance(m, annotated_types.Ge):
            lower = f">= {num_text(m.ge)}"
        elif isinstance(m, annotated_types.Lt):
            upper = f"< {num_text(m.lt)}"
        elif isinstance(m, annotated_types.Le):
            upper = f"<= {num_text(m.le)}"
    return " and ".join(t for t in (lower, upper) if t)


def _with_unit(text: str, info: FieldInfo | None) -> str:
    unit = unit_of(info)
    return f"{text} [{unit}]" if unit else text


def _expected_text(info: FieldInfo | None) -> str:
    """What a field accepts, e.g. 'a number > 0 [mm]', "one of 'flat', 'dome'"."""
    if info is None:
        return "a value"
    tp = _strip_annotated(info.annotation)
    args = [a for a in get_args(tp) if a is not type(None)]
    if get_origin(tp) is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if _model_of(tp) is not None:
        return "a table"
    if tp is float:
        base = "a number"
    elif tp is int:
        base = "an integer"
    elif tp is str:
        base = "a string"
    elif tp is dict or get_origin(tp) is dict:
        base = "a table of notes"
    elif get_origin(tp) is tuple or any(get_origin(_strip_annotated(a)) is tuple for a in args):
        base = "an array of numbers"
    else:
        base = "a value"
    rng = _range_text(info)
    return _with_unit(f"{base} {rng}" if rng else base, info)


def _length_limits(info: FieldInfo | None) -> tuple[int | None, int | None]:
    """(min_length, max_length) of an array field (None where unconstrained)."""
    n_min = n_max = None
    for m in info.metadata if info is not None else []:
        if isinstance(m, annotated_types.MinLen):
            n_min = m.min_length
        elif isinstance(m, annotated_types.MaxLen):
            n_max = m.max_length
    return n_min, n_max


_NUMBER_TYPES = {"float_type", "float_parsing", "bool_type"}
_INT_TYPES = {"int_type", "int_parsing", "int_from_float"}
_RANGE_TYPES = {"greater_than", "greater_than_equal", "less_than", "less_than_equal"}


def _error_line(root: type[BaseModel], err: Mapping[str, Any]) -> list[str]:
    loc: tuple[str | int, ...] = tuple(err["loc"])
    kind: str = err["type"]
    ctx: Mapping[str, Any] = err.get("ctx") or {}
    path = _loc_text(loc)
    value = err.get("input")
    info = _field_info(root, loc)
    exc = ctx.get("error")
    if isinstance(exc, SpecIssues):
        return [
            f"{_join_path(path if loc else '', i.field)}: {i.value}: {i.allowed}"
            for i in exc.issues
        ]
    vtext = value_text(value)
    is_item = bool(loc) and isinstance(loc[-1], int)
    if kind == "extra_forbidden":
        parent = _model_at(root, loc[:-1])
        allowed = ", ".join(parent.model_fields) if parent is not None else "(see the schema)"
        return [f"{path}: unknown key: allowed keys are {allowed}"]
    if kind == "missing":
        return [f"{path}: missing: required, {_expected_text(info)}"]
    if kind in _NUMBER_TYPES:
        return [f"{path}: {vtext}: must be a number"]
    if kind in _INT_TYPES:
        return [f"{path}: {vtext}: must be an integer"]
    if kind == "finite_number":
        return [f"{path}: {vtext}: must be a finite number"]
    if kind in _RANGE_TYPES:
        rng = _range_text(info) if not is_item else ""
        if not rng:
            rng = {
                "greater_than": "> {gt}",
                "greater_than_equal": ">= {ge}",
                "less_than": "< {lt}",
                "less_than_equal": "<= {le}",
            }[kind].format(**{k: num_text(v) for k, v in ctx.items()})
        return [f"{path}: {vtext}: {_with_unit('must be ' + rng, info)}"]
    if kind == "literal_error":
        return [f"{path}: {vtext}: must be one of {ctx.get('expected', '')}"]
    if kind == "string_type":
        return [f"{path}: {vtext}: must be a string"]
    if kind == "string_too_long":
        return [f"{path}: {vtext}: must be at most {ctx.get('max_length')} characters"]
    if kind in {"tuple_type", "list_type"}:
        return [f"{path}: {vtext}: must be an array (TOML [...])"]
    if kind in {"too_short", "too_long"}:
        n_min, n_max = _length_limits(info)
        if n_min is not None and n_min == n_max:
            need = f"must have exactly {n_min} values"
        elif n_min is not None and n_max is not None:
            need = f"must have {n_min} to {n_max} values"
        elif n_min is not None:
            need = f"must have at least {n_min} values"
        else:
            need = f"must have at most {n_max} values"
        return [f"{path}: {vtext}: {need}"]
    if kind in {"model_type", "model_attributes_type", "dict_type"}:
        what = "a table of notes" if loc and loc[-1] == "sources" else "a table"
        return [f"{path}: {vtext}: must be {what} (TOML [section] or {{...}})"]
    msg = str(err.get("msg", "invalid value")).removeprefix("Value error, ")
    return [f"{path}: {vtext}: {msg}"]


def validation_error_lines(err: ValidationError, root: type[BaseModel]) -> list[str]:
    """One line per problem of a pydantic error raised while validating ``root``.

    Each line is ``<dotted.field.path>: <value repr>: <what is allowed>``, e.g.
    ``geometry.bore_mm: -87.5: must be > 0 [mm]``,
    ``chamber.colour: unknown key: allowed keys are head, ...``,
    ``geometry.stroke_mm: 'abc': must be a number``.
    """
    lines: list[str] = []
    for e in err.errors(include_url=False):
        lines.extend(_error_line(root, e))
    return lines
