"""``enginecal analyze`` with malformed or hostile input: one line, exit 2, no output file."""

from __future__ import annotations

import os

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from enginecal.analysis.io import write_pressure_mdf
from enginecal.analysis.pressure import CylinderGeometry
from enginecal.analysis.synthetic import synthetic_record

from .harness import assert_unchanged, assert_user_error, run_cli, snapshot

GEO = CylinderGeometry(bore_m=0.0795, stroke_m=0.0955, conrod_m=0.159, compression_ratio=11.0)
OWN = ["--bore-mm", "79.5", "--stroke-mm", "95.5", "--rod-mm", "159", "--compression-ratio",
       "11"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    rec = synthetic_record(GEO, cycles=4, seed=31)
    cols = {"cycle": rec["cycle"], "crank_deg": rec["crank_deg"],
            "pressure_kpa": rec["pressure_pa"] / 1e3}
    pacsv.write_csv(pa.table(cols), d / "good.csv")
    pq.write_table(pa.table(cols), d / "good.parquet")
    write_pressure_mdf(d / "good.mf4", rec["cycle"], rec["crank_deg"], rec["pressure_pa"])
    for ext in ("csv", "parquet", "mf4"):
        good = (d / f"good.{ext}").read_bytes()
        (d / f"empty.{ext}").write_bytes(b"")
        (d / f"binary.{ext}").write_bytes(bytes(range(256)) * 16)
        (d / f"truncated.{ext}").write_bytes(good[: len(good) // 3])
    (d / "folder.csv").mkdir()
    text = pa.table({"cycle": cols["cycle"], "crank_deg": cols["crank_deg"],
                     "pressure_kpa": pa.array([f"{v:.2f} kPa" for v in cols["pressure_kpa"]])})
    pacsv.write_csv(text, d / "text.csv")
    pq.write_table(text, d / "text.parquet")
    nan = cols["pressure_kpa"].copy()
    nan[700] = np.nan
    pq.write_table(pa.table({**cols, "pressure_kpa": nan}), d / "nan.parquet")
    inf = cols["crank_deg"].copy()
    inf[10] = np.inf
    pq.write_table(pa.table({**cols, "crank_deg": inf}), d / "inf.parquet")
    pacsv.write_csv(pa.table({"cycle": cols["cycle"], "angle": cols["crank_deg"],
                              "pressure_kpa": cols["pressure_kpa"]}), d / "columns.csv")
    (d / "unicode_é✓.csv").write_bytes((d / "good.csv").read_bytes())
    return d


CASES = [
    (["missing.csv"], r"^error: path: .*missing\.csv: file not found$"),
    (["folder.csv"], r"^error: path: .*folder\.csv: is a directory"),
    (["good.xlsx"], r"^error: format: unknown extension '\.xlsx'"),
    (["good.csv", "--format", "xls"], r"^error: format: 'xls': one of csv, parquet, mdf$"),
    *[([f"empty.{e}"], r"^error: path: .*: empty file$") for e in ("csv", "parquet", "mf4")],
    *[([f"binary.{e}"], r"^error: path: .*binary") for e in ("csv", "parquet", "mf4")],
    (["truncated.parquet"], r"^error: path: .*not a readable parquet file"),
    (["truncated.mf4"], r"^error: path: .*not a readable MDF4 file"),
    (["text.csv"], r"^error: pressure_kpa: non-numeric value '.* kPa': numbers only$"),
    (["text.parquet"], r"^error: pressure_kpa: non-numeric value"),
    (["nan.parquet"], r"^error: pressure_kpa: NaN in cycle 1: "),
    (["inf.parquet"], r"^error: crank_deg: non-finite value in cycle 1"),
    (["columns.csv"], r"^error: crank_deg: missing column: .*the file has angle, cycle"),
    (["good.csv", "--crank-channel", "theta"], r"^error: crank_channel: column 'theta' not"),
    (["good.mf4", "--pressure-channel", "p1"], r"^error: pressure_channel: channel 'p1' not"),
    (["good.csv", "--pressure-unit", "psi"], r"^error: pressure_unit: 'psi': one of kPa"),
    # absurd or incomplete geometry
    (["good.csv", "--bore-mm", "10000", "--stroke-mm", "95.5", "--rod-mm", "159",
      "--compression-ratio", "11"], r"^error: bore_mm: 10000: a finite number from 20 to 1000"),
    (["good.csv", "--bore-mm", "nan"], r"^error: bore_mm: nan: "),
    (["good.csv", "--bore-mm", "inf"], r"^error: bore_mm: inf: "),
    (["good.csv", "--compression-ratio", "1000"], r"^error: compression_ratio: 1000: "),
    (["good.csv", "--bore-mm", "80"], r"^error: geometry: --stroke-mm, --rod-mm, "
                                      r"--compression-ratio missing"),
    (["good.csv", "--bore-mm", "80", "--stroke-mm", "95.5", "--rod-mm", "40",
      "--compression-ratio", "11"], r"^error: rod_mm: 40: rod length / crank radius"),
    (["good.csv", "--geometry", "missing.toml"], r"^error: geometry: .*file not found$"),
    (["good.csv", "--geometry", "good.csv"], r"^error: geometry: .*invalid TOML"),
    (["good.csv", "--geometry", "binary.csv"], r"^error: geometry: .*(UTF-8|invalid TOML)"),
    (["good.csv", "--engine", "missing.toml"], r"^error: .*missing\.toml.*not found"),
    # out-of-range options
    (["good.csv", *OWN, "--gamma", "0.9"], r"^error: gamma: 0\.9: a finite number from 1\.05"),
    (["good.csv", *OWN, "--gamma", "nan"], r"^error: gamma: nan: "),
    (["good.csv", *OWN, "--rw-index", "5"], r"^error: rw_index: 5: "),
    (["good.csv", *OWN, "--peg-index", "1"], r"^error: peg_index: 1: "),
    (["good.csv", *OWN, "--spark-btdc", "400"], r"^error: spark_btdc: 400: "),
    (["good.csv", *OWN, "--tdc-offset-deg", "1e9"], r"^error: tdc_offset_deg: 1e\+09: "),
    (["good.csv", *OWN, "--peg", "bdc"], r"^error: peg: 'bdc': none, map or polytropic$"),
    (["good.csv", *OWN, "--peg", "map"], r"^error: map_kpa: missing: "),
    (["good.csv", *OWN, "--peg", "map", "--map-kpa", "-5"], r"^error: map_kpa: -5: "),
    (["good.csv", *OWN, "--gamma", "x"], r"^error: .*gamma"),
    (["good.csv", *OWN, "--bogus"], r"^error: .*bogus"),
    # outputs
    (["good.csv", *OWN, "--out", "result.txt"], r"^error: out: .*extension must be one of "
                                                r"\.json$"),
    (["good.csv", *OWN, "--out", "folder.csv"], r"^error: out: .*(directory|extension)"),
    (["good.csv", *OWN, "--out", "good.csv/x.json"], r"^error: out: .*not a folder"),
]


@pytest.mark.parametrize(("args", "match"), CASES, ids=[" ".join(c[0])[:60] for c in CASES])
def test_bad_input_is_one_line_and_writes_nothing(files, args, match):
    snap = snapshot(files)
    assert_user_error(["analyze", *args, "--json"], match, cwd=files)
    assert_unchanged(files, snap)


def test_output_equal_to_the_input_is_refused(files, tmp_path):
    data = tmp_path / "data.json"  # a CSV under a .json name, read with --format csv
    data.write_bytes((files / "good.csv").read_bytes())
    before = data.read_bytes()
    assert_user_error(["analyze", data, "--format", "csv", *OWN, "--out", data],
                      r"^error: out: .*is also an input")
    assert data.read_bytes() == before
    ok = run_cli(["analyze", data, "--format", "csv", *OWN, "--json"])
    assert ok.exit_code == 0, ok.stderr


def test_a_failed_analysis_keeps_the_previous_output(files, tmp_path):
    dest = tmp_path / "result.json"
    dest.write_text('{"previous": true}\n')
    assert_user_error(["analyze", files / "nan.parquet", *OWN, "--out", dest])
    assert dest.read_text() == '{"previous": true}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into any folder")
def test_unwritable_output_folder(files, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert_user_error(["analyze", files / "good.csv", *OWN, "--out", locked / "r.json"],
                          r"^error: out: .*not writable")
    finally:
        locked.chmod(0o700)


def test_unicode_and_long_names(files):
    r = run_cli(["analyze", files / "unicode_é✓.csv", *OWN, "--json"])
    assert r.exit_code == 0, r.stderr
    assert_user_error(["analyze", "x" * 5000 + ".csv", *OWN], r"^error: path: ")
