"""The CLI's entry point: which failures are a user's (one `error:` line, exit 2 or 130) and
which are bugs (a traceback), and the shared helpers of `enginecal.cli._common`."""

from __future__ import annotations

import errno
import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import typer

import enginecal.cli.engine as engine_cli
from enginecal.cli import main
from enginecal.cli._common import (
    check_out,
    check_out_dir,
    emit_json,
    malformed_file,
    operating_point,
    spark_value,
)
from enginecal.errors import EnginecalError

from .harness import assert_user_error, run_cli


def _raising(exc: BaseException):
    def fail(*args, **kwargs):
        raise exc

    return fail


@pytest.mark.parametrize(("exc", "line"), [
    (PermissionError(errno.EACCES, "Permission denied", "/data/x.parquet"),
     "error: '/data/x.parquet': Permission denied"),
    (OSError(errno.ENOSPC, "No space left on device"), "error: file: No space left on device"),
    (IsADirectoryError(errno.EISDIR, "Is a directory", "out"), "error: 'out': Is a directory"),
    (sqlite3.DatabaseError("file is not a database"), "error: database: file is not a database"),
    (sqlite3.OperationalError("database is locked"), "error: database: database is locked"),
    (ValueError("rpm: -5: must be > 0"), "error: rpm: -5: must be > 0"),
    (EnginecalError("store", "'x.sqlite'", "not an enginecal store"),
     "error: store: 'x.sqlite': not an enginecal store"),
    (ValueError("x" * 5000), "error: " + "x" * 992 + "…"),
])
def test_user_failures_are_one_line_and_exit_2(monkeypatch, exc, line):
    monkeypatch.setattr(engine_cli, "read_engine_file", _raising(exc))
    res = assert_user_error(["engine", "check", "x.toml"])
    assert res.stderr.splitlines()[0] == line or res.stderr.startswith(line)


def test_several_problems_are_one_line_each(monkeypatch):
    monkeypatch.setattr(engine_cli, "read_engine_file",
                        _raising(EnginecalError.many(["a: 1: no", "b: 2: no"])))
    res = assert_user_error(["engine", "check", "x.toml"], lines=2)
    assert res.stderr == "error: a: 1: no\nerror: b: 2: no\n"


def test_ctrl_c_is_one_line_and_exit_130(monkeypatch):
    monkeypatch.setattr(engine_cli, "read_engine_file", _raising(KeyboardInterrupt()))
    res = run_cli(["engine", "check", "x.toml"])
    assert res.exit_code == 130
    assert [ln for ln in res.stderr.splitlines() if ln.strip()] == ["error: interrupted"]


@pytest.mark.parametrize("exc", [EOFError(), typer.Abort()])
def test_an_aborted_prompt_is_one_line_and_exit_2(monkeypatch, exc):
    monkeypatch.setattr(engine_cli, "read_engine_file", _raising(exc))
    res = run_cli(["engine", "check", "x.toml"])
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: aborted")


@pytest.mark.parametrize("exc", [ZeroDivisionError("bug"), KeyError("bug"), TypeError("bug"),
                                 AttributeError("bug")])
def test_programming_errors_keep_their_traceback(monkeypatch, exc):
    monkeypatch.setattr(engine_cli, "read_engine_file", _raising(exc))
    with pytest.raises(type(exc)):
        run_cli(["engine", "check", "x.toml"])


def test_traceback_on_request(monkeypatch):
    monkeypatch.setenv("ENGINECAL_TRACEBACK", "1")
    monkeypatch.setattr(engine_cli, "read_engine_file",
                        _raising(EnginecalError("rpm", "-5", "must be > 0")))
    with pytest.raises(EnginecalError):
        main(["engine", "check", "x.toml"])


def test_malformed_file_turns_lookup_errors_into_one_line():
    with pytest.raises(EnginecalError) as info, malformed_file("model", "m.json"):
        {}["weights"]
    assert str(info.value) == "model: 'm.json': malformed file (missing entry 'weights')"
    with pytest.raises(EnginecalError, match=r"^data: 'd.csv': malformed file \("), \
            malformed_file("data", "d.csv"):
        None + 1  # noqa: B018 - a TypeError, as from a value of the wrong type in a file


def test_console_script_prints_one_line_for_a_mistyped_option():
    script = Path(sys.executable).parent / "enginecal"
    proc = subprocess.run([str(script), "simulate", "--rmp", "3000"], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: --rmp: no such option (did you mean --rpm")
    assert len(proc.stderr.splitlines()) == 1
    assert proc.stdout == ""


def test_no_arguments_prints_the_help():
    res = run_cli([])
    assert res.exit_code == 2
    assert "Usage: enginecal" in res.stdout and "simulate" in res.stdout


def test_version():
    from enginecal import __version__

    res = run_cli(["--version"])
    assert res.exit_code == 0 and res.stdout == f"enginecal {__version__}\n"


# ------------------------------------------------------------------ shared helpers


def test_emit_json_is_plain_strict_json(capsys):
    emit_json({"b": np.float64(1.5), "a": [np.int64(2), float("nan")], "c": float("inf"),
               "d": Path("x/y"), "e": (1, 2)})
    text = capsys.readouterr().out
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"b": 1.5, "a": [2, None], "c": None, "d": "x/y", "e": [1, 2]}
    assert list(json.loads(text)) == ["b", "a", "c", "d", "e"]  # insertion order kept


def test_check_out_accepts_a_new_folder_without_creating_it(tmp_path):
    out = tmp_path / "a" / "b" / "t.parquet"
    assert check_out(out, "out", suffixes=(".parquet",)) == out
    assert not (tmp_path / "a").exists()
    assert check_out_dir(tmp_path / "new", "out") == tmp_path / "new"
    assert not (tmp_path / "new").exists()
    assert check_out(None) is None


def test_check_out_refuses_an_input(tmp_path):
    src = tmp_path / "in.parquet"
    src.write_bytes(b"x")
    with pytest.raises(EnginecalError, match="is also an input"):
        check_out(tmp_path / "." / "in.parquet", "out", inputs=[src])


def test_operating_point_checks_ranges_before_reading_the_engine(tmp_path):
    missing = tmp_path / "missing.toml"
    with pytest.raises(EnginecalError, match=r"^rpm: nan"):
        operating_point(missing, rpm=float("nan"), throttle_dia_cm=2.0)
    with pytest.raises(ValueError, match=r"rpm"):
        operating_point(missing, rpm=9000.0, throttle_dia_cm=2.0)
    with pytest.raises(ValueError, match=r"file not found"):
        operating_point(missing, rpm=3000.0, throttle_dia_cm=2.0)
    spec, op = operating_point(None, rpm=3000.0, bmep_kpa=300.0, cmv=" Blocked ",
                               spark_btdc="25")
    assert op.cmv == "blocked" and op.spark_btdc == 25.0 and op.bmep_kpa == 300.0
    assert spec.name


@pytest.mark.parametrize(("text", "value"), [("mbt", "mbt"), (" MBT ", "mbt"), ("25", 25.0),
                                             ("2.5e1", 25.0)])
def test_spark_value(text, value):
    assert spark_value(text) == value
