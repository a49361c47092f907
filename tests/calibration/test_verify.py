"""maps verify: the high-fidelity engine at set points of a maps table (target-BMEP mode)."""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.calibration.verify import select_cells, verify_maps


def _table(rows):
    cols = {k: [] for k in ("rpm", "bmep_kpa", "objective", "cmv", "icl_atdc", "ecl_btdc",
                            "spark_btdc", "bsfc_g_per_kwh", "cov_imep_pct", "map_kpa",
                            "in_domain")}
    for r in rows:
        for k in cols:
            cols[k].append(r[k])
    out = {k: np.asarray(v, dtype=object if k in ("objective", "cmv") else None)
           for k, v in cols.items()}
    out["in_domain"] = out["in_domain"].astype(bool)
    return out


def _row(rpm, bmep, ok=True, obj="fuel"):
    return {"rpm": rpm, "bmep_kpa": bmep, "objective": obj, "cmv": "unblocked",
            "icl_atdc": 115.0, "ecl_btdc": 111.0, "spark_btdc": 28.0, "bsfc_g_per_kwh": 380.0,
            "cov_imep_pct": 2.0, "map_kpa": 45.0, "in_domain": ok}


def test_select_cells_spreads_over_the_calibrated_cells():
    t = _table([_row(r, b, ok=(b != 300)) for r in (1000, 2000, 3000) for b in (100, 200, 300)])
    idx = select_cells(t, "fuel", 3)
    assert len(idx) == 3 and t["in_domain"][idx].all()
    assert set(t["rpm"][idx]) == {1000, 2000, 3000}
    assert len(select_cells(t, "fuel", 50)) == 6
    assert len(select_cells(t, "fuel+stability", 5)) == 0


@pytest.mark.slow
def test_verify_runs_the_engine_at_the_set_point():
    t = _table([_row(2000.0, 200.0)])
    rep = verify_maps(t, cells=1)
    assert rep["n_cells"] == 1 and rep["failed"] == 0, rep
    c = rep["cells"][0]
    assert c["ok"] and abs(c["bmep_error_kpa"]) < 5.0
    assert 200.0 < c["bsfc_engine_g_per_kwh"] < 600.0
    assert c["bsfc_error_pct"] == pytest.approx(100 * (380.0 / c["bsfc_engine_g_per_kwh"] - 1))
    assert rep["bsfc_error_pct_mean_abs"] == pytest.approx(abs(c["bsfc_error_pct"]))


def test_engine_search_finds_the_best_point_and_the_reference_gap():
    from enginecal.calibration.synthetic import responses
    from enginecal.calibration.verify import engine_search

    calls = []

    def fake_engine(p):  # the analytic stand-in in place of the simulation
        calls.append(p)
        if p["spark_btdc"] == 0.0:
            raise RuntimeError("did not settle")
        r = responses({k: np.asarray(p[k]) for k in ("rpm", "bmep_kpa", "icl_atdc", "ecl_btdc",
                                                    "spark_btdc")} | {"cmv": np.asarray(
                                                        [p["cmv"]], dtype=object)})
        fuel = float(np.real(r["fuel_flow_kg_per_h"]).ravel()[0])
        return {"bsfc_g_per_kwh": 1000 * fuel / (p["bmep_kpa"] * 2.4e-3 * p["rpm"] / 120),
                "bmep_kpa": p["bmep_kpa"]}

    rep = engine_search(2000, 200, "unblocked", [105, 111, 120], [100, 111, 120],
                        [0, 20, 28, 36], run=fake_engine, reference=(111.4, 110.8, 28.0))
    assert len(rep["points"]) == 36 and rep["failed"] == 9
    assert all(c["bmep_kpa"] == 200 for c in calls)  # target-BMEP mode at the cell
    best = rep["best"]
    assert (best["icl_atdc"], best["ecl_btdc"], best["spark_btdc"]) == (111.0, 111.0, 28.0)
    assert abs(rep["reference_gap_pct"]) < 0.1
    assert rep["reference_distance_deg"]["icl_atdc"] == pytest.approx(0.4)


def test_verify_with_engine_search_compares_the_set_point_with_the_engines_best(monkeypatch):
    import types

    import enginecal.sim.engine as sim_engine
    from enginecal.calibration.verify import ENGINE_SEARCH_GRID

    runs = []

    def fake_run(eng, op, warm=None):  # a bowl with its minimum at ICL 110, ECL 103, spark 30
        runs.append(op)
        bsfc = 300.0 * (1 + 1e-4 * ((op.icl_atdc - 110) ** 2 + (op.ecl_btdc - 103) ** 2
                                    + (op.spark_btdc - 30) ** 2))
        return types.SimpleNamespace(outputs={"bsfc_g_per_kwh": bsfc, "bmep_kpa": op.bmep_kpa,
                                              "map_kpa": 50.0}, warm_start=None)

    monkeypatch.setattr(sim_engine, "run_operating_point", fake_run)
    t = _table([_row(r, 200.0) for r in (1000.0, 2000.0, 3000.0)])
    t["spark_btdc"] = np.array([30.0, 30.0, 45.0])
    rep = verify_maps(t, spec=object(), engine=object(), cells=3, engine_search_cells=2)
    assert rep["failed"] == 0 and len(rep["engine_search"]) == 2
    n_grid = len(ENGINE_SEARCH_GRID["icl_atdc"]) * len(ENGINE_SEARCH_GRID["ecl_btdc"]) * 3
    assert len(runs) == 3 + 2 * (n_grid + 1)
    first, last = rep["engine_search"]
    assert (first["best"]["icl_atdc"], first["best"]["ecl_btdc"],
            first["best"]["spark_btdc"]) == (110.0, 103.0, 30.0)
    # the maps' point (ICL 115, ECL 111, spark 30) is worse than the engine's best
    assert first["reference_gap_pct"] == pytest.approx(100 * 1e-4 * (25 + 64), rel=1e-3)
    assert last["rpm"] == 3000.0 and max(r.spark_btdc for r in runs) == 50.0  # 45 + 8 clipped
