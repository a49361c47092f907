"""`enginecal demo` wiring, with the long-running library steps replaced by small stand-ins
(the steps themselves are tested where they live; the real demo runs in `make demo`)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from .harness import run_cli


@pytest.fixture()
def quick_demo(monkeypatch):
    import enginecal.demo as demo
    import enginecal.sensors.stability as stability
    import enginecal.sim.engine as sim_engine

    summary = {key: 1.5 for key, _, _ in demo.DEMO_COLUMNS}
    inputs = {"rpm": 2000.0, "p_ivc_kpa": 60.0, "t_ivc_k": 330.0, "residual_fraction": 0.1,
              "cmv": "unblocked"}
    results = [SimpleNamespace(inputs={**inputs, "spark_btdc": s}, summary=summary)
               for s in (15.0, 25.0)]
    point = {"rpm": 2000.0, "spark_btdc": 20.0, "torque_nm": 150.0, "power_kw": 31.4,
             "bmep_kpa": 800.0, "vol_eff": float("nan"), "bsfc_g_per_kwh": 250.0}
    cell = SimpleNamespace(
        summary={"cycles": 84, "cov_imep_pct": 1.2, "lnv_imep": 0.95, "mfb50_mean_deg": 8.0,
                 "mfb50_std_deg": 2.0, "burn_10_90_mean_deg": 20.0},
        operating_point={"spark_btdc": 30.0})
    calls = []

    def plot(data, path, *a, **k):
        calls.append(Path(path).name)
        return Path(path)

    monkeypatch.setattr(demo, "run_demo", lambda spec: (results, None))
    monkeypatch.setattr(sim_engine.Engine, "__init__", lambda self, *a, **k: None)
    monkeypatch.setattr(demo, "run_engine_demo", lambda spec, eng: ([point], [point]))
    monkeypatch.setattr(demo, "run_test_cell_demo",
                        lambda eng: {"unblocked": cell, "blocked": cell})
    monkeypatch.setattr(demo, "run_campaign_demo", lambda spec, out: {
        "maf": {"finished": 3, "failed": 0, "pending": 0, "export": str(out / "[x].parquet"),
                "store": str(out / "s.sqlite")}})
    monkeypatch.setattr(demo, "run_maf_sensor_demo", lambda spec, stores, out, eng: {
        "summary": {"reference_structure": "4-8-8-1", "temperature_exponent": 0.5},
        "sensor": str(out / "demo_maf_sensor.json"), "figures": []})
    monkeypatch.setattr(stability, "run_stability_demo",
                        lambda out, console, **k: {"unblocked": "COV = exp(...)"})
    for name in ("plot_full_load", "plot_imep_per_cycle", "plot_demo", "plot_flame_maps"):
        monkeypatch.setattr(demo, name, plot)
    return calls


def test_demo_json_is_strict_json_with_every_part(quick_demo, tmp_path):
    res = run_cli(["demo", "--out", str(tmp_path / "out"), "--json"])
    assert res.exit_code == 0, res.stderr
    data = json.loads(res.stdout)
    assert set(data) == {"full_load", "part_load", "closed_cycles", "test_cell_cov_imep_pct",
                         "campaign", "maf_sensor", "stability", "figures"}
    assert data["full_load"][0]["vol_eff"] is None  # NaN is never printed as NaN
    assert data["test_cell_cov_imep_pct"] == {"unblocked": 1.2, "blocked": 1.2}
    assert len(data["figures"]) == 4 == len(quick_demo)


def test_demo_tables_print_paths_and_names_as_written(quick_demo, tmp_path):
    res = run_cli(["demo", "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.stderr
    assert "[x].parquet" in res.stdout  # a path with brackets is not eaten as markup
    assert "COV_IMEP 1.20 %" in res.stdout
    assert "figure: " in res.stdout
