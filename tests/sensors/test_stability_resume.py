"""The stability collection is a campaign: killed with SIGKILL, running it again resumes it and
gives every point exactly once (like the MAF campaigns, tests/doe/test_campaign.py)."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time

import pandas as pd
import pytest


def _store_rows(path):
    con = sqlite3.connect(path)
    try:
        return con.execute("SELECT run_id, status FROM runs ORDER BY run_id").fetchall()
    finally:
        con.close()


@pytest.mark.slow
def test_sigkill_mid_collection_then_resume_gives_every_point_once(tmp_path):
    store, out = tmp_path / "stability.sqlite", tmp_path / "stability.parquet"
    cmd = [sys.executable, "-m", "enginecal.cli", "stability", "collect", "--n-per-cmv", "2",
           "--cycles", "3", "--seed", "1", "--store", str(store), "--out", str(out),
           "--quiet", "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.time() + 600
        while time.time() < deadline:
            if store.exists():
                try:
                    if len(_store_rows(store)) >= 1:
                        break
                except sqlite3.OperationalError:
                    pass
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    before = dict(_store_rows(store))
    assert 1 <= len(before) < 4
    assert not out.exists()  # the table is written only when the collection is complete
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    after = _store_rows(store)
    assert [rid for rid, _ in after] == [0, 1, 2, 3]  # every point exactly once
    assert all(dict(after)[k] == v for k, v in before.items())  # nothing finished was lost
    table = pd.read_parquet(out)
    assert list(table["point"]) == [0, 1, 2, 3]
    assert list(table["cmv"]) == ["unblocked", "unblocked", "blocked", "blocked"]
    assert table["ok"].astype(bool).sum() >= 2
    assert "unblocked: " in r.stdout and "points ok" in r.stdout
