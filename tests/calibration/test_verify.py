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
