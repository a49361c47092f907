"""``enginecal analyze`` tried as a new user with measured traces of a single-cylinder engine.

The engine (bore 79.5 mm, stroke 95.5 mm, rod 159 mm, compression ratio 11) is not the bundled
one; its "measurements" are synthetic records (:mod:`enginecal.analysis.synthetic`) written as
the user's files would be: a 0..720 deg CSV in bar with firing TDC at 360 deg, and so on.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from enginecal.analysis.pressure import CylinderGeometry, analyze_cycles
from enginecal.analysis.synthetic import ideal_otto_cycle, synthetic_record
from enginecal.io import read_json

from .harness import run_cli

OWN = {"--bore-mm": "79.5", "--stroke-mm": "95.5", "--rod-mm": "159",
       "--compression-ratio": "11"}
OWN_ARGS = [x for kv in OWN.items() for x in kv]
GEO = CylinderGeometry(bore_m=0.0795, stroke_m=0.0955, conrod_m=0.159, compression_ratio=11.0)


def _csv(path, rec, unit="bar"):
    scale = {"bar": 1e5, "kPa": 1e3}[unit]
    pacsv.write_csv(pa.table({"cycle": rec["cycle"], "crank_deg": rec["crank_deg"],
                              f"pressure_{unit.lower()}": rec["pressure_pa"] / scale}), path)
    return path


def _ok(args):
    r = run_cli(["analyze", *map(str, args), "--json"])
    assert r.exit_code == 0, r.stderr
    assert "Traceback" not in r.stderr
    return json.loads(r.stdout), [ln for ln in r.stderr.splitlines() if ln]


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """The user's file: 0..720 deg, bar, firing TDC at 360 deg, spark 25 deg BTDC."""
    d = tmp_path_factory.mktemp("cell")
    rec = synthetic_record(GEO, cycles=10, seed=21, noise_pa=150.0, tdc_at_deg=360.0,
                           burn_start_deg=-18.0)
    return _csv(d / "cell.csv", rec), rec


def test_own_geometry_from_options_is_used_and_reported(cell):
    path, rec = cell
    out, err = _ok([path, *OWN_ARGS, "--tdc-offset-deg", "360", "--spark-btdc", "25"])
    g = out["geometry"]
    assert g["source"] == "options" and g["assumed"] is False
    assert (g["bore_mm"], g["stroke_mm"], g["rod_mm"], g["compression_ratio"]) == (
        79.5, 95.5, 159.0, 11.0)
    assert g["displacement_cc"] == pytest.approx(474.05, abs=0.01)
    assert out["warnings"] == [] and err == []
    ref = {k: v.copy() for k, v in rec.items()}
    _, s = analyze_cycles(**ref, geometry=GEO, tdc_offset_deg=360.0, spark_deg=-25.0)
    assert out["summary"]["imep_net_mean_kpa"] == pytest.approx(s["imep_net_mean_kpa"],
                                                                 rel=1e-6)
    assert out["summary"]["cycles"] == 10 and out["cycles"][0]["combustion"] == "fired"


def test_imep_against_the_analytic_work_of_the_own_engine(tmp_path):
    theta = -360.0 + 0.5 * np.arange(1440)
    works = []
    cyc, th, pr = [], [], []
    for i, jr in enumerate((2.6, 3.0, 3.4)):
        p, wg, wn = ideal_otto_cycle(GEO, theta, p_intake_pa=55e3, jump_ratio=jr)
        cyc.append(np.full(theta.size, i + 1))
        th.append(theta)
        pr.append(p)
        works.append((wg, wn))
    rec = {"cycle": np.concatenate(cyc), "crank_deg": np.concatenate(th),
           "pressure_pa": np.concatenate(pr)}
    out, _ = _ok([_csv(tmp_path / "ideal.csv", rec, "kPa"), *OWN_ARGS])
    vd = GEO.displacement_m3
    for c, (wg, wn) in zip(out["cycles"], works, strict=True):
        assert c["imep_gross_kpa"] == pytest.approx(wg / vd / 1e3, rel=1e-3)
        assert c["imep_net_kpa"] == pytest.approx(wn / vd / 1e3, rel=1e-3)


def test_bundled_geometry_is_announced(cell):
    path, _ = cell
    out, err = _ok([path, "--tdc-offset-deg", "360"])
    assert out["geometry"]["source"] == "bundled engine" and out["geometry"]["assumed"] is True
    assert len(err) == 1 and err[0].startswith("warning: geometry: not given: using the bundled")
    assert out["warnings"][0].startswith("geometry: not given")


def test_geometry_file_and_override(cell, tmp_path):
    path, _ = cell
    g = tmp_path / "cell_geometry.toml"
    g.write_text("bore_mm = 79.5\nstroke_mm = 95.5\nrod_mm = 159.0\ncompression_ratio = 10\n")
    out, err = _ok([path, "--geometry", g, "--compression-ratio", "11", "--tdc-offset-deg",
                    "360"])
    assert out["geometry"]["source"] == "geometry file"
    assert out["geometry"]["path"] == str(g)
    assert out["geometry"]["compression_ratio"] == 11.0
    assert out["geometry"]["overridden"] == ["compression_ratio"]
    assert err == []


def test_0_to_720_without_offset_is_warned_with_the_fix(cell):
    path, _ = cell
    out, err = _ok([path, *OWN_ARGS])
    assert out["summary"]["imep_gross_mean_kpa"] < 0.0
    assert len(out["warnings"]) == 1 and "try --tdc-offset-deg 360" in out["warnings"][0]
    assert err == [f"warning: {out['warnings'][0]}"]


def test_spark_advance_sign(cell):
    path, _ = cell
    out, err = _ok([path, *OWN_ARGS, "--tdc-offset-deg", "360", "--spark-btdc", "-25"])
    assert any("did you mean --spark-btdc 25?" in w for w in out["warnings"])
    assert len(err) == len(out["warnings"])


def test_motored_cycles_report_null_mfb(tmp_path):
    rec = synthetic_record(GEO, cycles=5, motored=True, noise_pa=100.0)
    out, _ = _ok([_csv(tmp_path / "motored.csv", rec), *OWN_ARGS, "--spark-btdc", "20"])
    assert all(c["combustion"] == "motored" for c in out["cycles"])
    assert all(c["mfb50_deg"] is None and c["burn_10_90_deg"] is None for c in out["cycles"])
    assert out["summary"]["motored_cycles"] == 5 and out["summary"]["mfb50_mean_deg"] is None
    assert any(w.startswith("combustion: motored: all cycles are motored")
               for w in out["warnings"])


def test_stitched_blocks_and_an_incomplete_last_cycle(tmp_path):
    a = synthetic_record(GEO, cycles=5, seed=1, noise_pa=200.0)
    b = synthetic_record(GEO, cycles=5, seed=2, noise_pa=200.0, p_intake_pa=40e3,
                         p_exhaust_pa=125e3)
    rec = {"cycle": np.concatenate([a["cycle"], b["cycle"] + 5]),
           "crank_deg": np.concatenate([a["crank_deg"], b["crank_deg"]]),
           "pressure_pa": np.concatenate([a["pressure_pa"], b["pressure_pa"]])}
    keep = ~((rec["cycle"] == 10) & (rec["crank_deg"] > 0.0))
    rec = {k: v[keep] for k, v in rec.items()}
    out, _ = _ok([_csv(tmp_path / "two_blocks.csv", rec), *OWN_ARGS])
    s = out["summary"]
    assert s["cycles"] == 9 and s["incomplete_cycles"] == 1 and s["dropped_cycles"] == [10]
    assert s["cov_imep_basis"] == "net" and s["imep_net_mean_kpa"] is not None
    assert any(w.startswith("cycle: boundary 5→6: the record is not continuous")
               for w in out["warnings"])
    assert any(w.startswith("cycle: 1 incomplete cycle dropped: 10 (")
               for w in out["warnings"])


def test_separate_indices_in_the_output(cell):
    path, _ = cell
    common = [path, *OWN_ARGS, "--tdc-offset-deg", "360", "--spark-btdc", "25"]
    base, _ = _ok(common)
    rw, _ = _ok([*common, "--rw-index", "1.25"])
    hr, _ = _ok([*common, "--gamma", "1.36"])
    peg, _ = _ok([*common, "--peg", "polytropic", "--peg-index", "1.32"])
    assert rw["options"]["rw_index"] == 1.25 and rw["options"]["gamma"] == 1.32
    c0, c_rw, c_hr = base["cycles"][0], rw["cycles"][0], hr["cycles"][0]
    assert c_rw["mfb50_deg"] != pytest.approx(c0["mfb50_deg"], abs=1e-3)
    assert c_rw["mfb50_hr_deg"] == c0["mfb50_hr_deg"]
    assert c_hr["mfb50_hr_deg"] != pytest.approx(c0["mfb50_hr_deg"], abs=1e-3)
    assert c_hr["mfb50_deg"] == c0["mfb50_deg"]
    assert abs(peg["cycles"][0]["peg_offset_kpa"]) < 1.0  # the record is absolute already


def test_out_file_has_the_artifact_header(cell, tmp_path):
    path, _ = cell
    dest = tmp_path / "result.json"
    out, _ = _ok([path, *OWN_ARGS, "--tdc-offset-deg", "360", "--out", dest])
    saved = read_json(dest, format="enginecal.pressure_analysis", version=1)
    assert saved["summary"] == out["summary"] and saved["geometry"] == out["geometry"]


def test_help_lists_layouts_units_and_an_example():
    r = run_cli(["analyze", "--help"])
    assert r.exit_code == 0
    text = " ".join(r.stdout.split())
    for needle in ("cycle integer cycle number", "crank_deg crank angle, deg: -360..360 or "
                   "0..720", "pressure_kpa cylinder pressure, kPa", "pressure_bar",
                   "--tdc-offset-deg", "--bore-mm", "--rod-mm", "--compression-ratio",
                   "--geometry", "--rw-index", "--peg-index", "--gamma", "Example",
                   "enginecal analyze cell.csv"):
        assert needle in text, needle
