"""Options and helpers shared by the ``enginecal`` commands (declared once, reused everywhere).

Option aliases (``Annotated`` types; use them as the parameter annotation, with the default
as the parameter default, e.g. ``engine: EngineOpt = None``):

``EngineOpt``
    ``--engine PATH``: engine TOML file, ``None`` = the bundled default engine.
``JsonOpt``
    ``--json``: print one JSON object (with :func:`emit_json`) instead of tables.
``IclOpt``, ``EclOpt``
    ``--icl-atdc``, ``--ecl-btdc``: cam centrelines [deg], ``None`` = the spec's default.
``CmvOpt``
    ``--cmv``: ``unblocked`` | ``blocked``.

Helpers: :func:`spark_value` (``--spark-btdc`` text → float or ``"mbt"``),
:func:`text_value` (a value for a table cell), :func:`json_scalar` (NumPy scalar → Python,
non-finite → ``None``), :func:`print_point_table` (rows of dicts as one table).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

__all__ = [
    "CmvOpt",
    "EclOpt",
    "EngineOpt",
    "IclOpt",
    "JsonOpt",
    "json_scalar",
    "print_point_table",
    "spark_value",
    "text_value",
]

EngineOpt = Annotated[
    Path | None, typer.Option("--engine", help="Engine TOML file (default: the bundled engine).")
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]
IclOpt = Annotated[
    float | None, typer.Option("--icl-atdc", help="Intake centreline [deg ATDC gas exchange].")
]
EclOpt = Annotated[
    float | None, typer.Option("--ecl-btdc", help="Exhaust centreline [deg BTDC gas exchange].")
]
CmvOpt = Annotated[str, typer.Option("--cmv", help="unblocked | blocked")]


def spark_value(text: str) -> float | str:
    """``--spark-btdc`` text as a number of deg BTDC, or ``"mbt"``."""
    if text.strip().lower() == "mbt":
        return "mbt"
    try:
        return float(text)
    except ValueError:
        raise ValueError(
            f"spark_btdc: {text!r}: must be a number of deg BTDC (0..50) or 'mbt'"
        ) from None


def text_value(v: Any) -> str:
    """A value as the text of a table cell (floats with 4 significant digits)."""
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def json_scalar(v: Any) -> Any:
    """A NumPy scalar as a Python one; a non-finite float as ``None``."""
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def print_point_table(title: str, rows: list[dict[str, Any]], keys: list[str]) -> None:
    """Print rows (dicts) as one table with the columns ``keys``."""
    table = Table(title=title)
    for k in keys:
        table.add_column(k, justify="right")
    for row in rows:
        table.add_row(*(text_value(row.get(k)) for k in keys))
    Console(width=max(Console().width, 160)).print(table)
