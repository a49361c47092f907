"""CLI: enginecal analyze — CSV and MDF4 files, JSON keys, one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from enginecal.analysis.io import write_pressure_mdf
from enginecal.analysis.pressure import CylinderGeometry
from enginecal.engines.spec import load_engine

STEP = 1.0
THETA = -360.0 + STEP * np.arange(int(720 / STEP))
SUMMARY_KEYS = {"cycles", "cov_imep_pct", "imep_net_mean_kpa", "mfb50_mean_deg",
                "burn_10_90_mean_deg", "peak_pressure_mean_bar"}
CYCLE_KEYS = {"cycle", "imep_gross_kpa", "imep_net_kpa", "mfb10_deg", "mfb50_deg", "mfb90_deg",
              "burn_10_90_deg", "peak_pressure_bar"}


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "enginecal.cli", *args], capture_output=True, text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def long_form():
    geo = CylinderGeometry.from_spec(load_engine())
    v = geo.volume_m3(THETA)
    v1 = geo.clearance_volume_m3 + geo.displacement_m3
    cl = np.abs(THETA) <= 180.0
    u = np.clip((THETA + 15.0) / 50.0, 0.0, None)
    xb = 1.0 - np.exp(-5.0 * u**3)
    cyc, th, pr = [], [], []
    for i, s in enumerate((0.95, 1.0, 1.05, 1.02)):
        p = np.where(THETA < -180.0, 50e3, 105e3)
        fired = 50e3 * (v1 / v) ** 1.3 + s * 2e7 * xb * (geo.clearance_volume_m3 / v) ** 1.3
        cyc.append(np.full(THETA.size, i))
        th.append(THETA)
        pr.append(np.where(cl, fired, p))
    return np.concatenate(cyc), np.concatenate(th), np.concatenate(pr)


def _csv(path, cyc, th, p):
    pacsv.write_csv(pa.table({"cycle": cyc, "crank_deg": th, "pressure_kpa": p / 1e3}), path)
    return path


def _check_json(r):
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert SUMMARY_KEYS <= set(data["summary"])
    assert data["summary"]["cycles"] == 4
    assert len(data["cycles"]) == 4
    assert CYCLE_KEYS <= set(data["cycles"][0])
    assert "mfb_rw" not in data["cycles"][0]
    return data


def test_analyze_csv_and_mdf_agree(long_form, tmp_path):
    csv = _csv(tmp_path / "p.csv", *long_form)
    mf4 = write_pressure_mdf(tmp_path / "p.mf4", *long_form)
    a = _check_json(_run("analyze", str(csv), "--json"))
    b = _check_json(_run("analyze", str(mf4), "--pressure-unit", "kPa", "--json"))
    for k in SUMMARY_KEYS:
        assert b["summary"][k] == pytest.approx(a["summary"][k], rel=1e-9)
    r = _run("analyze", str(mf4), "--format", "mdf", "--spark-btdc", "20")
    assert r.returncode == 0, r.stderr
    assert "cov_imep_pct" in r.stdout and "mfb50_deg" in r.stdout


def _one_error(r, start):
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"error: {start}"), r.stderr
    assert "Traceback" not in r.stderr


def test_analyze_errors(long_form, tmp_path):
    _one_error(_run("analyze", str(tmp_path / "nope.csv"), "--json"), "path: ")
    cyc, th, p = long_form
    one = cyc == 0
    csv = _csv(tmp_path / "one.csv", cyc[one], th[one], p[one])
    _one_error(_run("analyze", str(csv)), "cycle: 1 cycle: at least 2 cycles")
    mf4 = write_pressure_mdf(tmp_path / "p.mf4", *long_form)
    _one_error(_run("analyze", str(mf4), "--crank-channel", "theta"), "crank_channel: ")
    _one_error(_run("analyze", str(mf4), "--peg", "bdc"), "peg: ")
