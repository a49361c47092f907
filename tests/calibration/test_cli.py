"""The calibrate / maps export / maps verify commands (their own Typer app)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from enginecal.cli.calibrate import app
from enginecal.errors import EnginecalError

runner = CliRunner()


def _run(args):
    return runner.invoke(app, args, catch_exceptions=True)


@pytest.fixture(scope="module")
def synthetic_out(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    r = _run(["calibrate", "--synthetic", "--rpm", "1000:3000:1000", "--bmep-kpa", "50:350:150",
              "--out", str(d), "--json", "--no-figures"])
    assert r.exit_code == 0, r.output
    return d, json.loads(r.output)


def test_calibrate_synthetic_writes_maps_and_reports_the_ratio(synthetic_out):
    d, rep = synthetic_out
    assert rep["synthetic_stand_in"] is True
    assert rep["w_ratio_mode"] == "auto" and rep["w_ratio_g_per_kwh_per_pct"] > 0
    assert rep["cells"] == 9 and set(rep["objectives"]) == {"fuel", "fuel+stability"}
    assert (d / "maps.parquet").is_file() and (d / "calibration.json").is_file()
    from enginecal.calibration import read_maps

    t = read_maps(d / "maps.parquet")
    assert len(t["rpm"]) == 18 and t["in_domain"].all()


@pytest.mark.parametrize("fmt, ext", [("dcm", "dcm"), ("cdfx", "cdfx"), ("csv", "csv")])
def test_maps_export(synthetic_out, tmp_path, fmt, ext):
    d, _ = synthetic_out
    out = tmp_path / f"m.{ext}"
    r = _run(["maps", "export", str(d / "maps.parquet"), "--format", fmt, "--out", str(out),
              "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["out"] == str(out) and out.stat().st_size > 100


def test_calibrate_with_model_files(mlp_nets, tmp_path):
    from enginecal.calibration.synthetic import synthetic_cov
    from enginecal.io import write_json
    from enginecal.surrogate import save_model

    paths = {}
    for role, net in mlp_nets.items():
        paths[role] = save_model(net, tmp_path / f"{role}.json")
    cov = write_json(tmp_path / "cov.json", {"equations": {
        c: {"intercept": b0, "coefficients": coefs}
        for c, (b0, coefs) in synthetic_cov().equations.items()}},
        format="enginecal.cov.equations", version=1)
    r = _run(["calibrate", "--rpm", "1500,2500", "--bmep-kpa", "150,300", "--out",
              str(tmp_path / "o"), "--fuel-model", str(paths["fuel"]), "--map-model",
              str(paths["map"]), "--burn-model", str(paths["burn"]), "--cov-model", str(cov),
              "--objective", "fuel", "--no-figures"])
    assert r.exit_code == 0, r.output
    assert "maps:" in r.output
    from enginecal.calibration import read_maps

    t = read_maps(tmp_path / "o" / "maps.parquet")
    assert len(t["rpm"]) == 4 and np.all(t["ecl_btdc"] >= 91.0)  # the engine's cam authority


@pytest.mark.parametrize("args, msg", [
    (["calibrate", "--synthetic", "--rpm", "1000:500:100"], r"^--rpm: '1000:500:100'"),
    (["calibrate", "--synthetic", "--objective", "speed"], r"^--objective: 'speed'"),
    (["calibrate", "--synthetic", "--w-ratio", "lots"], r"^--w-ratio: 'lots'"),
    (["calibrate", "--rpm", "1000", "--bmep-kpa", "100", "--cov-model", "missing.json"],
     r"^--cov-model: .*missing\.json"),
    (["calibrate", "--rpm", "1000", "--bmep-kpa", "100", "--fuel-model", "missing.json"],
     r"^--fuel-model: .*missing\.json"),
    (["maps", "export", "missing.parquet", "--format", "dcm", "--out", "x.dcm"],
     r"^maps: 'missing.parquet': file not found"),
    (["maps", "verify", "missing.parquet", "--cells", "0"], r"^--cells: 0: 1\.\.10000"),
    (["maps", "verify", "missing.parquet", "--cells", "2", "--engine-search", "5"],
     r"^--engine-search: 5: 0\.\.--cells \(2\)"),
    (["maps", "verify", "missing.parquet"], r"^maps: 'missing.parquet': file not found"),
])
def test_bad_input_is_one_line(args, msg, tmp_path):
    r = _run([*args, "--out", str(tmp_path / "o")] if args[0] == "calibrate" else args)
    assert r.exit_code != 0
    assert isinstance(r.exception, EnginecalError), r.output
    import re

    assert re.search(msg, str(r.exception)), str(r.exception)
    assert "\n" not in str(r.exception)


def test_full_load_from_a_file_and_from_wot(mlp_nets, tmp_path, monkeypatch):
    from enginecal.calibration import read_maps
    from enginecal.io import write_json, write_table
    from enginecal.surrogate import save_model

    files = [str(save_model(n, tmp_path / f"{r}.json")) for r, n in mlp_nets.items()]
    cov = write_json(tmp_path / "cov.json", {"equations": {
        "unblocked": {"intercept": -0.3, "coefficients": {"burn_10_90_deg": 0.05}},
        "blocked": {"intercept": -0.7, "coefficients": {"burn_10_90_deg": 0.05}}}},
        format="enginecal.cov.equations", version=1)
    common = ["calibrate", "--rpm", "1500,2500", "--bmep-kpa", "150,300", "--fuel-model",
              files[0], "--map-model", files[1], "--burn-model", files[2], "--cov-model",
              str(cov), "--objective", "fuel", "--no-figures", "--no-smooth"]
    fl = write_table(tmp_path / "fl.csv", {"rpm": [1000.0, 3000.0], "bmep_kpa": [200.0, 200.0]})
    r = _run([*common, "--full-load", str(fl), "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    t = read_maps(tmp_path / "a" / "maps.parquet")
    assert set(t["bmep_kpa"]) == {150.0}  # 300 kPa is above this full-load curve

    import enginecal.sim.engine as sim_engine

    seen = {}

    def fake_wot(spec, speeds_rpm, **kw):
        seen["speeds"] = list(speeds_rpm)
        return [{"rpm": float(s), "bmep_kpa": 250.0} for s in speeds_rpm]

    monkeypatch.setattr(sim_engine, "full_load_curve", fake_wot)
    r = _run([*common, "--full-load", "wot", "--out", str(tmp_path / "b")])
    assert r.exit_code == 0, r.output
    assert seen["speeds"] == [1500.0, 2500.0]
    assert set(read_maps(tmp_path / "b" / "maps.parquet")["bmep_kpa"]) == {150.0}
