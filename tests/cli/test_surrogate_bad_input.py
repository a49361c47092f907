"""``train``, ``predict`` and ``model export-onnx`` given bad input, as a new user would: one
line ``error: ...``, exit 2, no traceback, no partial output, no input overwritten."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from .harness import assert_unchanged, assert_user_error, run_cli, snapshot


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A training table, a trained model and a query table (built once)."""
    d = tmp_path_factory.mktemp("surrogate_bad")
    rng = np.random.default_rng(0)
    n = 200
    a, b = rng.uniform(-1, 1, n), rng.uniform(0, 2, n)
    cmv = np.where(rng.uniform(size=n) < 0.5, "unblocked", "blocked")
    y = 3.0 + np.sin(2 * a) + 0.5 * b ** 2 + (cmv == "blocked") * 0.4
    data = d / "data.csv"
    pacsv.write_csv(pa.table({"a": a, "b": b, "cmv": cmv, "y": y}), data)
    model = d / "m.json"
    res = run_cli(["train", "--data", data, "--inputs", "a,b,cmv", "--output", "y",
                   "--structure", "3-3-3-1", "--restarts", "1", "--epochs", "20", "--out",
                   model])
    assert res.exit_code == 0, res.stderr
    query = d / "q.csv"
    pacsv.write_csv(pa.table({"a": [0.1, 0.2], "b": [1.0, 1.5], "cmv": ["blocked"] * 2}), query)
    return {"dir": d, "data": data, "model": model, "query": query}


def _bad_models(d, model_text: str) -> dict:
    """Model files a user might hand over by mistake (name -> path)."""
    good = json.loads(model_text)
    out = {}

    def put(name, content, mode="w"):
        p = d / f"bad_{name}.json"
        if mode == "wb":
            p.write_bytes(content)
        else:
            p.write_text(content)
        out[name] = p

    put("empty", "")
    put("binary", b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "wb")
    put("truncated", model_text[: len(model_text) // 3])
    put("not_object", "[1, 2]")
    put("other_format", json.dumps({"format": "something", "version": 1}))
    put("future_version", json.dumps({**good, "version": 99}))
    shapes = json.loads(model_text)
    shapes["state"]["weights"] = shapes["state"]["weights"][:-3]
    put("weights_shape", json.dumps(shapes))
    xlo = json.loads(model_text)
    xlo["state"]["x_lo"] = xlo["state"]["x_lo"][:1]
    put("x_lo_shape", json.dumps(xlo))
    pts = json.loads(model_text)
    pts["state"]["domain"]["points"] = [[1.0, 2.0]]
    put("domain_shape", json.dumps(pts))
    typ = json.loads(model_text)
    typ["state"]["weights"] = "many"
    put("wrong_type", json.dumps(typ))
    nan = json.loads(model_text)
    nan["state"]["weights"][0] = float("nan")
    put("nan_weight", json.dumps(nan))  # json writes NaN, which Python reads back
    unk = json.loads(model_text)
    unk["params"]["hidden_layers"] = [3, 3]
    put("unknown_param", json.dumps(unk))
    miss = json.loads(model_text)
    del miss["state"]["inputs"]
    put("missing_key", json.dumps(miss))
    return out


BAD_MODELS = ["empty", "binary", "truncated", "not_object", "other_format", "future_version",
              "weights_shape", "x_lo_shape", "domain_shape", "wrong_type", "nan_weight",
              "unknown_param", "missing_key"]


@pytest.mark.parametrize("name", BAD_MODELS)
def test_predict_and_export_refuse_a_bad_model_file(files, name, tmp_path):
    bad = _bad_models(tmp_path, files["model"].read_text())[name]
    snap = snapshot(tmp_path)
    assert_user_error(["predict", "--model", bad, "--data", files["query"], "--out",
                       tmp_path / "p.csv"], match="model")
    assert_user_error(["model", "export-onnx", bad, "--out", tmp_path / "m.onnx"],
                      match="model")
    assert_unchanged(tmp_path, snap)


@pytest.mark.parametrize("what", ["missing", "folder", "empty", "binary"])
def test_missing_or_unreadable_inputs(files, tmp_path, what):
    p = tmp_path / "input.csv"
    if what == "folder":
        p.mkdir()
    elif what == "empty":
        p.write_text("")
    elif what == "binary":
        p.write_bytes(b"\x00\xff\x00\xfe" * 100)
    out = tmp_path / "out" / "p.csv"
    assert_user_error(["predict", "--model", files["model"], "--data", p, "--out", out],
                      match="data")
    assert_user_error(["predict", "--model", p, "--data", files["query"], "--out", out],
                      match="model")
    assert_user_error(["train", "--data", p, "--inputs", "a", "--output", "y", "--structure",
                       "1-2-2-1", "--out", tmp_path / "m.json"], match="data")
    assert_user_error(["model", "export-onnx", p, "--out", tmp_path / "m.onnx"], match="model")
    assert not out.exists() and not (tmp_path / "m.json").exists()
    assert not (tmp_path / "m.onnx").exists()


def test_outputs_never_overwrite_an_input(files):
    d = files["dir"]
    snap = snapshot(d)
    assert_user_error(["predict", "--model", files["model"], "--data", files["query"], "--out",
                       files["query"]], match="is also an input")
    assert_user_error(["model", "export-onnx", files["model"], "--out",
                       d / "." / files["model"].name], match="extension|is also an input")
    assert_user_error(["train", "--data", files["data"], "--inputs", "a,b", "--output", "y",
                       "--structure", "2-2-2-1", "--out", files["data"]], match="out")
    assert_unchanged(d, snap)


def test_train_out_equal_to_its_data(tmp_path):
    data = tmp_path / "runs.json"  # a table under a model's extension is still refused
    data.write_text("a,y\n1,2\n")
    assert_user_error(["train", "--data", data, "--inputs", "a", "--output", "y",
                       "--structure", "1-2-2-1", "--out", data], match="is also an input")
    assert data.read_text() == "a,y\n1,2\n"


def test_export_onnx_out_equal_to_the_model_with_onnx_suffix(files, tmp_path):
    model = tmp_path / "m.onnx.json"
    model.write_text(files["model"].read_text())
    assert_user_error(["model", "export-onnx", model, "--out", model], match="out")
    assert json.loads(model.read_text())["format"] == "enginecal.surrogate.mlp"


def test_outputs_in_unwritable_or_file_folders(files, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert_user_error(["predict", "--model", files["model"], "--data", files["query"], "--out",
                       blocker / "p.csv"], match="out")
    assert_user_error(["model", "export-onnx", files["model"], "--out", blocker / "m.onnx"],
                      match="out")
    assert_user_error(["predict", "--model", files["model"], "--data", files["query"], "--out",
                       tmp_path], match="out")
    assert_user_error(["predict", "--model", files["model"], "--data", files["query"], "--out",
                       tmp_path / "p.txt"], match="out")


def test_missing_folder_is_created_for_a_good_output(files, tmp_path):
    out = tmp_path / "new" / "deeper" / "p.parquet"
    res = run_cli(["predict", "--model", files["model"], "--data", files["query"], "--out",
                   out])
    assert res.exit_code == 0, res.stderr
    assert out.is_file() and not list(out.parent.glob(".*tmp*"))


@pytest.mark.parametrize(("args", "match"), [
    (["--gamma", "nan"], "gamma"),
    (["--gamma", "inf"], "gamma"),
    (["--gamma", "1.5"], "gamma"),
    (["--test-fraction", "nan"], "test_fraction"),
    (["--test-fraction", "1.5"], "test_fraction"),
    (["--seed", "-1"], "seed"),
    (["--seed", "99999999999"], "seed"),
    (["--restarts", "0"], "restarts"),
    (["--epochs", "-5"], "epochs"),
    (["--inputs", "a,\u00e9\u00e8" * 300], "missing"),
    (["--output", "nope"], "nope"),
    (["--output", "cmv"], "numeric|cmv"),
])
def test_train_bad_options(files, tmp_path, args, match):
    base = {"--inputs": "a,b", "--output": "y"}
    for k, v in zip(args[::2], args[1::2], strict=True):
        base[k] = v
    argv = ["train", "--data", files["data"], "--structure", "2-2-2-1", "--epochs", "5",
            "--restarts", "1", "--out", tmp_path / "m.json"]
    for k, v in base.items():
        if k in argv:
            argv[argv.index(k) + 1] = v
        else:
            argv += [k, v]
    assert_user_error(argv, match=match)
    assert not (tmp_path / "m.json").exists()


def test_predict_bad_query_tables(files, tmp_path):
    cases = {
        "missing_column": {"a": [0.1], "cmv": ["blocked"]},
        "nan": {"a": [np.nan], "b": [1.0], "cmv": ["blocked"]},
        "inf": {"a": [np.inf], "b": [1.0], "cmv": ["blocked"]},
        "text_in_number": {"a": ["high"], "b": [1.0], "cmv": ["blocked"]},
        "unknown_level": {"a": [0.1], "b": [1.0], "cmv": ["half-open"]},
    }
    for name, cols in cases.items():
        q = tmp_path / f"{name}.csv"
        pacsv.write_csv(pa.table(cols), q)
        out = tmp_path / f"{name}_pred.csv"
        assert_user_error(["predict", "--model", files["model"], "--data", q, "--out", out])
        assert not out.exists(), name
    trunc = tmp_path / "trunc.parquet"
    import pyarrow.parquet as pq

    pq.write_table(pa.table({"a": [0.1] * 100, "b": [1.0] * 100}), trunc)
    trunc.write_bytes(trunc.read_bytes()[:-40])
    assert_user_error(["predict", "--model", files["model"], "--data", trunc, "--out",
                       tmp_path / "x.csv"], match="data")


def test_nan_weights_are_not_exported(files, tmp_path):
    """A model whose weights went NaN in memory is neither saved nor exported."""
    from enginecal.surrogate import export_onnx, load_model, save_model

    m = load_model(files["model"])
    m.weights_ = m.weights_.copy()
    m.weights_[2] = np.nan
    for call, out in ((lambda o: export_onnx(m, o), tmp_path / "m.onnx"),
                      (lambda o: save_model(m, o), tmp_path / "m.json"),
                      (lambda o: save_model(m, o), tmp_path / "m.npz")):
        with pytest.raises(ValueError) as e:
            call(out)
        assert "\n" not in str(e.value) and "non-finite" in str(e.value)
        assert not out.exists()
    assert not list(tmp_path.glob(".*tmp*"))


def test_bad_npz_models(files, tmp_path):
    res = run_cli(["train", "--data", files["data"], "--inputs", "a,b,cmv", "--output", "y",
                   "--structure", "3-3-3-1", "--restarts", "1", "--epochs", "10", "--out",
                   tmp_path / "m.npz"])
    assert res.exit_code == 0, res.stderr
    good = (tmp_path / "m.npz").read_bytes()
    for name, content in (("truncated", good[: len(good) // 2]), ("zeros", b"\0" * 512),
                          ("json_inside", files["model"].read_bytes())):
        p = tmp_path / f"{name}.npz"
        p.write_bytes(content)
        assert_user_error(["predict", "--model", p, "--data", files["query"], "--out",
                           tmp_path / "p.csv"], match="model")
        assert_user_error(["model", "export-onnx", p, "--out", tmp_path / "m.onnx"],
                          match="model")
    assert not (tmp_path / "p.csv").exists() and not (tmp_path / "m.onnx").exists()
    res = run_cli(["predict", "--model", tmp_path / "m.npz", "--data", files["query"], "--out",
                   tmp_path / "p.csv"])
    assert res.exit_code == 0, res.stderr
