"""The runner registry: any run kind gets the store, resume, pool and a timeout that kills the
worker (deterministic: the sleeping run can never finish inside its limit)."""

from __future__ import annotations

import os
import time

import pytest

from enginecal.doe.campaign import run_campaign
from enginecal.doe.plan import PlanTable, parse_plan
from enginecal.doe.runners import RunResult, get_runner, register_runner, runner_names
from enginecal.doe.store import RunStore
from enginecal.engines.spec import load_engine
from enginecal.errors import EnginecalError


def _setup(spec):
    return {"pid": os.getpid(), "bore_mm": spec.geometry.bore_mm}


def _run_toy(ctx, row, warm):
    """Fast toy kind: sleeps ``sleep_s``, crashes the process when ``crash`` is set."""
    if row.get("crash"):
        os._exit(3)
    if row.get("raise"):
        raise RuntimeError("bad row\nsecond line")
    time.sleep(float(row.get("sleep_s", 0.0)))
    return RunResult({"y": 2.0 * row["x"], "pid": ctx["pid"], "warm_seen": warm is not None},
                     warm_start={"x": row["x"]})


register_runner("toy_test", _run_toy, setup=_setup, default_timeout_s=30.0, warm_start=True,
                replace=True, description="test kind")


@pytest.fixture(scope="module")
def spec():
    return load_engine()


def _plan(rows, kind="toy_test"):
    rows = [{"run_id": i, **r} for i, r in enumerate(rows)]
    cols = list(dict.fromkeys(k for r in rows for k in r))
    for r in rows:
        for c in cols:
            r.setdefault(c, None)
    return PlanTable(rows=rows, columns=cols, plan_hash="h" * 64, seed=0, name="toy",
                     kind=kind)


def test_registry_names_and_errors():
    assert {"point", "testcell", "toy_test"} <= set(runner_names())
    assert get_runner("toy_test").default_timeout_s == 30.0
    with pytest.raises(EnginecalError, match=r"^kind: 'nope': run kinds are point, testcell"):
        get_runner("nope")
    with pytest.raises(EnginecalError, match=r"^kind: 'Bad Name'"):
        register_runner("Bad Name", _run_toy)
    with pytest.raises(EnginecalError, match="already registered"):
        register_runner("point", _run_toy)
    with pytest.raises(ValueError, match=r"^kind: 'nope': run kinds are"):
        parse_plan({"name": "p", "kind": "nope", "factors": {
            "x": {"kind": "continuous", "low": 0.0, "high": 1.0}}})


def test_any_kind_gets_store_resume_and_warm_starts(tmp_path, spec):
    store = tmp_path / "toy.sqlite"
    plan = _plan([{"x": float(i), "rpm": 1000.0 + i} for i in range(5)])
    status = run_campaign(plan, store, spec, workers=2, progress=False)
    assert status == {"finished": 5, "failed": 0, "pending": 0, "failure_reasons": {}}
    with RunStore.open_read(store) as s:
        rows = s.rows()
        assert s.meta["run_kind"] == "toy_test"
    assert [r["y"] for r in rows] == [0.0, 2.0, 4.0, 6.0, 8.0]
    assert len({r["pid"] for r in rows}) <= 2  # set up once per worker, not per run
    assert any(r["warm_seen"] for r in rows)  # later runs get a finished neighbour's start
    again = run_campaign(plan, store, spec, workers=2, progress=False)  # resume: nothing to do
    assert again["finished"] == 5


def test_timeout_kills_the_worker_and_the_campaign_goes_on(tmp_path, spec):
    store = tmp_path / "t.sqlite"
    plan = _plan([{"x": 1.0, "sleep_s": 60.0}, {"x": 2.0, "sleep_s": 0.0},
                  {"x": 3.0, "sleep_s": 60.0}, {"x": 4.0, "raise": True},
                  {"x": 5.0, "crash": True}])
    t0 = time.perf_counter()
    status = run_campaign(plan, store, spec, workers=2, timeout_s=1.0, progress=False)
    assert time.perf_counter() - t0 < 30.0  # the sleeping runs were ended, not awaited
    assert status["finished"] == 1 and status["failed"] == 4 and status["pending"] == 0
    reasons = status["failure_reasons"]
    assert reasons["timeout after 1 s"] == 2
    assert reasons["RuntimeError: bad row"] == 1
    assert any(r.startswith("worker process died (exit code 3") for r in reasons)


def test_default_timeout_of_the_kind_applies(tmp_path, spec):
    register_runner("toy_fast_timeout", _run_toy, setup=_setup, default_timeout_s=0.5,
                    replace=True)
    plan = _plan([{"x": 1.0, "sleep_s": 60.0}], kind="toy_fast_timeout")
    status = run_campaign(plan, tmp_path / "d.sqlite", spec, workers=1, progress=False)
    assert status["failure_reasons"] == {"timeout after 0.5 s": 1}


def test_store_of_another_kind_is_refused(tmp_path, spec):
    store = tmp_path / "k.sqlite"
    run_campaign(_plan([{"x": 1.0}]), store, spec, workers=1, progress=False)
    register_runner("toy_other", _run_toy, setup=_setup, replace=True)
    with pytest.raises(EnginecalError, match="holds 'toy_test' runs, not 'toy_other'"):
        run_campaign(_plan([{"x": 1.0}], kind="toy_other"), store, spec, workers=1,
                     progress=False)


def test_bad_campaign_options_are_one_line(tmp_path, spec):
    plan = _plan([{"x": 1.0}])
    for kw, msg in (({"workers": 0}, "^workers: 0"), ({"timeout_s": float("nan")},
                                                      "^timeout_s: nan"),
                    ({"timeout_s": -1.0}, "^timeout_s: -1")):
        with pytest.raises(EnginecalError, match=msg):
            run_campaign(plan, tmp_path / "o.sqlite", spec, progress=False, **kw)
    assert not (tmp_path / "o.sqlite").exists()  # refused before the store is made


def test_retry_failed_reruns_only_the_failed_rows(tmp_path, spec):
    """A row that timed out is run again with --retry-failed (here with a longer timeout);
    the finished rows are neither rerun nor changed."""
    store = tmp_path / "r.sqlite"
    plan = _plan([{"x": 1.0, "sleep_s": 0.0}, {"x": 2.0, "sleep_s": 1.5}])
    status = run_campaign(plan, store, spec, workers=1, timeout_s=0.5, progress=False)
    assert status["finished"] == 1 and status["failed"] == 1
    with RunStore.open_read(store) as s:
        before = {r["run_id"]: r for r in s.rows()}
    assert run_campaign(plan, store, spec, workers=1, timeout_s=10.0,
                        progress=False)["failed"] == 1  # a plain resume keeps the failure
    status = run_campaign(plan, store, spec, workers=1, timeout_s=10.0, retry_failed=True,
                          progress=False)
    assert status == {"finished": 2, "failed": 0, "pending": 0, "failure_reasons": {}}
    with RunStore.open_read(store) as s:
        after = {r["run_id"]: r for r in s.rows()}
    assert after[0] == before[0] and after[1]["y"] == 4.0
