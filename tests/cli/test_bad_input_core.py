"""Bad input for `engine show|check`, `simulate`, `wot`, `testcell` and `demo`, tried as a new
user would: every case prints one `error:` line (one per problem for an engine file with
several), exits 2, shows no traceback, and creates, changes or removes no file.

No case builds an engine: the autouse fixture makes building or simulating one fail the test,
which also proves that every check comes before the work (and keeps these tests fast).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from types import SimpleNamespace

import pytest

from enginecal.engines import default_engine_text

from .harness import assert_unchanged, assert_user_error, run_cli, snapshot


def _refuse(*args, **kwargs):
    raise AssertionError("an engine was built or simulated for input that must be refused first")


@pytest.fixture(autouse=True)
def no_engine_work(monkeypatch):
    import enginecal.demo
    import enginecal.sim.engine
    import enginecal.sim.variability

    monkeypatch.setattr(enginecal.sim.engine.Engine, "__init__", _refuse)
    monkeypatch.setattr(enginecal.sim.engine, "run_operating_point", _refuse)
    monkeypatch.setattr(enginecal.sim.engine, "full_load_curve", _refuse)
    monkeypatch.setattr(enginecal.sim.variability, "run_test_cell", _refuse)
    monkeypatch.setattr(enginecal.demo, "run_demo", _refuse)


def _variant(old: str, new: str) -> str:
    text = default_engine_text()
    assert text.count(old) >= 1, old
    return text.replace(old, new, 1)


def _name_line() -> str:
    return re.search(r"^name = .*$", default_engine_text(), re.M).group(0)


def _cr_line() -> str:
    return re.search(r"^compression_ratio = .*$", default_engine_text(), re.M).group(0)


@pytest.fixture()
def d(tmp_path: Path) -> Path:
    """A folder of good and bad engine files (and a plain file to misuse as a folder)."""
    text = default_engine_text()
    files = {
        "good.toml": text,
        "eng.parquet": text,  # a valid engine file whose name an output could collide with
        "empty.toml": "",
        "nul.toml": "\x00" * 64,
        "truncated.toml": text[: text.index("bore_mm = 87.5") + len("bore_mm =")],
        "wrongtype.toml": _variant("stroke_mm = 101.0\n", 'stroke_mm = "abc"\n'),
        "array.toml": _variant("bore_mm = 87.5\n", "bore_mm = [87.5, 88.0]\n"),
        "nan.toml": _variant("bore_mm = 87.5\n", "bore_mm = nan\n"),
        "inf.toml": _variant("bore_mm = 87.5\n", "bore_mm = inf\n"),
        "neginf.toml": _variant("bore_mm = 87.5\n", "bore_mm = -inf\n"),
        "huge.toml": _variant("bore_mm = 87.5\n", "bore_mm = 1e300\n"),
        "bore10m.toml": _variant("bore_mm = 87.5\n", "bore_mm = 10000.0\n"),
        "cr1000.toml": _variant(_cr_line(), "compression_ratio = 1000.0"),
        "unknown.toml": _variant('head = "pent_roof"\n', 'head = "pent_roof"\ncolour = "red"\n'),
        "longname.toml": _variant(_name_line(), 'name = "' + "x" * 100_000 + '"'),
        "onlyname.toml": 'name = "x"\ngeometry = 5\n',
        "plainfile": "not a folder\n",
    }
    for name, content in files.items():
        (tmp_path / name).write_text(content, encoding="utf-8")
    (tmp_path / "binary.toml").write_bytes(bytes(range(256)) * 4)
    (tmp_path / "folder.toml").mkdir()
    return tmp_path


# (id, file name, regular expression of the first error line, number of lines or None = 1+)
ENGINE_FILES = [
    ("missing", "nope.toml", r"nope\.toml: file not found", 1),
    ("empty", "empty.toml", r"empty\.toml: empty file", 1),
    ("folder", "folder.toml", r"folder\.toml: is a folder", 1),
    ("binary", "binary.toml", r"binary\.toml: not UTF-8", 1),
    ("nul-bytes", "nul.toml", r"nul\.toml: invalid TOML", 1),
    ("truncated", "truncated.toml", r"truncated\.toml: invalid TOML", 1),
    ("wrong-type", "wrongtype.toml", r"geometry\.stroke_mm: 'abc': must be a number", 1),
    ("array", "array.toml", r"geometry\.bore_mm: .*must be a number", 1),
    ("nan", "nan.toml", r"geometry\.bore_mm: nan: .*finite", 1),
    ("inf", "inf.toml", r"geometry\.bore_mm: inf: .*finite", 1),
    ("-inf", "neginf.toml", r"geometry\.bore_mm: -inf: .*finite", 1),
    ("1e300", "huge.toml", r"geometry\.bore_mm: 1e\+?300", 1),
    ("10-m-bore", "bore10m.toml", r"geometry\.bore_mm: 10000", 1),
    ("cr-1000", "cr1000.toml", r"geometry\.compression_ratio: 1000", 1),
    ("unknown-key", "unknown.toml", r"chamber\.colour: unknown key", 1),
    ("100-kB-name", "longname.toml", r"^error: name: 'xxx", 1),
    ("not-a-table", "onlyname.toml", r"geometry", None),
    ("name-too-long", "x" * 300 + ".toml", r"xxx.*(too long|cannot be read)", 1),
    ("5-MB-file", "big.toml", r"big\.toml: \d+ bytes: too large", 1),
    *([("dev-zero", "/dev/zero", r"/dev/zero: not a regular file", 1),
       ("dev-null", "/dev/null", r"/dev/null: not a regular file", 1)]
      if Path("/dev/zero").exists() else []),
]

POINT = ["--rpm", "3000", "--throttle-dia-cm", "2"]

# every command that reads an engine file, as (id, args before the file, args after it)
ENGINE_COMMANDS = [
    ("engine-check", ["engine", "check"], []),
    ("engine-show", ["engine", "show"], []),
    ("engine-show-json", ["engine", "show"], ["--json"]),
    ("simulate", ["simulate", *POINT, "--engine"], []),
    ("wot", ["wot", "--rpm", "2000", "--engine"], []),
    ("testcell", ["testcell", *POINT, "--cycles", "4", "--engine"], []),
    ("demo", ["demo", "--out", "demo_out", "--engine"], []),
]


@pytest.mark.parametrize(("cmd_id", "before", "after"), ENGINE_COMMANDS,
                         ids=[c[0] for c in ENGINE_COMMANDS])
@pytest.mark.parametrize(("case", "name", "match", "lines"), ENGINE_FILES,
                         ids=[c[0] for c in ENGINE_FILES])
def test_bad_engine_file(d, cmd_id, before, after, case, name, match, lines):
    if name == "big.toml":  # written only here: 5 MB for every case would be slow
        (d / name).write_text(default_engine_text() + "# padding\n" * 500_000, encoding="utf-8")
    snap = snapshot(d)
    assert_user_error([*before, str(d / name), *after], match, cwd=d, lines=lines)
    assert_unchanged(d, snap)


def test_engine_check_reports_every_problem_of_a_file_one_line_each(d):
    bad = d / "three.toml"
    text = default_engine_text()
    for old, new in (("bore_mm = 87.5\n", "bore_mm = nan\n"),
                     ("stroke_mm = 101.0\n", 'stroke_mm = "abc"\n'),
                     ('head = "pent_roof"\n', 'head = "pent_roof"\ncolour = "red"\n')):
        text = text.replace(old, new, 1)
    bad.write_text(text, encoding="utf-8")
    res = assert_user_error(["engine", "check", str(bad)], r"geometry\.bore_mm: nan", lines=3)
    assert "stroke_mm" in res.stderr and "colour" in res.stderr


def test_long_name_is_refused_quickly_and_shortened(d):
    import time

    t0 = time.perf_counter()
    res = assert_user_error(["engine", "show", str(d / "longname.toml")], r"name:")
    assert time.perf_counter() - t0 < 10.0
    assert len(res.stderr) < 1000


# ------------------------------------------------------------------ user text printed as written


@pytest.mark.parametrize("name", ["[bold]x[/", "[/bold] x [red]", "Motor ü 🚗 [rev/min]",
                                  "a\\b [link=file:///etc]"])
def test_engine_names_with_markup_or_unicode_are_printed_as_written(d, name):
    path = d / "named.toml"
    path.write_text(_variant(_name_line(), f"name = '{name}'"), encoding="utf-8")  # literal
    from enginecal.engines import load_engine

    spec_name = load_engine(path).name
    res = run_cli(["engine", "show", str(path)])
    assert res.exit_code == 0, res.stderr
    assert "Traceback" not in res.stdout + res.stderr
    assert spec_name in res.stdout
    res = run_cli(["engine", "check", str(path)])
    assert res.exit_code == 0 and res.stdout.startswith(f"ok: {spec_name} (")


# ------------------------------------------------------------------ operating points and options

SIM = ["simulate"]
CELL = ["testcell", "--cycles", "4"]

OPTION_CASES = [
    # speed
    ("rpm-high", [*SIM, "--rpm", "8000", "--throttle-dia-cm", "2"], r"^error: rpm: "),
    ("rpm-low", [*SIM, "--rpm", "100", "--throttle-dia-cm", "2"], r"^error: rpm: "),
    ("rpm-negative", [*SIM, "--rpm", "-1", "--throttle-dia-cm", "2"], r"^error: rpm: "),
    ("rpm-nan", [*SIM, "--rpm", "nan", "--throttle-dia-cm", "2"], r"^error: rpm: nan"),
    ("rpm-inf", [*SIM, "--rpm", "inf", "--throttle-dia-cm", "2"], r"^error: rpm: inf"),
    ("rpm-1e308", [*SIM, "--rpm", "1e308", "--throttle-dia-cm", "2"], r"^error: rpm: "),
    ("rpm-text", [*SIM, "--rpm", "fast", "--throttle-dia-cm", "2"], r"^error: --rpm: 'fast'"),
    ("rpm-empty", [*SIM, "--rpm", "", "--throttle-dia-cm", "2"], r"^error: --rpm: "),
    ("rpm-missing", [*SIM, "--throttle-dia-cm", "2"], r"^error: --rpm: Missing option"),
    ("rpm-no-value", [*SIM, "--throttle-dia-cm", "2", "--rpm"], r"^error: --rpm: missing value"),
    # load
    ("no-load", [*SIM, "--rpm", "3000"], r"^error: throttle_dia_cm/bmep_kpa: give exactly one"),
    ("two-loads", [*SIM, "--rpm", "3000", "--throttle-dia-cm", "2", "--bmep-kpa", "300"],
     r"^error: throttle_dia_cm/bmep_kpa: "),
    ("throttle-zero", [*SIM, "--rpm", "3000", "--throttle-dia-cm", "0"],
     r"^error: throttle_dia_cm: "),
    ("throttle-10", [*SIM, "--rpm", "3000", "--throttle-dia-cm", "10"],
     r"^error: throttle_dia_cm: "),
    ("throttle-nan", [*SIM, "--rpm", "3000", "--throttle-dia-cm", "nan"],
     r"^error: throttle_dia_cm: nan"),
    ("bmep-negative", [*SIM, "--rpm", "3000", "--bmep-kpa", "-5"], r"^error: bmep_kpa: "),
    ("bmep-absurd", [*SIM, "--rpm", "3000", "--bmep-kpa", "1e9"], r"^error: bmep_kpa: "),
    ("bmep-inf", [*SIM, "--rpm", "3000", "--bmep-kpa", "inf"], r"^error: bmep_kpa: inf"),
    # spark
    ("spark-60", [*SIM, *POINT, "--spark-btdc", "60"], r"^error: spark_btdc: "),
    ("spark-negative", [*SIM, *POINT, "--spark-btdc", "-5"], r"^error: spark_btdc: "),
    ("spark-word", [*SIM, *POINT, "--spark-btdc", "late"], r"^error: spark_btdc: 'late'"),
    ("spark-nan", [*SIM, *POINT, "--spark-btdc", "nan"], r"^error: spark_btdc: 'nan'"),
    ("spark-100kB", [*SIM, *POINT, "--spark-btdc", "x" * 100_000], r"^error: spark_btdc: 'xxx"),
    # cams (checked against the engine's phasing range, still before any engine is built)
    ("icl-150", [*SIM, *POINT, "--icl-atdc", "150"], r"^error: icl_atdc: 150"),
    ("ecl-minus-90", [*SIM, *POINT, "--ecl-btdc", "-90"], r"^error: ecl_btdc: -90"),
    ("icl-nan", [*SIM, *POINT, "--icl-atdc", "nan"], r"^error: icl_atdc: nan"),
    # CMV
    ("cmv-half", [*SIM, *POINT, "--cmv", "half"], r"^error: cmv: 'half'"),
    ("cmv-unicode", [*SIM, *POINT, "--cmv", "ünblocked"], r"^error: cmv: "),
    ("cmv-100kB", [*SIM, *POINT, "--cmv", "x" * 100_000], r"^error: cmv: "),
    # ambient and mixture
    ("p-amb-negative", [*SIM, *POINT, "--p-amb-kpa", "-5"], r"^error: p_amb_kpa: "),
    ("p-amb-absurd", [*SIM, *POINT, "--p-amb-kpa", "1e6"], r"^error: p_amb_kpa: "),
    ("p-amb-nan", [*SIM, *POINT, "--p-amb-kpa", "nan"], r"^error: p_amb_kpa: nan"),
    ("t-amb-zero", [*SIM, *POINT, "--t-amb-k", "0"], r"^error: t_amb_k: "),
    ("t-amb-celsius", [*SIM, *POINT, "--t-amb-k", "25"], r"^error: t_amb_k: "),
    ("t-amb-inf", [*SIM, *POINT, "--t-amb-k", "inf"], r"^error: t_amb_k: inf"),
    ("phi-zero", [*SIM, *POINT, "--phi", "0"], r"^error: phi: "),
    ("phi-5", [*SIM, *POINT, "--phi", "5"], r"^error: phi: "),
    # mistyped options and stray arguments
    ("mistyped-rpm", [*SIM, "--rmp", "3000", "--throttle-dia-cm", "2"],
     r"^error: --rmp: no such option \(did you mean --rpm"),
    ("mistyped-throttle", [*SIM, "--rpm", "3000", "--throtle-dia-cm", "2"],
     r"^error: --throtle-dia-cm: no such option \(did you mean --throttle-dia-cm"),
    ("unknown-option", [*SIM, *POINT, "--colour", "red"], r"^error: --colour: no such option"),
    ("stray-argument", [*SIM, *POINT, "extra"], r"^error: extra: unexpected argument"),
    ("json-with-value", [*SIM, *POINT, "--json=yes"], r"^error: --json: "),
    ("mistyped-command", ["simulat", *POINT], r"^error: simulat: no such command"),
    ("100kB-option", [*SIM, *POINT, "--" + "x" * 100_000], r"^error: --xxx.*: no such option"),
    ("unicode-option", [*SIM, "--rpм", "3000", "--throttle-dia-cm", "2"],
     r"^error: --rpм: no such option"),
    ("100kB-rpm", [*SIM, "--rpm", "9" * 100_000, "--throttle-dia-cm", "2"], r"^error: "),
    ("rpm-1e400", [*SIM, "--rpm", "1e400", "--throttle-dia-cm", "2"], r"^error: rpm: inf"),
    ("icl-1e400", [*SIM, *POINT, "--icl-atdc", "-1e400"], r"^error: icl_atdc: -inf"),
    # testcell: the same point options, plus cycles, seed
    ("cell-rpm-high", ["testcell", "--rpm", "9000", "--throttle-dia-cm", "2"], r"^error: rpm: "),
    ("cell-spark", [*CELL, *POINT, "--spark-btdc", "99"], r"^error: spark_btdc: "),
    ("cell-one-cycle", ["testcell", *POINT, "--cycles", "1"], r"^error: cycles: 1: "),
    ("cell-zero-cycles", ["testcell", *POINT, "--cycles", "0"], r"^error: cycles: 0: "),
    ("cell-negative-cycles", ["testcell", *POINT, "--cycles", "-5"], r"^error: cycles: -5: "),
    ("cell-absurd-cycles", ["testcell", *POINT, "--cycles", "100000000"],
     r"^error: cycles: 100000000: "),
    ("cell-float-cycles", ["testcell", *POINT, "--cycles", "2.5"], r"^error: --cycles: '2.5'"),
    ("cell-seed-negative", [*CELL, *POINT, "--seed", "-1"], r"^error: seed: -1: "),
    ("cell-seed-huge", [*CELL, *POINT, "--seed", str(2**40)], r"^error: seed: "),
    ("cell-mistyped", [*CELL, *POINT, "--cylces", "4"], r"^error: --cylces: no such option"),
    ("cell-p-amb-nan", [*CELL, *POINT, "--p-amb-kpa", "nan"], r"^error: p_amb_kpa: nan"),
    # wot: the speed range
    ("wot-6.5-million-speeds", ["wot", "--rpm", "500:7000:0.001"],
     r"^error: rpm: '500:7000:0\.001': gives 6500001 speeds: at most"),
    ("wot-reversed", ["wot", "--rpm", "6500:1000:500"], r"^error: rpm: .*STOP >= START"),
    ("wot-zero-step", ["wot", "--rpm", "1000:2000:0"], r"^error: rpm: .*STEP > 0"),
    ("wot-negative-step", ["wot", "--rpm", "1000:2000:-5"], r"^error: rpm: .*STEP > 0"),
    ("wot-two-parts", ["wot", "--rpm", "1000:2000"], r"^error: rpm: .*START:STOP:STEP"),
    ("wot-text", ["wot", "--rpm", "fast"], r"^error: rpm: 'fast'"),
    ("wot-nan", ["wot", "--rpm", "nan"], r"^error: rpm: 'nan': .*finite"),
    ("wot-inf-stop", ["wot", "--rpm", "1000:inf:500"], r"^error: rpm: .*finite"),
    ("wot-nan-step", ["wot", "--rpm", "1000:2000:nan"], r"^error: rpm: .*finite"),
    ("wot-out-of-range", ["wot", "--rpm", "100:9000:100"], r"^error: rpm: .*500\.\.7000"),
    ("wot-one-out-of-range", ["wot", "--rpm", "8000"], r"^error: rpm: .*500\.\.7000"),
    ("wot-100kB", ["wot", "--rpm", "1" * 100_000], r"^error: rpm: "),
    ("wot-cmv", ["wot", "--rpm", "2000", "--cmv", "open"], r"^error: cmv: 'open'"),
    ("wot-icl", ["wot", "--rpm", "2000", "--icl-atdc", "500"], r"^error: icl_atdc: 500"),
    ("wot-t-amb", ["wot", "--rpm", "2000", "--t-amb-k", "-3"], r"^error: t_amb_k: "),
    ("wot-mistyped", ["wot", "--rmp", "2000"], r"^error: --rmp: no such option"),
    # engine show / check usage
    ("check-no-file", ["engine", "check"], r"^error: PATH: Missing argument"),
    ("check-two-files", ["engine", "check", "a.toml", "b.toml"], r"^error: b\.toml: unexpected"),
    ("show-mistyped", ["engine", "show", "--jsn"], r"^error: --jsn: no such option"),
    ("engine-no-subcommand-typo", ["engine", "chek"], r"^error: chek: no such command"),
    # demo
    ("demo-mistyped", ["demo", "--ot", "x"], r"^error: --ot: no such option"),
]


@pytest.mark.parametrize(("case", "args", "match"), OPTION_CASES,
                         ids=[c[0] for c in OPTION_CASES])
def test_bad_option(d, case, args, match):
    snap = snapshot(d)
    assert_user_error(args, match, cwd=d)
    assert_unchanged(d, snap)


# ------------------------------------------------------------------ output paths

OUTPUT_CASES = [
    ("traces-csv", [*SIM, *POINT, "--traces", "{d}/t.csv"], r"^error: traces: .*\.parquet"),
    ("traces-folder", [*SIM, *POINT, "--traces", "{d}/folder.toml"],
     r"^error: traces: .*(folder|directory)"),
    ("traces-under-a-file", [*SIM, *POINT, "--traces", "{d}/plainfile/t.parquet"],
     r"^error: traces: .*(not a folder|is a file)"),
    ("traces-deep-under-a-file", [*SIM, *POINT, "--traces", "{d}/plainfile/a/b/t.parquet"],
     r"^error: traces: .*(not a folder|is a file)"),
    ("traces-is-the-engine", [*SIM, *POINT, "--engine", "{d}/eng.parquet", "--traces",
                              "{d}/eng.parquet"], r"^error: traces: .*is also an input"),
    ("traces-empty", [*SIM, *POINT, "--traces", ""], r"^error: traces: "),
    ("cell-out-csv", [*CELL, *POINT, "--out", "x.csv"], r"^error: out: .*\.parquet"),
    ("cell-out-folder", [*CELL, *POINT, "--out", "{d}"], r"^error: out: "),
    ("cell-out-under-a-file", [*CELL, *POINT, "--out", "{d}/plainfile/c.parquet"],
     r"^error: out: .*(not a folder|is a file)"),
    ("cell-out-is-the-engine", [*CELL, *POINT, "--engine", "{d}/eng.parquet", "--out",
                                "{d}/eng.parquet"], r"^error: out: .*is also an input"),
    ("demo-out-is-a-file", ["demo", "--out", "{d}/plainfile"], r"^error: out: .*is a file"),
    ("demo-out-under-a-file", ["demo", "--out", "{d}/plainfile/sub"],
     r"^error: out: .*is a file, not a folder"),
]


@pytest.mark.parametrize(("case", "args", "match"), OUTPUT_CASES,
                         ids=[c[0] for c in OUTPUT_CASES])
def test_bad_output_path(d, case, args, match):
    snap = snapshot(d)
    assert_user_error([a.format(d=d) for a in args], match, cwd=d)
    assert_unchanged(d, snap)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="needs a POSIX user for whom chmod 555 makes a folder read-only")
@pytest.mark.parametrize("args", [
    [*SIM, *POINT, "--traces", "{ro}/t.parquet"],
    [*CELL, *POINT, "--out", "{ro}/sub/c.parquet"],
    ["demo", "--out", "{ro}/demo"],
])
def test_output_in_a_read_only_folder(d, args):
    ro = d / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        snap = snapshot(d)
        assert_user_error([a.format(ro=ro) for a in args], r"not writable", cwd=d)
        assert_unchanged(d, snap)
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("args", [
    [*SIM, *POINT, "--traces", "{ro}/t.parquet"],
    [*CELL, *POINT, "--out", "{ro}/sub/c.parquet"],
    ["demo", "--out", "{ro}/demo"],
])
def test_output_in_a_folder_the_user_cannot_write(d, args, monkeypatch):
    """The same as above where the tests run as root (for whom every folder is writable)."""
    ro = d / "ro"
    ro.mkdir()
    real_access = os.access

    def access(path, mode, *a, **k):
        if Path(path).resolve() == ro.resolve() and mode & os.W_OK:
            return False
        return real_access(path, mode, *a, **k)

    monkeypatch.setattr(os, "access", access)
    snap = snapshot(d)
    assert_user_error([a.format(ro=ro) for a in args], r"not writable", cwd=d)
    assert_unchanged(d, snap)


# ------------------------------------------------------------------ failed writes lose nothing


def _fake_simulation(monkeypatch):
    import enginecal.sim.engine as sim_engine
    from enginecal.sim.operating_point import OUTPUT_KEYS

    sol = SimpleNamespace(outputs={**{k: 1.0 for k in OUTPUT_KEYS}, "converged": True,
                                   "throttle_dia_cm": 2.0, "spark_btdc": 20.0})

    monkeypatch.setattr(sim_engine.Engine, "__init__", lambda self, *a, **k: None)
    monkeypatch.setattr(sim_engine, "run_operating_point", lambda *a, **k: sol)


def _fake_test_cell(monkeypatch):
    import enginecal.sim.engine as sim_engine
    import enginecal.sim.variability as variability

    result = SimpleNamespace(summary={"cycles": 4, "seed": 0, "cov_imep_pct": 1.0},
                             operating_point={"rpm": 3000.0},
                             traces={"cycle": [1], "crank_deg": [0.0], "pressure_kpa": [100.0]})

    monkeypatch.setattr(sim_engine.Engine, "__init__", lambda self, *a, **k: None)
    monkeypatch.setattr(variability, "run_test_cell", lambda *a, **k: result)


def _full_disk(path, *_):
    import errno

    Path(path).write_bytes(b"PAR1 half a file")
    raise OSError(errno.ENOSPC, "No space left on device", str(path))


@pytest.mark.parametrize(("cmd", "module", "writer", "fake"), [
    ([*SIM, *POINT, "--traces"], "enginecal.sim.traces", "write_traces", _fake_simulation),
    ([*CELL, *POINT, "--out"], "enginecal.sim.variability", "write_test_cell",
     _fake_test_cell),
])
def test_a_failed_write_keeps_the_previous_file_and_leaves_no_partial_one(
        d, monkeypatch, cmd, module, writer, fake):
    import importlib

    fake(monkeypatch)
    monkeypatch.setattr(importlib.import_module(module), writer,
                        lambda result, *rest: _full_disk(rest[-1]))
    previous = d / "result.parquet"
    previous.write_bytes(b"the user's earlier result")
    snap = snapshot(d)
    assert_user_error([*cmd, str(previous)], r"No space left on device")
    assert previous.read_bytes() == b"the user's earlier result"
    assert_unchanged(d, snap)


@pytest.mark.parametrize(("cmd", "module", "writer", "fake"), [
    ([*SIM, *POINT, "--traces"], "enginecal.sim.traces", "write_traces", _fake_simulation),
    ([*CELL, *POINT, "--out"], "enginecal.sim.variability", "write_test_cell",
     _fake_test_cell),
])
def test_outputs_are_written_atomically_into_a_new_folder(d, monkeypatch, cmd, module, writer,
                                                          fake):
    import importlib

    fake(monkeypatch)
    monkeypatch.setattr(importlib.import_module(module), writer,
                        lambda result, *rest: Path(rest[-1]).write_bytes(b"complete"))
    out = d / "new" / "sub" / "result.parquet"
    res = run_cli([*cmd, str(out), "--json"])
    assert res.exit_code == 0, res.stderr
    assert out.read_bytes() == b"complete"
    assert sorted(p.name for p in out.parent.iterdir()) == ["result.parquet"]  # no temp left
