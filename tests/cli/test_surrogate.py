"""CLI: train, predict, model export-onnx, sensor maf build/predict (synthetic data, fast)."""

from __future__ import annotations

import json
import sys

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from enginecal.cli import main

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parents[1] / "sensors"))
from test_maf_unit import synthetic_runs


def run(capsys, *args):
    with pytest.raises(SystemExit) as e:
        main(list(args))
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def ok(capsys, *args):
    try:
        main(list(args))
    except SystemExit as e:
        assert e.code in (0, None), capsys.readouterr().err
    return capsys.readouterr().out


@pytest.fixture(scope="module")
def table_path(tmp_path_factory):
    rng = np.random.default_rng(0)
    n = 400
    a, b = rng.uniform(-1, 1, n), rng.uniform(0, 2, n)
    cmv = np.where(rng.uniform(size=n) < 0.5, "unblocked", "blocked")
    y = 3.0 + np.sin(2 * a) + 0.5 * b ** 2 + (cmv == "blocked") * 0.4
    p = tmp_path_factory.mktemp("cli") / "data.csv"
    pacsv.write_csv(pa.table({"a": a, "b": b, "cmv": cmv, "y": y}), p)
    return p


def test_train_fixed_structure_and_predict(capsys, table_path, tmp_path):
    model = tmp_path / "m.json"
    out = ok(capsys, "train", "--data", str(table_path), "--inputs", "a,b,cmv", "--output", "y",
             "--structure", "3-6-6-1", "--seed", "1", "--restarts", "1", "--epochs", "60",
             "--out", str(model), "--json")
    s = json.loads(out)
    assert s["structure"] == "3-6-6-1" and s["test_within_5pct"] > 0.95
    assert s["test_rmse"] > 0 and s["train_rmse"] > 0 and model.is_file()
    q = tmp_path / "q.csv"
    pacsv.write_csv(pa.table({"a": [0.1, 5.0], "b": [1.0, 1.0],
                              "cmv": ["blocked", "unblocked"]}), q)
    pred = tmp_path / "p.parquet"
    out = ok(capsys, "predict", "--model", str(model), "--data", str(q), "--out", str(pred),
             "--check-domain")
    assert "1 outside the model's validity domain" in out
    t = pq.read_table(pred).to_pydict()
    assert t["in_domain"] == [True, False] and "a = 5 outside" in t["domain_reason"][1]
    assert t["y"][0] == pytest.approx(3.0 + np.sin(0.2) + 0.5 + 0.4, rel=0.03)
    onnx_path = tmp_path / "m.onnx"
    out = ok(capsys, "model", "export-onnx", str(model), "--out", str(onnx_path))
    assert onnx_path.is_file() and "3-6-6-1" in out
    diff = float(out.rsplit("difference", 1)[1])
    assert diff < 1e-6


def test_train_search(capsys, table_path, tmp_path):
    out = ok(capsys, "train", "--data", str(table_path), "--inputs", "a,b,cmv", "--output", "y",
             "--search", "--start", "2", "--max-hidden", "6", "--restarts", "1", "--epochs",
             "60", "--out", str(tmp_path / "s.npz"), "--json")
    s = json.loads(out)
    assert s["criterion_met"] and s["structure"].startswith("3-")
    assert s["test_within_5pct"] >= 0.95


@pytest.mark.parametrize(("args", "message"), [
    (["--inputs", "a,zz", "--structure", "2-3-3-1"], "error: columns: 'zz' missing"),
    (["--inputs", "a,b", "--structure", "2-30-30-1"], "error: data: 320 training rows: a "
     "2-30-30-1 network has 1051 parameters"),
    (["--inputs", "a,b", "--structure", "2-3-3-1", "--search"], "error: structure: give "
     "exactly one of"),
    (["--inputs", "a,b", "--structure", "2-3-1"], "error: structure: '2-3-1': write i-h1-h2-o"),
])
def test_train_bad_input(capsys, table_path, tmp_path, args, message):
    code, _, err = run(capsys, "train", "--data", str(table_path), "--output", "y", "--out",
                       str(tmp_path / "m.json"), *args)
    assert code == 2 and err.startswith(message) and err.count("\n") == 1


def test_train_bad_data(capsys, tmp_path):
    p = tmp_path / "nan.csv"
    pacsv.write_csv(pa.table({"a": [1.0, float("nan"), 3.0] * 20, "y": [1.0, 2.0, 3.0] * 20}), p)
    code, _, err = run(capsys, "train", "--data", str(p), "--inputs", "a", "--output", "y",
                       "--structure", "1-2-2-1", "--out", str(tmp_path / "m.json"))
    assert code == 2 and err.startswith("error: a: row 1 = nan: inputs must be finite")
    p = tmp_path / "const.csv"
    pacsv.write_csv(pa.table({"a": np.arange(60.0), "y": np.full(60, 2.0)}), p)
    code, _, err = run(capsys, "train", "--data", str(p), "--inputs", "a", "--output", "y",
                       "--structure", "1-2-2-1", "--out", str(tmp_path / "m.json"))
    assert code == 2 and err.startswith("error: y: constant 2.0: the output must vary")


def test_sensor_maf_build_and_predict(capsys, tmp_path):
    runs = synthetic_runs(500, 250)
    p = tmp_path / "runs.parquet"
    pq.write_table(pa.table({k: (v.tolist() if v.dtype.kind == "O" else v)
                             for k, v in runs.items()}), p)
    sensor = tmp_path / "maf.json"
    out = ok(capsys, "sensor", "maf", "build", "--store", str(p), "--out", str(sensor),
             "--restarts", "1", "--epochs", "60", "--max-hidden", "10",
             "--temperature-exponent", "1", "--json")
    s = json.loads(out)
    assert s["reference_structure"].startswith("5-") and s["compensation_structure"].startswith(
        "6-")
    out = ok(capsys, "sensor", "maf", "predict", "--sensor", str(sensor), "--rpm", "3000",
             "--icl-atdc", "115", "--ecl-btdc", "111", "--map-kpa", "60", "--cmv", "unblocked",
             "--p-amb-kpa", "90", "--t-amb-k", "310", "--json")
    r = json.loads(out)
    assert r["air_flow_kg_per_h"] == pytest.approx(
        r["pressure_similarity_kg_per_h"] * r["compensation_factor"] * r["temperature_factor"])
    assert r["temperature_factor"] == pytest.approx(298.15 / 310)
    code, _, err = run(capsys, "sensor", "maf", "predict", "--sensor", str(sensor), "--rpm",
                       "3000", "--icl-atdc", "115", "--ecl-btdc", "111", "--map-kpa", "60",
                       "--cmv", "half")
    assert code == 2 and err.startswith("error: cmv: 'half': allowed")

