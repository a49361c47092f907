"""Campaigns on the local process pool: results stored, failures recorded, SIGKILL-safe resume."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from enginecal.doe.campaign import run_campaign
from enginecal.doe.plan import load_plan, read_plan_table
from enginecal.engines.spec import load_engine

PLAN_TOML = """
name = "small"
description = "a small fixed-spark plan for the campaign tests"
method = "lhs"
[factors.rpm]
kind = "continuous"
low = 2000.0
high = 4000.0
[factors.throttle_dia_cm]
kind = "continuous"
low = 1.5
high = 4.2
[fixed]
spark_btdc = 25.0
"""


@pytest.fixture(scope="module")
def spec():
    return load_engine()


def _plan(tmp_path, n, seed=0):
    f = tmp_path / "small.toml"
    f.write_text(PLAN_TOML)
    table = load_plan(str(f)).sample(n, seed=seed)
    out = tmp_path / "plan.parquet"
    table.to_parquet(out)
    return read_plan_table(out), out


def _store_rows(path):
    con = sqlite3.connect(path)
    try:
        return con.execute("SELECT run_id, status FROM runs ORDER BY run_id").fetchall()
    finally:
        con.close()


def test_campaign_stores_every_row_and_resumes_without_duplicates(tmp_path, spec):
    plan, _ = _plan(tmp_path, 4)
    store = tmp_path / "runs.sqlite"
    status = run_campaign(plan, store, spec, workers=2, progress=False)
    assert status["finished"] == 4 and status["failed"] == 0 and status["pending"] == 0
    again = run_campaign(plan, store, spec, workers=2, progress=False)
    assert again["finished"] == 4
    assert [r[0] for r in _store_rows(store)] == [0, 1, 2, 3]


def test_failed_runs_are_recorded_with_their_reason(tmp_path, spec):
    plan, _ = _plan(tmp_path, 3)
    store = tmp_path / "runs.sqlite"
    status = run_campaign(plan, store, spec, workers=1, timeout_s=0.01, progress=False)
    assert status["failed"] == 3 and status["finished"] == 0
    assert any("timeout" in reason for reason in status["failure_reasons"])


def test_sigkill_mid_campaign_then_resume_gives_every_row_once(tmp_path, spec):
    _plan_table, plan_file = _plan(tmp_path, 10)
    store = tmp_path / "runs.sqlite"
    cmd = [sys.executable, "-m", "enginecal.cli", "doe", "run", str(plan_file), "--store",
           str(store), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.time() + 300
        while time.time() < deadline:
            if store.exists():
                try:
                    if len(_store_rows(store)) >= 3:
                        break
                except sqlite3.OperationalError:
                    pass
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    before = dict(_store_rows(store))
    assert 3 <= len(before) < 10
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    after = _store_rows(store)
    assert [rid for rid, _ in after] == list(range(10))  # every row exactly once
    assert all(dict(after)[k] == v for k, v in before.items())  # nothing finished was lost
    status = json.loads(r.stdout.strip().splitlines()[-1])
    assert status["finished"] + status["failed"] == 10 and status["pending"] == 0


@pytest.mark.slow
def test_dask_local_cluster_matches_the_local_pool_and_survives_a_lost_worker(tmp_path, spec):
    import threading

    from distributed import Client, LocalCluster

    plan, _ = _plan(tmp_path, 6, seed=4)
    local = run_campaign(plan, tmp_path / "pool.sqlite", spec, workers=2, progress=False)
    assert local["finished"] == 6
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    client = Client(cluster)
    store = tmp_path / "dask.sqlite"
    try:
        pids = list(client.run(os.getpid).values())
        killed = []

        def kill_one_worker_mid_run():
            deadline = time.time() + 300
            while time.time() < deadline and not killed:
                try:
                    if store.exists() and len(_store_rows(store)) >= 2:
                        os.kill(pids[0], signal.SIGKILL)
                        killed.append(pids[0])
                except sqlite3.OperationalError:
                    pass
                time.sleep(0.1)

        t = threading.Thread(target=kill_one_worker_mid_run, daemon=True)
        t.start()
        status = run_campaign(plan, store, spec, dask_client=client, progress=False)
        t.join(timeout=5)
    finally:
        client.close()
        cluster.close()
    assert killed  # a worker really died mid-campaign
    assert status["finished"] == 6 and status["pending"] == 0
    assert [r[0] for r in _store_rows(store)] == list(range(6))

    def air(path):
        con = sqlite3.connect(path)
        try:
            rows = con.execute("SELECT run_id, outputs_json FROM runs ORDER BY run_id")
            return [json.loads(o)["air_flow_kg_per_h"] for _rid, o in rows]
        finally:
            con.close()

    # same operating points → the same converged results (warm starts differ by scheduling,
    # so agreement is to the cycle-convergence tolerance, 0.5 % per quantity)
    for a, b in zip(air(tmp_path / "pool.sqlite"), air(store), strict=True):
        assert b == pytest.approx(a, rel=0.01)
