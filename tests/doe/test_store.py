"""enginecal.doe.store: round trip, no overwrite, hash guard, export, crash safety (SIGKILL)."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pyarrow.parquet as pq
import pytest

from enginecal.doe.store import RunStore

KW = dict(spec_hash="a" * 64, plan_hash="b" * 64, plan_name="lhs-test", code_version="0.1.0")


def _open(path, **over):
    return RunStore.open(path, **{**KW, **over})


def _fill(store):
    store.record(
        0,
        {"rpm": 2000.0, "fuel": "E10", "egr_on": True, "note": None},
        {"bmep_bar": 9.87654321, "knock": False, "rpm": 1999.5, "tag": None},
        "finished",
        wall_time_s=1.25,
        seed=11,
    )
    store.record(
        1,
        {"rpm": 3000.0, "fuel": "E5", "egr_on": False, "note": "x"},
        None,
        "failed",
        "solver diverged",
        wall_time_s=0.5,
        seed=12,
    )
    store.record(
        2,
        {"rpm": 4000.0, "fuel": "E5", "egr_on": False, "note": "y"},
        None,
        "failed",
        "solver diverged",
        wall_time_s=0.4,
        seed=13,
    )
    store.record(
        3,
        {"rpm": 5000.0, "fuel": "E0", "egr_on": True, "note": None},
        None,
        "failed",
        "knock limit",
        wall_time_s=0.3,
        seed=14,
    )


def test_round_trip_and_status(tmp_path):
    path = tmp_path / "c.sqlite"
    with _open(path) as s:
        _fill(s)
        assert s.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    with _open(path) as s:
        assert s.meta["plan_name"] == "lhs-test" and s.meta["spec_hash"] == "a" * 64
        assert s.done_ids() == {0, 1, 2, 3}
        assert s.pending(range(6)) == [4, 5]
        assert s.status(plan_size=6) == {
            "finished": 1,
            "failed": 3,
            "pending": 2,
            "failure_reasons": {"solver diverged": 2, "knock limit": 1},
        }
        assert "pending" not in s.status()
        rows = s.rows()
        assert [r["run_id"] for r in rows] == [0, 1, 2, 3]
        r0 = rows[0]
        # "rpm" is both an input and an output → prefixed; other names stay plain
        assert r0["in_rpm"] == 2000.0 and r0["out_rpm"] == 1999.5
        assert r0["fuel"] == "E10" and r0["egr_on"] is True and r0["note"] is None
        assert r0["bmep_bar"] == 9.87654321 and r0["knock"] is False and r0["tag"] is None
        assert r0["status"] == "finished" and r0["seed"] == 11 and r0["wall_time_s"] == 1.25
        assert r0["spec_hash"] == "a" * 64 and r0["code_version"] == "0.1.0"
        assert rows[1]["bmep_bar"] is None and rows[1]["reason"] == "solver diverged"
        assert [r["run_id"] for r in s.rows("failed")] == [1, 2, 3]


def test_json_keeps_nan_and_numpy(tmp_path):
    np = pytest.importorskip("numpy")
    with _open(tmp_path / "c.sqlite") as s:
        s.record(
            5,
            {"x": np.float64(0.5), "v": np.arange(3)},
            {"y": math.nan, "z": math.inf},
            "finished",
            wall_time_s=0.1,
            seed=np.int64(3),
        )
        (r,) = s.rows()
    assert r["x"] == 0.5 and r["v"] == [0, 1, 2] and math.isnan(r["y"]) and r["z"] == math.inf


def test_duplicate_rejected_first_row_kept(tmp_path):
    with _open(tmp_path / "c.sqlite") as s:
        assert s.record(7, {"a": 1}, {"b": 2}, "finished", wall_time_s=1.0, seed=1)
        assert not s.record(7, {"a": 99}, None, "failed", "boom", wall_time_s=2.0, seed=2)
        batch = [
            dict(run_id=7, inputs={"a": 5}, outputs={"b": 5}, status="finished", seed=5),
            dict(run_id=8, inputs={"a": 8}, outputs={"b": 8}, status="finished", seed=8),
            dict(run_id=8, inputs={"a": 9}, outputs={"b": 9}, status="finished", seed=9),
        ]
        assert s.record_many(batch) == 1
        rows = {r["run_id"]: r for r in s.rows()}
    assert rows[7]["a"] == 1 and rows[7]["b"] == 2 and rows[7]["status"] == "finished"
    assert rows[8]["a"] == 8 and len(rows) == 2


def test_bad_records_refused(tmp_path):
    with _open(tmp_path / "c.sqlite") as s:
        with pytest.raises(ValueError, match="status"):
            s.record(1, {}, {}, "done", wall_time_s=1.0, seed=1)
        with pytest.raises(ValueError, match="needs outputs"):
            s.record(1, {}, None, "finished", wall_time_s=1.0, seed=1)
        batch = [
            dict(run_id=2, inputs={}, outputs={}, status="finished"),
            dict(run_id=3, inputs={}, outputs={}, status="nope"),
        ]
        with pytest.raises(ValueError):
            s.record_many(batch)
        assert s.done_ids() == set()  # validated before writing: nothing half-committed


def test_hash_mismatch_refused_unless_allowed(tmp_path):
    path = tmp_path / "c.sqlite"
    with _open(path) as s:
        s.record(0, {"a": 1}, {"b": 1}, "finished", wall_time_s=1.0, seed=0)
    for over in ({"spec_hash": "c" * 64}, {"plan_hash": "d" * 64}):
        with pytest.raises(ValueError) as ei:
            _open(path, **over)
        msg = str(ei.value)
        assert "\n" not in msg and "allow_mismatch" in msg
        assert f"made for engine spec {'a' * 12} / plan {'b' * 12}, not" in msg
    with _open(path, spec_hash="c" * 64, allow_mismatch=True) as s:
        assert s.record(1, {"a": 2}, {"b": 2}, "finished", wall_time_s=1.0, seed=1)
        assert s.meta["spec_hash"] == "a" * 64  # meta keeps what the store was made for
        assert [r["spec_hash"] for r in s.rows()] == ["a" * 64, "c" * 64]
    with _open(path, code_version="0.2.0") as s:  # a new code version alone is fine
        assert s.done_ids() == {0, 1}


def test_export_parquet_and_csv(tmp_path):
    with _open(tmp_path / "c.sqlite") as s:
        _fill(s)
        rows = s.rows()
        pq_path = s.export(tmp_path / "out.parquet")
        csv_path = s.export(tmp_path / "out.csv")
        with pytest.raises(ValueError, match=r"\.parquet or \.csv"):
            s.export(tmp_path / "out.xlsx")
    assert pq.read_table(pq_path).to_pylist() == rows
    with open(csv_path, newline="", encoding="utf-8") as fh:
        got = list(csv.DictReader(fh))
    want = [{k: "" if v is None else str(v) for k, v in r.items()} for r in rows]
    assert got == want
    assert float(got[0]["bmep_bar"]) == rows[0]["bmep_bar"]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("out")) == [
        "out.csv",
        "out.parquet",
    ]  # no temporary files left behind


WRITER = textwrap.dedent(
    """
    import sys, time
    from enginecal.doe.store import RunStore
    kw = dict(spec_hash="a" * 64, plan_hash="b" * 64, plan_name="lhs-test", code_version="0.1.0")
    with RunStore.open(sys.argv[1], **kw) as s:
        for i in range(int(sys.argv[2])):
            if i % 7 == 3:
                s.record(i, {"i": i, "x": i / 3}, None, "failed", f"r{i % 2}",
                         wall_time_s=0.01, seed=i)
            else:
                s.record(i, {"i": i, "x": i / 3}, {"y": i * 0.5, "ok": True, "s": str(i)},
                         "finished", wall_time_s=0.01, seed=i)
            time.sleep(0.02)
    """
)


def _expected(i):
    ins = {"i": i, "x": i / 3}
    outs = None if i % 7 == 3 else {"y": i * 0.5, "ok": True, "s": str(i)}
    return ins, outs


def test_sigkill_loses_nothing_committed_and_resume_completes(tmp_path):
    path = tmp_path / "c.sqlite"
    n_plan = 300  # ~6 s if left alone; we kill it long before
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(n_plan)])
    try:
        deadline = time.monotonic() + 15.0
        seen: dict = {}
        while time.monotonic() < deadline:
            try:
                with RunStore.open_read(path) as r:  # a second connection while the writer runs
                    st = r.status(plan_size=n_plan)
                    if st["finished"] >= 5:
                        seen = {row["run_id"]: row for row in r.rows()}
                        break
            except (FileNotFoundError, ValueError, sqlite3.OperationalError):
                pass  # the writer has not created the file yet
            time.sleep(0.01)
        assert proc.poll() is None, "writer finished before it could be killed"
        assert st["finished"] >= 5 and st["pending"] == n_plan - st["finished"] - st["failed"]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL

    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()
    with RunStore.open(path, **KW) as s:
        after = {row["run_id"]: row for row in s.rows()}
        assert len(after) < n_plan
        for rid, row in seen.items():  # every row committed before the kill is intact
            assert after[rid] == row
        for rid in after:
            raw = s.conn.execute(
                "SELECT inputs_json, outputs_json FROM runs WHERE run_id = ?", (rid,)
            ).fetchone()
            ins, outs = _expected(rid)
            assert json.loads(raw[0]) == ins
            assert (None if raw[1] is None else json.loads(raw[1])) == outs
        assert set(after) == set(range(len(after)))  # committed in order, no gaps

        todo = s.pending(range(n_plan))
        assert todo == sorted(set(range(n_plan)) - set(after))
        batch = []
        for i in todo:
            ins, outs = _expected(i)
            st = "failed" if outs is None else "finished"
            batch.append(dict(run_id=i, inputs=ins, outputs=outs, status=st, seed=i))
        assert s.record_many(batch) == len(todo)
        assert s.record_many(batch) == 0  # resuming twice adds nothing
        ids = [r[0] for r in s.conn.execute("SELECT run_id FROM runs ORDER BY run_id")]
        assert ids == list(range(n_plan))  # every id exactly once
        assert s.pending(range(n_plan)) == []
        st = s.status(plan_size=n_plan)
        assert st["pending"] == 0 and st["finished"] + st["failed"] == n_plan
        assert sum(st["failure_reasons"].values()) == st["failed"]


def test_foreign_or_corrupt_sqlite_is_refused_and_left_untouched(tmp_path):
    from enginecal.doe.store import export_store, read_status, verify_store
    from enginecal.errors import EnginecalError

    foreign = tmp_path / "someone.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE people (name TEXT)")
    con.execute("INSERT INTO people VALUES ('ada')")
    con.commit()
    con.close()
    before = foreign.read_bytes()
    corrupt = tmp_path / "corrupt.sqlite"
    corrupt.write_bytes(b"SQLite format 3\x00" + b"\x07" * 4000)
    text = tmp_path / "notes.sqlite"
    text.write_text("hello")
    for path, msg in ((foreign, "not an enginecal run store"), (corrupt, "store: "),
                      (text, "not an SQLite file")):
        with pytest.raises(EnginecalError, match=msg):
            _open(path)
        with pytest.raises(EnginecalError, match=msg):
            read_status(path)
        with pytest.raises(EnginecalError, match=msg):
            export_store(path, tmp_path / "x.parquet")
    assert foreign.read_bytes() == before  # no tables added, not switched to WAL
    assert not (tmp_path / "someone.sqlite-wal").exists()
    assert not (tmp_path / "x.parquet").exists()
    assert verify_store(tmp_path / "new.sqlite", allow_new=True) is None
    with _open(tmp_path / "ours.sqlite") as s:
        _fill(s)
    assert verify_store(tmp_path / "ours.sqlite")["plan_name"] == "lhs-test"
    with pytest.raises(EnginecalError, match=r"^out: .*extension must be one of"):
        export_store(tmp_path / "ours.sqlite", tmp_path / "ours.sqlite")
