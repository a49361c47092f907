"""``enginecal doe …`` given bad input, as a new user would: one line, exit 2, nothing lost."""

from __future__ import annotations

import sqlite3

import pytest

from enginecal.doe.plan import load_plan
from enginecal.doe.store import RunStore

from .harness import assert_unchanged, assert_user_error, run_cli, snapshot


def _data_files(folder):
    """snapshot() without SQLite's own -wal/-shm side files (a read-only reader of a WAL
    store may leave them; they hold no data of their own)."""
    return {k: v for k, v in snapshot(folder).items() if not k.endswith(("-wal", "-shm"))}

SMALL = """
name = "small"
method = "lhs"
[factors.rpm]
kind = "continuous"
low = 2000.0
high = 4000.0
[fixed]
spark_btdc = 25.0
throttle_dia_cm = 3.0
"""


@pytest.fixture()
def work(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL)
    load_plan(str(tmp_path / "small.toml")).sample(3, seed=0).to_parquet(tmp_path / "plan.parquet")
    with RunStore.open(tmp_path / "ours.sqlite", spec_hash="s", plan_hash="p", plan_name="x",
                       code_version="0") as s:
        s.record(0, {"rpm": 2000.0}, {"y": 1.0}, "finished", wall_time_s=1.0, seed=0)
    con = sqlite3.connect(tmp_path / "foreign.sqlite")
    con.execute("CREATE TABLE people (name TEXT)")
    con.execute("INSERT INTO people VALUES ('ada')")
    con.commit()
    con.close()
    (tmp_path / "corrupt.sqlite").write_bytes(b"SQLite format 3\x00" + b"\x07" * 3000)
    (tmp_path / "binary.parquet").write_bytes(bytes(range(256)) * 4)
    (tmp_path / "folder").mkdir()
    return tmp_path


def _plan_cases(w):
    return [
        (["doe", "plan", "--plan", str(w / "missing.toml"), "--n", "3", "--out",
          str(w / "p.parquet")], r"^error: plan: .*no such file"),
        (["doe", "plan", "--plan", "nosuchplan", "--n", "3", "--out", str(w / "p.parquet")],
         r"^error: plan: 'nosuchplan': bundled plans are"),
        (["doe", "plan", "--plan", "maf", "--n", str(10**9), "--out", str(w / "p.parquet")],
         r"^error: n: 1000000000: at most"),
        (["doe", "plan", "--plan", "maf", "--n", "0", "--out", str(w / "p.parquet")],
         r"^error: n: 0: must be a positive integer"),
        (["doe", "plan", "--plan", "maf", "--n", "3", "--out", str(w / "p.csv")],
         r"^error: out: .*extension must be one of \.parquet"),
        (["doe", "plan", "--plan", "maf", "--n", "3", "--out", str(w / "folder")],
         r"^error: out: .*"),
        (["doe", "plan", "--plan", "maf", "--n", "3", "--seed", "-1", "--out",
          str(w / "p.parquet")], r"^error: seed: -1"),
        (["doe", "plan", "--plan", str(w / "small.toml"), "--n", "3", "--out",
          str(w / "small.toml")], r"^error: out: "),
    ]


def test_doe_plan_bad_input(work):
    snap = snapshot(work)
    for args, match in _plan_cases(work):
        assert_user_error(args, match)
    assert_unchanged(work, snap)


def test_doe_plan_refuses_cams_outside_the_engines_authority(work):
    """A plan whose ECL reaches 90 deg BTDC is refused when sampled for the default engine
    (exhaust phaser 91..131), in one line, before a row is drawn."""
    text = SMALL + "[factors.ecl_btdc]\nkind = 'continuous'\nlow = 90.0\nhigh = 120.0\n"
    (work / "cams.toml").write_text(text)
    snap = snapshot(work)
    assert_user_error(["doe", "plan", "--plan", str(work / "cams.toml"), "--n", "3", "--out",
                       str(work / "cams.parquet")],
                      r"^error: factors\.ecl_btdc.*: 90.*outside the engine's cam authority "
                      r"91\.\.131 deg BTDC")
    assert_unchanged(work, snap)


def test_plan_files_with_unknown_keys_nan_and_binary(work):
    cases = {
        "unknown.toml": ("colour = 'red'\n" + SMALL, r"colour: 'red': unknown key"),
        "nan.toml": (SMALL.replace("high = 4000.0", "high = nan"), r"factors\.rpm\.high: nan"),
        "inf.toml": (SMALL.replace("throttle_dia_cm = 3.0", "throttle_dia_cm = inf"),
                     r"fixed\.throttle_dia_cm: inf: must be a finite number"),
        "kind.toml": ("kind = 'warp'\n" + SMALL, r"kind: 'warp': run kinds are point"),
        "empty.toml": ("", r"name: \(missing\): required"),
    }
    for name, (text, _match) in cases.items():
        (work / name).write_text(text)
    (work / "binary.toml").write_bytes(b"\xff\xfe\x00garbage")
    cases["binary.toml"] = (None, "not a text")
    snap = snapshot(work)
    for name, (_, match) in cases.items():
        assert_user_error(["doe", "plan", "--plan", str(work / name), "--n", "2", "--out",
                           str(work / "out.parquet")], match)
    assert_unchanged(work, snap)


def test_doe_run_status_export_bad_input(work):
    w = work
    foreign_before = (w / "foreign.sqlite").read_bytes()
    snap = _data_files(w)
    cases = [
        (["doe", "run", str(w / "missing.parquet"), "--store", str(w / "new.sqlite")],
         r"^error: plan: .*file not found"),
        (["doe", "run", str(w / "binary.parquet"), "--store", str(w / "new.sqlite")],
         r"^error: plan: .*not a readable parquet"),
        (["doe", "run", str(w / "plan.parquet"), "--store", str(w / "foreign.sqlite")],
         r"^error: store: .*not an enginecal run store"),
        (["doe", "run", str(w / "plan.parquet"), "--store", str(w / "corrupt.sqlite")],
         r"^error: store: .*"),
        (["doe", "run", str(w / "plan.parquet"), "--store", str(w / "small.toml")],
         r"^error: store: .*not an SQLite file"),
        (["doe", "run", str(w / "plan.parquet"), "--store", str(w / "plan.parquet")],
         r"^error: store: "),
        (["doe", "run", str(w / "plan.parquet"), "--store", str(w / "folder")],
         r"^error: store: "),
        (["doe", "run", str(w / "plan.parquet"), "--store", str(w / "new.sqlite"),
          "--workers", "0"], r"^error: workers: 0"),
        (["doe", "run", str(w / "plan.parquet"), "--store", str(w / "new.sqlite"),
          "--timeout-s", "nan"], r"^error: timeout_s: nan"),
        (["doe", "run", str(w / "plan.parquet"), "--store", str(w / "ours.sqlite")],
         r"^error: store: .*made for engine spec"),
        (["doe", "status", str(w / "foreign.sqlite")], r"^error: store: .*not an enginecal"),
        (["doe", "status", str(w / "missing.sqlite")], r"^error: store: .*no such store"),
        (["doe", "status", str(w / "corrupt.sqlite")], r"^error: store: "),
        (["doe", "export", str(w / "foreign.sqlite"), "--out", str(w / "x.parquet")],
         r"^error: store: .*not an enginecal"),
        (["doe", "export", str(w / "ours.sqlite"), "--out", str(w / "ours.sqlite")],
         r"^error: out: "),
        (["doe", "export", str(w / "ours.sqlite"), "--out", str(w / "x.txt")],
         r"^error: out: .*extension"),
        (["doe", "export", str(w / "ours.sqlite"), "--out", str(w / "folder")],
         r"^error: out: "),
    ]
    for args, match in cases:
        assert_user_error(args, match)
    assert _data_files(w) == snap  # nothing created, changed or removed
    assert not (w / "foreign.sqlite-wal").exists() and not (w / "new.sqlite").exists()
    assert (w / "foreign.sqlite").read_bytes() == foreign_before  # not switched to WAL


def test_doe_status_and_export_of_our_store(work):
    res = run_cli(["doe", "status", str(work / "ours.sqlite"), "--json"])
    assert res.exit_code == 0 and '"finished": 1' in res.stdout
    res = run_cli(["doe", "export", str(work / "ours.sqlite"), "--out",
                   str(work / "new" / "x.csv")])
    assert res.exit_code == 0 and (work / "new" / "x.csv").read_text().startswith("run_id,")
