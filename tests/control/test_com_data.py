"""The COM's training plans (enginecal.control.com_data): the feed-forward plan and the
bundled data's plans."""

from __future__ import annotations

import numpy as np

from enginecal.calibration.models import bundled_maps_path
from enginecal.control.com import load_com
from enginecal.control.com_data import COM_PLAN_RANGES, concat_runs, feedforward_plan
from enginecal.control.feedforward import FeedForward


def test_feedforward_plan_sits_where_the_controllers_run():
    com = load_com()
    pts = feedforward_plan(com, bundled_maps_path(), n=12, seed=0)
    assert pts == feedforward_plan(com, bundled_maps_path(), n=12, seed=0)  # seeded
    ff = FeedForward(com, bundled_maps_path())
    for p in pts:
        assert 1200.0 <= p["rpm"] <= 3600.0
        assert COM_PLAN_RANGES["icl_atdc"][0] <= p["icl_atdc"] <= COM_PLAN_RANGES["icl_atdc"][1]
        assert COM_PLAN_RANGES["ecl_btdc"][0] <= p["ecl_btdc"] <= COM_PLAN_RANGES["ecl_btdc"][1]
    # each point is a feed-forward command with the NMPC's spark reserve and cam band: at its
    # own speed some demand in the range has the same throttle, CMV and a spark within 15° below
    keys = [(p["cmv"], round(p["rpm"] / 250.0), p["throttle_deg"]) for p in pts]
    assert keys == sorted(keys)  # sorted for warm starts
    for p in pts[:4]:
        demands = np.linspace(10.0, 130.0, 241)
        refs = [ff.reference(p["rpm"], d) for d in demands]
        r = min(refs, key=lambda r: abs(r.throttle_deg - p["throttle_deg"]))
        assert abs(r.throttle_deg - p["throttle_deg"]) < 0.2
        assert r.cmv == p["cmv"]
        assert r.spark_btdc - 15.0 - 0.5 <= p["spark_btdc"] <= r.spark_btdc + 0.5
        assert abs(r.icl_atdc - p["icl_atdc"]) <= 8.5 and abs(r.ecl_btdc - p["ecl_btdc"]) <= 8.5


def test_bundled_com_runs_hold_the_four_plans():
    from importlib import resources

    from enginecal.io import read_table

    t = read_table(str(resources.files("enginecal.control") / "data" / "com_runs.parquet"))
    plans, counts = np.unique(np.asarray(t["plan"]), return_counts=True)
    assert plans.tolist() == [0.0, 1.0, 2.0, 3.0]
    assert counts.tolist() == [240, 100, 300, 200]
    assert np.mean(np.asarray(t["converged"])) > 0.98


def test_concat_runs_keeps_a_part_s_own_plan_column():
    a = {"rpm": np.array([1.0, 2.0]), "plan": np.array([0.0, 1.0])}
    b = {"rpm": np.array([3.0])}
    c = concat_runs([a, b])
    assert c["plan"].tolist() == [0.0, 1.0, 1.0] and c["rpm"].tolist() == [1.0, 2.0, 3.0]


def test_with_feedforward_plan_fits_first_then_adds_plan_3(monkeypatch):
    from enginecal.control import com_data, com_fit

    cols = {"rpm": np.array([1000.0, 2000.0]), "torque_nm": np.array([10.0, 20.0]),
            "plan": np.array([0.0, 2.0])}
    assert com_data.with_feedforward_plan(None, cols, "maps", n=0) is cols
    calls = {}

    def fake_fit(spec, c, seed=0, extra=None):
        calls["fit"] = (len(c["rpm"]), seed, extra)
        return "first COM"

    def fake_collect(spec, com, maps, n=200, seed=0, progress=None):
        calls["collect"] = (com, maps, n, seed)
        return {"rpm": np.array([3000.0]), "torque_nm": np.array([30.0]),
                "plan": np.array([3.0]), "ignored": np.array([1.0])}

    monkeypatch.setattr(com_fit, "fit_com", fake_fit)
    monkeypatch.setattr(com_data, "collect_feedforward_plan", fake_collect)
    out = com_data.with_feedforward_plan("spec", cols, "maps", n=5, seed=2, extra={"x": 1})
    assert calls == {"fit": (2, 2, {"x": 1}), "collect": ("first COM", "maps", 5, 2)}
    assert out["rpm"].tolist() == [1000.0, 2000.0, 3000.0]
    assert out["plan"].tolist() == [0.0, 2.0, 3.0] and "ignored" not in out
    assert com_data.with_feedforward_plan("spec", out, "maps", n=5) is out  # already there
