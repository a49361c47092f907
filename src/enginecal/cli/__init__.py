"""The ``enginecal`` command line (console script ``enginecal = enginecal.cli:main``).

Structure, for adding commands:

* One module per stage (``engine``, ``simulate``, ``analyze``, ``combustion``, ``doe``,
  ``stability``, ``surrogate``, ``sensor``, ``demo``). Each defines ``app = typer.Typer()`` and
  adds its commands to it: top-level commands with ``@app.command("name")``, a command group as
  a sub-app (``group_app = typer.Typer(...)``; ``app.add_typer(group_app, name="group")``).
  This package merges every stage's ``app`` into the root :data:`app`.
* Shared options (``--engine``, ``--json``, the operating point) and output helpers live in
  :mod:`enginecal.cli._common`; reuse them instead of declaring an option again.
* Imports at the top of each module; heavy ones (the simulator, numba, matplotlib) inside
  command bodies, so that ``enginecal --help`` stays fast.
* Commands contain no error handling for bad user input: they raise ``ValueError``
  (:class:`~enginecal.errors.EnginecalError`, :class:`~enginecal.engines.spec.EngineSpecError`,
  pydantic ``ValidationError`` or a plain ``ValueError`` whose message is
  ``<field>: <value>: <what is allowed>``). :func:`main` prints each message line as
  ``error: <line>`` on stderr and exits with code 2, without a traceback.
  Set ``ENGINECAL_TRACEBACK=1`` to see the traceback instead (for debugging).
* Usage errors (unknown option, missing argument) are reported by Typer, also with code 2.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from typing import Annotated

import typer
from pydantic import ValidationError

from enginecal import __version__
from enginecal.cli import (
    analyze,
    combustion,
    demo,
    doe,
    engine,
    sensor,
    simulate,
    stability,
    surrogate,
)
from enginecal.engines.spec import EngineSpecError, format_validation_error

__all__ = ["USER_ERROR_EXIT_CODE", "app", "main", "user_error_lines"]

USER_ERROR_EXIT_CODE = 2
"""Exit code for bad user input (invalid engine file, out-of-range value, usage error)."""

app = typer.Typer(
    name="enginecal",
    help="Simulate, sample, learn, calibrate and control a spark-ignition engine.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"enginecal {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            help="Print the version and exit.",
            callback=_print_version,
            is_eager=True,
        ),
    ] = False,
) -> None:
    """Simulate, sample, learn, calibrate and control a spark-ignition engine."""


for _stage in (engine, simulate, analyze, combustion, doe, surrogate, sensor, stability, demo):
    app.add_typer(_stage.app)


def user_error_lines(exc: ValueError) -> list[str]:
    """The one-line messages of a user-input error (one per problem)."""
    if isinstance(exc, EngineSpecError):
        return list(exc.lines)
    if isinstance(exc, ValidationError):
        return format_validation_error(exc)
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines or [type(exc).__name__]


def main(argv: Sequence[str] | None = None) -> None:
    """Run the CLI (argv: arguments without the program name; None = sys.argv[1:]).

    Exits the process: 0 on success, 2 with ``error: ...`` lines on stderr for bad input.
    """
    try:
        app(args=None if argv is None else list(argv), prog_name="enginecal")
    except ValueError as exc:  # EngineSpecError and pydantic ValidationError included
        if os.environ.get("ENGINECAL_TRACEBACK"):
            raise
        for line in user_error_lines(exc):
            typer.echo(f"error: {line}", err=True)
        sys.exit(USER_ERROR_EXIT_CODE)
