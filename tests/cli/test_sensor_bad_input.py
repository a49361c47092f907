"""``sensor maf build|predict`` and ``sensor burn build`` given bad input, as a new user would:
one line ``error: ...``, exit 2, no traceback, no partial output, no input overwritten."""

from __future__ import annotations

import json

import pytest

from enginecal.sensors.maf import BUNDLED_SENSOR

from .harness import assert_unchanged, assert_user_error, run_cli, snapshot

POINT = ["--rpm", "2000", "--icl-atdc", "115", "--ecl-btdc", "111", "--map-kpa", "60",
         "--cmv", "blocked"]


def _predict(*extra, sensor=None):
    args = ["sensor", "maf", "predict", *POINT, *extra]
    if sensor is not None:
        args += ["--sensor", sensor]
    return args


@pytest.mark.parametrize(("option", "value", "match"), [
    ("--t-amb-k", "nan", "t_amb_k"),
    ("--t-amb-k", "inf", "t_amb_k"),
    ("--t-amb-k", "5000", "t_amb_k = 5000 outside"),
    ("--t-amb-k", "1e-3", "t_amb_k"),
    ("--t-amb-k", "0", "t_amb_k"),
    ("--t-amb-k", "-20", "t_amb_k"),
    ("--p-amb-kpa", "nan", "p_amb_kpa"),
    ("--p-amb-kpa", "0", "p_amb_kpa"),
    ("--p-amb-kpa", "1e6", "outside"),
    ("--p-amb-kpa", "30", "outside"),
    ("--rpm", "nan", "rpm"),
    ("--rpm", "-1", "rpm"),
    ("--rpm", "1e9", "rpm = 1e\\+09 outside"),
    ("--map-kpa", "inf", "map_kpa"),
    ("--map-kpa", "500", "map_kpa"),
    ("--icl-atdc", "nan", "icl_atdc"),
    ("--ecl-btdc", "1e300", "ecl_btdc"),
    ("--cmv", "h\u00e4lf" * 500, "cmv"),
])
def test_maf_predict_refuses_bad_and_out_of_domain_points(tmp_path, option, value, match):
    args = _predict()
    args[args.index(option) + 1 if option in args else len(args):] = (
        [value, *args[args.index(option) + 2:]] if option in args else [option, value])
    assert_user_error(args, match=match, cwd=tmp_path)


def test_maf_predict_outside_the_domain_on_request(tmp_path):
    res = run_cli([*_predict("--t-amb-k", "5000", "--allow-outside-domain"), "--json"],
                  cwd=tmp_path)
    assert res.exit_code == 0, res.stderr
    r = json.loads(res.stdout)
    assert r["in_domain"] is False and "t_amb_k" in r["domain_reason"]
    # NaN is never evaluated, even on request
    assert_user_error([*_predict("--t-amb-k", "nan", "--allow-outside-domain")], cwd=tmp_path,
                      match="t_amb_k")


def _sensor_files(d) -> dict:
    text = BUNDLED_SENSOR.read_text()
    out = {}

    def put(name, content):
        p = d / f"{name}.json"
        (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
        out[name] = p

    put("empty", "")
    put("binary", b"\x00\x01\xff\xfe" * 64)
    put("truncated", text[: len(text) // 2])
    put("other_format", json.dumps({"format": "enginecal.sensor.burn", "version": 2}))
    good = json.loads(text)
    shapes = json.loads(text)
    ref = shapes["state"]["reference"] if "state" in shapes else shapes["reference"]
    (ref["state"] if "state" in ref else ref)["weights"].pop()
    put("weights_shape", json.dumps(shapes))
    swapped = json.loads(text)
    body = swapped["state"] if "state" in swapped else swapped
    body["reference"], body["compensation"] = body["compensation"], body["reference"]
    put("networks_swapped", json.dumps(swapped))
    put("future_version", json.dumps({**good, "version": 99}))
    return out


@pytest.mark.parametrize("name", ["empty", "binary", "truncated", "other_format",
                                  "weights_shape", "networks_swapped", "future_version"])
def test_maf_predict_refuses_a_bad_sensor_file(tmp_path, name):
    path = _sensor_files(tmp_path)[name]
    assert_user_error(_predict(sensor=path), match="sensor", cwd=tmp_path)


def test_maf_predict_sensor_missing_or_folder(tmp_path):
    assert_user_error(_predict(sensor=tmp_path / "none.json"), match="file not found",
                      cwd=tmp_path)
    assert_user_error(_predict(sensor=tmp_path), match="directory", cwd=tmp_path)


@pytest.fixture
def store(tmp_path):
    p = tmp_path / "runs.parquet"
    p.write_bytes(b"not really a parquet file")
    return p


@pytest.mark.parametrize("extra", [
    ["--temperature-exponent", "nan"],
    ["--temperature-exponent", "-3"],
    ["--seed", "-1"],
    ["--restarts", "0"],
    ["--epochs", "0"],
    ["--start", "5", "--max-hidden", "2"],
    ["--figures", "runs.parquet"],
    ["--figures", "runs.parquet/sub"],
])
def test_maf_build_bad_options_before_any_work(tmp_path, store, extra):
    snap = snapshot(tmp_path)
    assert_user_error(["sensor", "maf", "build", "--store", store, "--out",
                       tmp_path / "s.json", *extra], cwd=tmp_path)
    assert_unchanged(tmp_path, snap)


@pytest.mark.parametrize("group", ["maf", "burn"])
def test_build_stores_and_outputs(tmp_path, store, group):
    snap = snapshot(tmp_path)
    cmd = ["sensor", group, "build"]
    assert_user_error([*cmd, "--store", tmp_path / "none.sqlite", "--out",
                       tmp_path / "s.json"], match="store", cwd=tmp_path)
    assert_user_error([*cmd, "--store", tmp_path, "--out", tmp_path / "s.json"],
                      match="store", cwd=tmp_path)
    same = tmp_path / "runs.json"
    same.write_text("{}")
    snap = snapshot(tmp_path)
    assert_user_error([*cmd, "--store", same, "--out", same], match="is also an input",
                      cwd=tmp_path)
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    assert_user_error([*cmd, "--store", store, "--out", blocker / "s.json"], match="out",
                      cwd=tmp_path)
    assert_user_error([*cmd, "--store", store, "--out", tmp_path / "s.txt"], match="out",
                      cwd=tmp_path)
    assert_user_error([*cmd, "--store", store, "--out", tmp_path / "s.json"], match="store",
                      cwd=tmp_path)  # the store itself is not a readable table
    blocker.unlink()
    assert_unchanged(tmp_path, snap)
