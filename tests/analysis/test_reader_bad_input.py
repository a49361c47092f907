"""The one pressure reader: every format through enginecal.io, one line for every bad input."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from enginecal.analysis.io import (
    read_pressure_file,
    read_pressure_mdf,
    read_pressure_table,
    validate_pressure_data,
    write_pressure_mdf,
)
from enginecal.analysis.pressure import CylinderGeometry
from enginecal.analysis.synthetic import synthetic_record
from enginecal.errors import EnginecalError

GEO = CylinderGeometry(bore_m=0.0795, stroke_m=0.0955, conrod_m=0.159, compression_ratio=11.0)


@pytest.fixture(scope="module")
def rec():
    return synthetic_record(GEO, cycles=12, seed=11, noise_pa=50.0)


def _one_line(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg and "Traceback" not in msg
    return msg


def test_all_formats_read_the_same(rec, tmp_path):
    t = pa.table({"cycle": rec["cycle"], "crank_deg": rec["crank_deg"],
                  "pressure_bar": rec["pressure_pa"] / 1e5})
    pacsv.write_csv(t, tmp_path / "p.csv")
    pq.write_table(t, tmp_path / "p.parquet")
    write_pressure_mdf(tmp_path / "p.mf4", rec["cycle"], rec["crank_deg"], rec["pressure_pa"])
    for name in ("p.csv", "p.parquet", "p.mf4"):
        d = read_pressure_file(tmp_path / name)
        np.testing.assert_array_equal(d["cycle"], rec["cycle"])
        np.testing.assert_allclose(d["pressure_pa"], rec["pressure_pa"], rtol=1e-12)
    np.testing.assert_allclose(read_pressure_table(tmp_path / "p.csv")["pressure_pa"],
                               rec["pressure_pa"], rtol=1e-12)
    # a format override: the same CSV under another name
    (tmp_path / "p.dat").write_bytes((tmp_path / "p.csv").read_bytes())
    d = read_pressure_file(tmp_path / "p.dat", "csv")
    np.testing.assert_allclose(d["pressure_pa"], rec["pressure_pa"], rtol=1e-12)


def test_other_column_names_in_tables_and_units(rec, tmp_path):
    path = tmp_path / "own.csv"
    pacsv.write_csv(pa.table({"zyklus": rec["cycle"], "kw": rec["crank_deg"],
                              "p_zyl": rec["pressure_pa"] / 1e5}), path)
    d = read_pressure_file(path, cycle_channel="zyklus", crank_channel="kw",
                           pressure_channel="p_zyl", pressure_unit="bar")
    np.testing.assert_allclose(d["pressure_pa"], rec["pressure_pa"], rtol=1e-12)
    with pytest.raises(EnginecalError) as e:
        read_pressure_file(path, crank_channel="theta", cycle_channel="zyklus")
    assert _one_line(e).startswith("crank_channel: column 'theta' not found: available columns")
    with pytest.raises(EnginecalError) as e:
        read_pressure_file(path)
    assert _one_line(e).startswith("cycle: missing column: ")
    pa_path = tmp_path / "pa.parquet"
    pq.write_table(pa.table({"cycle": rec["cycle"], "crank_deg": rec["crank_deg"],
                             "pressure_pa": rec["pressure_pa"]}), pa_path)
    np.testing.assert_allclose(read_pressure_file(pa_path)["pressure_pa"], rec["pressure_pa"])


def test_a_0_to_720_record_with_one_wrap_is_accepted_but_not_a_swap():
    th = np.mod(np.arange(-360.0, 360.0, 1.0), 720.0)  # 360..719, 0..359
    cyc = np.repeat([1, 2], th.size)
    c, t, _ = validate_pressure_data(cyc, np.tile(th, 2), np.ones(2 * th.size))
    assert c.dtype == np.int64 and t.size == 2 * th.size
    twice = np.concatenate([th[:400], th[:320]])  # wraps and then overlaps its start
    with pytest.raises(EnginecalError, match="must increase within each cycle"):
        validate_pressure_data(cyc, np.tile(twice, 2), np.ones(2 * th.size))


@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.6, 0.9, 0.995])
def test_truncated_mdf4_is_one_line(rec, tmp_path, fraction):
    full = write_pressure_mdf(tmp_path / "p.mf4", rec["cycle"], rec["crank_deg"],
                              rec["pressure_pa"])
    data = full.read_bytes()
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(EnginecalError) as e:
        read_pressure_file(cut)
    assert _one_line(e).startswith(f"path: {cut}: not a readable MDF4 file")
    with pytest.raises(EnginecalError):
        read_pressure_mdf(cut)


@pytest.mark.parametrize("ext", ["csv", "parquet", "mf4"])
@pytest.mark.parametrize("case", ["binary", "directory", "truncated", "text", "inf"])
def test_bad_files_are_one_line(rec, tmp_path, ext, case):
    good = tmp_path / f"good.{ext}"
    cols = {"cycle": rec["cycle"], "crank_deg": rec["crank_deg"],
            "pressure_kpa": rec["pressure_pa"] / 1e3}
    if ext == "mf4":
        write_pressure_mdf(good, rec["cycle"], rec["crank_deg"], rec["pressure_pa"])
    elif ext == "csv":
        pacsv.write_csv(pa.table(cols), good)
    else:
        pq.write_table(pa.table(cols), good)
    path = tmp_path / f"bad.{ext}"
    if case == "binary":
        path.write_bytes(bytes(range(256)) * 40)
    elif case == "directory":
        path.mkdir()
    elif case == "truncated":
        path.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    elif case == "text":
        text = np.array([f"{v:.3f}" for v in cols["pressure_kpa"]], dtype=object)
        text[100] = "12,5 kPa"
        t = pa.table({**{k: v for k, v in cols.items() if k != "pressure_kpa"},
                      "pressure_kpa": pa.array(list(text))})
        if ext == "mf4":
            from enginecal.io import write_table

            write_table(path, t)
        elif ext == "csv":
            pacsv.write_csv(t, path)
        else:
            pq.write_table(t, path)
    else:  # inf
        p = cols["pressure_kpa"].copy()
        p[50] = np.inf
        if ext == "mf4":
            write_pressure_mdf(path, rec["cycle"], rec["crank_deg"], p * 1e3)
        else:
            t = pa.table({**cols, "pressure_kpa": p})
            (pacsv.write_csv if ext == "csv" else pq.write_table)(t, path)
    if case == "truncated" and ext == "csv":
        # half a CSV is still a CSV: its last cycle is short, and the analysis drops it
        from enginecal.analysis.pressure import analyze_cycles

        _, summary = analyze_cycles(**read_pressure_file(path), geometry=GEO)
        assert summary["incomplete_cycles"] == 1 and summary["cycles"] >= 5
        return
    with pytest.raises(EnginecalError) as e:
        read_pressure_file(path)
    msg = _one_line(e)
    expected = {"binary": "path: ", "directory": "path: ", "truncated": "path: ",
                "text": "pressure_kpa: non-numeric value", "inf": "pressure_kpa: "}[case]
    assert msg.startswith(expected), msg
    if case == "directory":
        assert msg.endswith("is a directory: a file is needed")
