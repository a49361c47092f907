"""MAF sensor assembly on a synthetic campaign: composition, files, bad data (fast)."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.sensors.maf import P_REF_KPA, T_REF_K, MafSensor, build_maf_sensor
from enginecal.surrogate import ErrorCriterion


def synthetic_runs(n_ref=800, n_amb=400, seed=0):
    """Air flow ∝ rpm · MAP · η_v(rpm, cams, CMV) at reference ambient; away from it the
    pressure-similar flow times a non-similar term of up to ~±7 % for the compensation."""
    rng = np.random.default_rng(seed)
    n = n_ref + n_amb
    rpm = rng.uniform(600, 6500, n)
    icl = rng.uniform(95, 135, n)
    ecl = rng.uniform(91, 131, n)
    pamb = np.where(np.arange(n) < n_ref, P_REF_KPA, rng.uniform(70.9, 131.7, n))
    frac = rng.uniform(0.2, 0.98, n)
    map_kpa = frac * pamb
    cmv = np.where(rng.uniform(size=n) < 0.5, "unblocked", "blocked").astype(object)
    ve = (0.9 - 0.2 * ((rpm - 3800) / 3000) ** 2 - 0.0005 * (icl - 115) ** 2
          - (cmv == "blocked") * 0.2 * np.clip((rpm - 3000) / 3500, 0, 1))
    map_sim = frac * P_REF_KPA  # the similar reference state
    air = 2.4e-3 * rpm / 120 * map_sim * 1e3 / (287 * 300) * ve * 3600 * pamb / P_REF_KPA
    air *= 1.0 + 0.3 * (pamb - P_REF_KPA) / P_REF_KPA * (1 - frac)
    return {"rpm": rpm, "icl_atdc": icl, "ecl_btdc": ecl, "map_kpa": map_kpa, "cmv": cmv,
            "p_amb_kpa": pamb, "air_flow_kg_per_h": air}


def point(rpm, icl_atdc, ecl_btdc, map_kpa, cmv, p_amb_kpa=P_REF_KPA, t_amb_k=T_REF_K):
    """The inputs of ``MafSensor.predict`` as a mapping (scalars broadcast to the arrays)."""
    return {"rpm": rpm, "icl_atdc": icl_atdc, "ecl_btdc": ecl_btdc, "map_kpa": map_kpa,
            "cmv": cmv, "p_amb_kpa": p_amb_kpa, "t_amb_k": t_amb_k}


@pytest.fixture(scope="module")
def sensor():
    return build_maf_sensor(synthetic_runs(), displacement_m3=2.4e-3, start=4, max_hidden=10,
                            n_restarts=1, max_epochs=80, comp_start=2,
                            criterion=ErrorCriterion(tolerance=0.02, fraction=0.95))


def test_components_compose_as_documented(sensor):
    c = sensor.components(3000.0, 115.0, 111.0, 60.0, "unblocked", 80.0, 310.0)
    ref = sensor.reference_flow(3000.0, 115.0, 111.0, 60.0 * P_REF_KPA / 80.0, "unblocked")
    assert c["reference"][0] == pytest.approx(ref[0], rel=1e-12)
    assert c["similarity"][0] == pytest.approx(ref[0] * 80.0 / P_REF_KPA, rel=1e-12)
    assert c["temperature"][0] == pytest.approx(T_REF_K / 310.0, rel=1e-12)
    assert c["air_flow_kg_per_h"][0] == pytest.approx(
        c["similarity"][0] * c["compensation"][0] * c["temperature"][0], rel=1e-12)
    at_ref = sensor.components(3000.0, 115.0, 111.0, 60.0, "unblocked")
    assert at_ref["compensation"][0] == 1.0  # no compensation at the reference ambient


def test_temperature_correction_is_the_ideal_gas_scaling(sensor):
    args = (2500.0, 110.0, 115.0, 70.0, "blocked")
    base = sensor.predict(point(*args))[0]
    for t in (250.0, 298.15, 330.0):
        assert sensor.predict(point(*args, t_amb_k=t))[0] == pytest.approx(
            base * T_REF_K / t, rel=1e-12)
    sensor2 = MafSensor.from_networks(sensor.reference, sensor.compensation,
                                      sensor.displacement_m3, temperature_exponent=0.5)
    assert sensor2.predict(point(*args, t_amb_k=330.0))[0] == pytest.approx(
        base * (T_REF_K / 330.0) ** 0.5, rel=1e-12)


def test_compensation_learns_the_non_similar_part(sensor):
    r = sensor.report
    assert r["ambient_holdout"]["rmse"] < 0.7 * r["ambient_holdout_similarity_only"]["rmse"]
    lo, hi = r["compensation_factor_range"]
    assert lo < 0.97 and hi > 1.03
    assert r["n_reference_runs"] >= 800 and r["n_reference_runs"] + r["n_ambient_runs"] == 1200


def test_save_load_identical(sensor, tmp_path):
    p = sensor.save(tmp_path / "maf.json")
    s2 = MafSensor.load(p)
    rng = np.random.default_rng(1)
    q = (rng.uniform(800, 6000, 50), 115.0, 111.0, rng.uniform(30, 95, 50), "unblocked",
         rng.uniform(75, 125, 50), 300.0)
    np.testing.assert_array_equal(s2.predict(point(*q)), sensor.predict(point(*q)))
    with pytest.raises(ValueError, match="not an enginecal MAF sensor file"):
        (tmp_path / "x.json").write_text('{"format": "x"}')
        MafSensor.load(tmp_path / "x.json")


def test_bad_campaign_data():
    runs = synthetic_runs(50, 50)
    with pytest.raises(ValueError, match=r"^columns: 'map_kpa' missing"):
        build_maf_sensor({k: v for k, v in runs.items() if k != "map_kpa"}, displacement_m3=2e-3)
    few = synthetic_runs(10, 100)
    with pytest.raises(ValueError, match=r"^p_amb_kpa: 10 runs at the reference ambient"):
        build_maf_sensor(few, displacement_m3=2e-3)


def test_figures_are_written(sensor, tmp_path):
    from enginecal.sensors.maf import parity_figures, plot_maf_figures

    paths = plot_maf_figures(sensor, tmp_path, runs=synthetic_runs())
    paths += parity_figures(sensor, synthetic_runs(), tmp_path)
    names = sorted(p.name for p in paths)
    for fig in ("3-10", "3-11", "3-12", "3-13", "3-14", "3-15", "3-16"):
        assert any(f"fig{fig}_" in n for n in names), fig
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_version_1_sensor_files_still_load(sensor, tmp_path):
    """Sensor files of earlier enginecal (version 1: flat layout, networks of version 1)."""
    import json

    def _as_version_1(d: dict) -> dict:  # a network in the flat layout of version 1
        s = d["state"]
        return {"format": d["format"], "version": 1, "structure": s["structure"],
                "hidden": d["params"]["hidden"], "inputs": s["inputs"], "output": s["output"],
                "categories": s["categories"], "x_lo": s["x_lo"], "x_hi": s["x_hi"],
                "y_lo": s["y_lo"], "y_hi": s["y_hi"], "weights": s["weights"],
                "train_rmse": s["train_rmse"],
                "params": {k: v for k, v in d["params"].items()
                           if k not in ("inputs", "output")},
                "domain": s["domain"], "extra": s["extra"]}

    d = json.loads(sensor.save(tmp_path / "v2.json").read_text())
    st, pa = d["state"], d["params"]
    v1 = {"format": d["format"], "version": 1, "p_ref_kpa": pa["p_ref_kpa"],
          "displacement_m3": pa["displacement_m3"], "t_ref_k": pa["t_ref_k"],
          "temperature_exponent": pa["temperature_exponent"],
          "reference": _as_version_1(st["reference"]),
          "compensation": _as_version_1(st["compensation"]), "report": st["report"]}
    (tmp_path / "v1.json").write_text(json.dumps(v1))
    s1 = MafSensor.load(tmp_path / "v1.json")
    q = point(np.linspace(900, 5500, 30), 115.0, 111.0, np.linspace(30, 90, 30), "blocked",
              np.linspace(75, 125, 30), 305.0)
    np.testing.assert_array_equal(s1.predict(q), sensor.predict(q))
    np.testing.assert_array_equal(s1.in_domain(q), sensor.in_domain(q))
