"""``enginecal fit-combustion`` with malformed input: one line, exit 2, before any simulation,
and no figure written."""

from __future__ import annotations

import time

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from enginecal.analysis.synthetic import wiebe_mfb

from .harness import assert_unchanged, assert_user_error, snapshot

POINT = ["--rpm", "2000", "--spark-btdc", "25", "--p-ivc-kpa", "50"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("mfb")
    th = np.arange(-30.0, 60.0, 0.5)
    x = wiebe_mfb(th, -20.0, 45.0)
    good = pa.table({"crank_deg": th, "mfb": x})
    pacsv.write_csv(good, d / "good.csv")
    pq.write_table(good, d / "good.parquet")
    (d / "empty.csv").write_bytes(b"")
    (d / "binary.csv").write_bytes(bytes(range(256)) * 8)
    (d / "binary.parquet").write_bytes(bytes(range(256)) * 8)
    data = (d / "good.parquet").read_bytes()
    (d / "truncated.parquet").write_bytes(data[: len(data) // 2])
    (d / "folder.csv").mkdir()
    (d / "figdir.png").mkdir()
    (d / "good.txt").write_bytes((d / "good.csv").read_bytes())
    (d / "header.csv").write_text("crank_deg,mfb\n")
    pacsv.write_csv(pa.table({"crank_deg": th, "mfb": pa.array([f"{v:.3f}%" for v in x])}),
                    d / "text.csv")
    nan = x.copy()
    nan[20] = np.nan
    pq.write_table(pa.table({"crank_deg": th, "mfb": nan}), d / "nan.parquet")
    inf = th.copy()
    inf[3] = np.inf
    pq.write_table(pa.table({"crank_deg": inf, "mfb": x}), d / "inf.parquet")
    pacsv.write_csv(pa.table({"crank_deg": th, "mfb": 100.0 * x}), d / "percent.csv")
    pacsv.write_csv(pa.table({"angle": th, "mfb": x}), d / "columns.csv")
    pacsv.write_csv(pa.table({"crank_deg": th, "burned": x}), d / "nomfb.csv")
    pacsv.write_csv(pa.table({"cycle": np.repeat([1, 2], th.size // 2), "crank_deg": th,
                              "pressure_kpa": 100.0 + x}), d / "cycles.csv")
    (d / "good.mf4").write_bytes(b"")
    return d


CASES = [
    (["--mfb", "missing.csv"], r"^error: mfb: .*missing\.csv': file not found$"),
    (["--mfb", "folder.csv"], r"^error: mfb: .*is a directory"),
    (["--mfb", "empty.csv"], r"^error: mfb: .*empty file$"),
    (["--mfb", "binary.csv"], r"^error: (mfb|crank_deg): "),
    (["--mfb", "binary.parquet"], r"^error: mfb: .*not a readable parquet file"),
    (["--mfb", "truncated.parquet"], r"^error: mfb: .*not a readable parquet file"),
    (["--mfb", "header.csv"], r"^error: mfb: .*no data rows"),
    (["--mfb", "text.csv"], r"^error: mfb: non-numeric value '.*%': numbers only$"),
    (["--mfb", "nan.parquet"], r"^error: mfb: nan in row 21: finite numbers only$"),
    (["--mfb", "inf.parquet"], r"^error: crank_deg: inf: finite crank angles only$"),
    (["--mfb", "percent.csv"], r"^error: mfb: range 0\.\.100: .*not percent"),
    (["--mfb", "columns.csv"], r"^error: crank_deg: missing column: "),
    (["--mfb", "nomfb.csv"], r"^error: mfb: missing column: "),
    (["--mfb", "cycles.csv"], r"^error: cycle: 2 cycles: one cycle per file"),
    (["--mfb", "good.txt"], r"^error: mfb: .*unknown extension '\.txt'"),
    (["--mfb", "good.csv", "--mfb-blocked", "missing.csv"], r"^error: mfb_blocked: .*not found"),
    # out-of-range operating point: refused before the engine is built
    (["--mfb", "good.csv", "--rpm", "1e6"], r"^error: rpm: 1e\+06: a finite number from 300"),
    (["--mfb", "good.csv", "--rpm", "nan"], r"^error: rpm: nan: "),
    (["--mfb", "good.csv", "--spark-btdc", "-400"], r"^error: spark_btdc: -400: "),
    (["--mfb", "good.csv", "--p-ivc-kpa", "0"], r"^error: p_ivc_kpa: 0: "),
    (["--mfb", "good.csv", "--t-ivc-k", "inf"], r"^error: t_ivc_k: inf: "),
    (["--mfb", "good.csv", "--residual-fraction", "2"], r"^error: residual_fraction: 2: "),
    (["--mfb", "good.csv", "--cmv", "half"], r"^error: cmv: 'half': "),
    (["--mfb", "good.csv", "--engine", "good.mf4"], r"^error: .*good\.mf4.*empty file"),
    # outputs
    (["--mfb", "good.csv", "--sequential"], r"^error: sequential: set: needs --mfb-blocked"),
    (["--mfb", "good.csv", "--figure", "fig.png"], r"^error: figure: .*needs --sequential"),
    (["--mfb", "good.csv", "--mfb-blocked", "good.parquet", "--sequential", "--figure",
      "good.csv"], r"^error: figure: .*extension must be one of \.png, \.pdf, \.svg$"),
    (["--mfb", "good.csv", "--mfb-blocked", "good.parquet", "--sequential", "--figure",
      "figdir.png"], r"^error: figure: .*is a directory"),
    (["--mfb", "good.csv", "--mfb-blocked", "good.parquet", "--sequential", "--figure",
      "good.parquet"], r"^error: figure: .*extension must be one of"),
    (["--mfb", "good.csv", "--mfb-blocked", "good.parquet", "--sequential", "--figure",
      "good.csv/fig.png"], r"^error: figure: .*is a file, not a folder"),
]


@pytest.mark.parametrize(("args", "match"), CASES, ids=[" ".join(c[0])[:60] for c in CASES])
def test_bad_input_is_one_line_before_any_simulation(files, args, match):
    snap = snapshot(files)
    # the operating point, unless the case sets one of its options itself
    point = [x for k, v in zip(POINT[::2], POINT[1::2], strict=True) if k not in args
             for x in (k, v)]
    start = time.perf_counter()
    assert_user_error(["fit-combustion", *args, *point], match, cwd=files)
    assert time.perf_counter() - start < 20.0  # no cycle simulation ran
    assert_unchanged(files, snap)
