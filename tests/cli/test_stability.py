"""``enginecal stability …`` given bad input, as a new user would: one line, exit 2, nothing
lost (a failed fit keeps the model it was to replace; predictions are never inf)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from .harness import assert_unchanged, assert_user_error, run_cli, snapshot


def _table(n=30, seed=1):
    rng = np.random.default_rng(seed)
    parts = []
    for cmv, b0 in (("unblocked", -1.0), ("blocked", -0.8)):
        burn, mp = rng.uniform(12, 35, n), rng.uniform(30, 90, n)
        parts.append(pd.DataFrame({
            "cov_imep_pct": np.exp(b0 + 0.08 * burn + 0.01 * mp + rng.normal(0, 0.1, n)),
            "burn_10_90_deg": burn, "dpdtheta_max_bar_per_deg": 2.0, "map_kpa": mp,
            "spark_btdc": rng.uniform(10, 40, n), "rpm": rng.uniform(1000, 3000, n),
            "overlap_deg": rng.uniform(-20, 40, n), "cmv": cmv}))
    return pd.concat(parts, ignore_index=True)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    w = tmp_path_factory.mktemp("stab")
    _table().to_parquet(w / "data.parquet")
    res = run_cli(["stability", "fit", "--data", str(w / "data.parquet"), "--out",
                   str(w / "model.json"), "--json"])
    assert res.exit_code == 0, res.stderr
    (w / "corrupt.parquet").write_bytes(b"PAR1" + b"\x00" * 100)
    _table().query("cmv == 'blocked'").to_csv(w / "one_cmv.csv", index=False)
    (w / "folder").mkdir()
    (w / "bad_model.json").write_text('{"format": "enginecal.cov_estimator", "version": 2, '
                                      '"state": {"equations": []}}')
    return w


def test_failed_fit_keeps_the_model_it_was_to_replace(work):
    snap = snapshot(work)
    for data, match in ((work / "one_cmv.csv", r"cmv: only 'blocked' present"),
                        (work / "corrupt.parquet", r"^error: data: .*not a readable parquet"),
                        (work / "missing.csv", r"^error: data: .*file not found")):
        assert_user_error(["stability", "fit", "--data", str(data), "--out",
                           str(work / "model.json")], match)
    assert_user_error(["stability", "fit", "--data", str(work / "data.parquet"), "--out",
                       str(work / "data.parquet")], r"^error: out: ")
    assert_user_error(["stability", "fit", "--data", str(work / "data.parquet"), "--out",
                       str(work / "folder")], r"^error: out: ")
    assert_user_error(["stability", "fit", "--data", str(work / "data.parquet"), "--alpha",
                       "nan", "--out", str(work / "m2.json")], r"^error: alpha: nan")
    assert_unchanged(work, snap)


def test_predict_refuses_non_finite_and_out_of_domain(work):
    m = str(work / "model.json")
    base = ["stability", "predict", "--model", m, "--map-kpa", "50", "--rpm", "2000",
            "--overlap-deg", "10", "--spark-btdc", "25", "--cmv", "blocked"]
    assert_user_error([*base, "--burn-10-90-deg", "1e6"],
                      r"^error: burn_10_90_deg: 1e\+06: outside the fitted domain")
    assert_user_error([*base, "--burn-10-90-deg", "nan"], r"^error: burn_10_90_deg: nan")
    assert_user_error([*base, "--burn-10-90-deg", "inf"], r"^error: burn_10_90_deg: inf")
    res = run_cli([*base, "--burn-10-90-deg", "1e6", "--extrapolate", "--json"])
    assert res.exit_code == 2 and "no finite COV" in res.stderr  # exp overflow is refused
    res = run_cli([*base, "--burn-10-90-deg", "40", "--extrapolate", "--json"])
    assert res.exit_code == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["extrapolated"] is True and np.isfinite(doc["cov_imep_pct"])
    for model, match in ((work / "missing.json", r"^error: model: .*file not found"),
                         (work / "data.parquet", r"^error: model: .*not valid JSON"),
                         (work / "bad_model.json", r"^error: model ")):
        assert_user_error(["stability", "predict", "--model", str(model), "--burn-10-90-deg",
                           "20", "--map-kpa", "50", "--cmv", "blocked"], match)
    assert_user_error([*base[:-1], "open", "--burn-10-90-deg", "20"], r"^error: cmv: 'open'")


def test_collect_bad_input_before_any_work(work):
    snap = snapshot(work)
    out = str(work / "s.parquet")
    for extra, match in ((["--n-per-cmv", str(10**9)], r"^error: n_per_cmv: 1000000000"),
                         (["--n-per-cmv", "0"], r"^error: n_per_cmv: 0"),
                         (["--cycles", "1"], r"^error: cycles: 1"),
                         (["--seed", "-3"], r"^error: seed: -3"),
                         (["--store", str(work / "data.parquet")],
                          r"^error: store: .*not an SQLite file"),
                         (["--timeout-s", "inf"], r"^error: timeout_s: inf")):
        assert_user_error(["stability", "collect", "--out", out, *extra], match)
    assert_user_error(["stability", "collect", "--out", str(work / "s.txt")], r"^error: out: ")
    assert_unchanged(work, snap)
