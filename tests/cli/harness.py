"""Run the ``enginecal`` CLI in-process and check how it treats bad input.

``run_cli(args)`` calls :func:`enginecal.cli.main` like the console script would (catching
``SystemExit``, capturing stdout and stderr); ``assert_user_error(args, match)`` asserts the
contract for bad user input: exit code 2, stderr exactly one line starting with ``error: ``, no
traceback anywhere. ``snapshot(folder)`` / ``assert_unchanged(folder, snap)`` prove that a
failed command created, changed or removed no file.

Use from a test module in ``tests/cli``: ``from .harness import assert_user_error, run_cli``.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CliResult", "assert_unchanged", "assert_user_error", "run_cli", "snapshot"]


@dataclass(frozen=True)
class CliResult:
    """Outcome of one CLI call: exit code and the captured text streams."""

    exit_code: int
    stdout: str
    stderr: str


def run_cli(args: Sequence[str], cwd: Path | str | None = None) -> CliResult:
    """Run ``enginecal <args>`` in this process; return its exit code, stdout and stderr.

    An exception escaping :func:`enginecal.cli.main` (a bug, not a user error) is not caught:
    the test fails with its traceback.
    """
    from enginecal.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = Path.cwd()
    env_tb = os.environ.pop("ENGINECAL_TRACEBACK", None)
    code: int | str | None = 0
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main([str(a) for a in args])
            except SystemExit as exc:
                code = exc.code
    finally:
        os.chdir(old)
        if env_tb is not None:
            os.environ["ENGINECAL_TRACEBACK"] = env_tb
    if code is None:
        code = 0
    elif not isinstance(code, int):  # sys.exit("message") prints it and exits 1
        err.write(f"{code}\n")
        code = 1
    return CliResult(code, out.getvalue(), err.getvalue())


def assert_user_error(
    args: Sequence[str], match: str | None = None, cwd: Path | str | None = None, *,
    lines: int | None = 1,
) -> CliResult:
    """Assert that ``enginecal <args>`` refuses its input the way a user should see it.

    Exit code 2, stderr exactly ``lines`` lines (``None``: one or more, e.g. an engine file
    with several problems, one line each), every one starting with ``error: ``, the first
    containing the regular expression ``match`` when given, no ``Traceback`` in either
    stream, and no line longer than 1000 characters.
    """
    res = run_cli(args, cwd=cwd)
    shown = (f"args={[str(a)[:200] for a in args]}\nexit={res.exit_code}\n"
             f"stdout={res.stdout[:2000]!r}\nstderr={res.stderr[:2000]!r}")
    assert "Traceback" not in res.stdout + res.stderr, shown
    assert res.exit_code == 2, shown
    err = res.stderr.splitlines()
    if lines is None:
        assert len(err) >= 1, shown
    else:
        assert len(err) == lines, shown
    for line in err:
        assert line.startswith("error: "), shown
        assert len(line) <= 1000, shown
    if match is not None:
        assert re.search(match, err[0]), f"{match!r} not in the error line\n{shown}"
    return res


def snapshot(folder: Path | str) -> dict[str, str]:
    """Relative path → SHA-256 of every file below ``folder`` (and ``<dir>`` for folders)."""
    root = Path(folder)
    snap: dict[str, str] = {}
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        if path.is_dir() and not path.is_symlink():
            snap[rel] = "<dir>"
        else:
            try:
                snap[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
            except OSError:
                snap[rel] = "<unreadable>"
    return snap


def assert_unchanged(folder: Path | str, snap: dict[str, str]) -> None:
    """Assert that no file below ``folder`` was created, changed or removed since ``snap``."""
    now = snapshot(folder)
    created = sorted(set(now) - set(snap))
    removed = sorted(set(snap) - set(now))
    changed = sorted(k for k in set(now) & set(snap) if now[k] != snap[k])
    assert not (created or removed or changed), (
        f"created {created}, removed {removed}, changed {changed}"
    )
