"""CLI: enginecal fit-combustion recovers C_β from a simulated unblocked MFB measurement."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from enginecal.engines.spec import load_engine
from enginecal.sim.cylinder import ClosedCylinder, IVCState


def test_fit_combustion_recovers_c_beta_from_a_csv(tmp_path):
    spec = load_engine()
    cyl = ClosedCylinder(spec)
    c_beta = 2.2
    ivc = IVCState.from_induction(spec, 2000.0, 50e3, 330.0, 0.12, c_beta=c_beta)
    tr = cyl.run(ivc, 2000.0, 25.0, "unblocked", c_beta=c_beta).traces
    path = tmp_path / "mfb.csv"
    keep = (tr["mfb"] > 0.005) & (tr["mfb"] < 0.995)
    rows = np.column_stack([tr["theta_deg"][keep], tr["mfb"][keep]])
    np.savetxt(path, rows, delimiter=",", header="crank_deg,mfb", comments="")
    r = subprocess.run(
        [sys.executable, "-m", "enginecal.cli", "fit-combustion", "--mfb", str(path),
         "--rpm", "2000", "--spark-btdc", "25", "--p-ivc-kpa", "50", "--t-ivc-k", "330",
         "--residual-fraction", "0.12", "--json"],
        capture_output=True, text=True, timeout=600,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["fitted"] == ["c_beta"]
    assert abs(out["c_beta"] / c_beta - 1.0) < 0.05
    assert out["c_m"] == spec.combustion.c_m_unblocked
    assert out["rms_mfb"] < 0.01


def test_fit_combustion_missing_file_is_one_line(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "enginecal.cli", "fit-combustion", "--mfb",
         str(tmp_path / "nope.csv"), "--rpm", "2000", "--spark-btdc", "25", "--p-ivc-kpa", "50"],
        capture_output=True, text=True, timeout=600,
    )
    assert r.returncode == 2 and r.stderr.startswith("error: mfb:")
    assert len(r.stderr.strip().splitlines()) == 1


def _write_mfb(path, cyl, spec, cmv, c_m, c_beta):
    ivc = IVCState.from_induction(spec, 2000.0, 50e3, 330.0, 0.12, c_beta=c_beta)
    tr = cyl.run(ivc, 2000.0, 25.0, cmv, c_m=c_m, c_beta=c_beta).traces
    keep = (tr["mfb"] > 0.005) & (tr["mfb"] < 0.995)
    np.savetxt(path, np.column_stack([tr["theta_deg"][keep], tr["mfb"][keep]]), delimiter=",",
               header="crank_deg,mfb", comments="")


def test_fit_combustion_joint_and_sequential_with_figure(tmp_path):
    spec = load_engine()
    cyl = ClosedCylinder(spec)
    _write_mfb(tmp_path / "u.csv", cyl, spec, "unblocked", 1.0, 2.5)
    _write_mfb(tmp_path / "b.csv", cyl, spec, "blocked", 1.75, 2.5)
    fig = tmp_path / "fig.png"
    r = subprocess.run(
        [sys.executable, "-m", "enginecal.cli", "fit-combustion", "--mfb", str(tmp_path / "u.csv"),
         "--mfb-blocked", str(tmp_path / "b.csv"), "--rpm", "2000", "--spark-btdc", "25",
         "--p-ivc-kpa", "50", "--residual-fraction", "0.12", "--sequential", "--figure",
         str(fig), "--json"],
        capture_output=True, text=True, timeout=600,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert abs(out["c_beta"] / 2.5 - 1.0) < 0.05 and abs(out["c_m"] / 1.75 - 1.0) < 0.05
    assert out["sequential"]["c_beta"] == 2.5 and out["sequential"]["c_m"] == 1.75
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
