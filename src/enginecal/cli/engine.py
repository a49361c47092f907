"""``enginecal engine show`` and ``enginecal engine check``: inspect and validate engine files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import BaseModel
from rich.console import Console
from rich.table import Table
from rich.text import Text

from enginecal.engines.spec import EngineSpec, load_engine

__all__ = ["app", "engine_app"]

app = typer.Typer()
engine_app = typer.Typer(
    help="Inspect and validate engine description files (TOML).", no_args_is_help=True
)
app.add_typer(engine_app, name="engine")

_EnginePath = Annotated[
    Path | None,
    typer.Argument(
        help="Engine TOML file; the bundled default engine when omitted.", show_default=False
    ),
]


@engine_app.command("show")
def engine_show(
    path: _EnginePath = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the validated model as JSON.")
    ] = False,
) -> None:
    """Print an engine spec: one table per section (or JSON with --json)."""
    spec = load_engine(path)
    if as_json:
        typer.echo(spec.model_dump_json(indent=2))
        return
    _print_spec_tables(spec, Console())


@engine_app.command("check")
def engine_check(
    path: Annotated[Path, typer.Argument(help="Engine TOML file to validate.")],
) -> None:
    """Validate an engine file: prints `ok: <name> (<hash>)`, or every error and exits 2."""
    spec = load_engine(path)
    typer.echo(f"ok: {spec.name} ({spec.spec_hash()[:12]})")


def _sections(model: BaseModel, prefix: str = "") -> list[tuple[str, BaseModel]]:
    """(TOML section name, section model) for every section of a spec, depth first."""
    out: list[tuple[str, BaseModel]] = []
    for name in type(model).model_fields:
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            full = f"{prefix}{name}"
            if "sources" in type(value).model_fields:
                out.append((full, value))
            out.extend(_sections(value, f"{full}."))
    return out


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, tuple):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return "-" if value is None else str(value)


def _derived(section: BaseModel) -> list[tuple[str, Any]]:
    """Public properties of a section (SI values and derived quantities), by name."""
    out = []
    for cls in type(section).__mro__:
        for name, attr in vars(cls).items():
            if isinstance(attr, property) and not name.startswith(("_", "model_")):
                out.append((name, getattr(section, name)))
        if cls is BaseModel:
            break
    return sorted(set(out), key=lambda item: item[0])


def _print_spec_tables(spec: EngineSpec, console: Console) -> None:
    console.print(f"[bold]{spec.name}[/bold]  (spec hash {spec.spec_hash()[:12]})", markup=True)
    if spec.description:
        console.print(spec.description, markup=False, highlight=False)
    for name, section in _sections(spec):
        table = Table(title=Text(f"[{name}]", style="bold"), title_justify="left")
        table.add_column("key", no_wrap=True)
        table.add_column("value")
        table.add_column("unit", no_wrap=True)
        table.add_column("source")
        sources = getattr(section, "sources", None) or {}
        for field, info in type(section).model_fields.items():
            if field == "sources" or isinstance(getattr(section, field), BaseModel):
                continue
            extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
            table.add_row(
                field,
                _text(getattr(section, field)),
                str(extra.get("unit", "")),
                sources.get(field, ""),
            )
        console.print(table, markup=False)
        derived = [(k, v) for k, v in _derived(section) if not callable(v)]
        if derived:
            dtable = Table(title=Text(f"[{name}] derived values (SI)"), title_justify="left")
            dtable.add_column("property", no_wrap=True)
            dtable.add_column("value")
            for key, value in derived:
                dtable.add_row(key, _text(value))
            console.print(dtable, markup=False)
    console.print(f"valve overlap at event lift: {spec.valves.overlap_deg:g} deg CA")
