"""Reading engine descriptions: TOML files, mappings and the bundled default engine.

Every problem — a missing, unreadable, oversized or non-UTF-8 file, a TOML syntax error and
each schema violation — raises :class:`~enginecal.engines.errors.EngineSpecError` with one line
per problem (file problems name the file).

>>> spec = load_engine()                 # the bundled default engine
>>> spec.geometry.bore_mm, round(spec.geometry.bore_m, 6)
(87.5, 0.0875)
>>> engine_from_dict({**spec.model_dump(), "name": ""})
Traceback (most recent call last):
...
enginecal.engines.errors.EngineSpecError: name: '': must be a non-empty string
"""

from __future__ import annotations

import os
import stat
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from enginecal.engines.errors import EngineSpecError, validation_error_lines
from enginecal.engines.sections import EngineSpec
from enginecal.errors import one_line

__all__ = [
    "DEFAULT_ENGINE_FILE",
    "MAX_ENGINE_FILE_BYTES",
    "default_engine_text",
    "engine_from_dict",
    "format_validation_error",
    "load_engine",
]

DEFAULT_ENGINE_FILE = "default_2p4_i4.toml"
"""File name of the bundled default engine in ``enginecal/engines/data``."""

MAX_ENGINE_FILE_BYTES = 4 * 1024 * 1024
"""Largest engine file read [bytes]; the bundled one has about 15 kB."""


def format_validation_error(err: ValidationError) -> list[str]:
    """One line per problem of an :class:`EngineSpec` validation error.

    ``<dotted.field.path>: <value repr>: <what is allowed>``, e.g.
    ``geometry.bore_mm: -87.5: must be > 0 [mm]``,
    ``chamber.colour: unknown key: allowed keys are head, ...``,
    ``geometry.stroke_mm: 'abc': must be a number``.
    """
    return validation_error_lines(err, EngineSpec)


def engine_from_dict(d: Mapping[str, Any]) -> EngineSpec:
    """Validate a mapping (as read from TOML) into an :class:`EngineSpec`.

    Raises :class:`EngineSpecError` with one line per problem.
    """
    if not isinstance(d, Mapping):
        raise EngineSpecError([f"(engine): {one_line(repr(d), 80)}: must be a table"])
    try:
        return EngineSpec.model_validate(d)
    except ValidationError as err:
        raise EngineSpecError(format_validation_error(err)) from err


def default_engine_text() -> str:
    """TOML text of the bundled default engine (the dissertation's 2.4 L I4)."""
    return (resources.files("enginecal.engines") / "data" / DEFAULT_ENGINE_FILE).read_text(
        encoding="utf-8"
    )


def _label(path: str | os.PathLike[str]) -> str:
    """The file name as shown in messages (a very long path is shortened in the middle)."""
    text = str(Path(path))
    return text if len(text) <= 240 else text[:120] + "…" + text[-119:]


def _read_text(p: Path) -> str:
    label = _label(p)
    try:
        st = p.stat()
        size = st.st_size
        if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):  # a FIFO would block
            raise EngineSpecError(
                [f"{label}: not a regular file: an engine TOML file is needed"], path=p
            )
        if stat.S_ISREG(st.st_mode) and size > MAX_ENGINE_FILE_BYTES:
            raise EngineSpecError(
                [
                    f"{label}: {size} bytes: an engine file must be at most "
                    f"{MAX_ENGINE_FILE_BYTES} bytes"
                ],
                path=p,
            )
        return p.read_bytes().decode("utf-8-sig")  # a BOM (Windows editors) is dropped
    except EngineSpecError:
        raise
    except FileNotFoundError:
        raise EngineSpecError([f"{label}: file not found"], path=p) from None
    except UnicodeDecodeError:
        raise EngineSpecError([f"{label}: not UTF-8 text (TOML must be UTF-8)"], path=p) from None
    except OSError as exc:
        raise EngineSpecError([f"{label}: cannot read: {exc.strerror or exc}"], path=p) from None
    except ValueError as exc:  # an embedded NUL character in the path
        raise EngineSpecError([f"{label}: cannot read: {exc}"], path=p) from None


def load_engine(path: str | os.PathLike[str] | None = None) -> EngineSpec:
    """Read and validate an engine TOML file (None = the bundled default engine).

    Parameters
    ----------
    path : path-like, optional
        A UTF-8 TOML file of at most :data:`MAX_ENGINE_FILE_BYTES`; None for the bundled
        default engine.

    Returns
    -------
    EngineSpec
        The validated, immutable engine description.

    Raises
    ------
    EngineSpecError
        A missing or unreadable file, a TOML syntax error and every schema violation
        (one line each; file problems name the file).

    Checked in tests/engines/test_spec.py (the bundled engine's Table 2-1 values, one-line
    errors naming the file) and tests/engines/test_hostile_input.py (binary, truncated, NaN,
    absurd and huge inputs).

    Examples
    --------
    >>> import enginecal as ec
    >>> spec = ec.load_engine()
    >>> spec.geometry.compression_ratio
    9.4
    >>> ec.load_engine("no_such_engine.toml")
    Traceback (most recent call last):
    enginecal.engines.errors.EngineSpecError: no_such_engine.toml: file not found
    """
    if path is None:
        label = f"<bundled {DEFAULT_ENGINE_FILE}>"
        text = default_engine_text()
    else:
        label = _label(path)
        text = _read_text(Path(path))
    if not text.strip():
        raise EngineSpecError(
            [f"{label}: empty file: an engine TOML needs the tables [geometry], [chamber], "
             "[valves.intake], [valves.exhaust], [intake], [exhaust], [fuel], "
             "[heat_transfer], [friction], [combustion], [variability]"], path=path,
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc).replace("\n", " ")
        raise EngineSpecError([f"{label}: invalid TOML: {msg}"], path=path) from None
    except RecursionError:  # pathologically nested arrays/tables
        raise EngineSpecError([f"{label}: invalid TOML: nested too deeply"], path=path) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        msg = str(exc).split(";")[0]
        raise EngineSpecError([f"{label}: invalid TOML: {msg}"], path=path) from None
    try:
        return EngineSpec.model_validate(data)
    except ValidationError as err:
        raise EngineSpecError(format_validation_error(err), path=path) from err
