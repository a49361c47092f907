"""Combustion-stability virtual sensor (issue 7, dissertation ch. 4): data, analysis, CLI.

The synthetic tests draw COV from a known log-linear law in two of the five candidates
(burn duration and MAP, as in eqs. 4-21/4-22) with the other three as nuisance variables.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from enginecal.cli.stability import stability_app
from enginecal.engines.spec import load_engine
from enginecal.sensors.stability import (
    CANDIDATES,
    TABLE_COLUMNS,
    CovEstimator,
    box_cox_check,
    collect_stability_data,
    fit_stability,
    normal_probability_points,
    overlap_deg,
    read_stability_table,
    validate_stability_table,
    write_stability_figures,
)

TRUE = {"unblocked": (-1.0, 0.08, 0.010), "blocked": (-0.8, 0.06, 0.012)}
"""(b0, b_burn, b_map) of the synthetic law ln COV = b0 + b_burn·Δθ + b_map·MAP."""
SIGMA_LN = 0.10
REAL_DATA = Path(__file__).resolve().parents[1] / "data" / "stability_test_cell.parquet"


def synthetic(n: int = 80, seed: int = 1, kind: str = "log") -> pd.DataFrame:
    """Synthetic stability table; kind: log (true law), additive (exp law + constant-variance
    noise on the COV scale), linear (COV linear in the variables), hetero (ln law whose noise
    grows with burn duration)."""
    rng = np.random.default_rng(seed)
    parts = []
    for cmv, (b0, b1, b2) in TRUE.items():
        burn = rng.uniform(12.0, 35.0, n)
        mp = rng.uniform(30.0, 90.0, n)
        nuis = {"spark_btdc": rng.uniform(10.0, 40.0, n), "rpm": rng.uniform(1000.0, 3000.0, n),
                "overlap_deg": rng.uniform(-20.0, 40.0, n)}
        mu = b0 + b1 * burn + b2 * mp
        if kind == "log":
            cov = np.exp(mu + rng.normal(0.0, SIGMA_LN, n))
        elif kind == "additive":
            cov = np.exp(mu) + rng.normal(0.0, 0.3, n)
        elif kind == "linear":
            cov = 0.5 + 0.1 * burn + 0.02 * mp + rng.normal(0.0, 0.2, n)
        elif kind == "hetero":
            cov = np.exp(mu + rng.normal(0.0, 1.0, n) * 0.01 * (burn - 10.0) ** 1.5)
        else:
            raise AssertionError(kind)
        parts.append(pd.DataFrame({"cov_imep_pct": cov, "burn_10_90_deg": burn,
                                   "dpdtheta_max_bar_per_deg": 3.0 - 0.05 * burn, **nuis,
                                   "map_kpa": mp, "cmv": cmv}))
    return pd.concat(parts, ignore_index=True)


# --------------------------------------------------------------------------- synthetic law


def test_synthetic_law_keeps_exactly_the_true_variables_and_ci_covers_truth():
    fit = fit_stability(synthetic(seed=2), alpha=0.05)
    for cmv, (b0, b1, b2) in TRUE.items():
        a = fit.per_cmv[cmv]
        assert a.full.variables == list(CANDIDATES)
        assert a.final.variables == ["burn_10_90_deg", "map_kpa"], a.steps
        f = a.final
        for name, true in (("const", b0), ("burn_10_90_deg", b1), ("map_kpa", b2)):
            assert f.ci_low[name] <= true <= f.ci_high[name], (cmv, name, true)
            assert f.p[name] < 0.05
        # every step is recorded: three nuisance variables dropped, then the stop
        dropped = [s.candidate for s in a.steps if s.accepted]
        assert sorted(dropped) == ["overlap_deg", "rpm", "spark_btdc"]
        assert a.steps[-1].candidate is None and "significant" in a.steps[-1].reason
        assert f.normality["test"] == "shapiro-wilk" and f.normality["p_value"] > 0.05
        assert a.box_cox.log_in_ci and a.box_cox.log_appropriate, a.box_cox.verdict
        assert a.holdout["rmse_pct_points"] < 1.0


def test_synthetic_law_selection_is_right_for_most_seeds():
    """At alpha = 0.05 a nuisance variable survives now and then; the true pair must always be
    kept and the exact selection found in most replications."""
    exact, total = 0, 0
    for seed in range(10):
        fit = fit_stability(synthetic(n=60, seed=100 + seed), holdout_fraction=0.0)
        for a in fit.per_cmv.values():
            total += 1
            assert {"burn_10_90_deg", "map_kpa"} <= set(a.final.variables)
            exact += a.final.variables == ["burn_10_90_deg", "map_kpa"]
    assert exact >= 0.7 * total


@pytest.mark.parametrize("kind", ["additive", "linear", "hetero"])
def test_box_cox_check_flags_heteroscedastic_or_non_log_data(kind):
    t = synthetic(seed=3, kind=kind)
    for cmv in TRUE:
        rows = t[t["cmv"] == cmv]
        bc = box_cox_check(rows)
        assert not bc.log_appropriate, bc.verdict
        assert bc.verdict.startswith("log transform NOT appropriate")
    if kind == "linear":  # a linear law: λ near 1, 0 far outside the interval
        bc = box_cox_check(t[t["cmv"] == "unblocked"])
        assert bc.lambda_ci[0] > 0.3 and bc.lambda_ci[0] <= 1.0 <= bc.lambda_ci[1]


def test_box_cox_check_accepts_log_law_and_eq_4_20_power():
    t = synthetic(n=150, seed=4)
    bc = box_cox_check(t[t["cmv"] == "blocked"])
    assert bc.log_appropriate, bc.verdict
    # σ_y ∝ μ^α with α ≈ 1 for a log-normal law, i.e. the (4-20) exponent 1 − α ≈ 0
    assert bc.alpha_ci[0] <= 1.0 <= bc.alpha_ci[1]
    assert abs(bc.lambda_variance) < 0.4


def test_normal_probability_points_eq_4_15():
    r, q = normal_probability_points([0.3, -0.1, 0.0, 0.2])
    assert list(r) == [-0.1, 0.0, 0.2, 0.3]
    assert q[0] == pytest.approx(-1.1503, abs=1e-4)  # Φ⁻¹(0.125)
    assert q == pytest.approx(-q[::-1])


# --------------------------------------------------------------------------- bad data


def _bad_tables():
    good = synthetic(n=20, seed=5)
    neg = good.copy()
    neg.loc[12, "cov_imep_pct"] = -0.3
    nan = good.copy()
    nan.loc[7, "map_kpa"] = np.nan
    few = pd.concat([good[good.cmv == "unblocked"], good[good.cmv == "blocked"].iloc[:5]])
    missing = good.drop(columns=["map_kpa"])
    single = good[good.cmv == "unblocked"]
    label = good.copy()
    label["cmv"] = label["cmv"].astype(object)
    label.loc[3, "cmv"] = "half"
    return [
        (neg, "cov_imep_pct: row 12 = -0.3: must be > 0"),
        (nan, "map_kpa: row 7 = nan: must be a finite number"),
        (few, "data: 5 rows for cmv='blocked': at least 7 (variables + 2) are needed"),
        (missing, "columns: 'map_kpa' missing: need cov_imep_pct, burn_10_90_deg, spark_btdc, "
                  "map_kpa, rpm, overlap_deg, cmv"),
        (single, "cmv: only 'unblocked' present: both CMV positions are needed"),
        (label, "cmv: row 3 = 'half': must be 'unblocked' or 'blocked'"),
    ]


@pytest.mark.parametrize(("table", "message"), _bad_tables(),
                         ids=["nonpositive", "nan", "few_rows", "missing_column", "single_cmv",
                              "bad_cmv"])
def test_bad_data_gives_one_line_errors(table, message, tmp_path):
    with pytest.raises(ValueError) as exc:
        fit_stability(table)
    assert str(exc.value) == message
    assert "\n" not in str(exc.value)
    # the same through the file reader (CSV)
    path = tmp_path / "bad.csv"
    table.to_csv(path, index=False)
    with pytest.raises(ValueError, match="^" + message.split(":")[0]):
        read_stability_table(path)


def test_failed_collector_rows_are_skipped_not_errors():
    t = synthetic(n=20, seed=6)
    t["ok"] = True
    t["error"] = ""
    t.loc[4, ["ok", "cov_imep_pct", "burn_10_90_deg"]] = [False, np.nan, np.nan]
    v = validate_stability_table(t)
    assert len(v) == len(t) - 1 and 4 not in v.index


# --------------------------------------------------------------------------- estimator


@pytest.fixture(scope="module")
def synthetic_fit():
    return fit_stability(synthetic(seed=2))


def test_cov_estimator_json_round_trip_domain_and_extrapolation(synthetic_fit, tmp_path):
    est = synthetic_fit.estimator()
    path = tmp_path / "m.json"
    est.to_json(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == "enginecal.cov_estimator"
    back = CovEstimator.from_json(path)
    f = synthetic_fit.per_cmv["blocked"].final
    expect = math.exp(f.coef["const"] + 20.0 * f.coef["burn_10_90_deg"]
                      + 50.0 * f.coef["map_kpa"])
    q = {"burn_10_90_deg": 20.0, "map_kpa": 50.0, "cmv": "blocked"}
    assert back.predict(q)[0] == pytest.approx(expect, rel=1e-12)
    assert est.predict(q)[0] == pytest.approx(expect, rel=1e-12)
    inside = back.evaluate("blocked", burn_10_90_deg=20.0, map_kpa=50.0)
    assert inside["extrapolated"] is False
    outside = back.evaluate("blocked", burn_10_90_deg=np.array([20.0, 60.0]), map_kpa=50.0)
    assert list(outside["extrapolated"]) == [False, True]
    assert outside["outside"] == ["burn_10_90_deg"]
    dom = doc["state"]["equations"]["blocked"]["domain"]["map_kpa"]
    assert 30.0 <= dom[0] < dom[1] <= 90.0
    with pytest.raises(ValueError, match=r"^cmv: 'open': must be"):
        back.predict({"burn_10_90_deg": 20.0, "map_kpa": 50.0, "cmv": "open"})
    with pytest.raises(ValueError, match=r"^map_kpa: missing: the unblocked equation needs"):
        back.predict({"burn_10_90_deg": 20.0, "cmv": "unblocked"})


class _FakeBurnSensor:
    """The burn-duration sensor interface: predict(dict of arrays) → burn_10_90_deg array."""

    def __init__(self):
        self.seen = None

    def predict(self, inputs):
        self.seen = inputs
        return 10.0 + inputs["rpm"] / 200.0 + 0.0 * inputs["map_kpa"]


def test_predict_from_burn_sensor(synthetic_fit):
    est = synthetic_fit.estimator(
        cam_reference=CovEstimator.cam_reference_from_spec(load_engine(None)))
    sensor = _FakeBurnSensor()
    cov = est.predict_from_sensor(sensor, rpm=2000.0, icl_atdc=115.0, ecl_btdc=111.0,
                                  map_kpa=50.0, spark_btdc=25.0, cmv="unblocked")
    assert isinstance(cov, float)
    assert cov == pytest.approx(
        est.predict({"burn_10_90_deg": 20.0, "map_kpa": 50.0, "cmv": "unblocked"})[0])
    assert set(sensor.seen) == {"rpm", "icl_atdc", "ecl_btdc", "map_kpa", "spark_btdc", "cmv"}
    arr = est.predict_from_sensor(sensor, rpm=np.array([1000.0, 3000.0]), icl_atdc=115.0,
                                  ecl_btdc=111.0, map_kpa=50.0, spark_btdc=25.0, cmv="blocked")
    assert arr.shape == (2,) and arr[1] > arr[0]


def test_overlap_follows_cam_phasing():
    spec = load_engine(None)
    v = spec.valves
    assert overlap_deg(spec, v.intake.default_centreline, v.exhaust.default_centreline) == \
        pytest.approx(v.overlap_deg)
    # retard intake 10°, advance exhaust 5° → 15° less overlap
    assert overlap_deg(spec, v.intake.default_centreline + 10, v.exhaust.default_centreline + 5) \
        == pytest.approx(v.overlap_deg - 15.0)


def test_figures_are_written(synthetic_fit, tmp_path):
    paths = write_stability_figures(synthetic_fit, tmp_path)
    names = sorted(p.name for p in paths)
    assert names == sorted(f"stability_{k}_{c}.png" for k in ("trends", "residuals", "surface")
                           for c in ("unblocked", "blocked"))
    assert all(p.stat().st_size > 10_000 for p in paths)


# --------------------------------------------------------------------------- CLI


def _app() -> typer.Typer:
    app = typer.Typer()
    app.add_typer(stability_app, name="stability")

    @app.callback()
    def _root() -> None:
        """test root"""

    return app


def _invoke(args: list[str]):
    """Invoke like enginecal.cli.main: a ValueError becomes 'error: <line>' and exit 2."""
    res = CliRunner().invoke(_app(), args)
    if isinstance(res.exception, ValueError):
        return 2, "".join(f"error: {ln}\n" for ln in str(res.exception).splitlines())
    return res.exit_code, res.output


def test_cli_fit_and_predict(tmp_path):
    data = tmp_path / "d.csv"
    synthetic(seed=2).to_csv(data, index=False)
    model = tmp_path / "m.json"
    code, out = _invoke(["stability", "fit", "--data", str(data), "--out", str(model)])
    assert code == 0, out
    assert "backward elimination, CMV unblocked" in out and "drop overlap_deg" in out
    assert "final equation, CMV blocked" in out and "COV_IMEP[%] = exp(" in out
    code, out = _invoke(["stability", "fit", "--data", str(data), "--out", str(model),
                         "--json"])
    assert code == 0, out
    doc = json.loads(out)
    assert doc["per_cmv"]["blocked"]["final"]["variables"] == ["burn_10_90_deg", "map_kpa"]
    terms = {t["term"]: t for t in doc["per_cmv"]["blocked"]["final"]["terms"]}
    assert terms["map_kpa"]["p"] < 0.05 and "t" in terms["map_kpa"]
    assert len(doc["per_cmv"]["unblocked"]["steps"]) == 4
    code, out = _invoke(["stability", "predict", "--model", str(model), "--burn-10-90-deg",
                         "20", "--map-kpa", "50", "--cmv", "blocked", "--json"])
    assert code == 0, out
    pred = json.loads(out)
    est = CovEstimator.from_json(model)
    assert pred["cov_imep_pct"] == pytest.approx(
        est.predict({"burn_10_90_deg": 20.0, "map_kpa": 50.0, "cmv": "blocked"})[0])
    assert pred["extrapolated"] is False
    code, out = _invoke(["stability", "predict", "--model", str(model), "--burn-10-90-deg",
                         "20", "--map-kpa", "50", "--cmv", "blocked"])
    assert code == 0 and out.startswith("cov_imep_pct: ")


def test_cli_bad_input_one_line_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    synthetic(n=20, seed=5).query("cmv == 'blocked'").to_csv(bad, index=False)
    code, out = _invoke(["stability", "fit", "--data", str(bad), "--out",
                         str(tmp_path / "m.json")])
    assert (code, out) == (2, "error: cmv: only 'blocked' present: both CMV positions are "
                              "needed\n")
    code, out = _invoke(["stability", "fit", "--data", str(tmp_path / "none.csv")])
    assert code == 2 and out.startswith("error: data: ") and out.count("\n") == 1
    code, out = _invoke(["stability", "collect", "--out", str(tmp_path / "x.txt")])
    assert code == 2 and out.startswith("error: out: ")
    code, out = _invoke(["stability", "predict", "--model", str(tmp_path / "none.json"),
                         "--burn-10-90-deg", "20", "--map-kpa", "50", "--cmv", "blocked"])
    assert code == 2 and out.startswith("error: model: ")


# --------------------------------------------------------------------------- collector


@pytest.mark.slow
def test_collector_columns_and_failure_rows(tmp_path):
    """Two points: one real (4 cycles), one whose cams are outside the phasing range (fails
    at validation, recorded as a row with ok = False; the collection goes on)."""
    spec = load_engine(None)

    def cams(rpm, bmep, cmv):
        return (115.0, 111.0) if cmv == "unblocked" else (170.0, 111.0)

    out = tmp_path / "s.parquet"
    t = collect_stability_data(spec, n_per_cmv=1, cycles=4, seed=3, cam_schedule=cams,
                               out=out)
    assert set(TABLE_COLUMNS) <= set(t.columns)
    assert list(t["cmv"]) == ["unblocked", "blocked"]
    ok = t.iloc[0]
    assert bool(ok["ok"]) and ok["error"] == ""
    assert ok["cov_imep_pct"] > 0 and 5.0 < ok["burn_10_90_deg"] < 60.0
    assert ok["rpm"] <= 3000.0 and ok["bmep_kpa"] <= 420.0 and 0 <= ok["spark_btdc"] <= 50
    assert ok["overlap_deg"] == pytest.approx(spec.valves.overlap_deg)
    assert ok["dpdtheta_max_bar_per_deg"] > 0 and ok["map_kpa"] < 101.325
    bad = t.iloc[1]
    assert not bool(bad["ok"]) and bad["error"].startswith("ValueError: icl_atdc: 170")
    assert math.isnan(bad["cov_imep_pct"])
    back = pd.read_parquet(out)
    assert len(back) == 2 and list(back.columns) == list(t.columns)


def _assert_real_data_fit(table) -> dict:
    fit = fit_stability(table, alpha=0.05, holdout_fraction=0.2, holdout_seed=0)
    report = {}
    for cmv, a in fit.per_cmv.items():
        f = a.final
        assert f.variables, f"{cmv}: no variable survived"
        for v in f.variables:
            assert f.p[v] < 0.05, (cmv, v, f.p[v])
        assert f.normality["p_value"] >= 0.05, (cmv, f.normality)
        h = a.holdout
        assert h is not None and np.isfinite(h["rmse_pct_points"])
        report[cmv] = (f.variables, h["rmse_pct_points"])
        print(f"{cmv}: {f.variables}, adj R² {f.adj_r2:.3f}, SW p "
              f"{f.normality['p_value']:.3f}, held-out RMSE {h['rmse_pct_points']:.3f} COV "
              f"points (MAE {h['mae_pct_points']:.3f}, {h['n_test']} points)")
    return report


@pytest.mark.skipif(not REAL_DATA.is_file(), reason="no saved test-cell data set")
def test_real_test_cell_data_fit():
    """Saved virtual-test-cell data (tests/data/stability_test_cell.parquet), generated by
    ``collect_stability_data(load_engine(None), n_per_cmv=60, cycles=84, seed=0)`` — the same
    as ``enginecal stability collect --n-per-cmv 60 --cycles 84 --seed 0 --out FILE`` (it was
    run as two processes, the blocked half with ``only_cmv="blocked"``, which gives the same
    design and seeds). The final model's variables are significant, its residuals pass
    Shapiro–Wilk, and its held-out error (20 %, seed 0) is printed in COV percentage points
    (run with ``-s`` to see it)."""
    table = read_stability_table(REAL_DATA)
    assert (table.groupby("cmv").size() >= 50).all()
    _assert_real_data_fit(table)


@pytest.mark.slow
def test_collected_test_cell_data_fit(tmp_path):
    """Collect ≥ 60 points per CMV position at 84 cycles and fit them (about 30 min on a busy
    two-core machine)."""
    spec = load_engine(None)
    t = collect_stability_data(spec, n_per_cmv=60, cycles=84, seed=0,
                               out=tmp_path / "stability.parquet")
    assert (t[t["ok"].astype(bool)].groupby("cmv").size() >= 50).all()
    _assert_real_data_fit(t)
