"""CLI: enginecal simulate / wot — JSON keys, traces, one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from enginecal.sim.operating_point import OUTPUT_KEYS


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "enginecal.cli", *args], capture_output=True, text=True,
        timeout=600,
    )


def test_simulate_prints_the_system_keys_and_writes_traces(tmp_path):
    out = tmp_path / "traces.parquet"
    r = _run("simulate", "--rpm", "3000", "--throttle-dia-cm", "2.0", "--spark-btdc", "30",
             "--traces", str(out), "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert set(OUTPUT_KEYS) <= set(data)
    assert data["converged"] is True
    assert data["inputs"]["rpm"] == 3000.0 and data["inputs"]["spark_btdc"] == 30.0
    t = pq.read_table(out)
    for col in ("cylinder", "crank_deg", "pressure_kpa", "temperature_k",
                "intake_flow_kg_per_s", "exhaust_flow_kg_per_s", "mfb", "phase"):
        assert col in t.column_names
    cyl = np.asarray(t["cylinder"])
    p = np.asarray(t["pressure_kpa"])
    assert set(np.unique(cyl)) == {1, 2, 3, 4}
    # the trace's peak is the reported peak pressure (closed-phase rows of the same cycle)
    assert np.nanmax(p) / 100.0 == pytest.approx(data["peak_pressure_bar"], rel=0.05)


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--rpm", "8000", "--throttle-dia-cm", "2"], "rpm"),
        (["--rpm", "2000", "--throttle-dia-cm", "2", "--icl-atdc", "150"], "icl_atdc"),
        (["--rpm", "2000", "--throttle-dia-cm", "2", "--p-amb-kpa", "-5"], "p_amb_kpa"),
        (["--rpm", "2000", "--throttle-dia-cm", "2", "--spark-btdc", "late"], "spark_btdc"),
        (["--rpm", "2000", "--bmep-kpa", "1900", "--spark-btdc", "25"], "bmep_kpa"),
    ],
)
def test_simulate_rejects_requests_that_cannot_be_met(args, field):
    r = _run("simulate", *args)
    assert r.returncode == 2
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}:"), r.stderr
    assert "Traceback" not in r.stderr


def test_wot_single_speed_json():
    r = _run("wot", "--rpm", "4000", "--json")
    assert r.returncode == 0, r.stderr
    pts = json.loads(r.stdout)["points"]
    assert len(pts) == 1 and pts[0]["rpm"] == 4000.0
    assert set(OUTPUT_KEYS) <= set(pts[0])
    assert 0.0 < pts[0]["spark_btdc"] < 50.0


def test_wot_rejects_a_bad_speed_range():
    r = _run("wot", "--rpm", "6500:1000:500")
    assert r.returncode == 2 and r.stderr.startswith("error: rpm:")


def test_testcell_json_and_long_form_output(tmp_path):
    out = tmp_path / "cell.parquet"
    r = _run("testcell", "--rpm", "3000", "--throttle-dia-cm", "1.6", "--spark-btdc", "28",
             "--cycles", "6", "--seed", "2", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["summary"]["cycles"] == 6 and data["summary"]["seed"] == 2
    assert data["summary"]["cov_imep_pct"] > 0.0
    t = pq.read_table(out)
    assert t.column_names == ["cycle", "crank_deg", "pressure_kpa"]
    assert set(np.unique(np.asarray(t["cycle"]))) == set(range(1, 7))


def test_testcell_rejects_one_cycle_and_a_bad_output_name():
    r = _run("testcell", "--rpm", "3000", "--throttle-dia-cm", "1.6", "--cycles", "1")
    assert r.returncode == 2 and r.stderr.startswith("error: cycles: 1:")
    r = _run("testcell", "--rpm", "3000", "--throttle-dia-cm", "1.6", "--out", "x.csv")
    assert r.returncode == 2 and r.stderr.startswith("error: out:")
