"""`--help` of every command: it works, keeps its units, and cites no document users lack."""

from __future__ import annotations

import re

import pytest
import typer

from enginecal.cli import app

from .harness import run_cli


def _command_paths(group=None, prefix=()) -> list[tuple[str, ...]]:
    group = group or typer.main.get_command(app)
    paths = []
    for name, cmd in getattr(group, "commands", {}).items():
        paths.append((*prefix, name))
        paths.extend(_command_paths(cmd, (*prefix, name)))
    return paths


ALL_COMMANDS = _command_paths()

# commands owned with this test: each has an example and its units in the help
CORE_HELP = {
    (): ["Example", "[rev/min]", "enginecal simulate --rpm"],
    ("engine",): ["Example", "enginecal engine check"],
    ("engine", "show"): ["Example", "bore_mm [mm]", "enginecal engine show"],
    ("engine", "check"): ["Example", "enginecal engine check"],
    ("simulate",): ["Example", "Engine speed [rev/min], 500..7000", "[cm]", "Target BMEP [kPa]",
                    "[deg BTDC]", "[deg ATDC gas exchange]", "Ambient pressure [kPa]",
                    "Ambient temperature [K]", "ratio [-]", "enginecal simulate --rpm"],
    ("wot",): ["Example", "[rev/min]", "enginecal wot --rpm", "[N m]", "[kW]"],
    ("testcell",): ["Example", "Engine speed [rev/min]", "[cm]", "[deg BTDC]", "[%]",
                    "enginecal testcell --rpm"],
    ("demo",): ["Example", "[N m]", "[kW]", "enginecal demo"],
}


def test_the_command_tree_is_complete():
    names = {p[0] for p in ALL_COMMANDS}
    assert {"engine", "simulate", "wot", "testcell", "analyze", "fit-combustion", "doe", "train",
            "predict", "model", "sensor", "stability", "demo"} <= names
    assert ("sensor", "maf", "predict") in ALL_COMMANDS and ("doe", "run") in ALL_COMMANDS


@pytest.mark.parametrize("path", ALL_COMMANDS, ids=[" ".join(p) for p in ALL_COMMANDS])
def test_help_works_and_cites_no_missing_document(path):
    res = run_cli([*path, "--help"])
    assert res.exit_code == 0, res.stderr
    assert res.stdout.startswith("Usage: enginecal " + " ".join(path))
    assert not re.search(r"(?<!docs/)\b(SYSTEM|physics|ecosystem)\.md", res.stdout), res.stdout


@pytest.mark.parametrize("path", list(CORE_HELP), ids=[" ".join(p) for p in CORE_HELP])
def test_help_has_an_example_and_the_units(path):
    out = run_cli([*path, "--help"]).stdout
    flat = " ".join(out.split())  # help text is wrapped to the terminal width
    for text in CORE_HELP[path]:
        assert text in flat, (text, out)


def test_units_in_brackets_are_not_eaten_as_markup():
    """Before, "Engine speed [rev/min], 500..7000." showed as "Engine speed , 500..7000."."""
    flat = " ".join(run_cli(["simulate", "--help"]).stdout.split())
    assert "Engine speed , " not in flat and "Target BMEP (" not in flat
    assert "Engine speed [rev/min]" in flat
