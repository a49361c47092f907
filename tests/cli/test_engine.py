"""`enginecal engine show|check`: output, exit codes, one `error:` line per problem."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from enginecal.cli import app, main
from enginecal.engines import default_engine_text, engine_from_dict, load_engine

CONSOLE_SCRIPT = Path(sys.executable).parent / "enginecal"


def _variant(tmp_path: Path, name: str, *replacements: tuple[str, str]) -> Path:
    """The default engine TOML with exact, unique text replacements, written to a file."""
    text = default_engine_text()
    for old, new in replacements:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture()
def three_errors(tmp_path: Path) -> Path:
    return _variant(
        tmp_path,
        "bad.toml",
        ("bore_mm = 87.5\n", "bore_mm = -87.5\n"),
        ("stroke_mm = 101.0\n", 'stroke_mm = "abc"\n'),
        ('head = "pent_roof"\n', 'head = "pent_roof"\ncolour = "red"\n'),
    )


THREE_ERROR_LINES = [
    "error: geometry.bore_mm: -87.5: must be > 0 [mm]",
    "error: geometry.stroke_mm: 'abc': must be a number",
    "error: chamber.colour: unknown key: allowed keys are ",
]


def _run(*args: str, script: bool = False) -> subprocess.CompletedProcess[str]:
    cmd = [str(CONSOLE_SCRIPT)] if script else [sys.executable, "-m", "enginecal.cli"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=120, check=False)


def _check_error_output(proc: subprocess.CompletedProcess[str], expected: list[str]) -> None:
    assert proc.returncode == 2
    assert "Traceback" not in proc.stdout + proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == len(expected), proc.stderr
    for line, start in zip(lines, expected, strict=True):
        assert line.startswith(start), (line, start)
    assert proc.stdout == ""


def test_console_script_check_reports_every_error_and_exits_2(three_errors: Path) -> None:
    assert CONSOLE_SCRIPT.is_file(), "the package's console script must be installed"
    _check_error_output(_run("engine", "check", str(three_errors), script=True), THREE_ERROR_LINES)


def test_console_script_check_ok() -> None:
    spec = load_engine()
    proc = _run("engine", "check", str(_default_path()), script=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == f"ok: {spec.name} ({spec.spec_hash()[:12]})\n"
    assert re.fullmatch(r"ok: .+ \([0-9a-f]{12}\)\n", proc.stdout)


def test_module_check_reports_every_error_and_exits_2(three_errors: Path) -> None:
    _check_error_output(_run("engine", "check", str(three_errors)), THREE_ERROR_LINES)


def test_show_with_a_bad_file_exits_2_too(three_errors: Path) -> None:
    _check_error_output(_run("engine", "show", str(three_errors), "--json"), THREE_ERROR_LINES)


def test_missing_file_and_toml_syntax_error_are_one_line(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    _check_error_output(
        _run("engine", "check", str(missing)), [f"error: {missing}: file not found"]
    )
    broken = tmp_path / "broken.toml"
    broken.write_text("[geometry\nbore_mm = 87.5\n", encoding="utf-8")
    _check_error_output(_run("engine", "check", str(broken)), [f"error: {broken}: invalid TOML: "])


def test_usage_error_exits_2_without_traceback() -> None:
    proc = _run("engine", "check")
    assert proc.returncode == 2
    assert "Traceback" not in proc.stdout + proc.stderr
    assert "Missing argument" in proc.stderr


def test_show_json_is_the_validated_model() -> None:
    proc = _run("engine", "show", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["geometry"]["bore_mm"] == 87.5
    assert engine_from_dict(data) == load_engine()


def test_show_tables_list_every_section_and_field() -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["engine", "show"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    out = result.output
    spec = load_engine()
    assert spec.name in out
    assert spec.spec_hash()[:12] in out
    for section in (
        "geometry",
        "chamber",
        "valves.intake",
        "valves.exhaust",
        "intake",
        "exhaust",
        "fuel",
        "heat_transfer",
        "friction",
        "combustion",
    ):
        assert f"[{section}]" in out
    for key in ("bore_mm", "cd_lift_over_d", "throttle_area_fraction", "woschni_c1"):
        assert key in out
    assert "displacement_m3" in out  # derived SI values
    assert "dissertation Table 2-1" in out  # sources
    assert "valve overlap at event lift: 10 deg CA" in out


def test_show_with_a_path(tmp_path: Path) -> None:
    path = _variant(tmp_path, "mine.toml", ("bore_mm = 87.5\n", "bore_mm = 88.0\n"))
    result = CliRunner().invoke(app, ["engine", "show", str(path), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["geometry"]["bore_mm"] == 88.0


def test_main_in_process(three_errors: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["engine", "check", str(three_errors)])
    assert info.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3
    assert err[0] == THREE_ERROR_LINES[0]
    with pytest.raises(SystemExit) as info:
        main(["engine", "check", str(_default_path())])
    assert info.value.code == 0
    assert capsys.readouterr().out.startswith("ok: ")


def test_main_formats_plain_value_and_pydantic_errors(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Any command raising ValueError / ValidationError gets `error:` lines and exit 2."""
    from pydantic import ValidationError

    from enginecal.cli import engine as cli
    from enginecal.engines import EngineSpec

    def plain(path: object) -> None:
        raise ValueError("rpm: -5.0: must be > 0 [rpm]")

    monkeypatch.setattr(cli, "load_engine", plain)
    with pytest.raises(SystemExit) as info:
        main(["engine", "check", "x.toml"])
    assert info.value.code == 2
    assert capsys.readouterr().err == "error: rpm: -5.0: must be > 0 [rpm]\n"

    def raw_pydantic(path: object) -> None:
        EngineSpec.model_validate({"name": "x", "description": 3})

    monkeypatch.setattr(cli, "load_engine", raw_pydantic)
    with pytest.raises(SystemExit) as info:
        main(["engine", "show", "x.toml"])
    assert info.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "error: description: 3: must be a string"
    assert "error: geometry: missing: required, a table" in err
    assert len(err) == 1 + 10  # description + the ten missing sections
    assert issubclass(ValidationError, ValueError)


def _default_path() -> Path:
    import enginecal.engines

    return Path(enginecal.engines.__file__).parent / "data" / "default_2p4_i4.toml"
