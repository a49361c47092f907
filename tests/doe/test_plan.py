"""DoE plans: LHS strata, maximin, constraints, load sampling, Parquet, errors (SYSTEM.md §6.3)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist
from scipy.stats import qmc

from enginecal.doe.plan import (
    PlanError,
    load_fraction_to_bmep,
    load_plan,
    maximin_lhs,
    parse_plan,
    read_plan_table,
)


def _plan(**over):
    data = {
        "name": "t",
        "method": "lhs",
        "factors": {
            "rpm": {"kind": "continuous", "low": 600.0, "high": 6500.0},
            "icl": {"kind": "continuous", "low": 95.0, "high": 135.0},
            "load_fraction": {"kind": "continuous", "low": 0.0, "high": 1.0},
        },
    }
    data.update(over)
    return data


def test_lhs_one_sample_per_stratum_per_factor():
    n = 64
    spec = parse_plan(_plan())
    table = spec.sample(n, seed=3)
    assert [r["run_id"] for r in table.rows] == list(range(n))
    for name, f in spec.factors.items():
        x = np.array(table.column(name))
        strata = np.floor((x - f.low) / (f.high - f.low) * n).astype(int)
        assert sorted(strata) == list(range(n)), name


def test_maximin_beats_plain_lhs():
    n, d, seed = 40, 4, 7
    plain = qmc.LatinHypercube(d, seed=np.random.default_rng(seed)).random(n)
    best = maximin_lhs(n, d, seed=seed)
    assert pdist(best).min() > pdist(plain).min()
    # the plan sampler uses the same selection: its unit design is the maximin one
    spec = parse_plan(_plan(factors={f"x{i}": {"kind": "continuous", "low": 0.0, "high": 1.0}
                                     for i in range(d)}))
    u = np.array([[r[f"x{i}"] for i in range(d)] for r in spec.sample(n, seed=seed).rows])
    assert np.allclose(u, best)


@pytest.mark.parametrize("name", ["maf", "maf_reference", "burn", "calibration"])
def test_bundled_plans_respect_constraints(name):
    spec = load_plan(name)
    table = spec.sample(300, seed=1)
    assert len(table) == 300
    blocked_fast = sum(r["cmv"] == "blocked" and r["rpm"] > 3000 for r in table.rows)
    if name.startswith("maf"):  # Table 3-2 / Fig. 3-9: blocked CMV at every speed
        assert blocked_fast > 30
    else:  # calibration use (SYSTEM.md §6.6): blocked CMV only up to 3000 rpm
        assert blocked_fast == 0
    for r in table.rows:
        for k, f in spec.factors.items():
            if f.kind == "continuous":
                assert f.low <= r[k] <= f.high
    assert {r["cmv"] for r in table.rows} == {"unblocked", "blocked"}
    if name == "maf":
        assert all(r["spark_btdc"] == "mbt" for r in table.rows)
        assert spec.factors["p_amb_kpa"].low == pytest.approx(0.7 * 101.325, abs=0.1)
    if name in ("maf_reference", "burn"):
        assert all(r["p_amb_kpa"] == 101.325 for r in table.rows)


def test_log_scale_factor_is_log_uniform():
    spec = parse_plan({"name": "t", "factors": {
        "d": {"kind": "continuous", "low": 0.3, "high": 4.2, "scale": "log"}}})
    x = np.array([r["d"] for r in spec.sample(400, seed=0).rows])
    u = np.log(x / 0.3) / np.log(4.2 / 0.3)  # one point per 1/400 stratum of ln x
    np.testing.assert_array_equal(np.sort(np.floor(u * 400)), np.arange(400))
    with pytest.raises(ValueError, match=r"factors.d.scale: 'log': needs a continuous factor"):
        parse_plan({"name": "t", "factors": {
            "d": {"kind": "continuous", "low": 0.0, "high": 4.2, "scale": "log"}}})


def test_load_fraction_gives_even_bmep_in_percent_of_full_load():
    n = 500
    table = load_plan("calibration").sample(n, seed=2)

    def full_load(rpm):  # made-up torque curve, kPa
        return 900.0 + 250.0 * np.sin(np.pi * (rpm - 700.0) / 5300.0) - 3e-5 * rpm**1.5

    rows = load_fraction_to_bmep(table.rows, full_load)
    pct = np.array([r["bmep_kpa"] / full_load(r["rpm"]) for r in rows])
    counts, _ = np.histogram(pct, bins=10, range=(0.05, 1.0))
    assert np.all(np.abs(counts - n / 10) <= 0.4 * n / 10), counts
    assert "bmep_kpa" not in table.rows[0]  # input rows are not modified


def test_parquet_round_trip(tmp_path):
    table = load_plan("maf").sample(50, seed=5)
    path = table.to_parquet(tmp_path / "maf.parquet")
    back = read_plan_table(path)
    assert back.rows == table.rows
    assert back.columns == table.columns
    assert (back.plan_hash, back.seed, back.name) == (table.plan_hash, 5, "maf")


def test_seed_reproducibility():
    spec = load_plan("calibration")
    a, b, c = spec.sample(40, seed=11), spec.sample(40, seed=11), spec.sample(40, seed=12)
    assert a.rows == b.rows and a.plan_hash == b.plan_hash
    assert a.rows != c.rows and a.plan_hash != c.plan_hash
    assert spec.sample(41, seed=11).plan_hash != a.plan_hash


def test_sobol_and_factorial_sizes():
    sob = parse_plan(_plan(method="sobol")).sample(100, seed=0)
    assert len(sob) == 100
    fac = parse_plan({
        "name": "f", "method": "factorial",
        "factors": {
            "rpm": {"kind": "continuous", "low": 1000.0, "high": 5000.0, "n_levels": 5},
            "spark": {"kind": "continuous", "low": 0.0, "high": 40.0, "levels": [10.0, 20.0]},
            "gear": {"kind": "integer", "low": 1, "high": 3},
            "cmv": {"kind": "categorical", "levels": ["unblocked", "blocked"]},
        },
    })
    assert len(fac.sample()) == 5 * 2 * 3 * 2
    con = parse_plan({**fac.model_dump(), "constraints": [
        {"expr": "cmv == 'unblocked' or rpm <= 3000"}]})
    t = con.sample()
    assert len(t) == 5 * 2 * 3 + 3 * 2 * 3  # blocked only at 1000, 2000, 3000 rpm
    with pytest.raises(PlanError, match=r"^n: 7: factorial plan"):
        con.sample(7)


def test_constrained_sobol_and_integer_factor():
    spec = parse_plan(_plan(method="sobol", factors={
        "rpm": {"kind": "continuous", "low": 600.0, "high": 6500.0},
        "gear": {"kind": "integer", "low": 1, "high": 5},
    }, constraints=[{"expr": "rpm / 1000 + gear < 6"}]))
    rows = spec.sample(200, seed=4).rows
    assert len(rows) == 200
    assert all(r["rpm"] / 1000 + r["gear"] < 6 and isinstance(r["gear"], int) for r in rows)


def _one_line_error(data):
    with pytest.raises(PlanError) as exc:
        parse_plan(data)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_bad_plans_give_one_line_errors(tmp_path):
    f = {"rpm": {"kind": "continuous", "low": 600.0, "high": 6500.0}}
    msg = _one_line_error(_plan(factors={"rpm": {"kind": "fuzzy", "low": 0.0, "high": 1.0}}))
    assert msg.startswith("factors.rpm.kind: 'fuzzy': ") and "continuous" in msg
    msg = _one_line_error(_plan(factors={"rpm": {"kind": "continuous", "low": 5.0, "high": 5.0}}))
    assert msg.startswith("factors.rpm.low: 5.0: must be < high")
    msg = _one_line_error(_plan(factors=f, constraints=[{"expr": "tps < 3"}]))
    assert msg.startswith("constraints[0].expr: 'tps < 3': 'tps' is not a factor")
    msg = _one_line_error(_plan(factors=f, constraints=[{"expr": "abs(rpm) < 3"}]))
    assert msg.startswith("constraints[0].expr: 'abs(rpm) < 3': Call is not allowed")
    msg = _one_line_error(_plan(factors=f, constraints=[{"expr": "rpm.real < 3"}]))
    assert "Attribute is not allowed" in msg
    msg = _one_line_error(_plan(factors={"rpm": {**f["rpm"], "lo": 1.0}}))
    assert msg.startswith("factors.rpm.lo: 1.0: unknown key")
    msg = _one_line_error(_plan(sampler="lhs"))
    assert msg.startswith("sampler: 'lhs': unknown key")
    spec = parse_plan(_plan())
    for bad in (0, -3):
        with pytest.raises(PlanError, match=rf"^n: {bad}: must be a positive integer$"):
            spec.sample(bad)
    with pytest.raises(PlanError, match=r"^plan: 'nope': bundled plans are"):
        load_plan("nope")
    p = tmp_path / "bad.toml"
    p.write_text('name = "b"\n[factors.x]\nkind = "integer"\nlow = 3\nhigh = 1\n')
    with pytest.raises(PlanError, match=r"^factors\.x\.low: 3\.0: must be < high"):
        load_plan(p)


def test_split_by_plan_draws_one_design_per_level_with_row_seeds():
    """The bundled stability plan: one maximin LHS of n rows per CMV position (seed · 1000 +
    k, 20 candidates), values rounded to their digits, one perturbation seed per row."""
    from enginecal.doe.plan import maximin_lhs

    spec = load_plan("stability")
    assert spec.kind == "testcell" and spec.split_by == "cmv"
    t = spec.sample(5, seed=3)
    assert t.kind == "testcell" and len(t) == 10
    assert [r["cmv"] for r in t.rows] == ["unblocked"] * 5 + ["blocked"] * 5
    seeds = np.random.default_rng(3).integers(0, 2**31 - 1, size=10)
    assert [r["cycle_seed"] for r in t.rows] == [int(s) for s in seeds]
    for k in range(2):
        u = maximin_lhs(5, 4, seed=3 * 1000 + k, n_candidates=20)
        rows = t.rows[5 * k:5 * k + 5]
        assert [r["rpm"] for r in rows] == [round(1000.0 + x * 2000.0, 1) for x in u[:, 0]]
        assert [r["ecl_btdc"] for r in rows] == [round(91.0 + x * 35.0, 2) for x in u[:, 3]]
    assert all(r["cycles"] == 84 and r["spark_btdc"] == "mbt" for r in t.rows)
    with pytest.raises(PlanError, match=r"^n: 60000: at most 50000 per level of cmv"):
        spec.sample(60000, seed=0)


def test_plan_table_round_trip_keeps_kind_and_refuses_bad_files(tmp_path):
    t = load_plan("stability").sample(2, seed=0)
    p = t.to_parquet(tmp_path / "s.parquet")
    back = read_plan_table(p)
    assert back.kind == "testcell" and back.rows == t.rows and back.plan_hash == t.plan_hash
    (tmp_path / "junk.parquet").write_bytes(b"PAR1junk")
    with pytest.raises(ValueError, match=r"^plan: .*not a readable parquet"):
        read_plan_table(tmp_path / "junk.parquet")
    with pytest.raises(ValueError, match=r"^plan: .*file not found"):
        read_plan_table(tmp_path / "none.parquet")


def test_plan_and_scenario_files_with_a_utf8_bom_load_as_without(tmp_path):
    from importlib import resources

    from enginecal.control.scenario import load_scenario

    text = (resources.files("enginecal.doe") / "plans" / "calibration.toml").read_text("utf-8")
    (tmp_path / "p.toml").write_text(text, encoding="utf-8")
    (tmp_path / "pb.toml").write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    assert load_plan(str(tmp_path / "pb.toml")).sample(5, seed=1).plan_hash == \
        load_plan(str(tmp_path / "p.toml")).sample(5, seed=1).plan_hash
    sc = (resources.files("enginecal.control") / "scenarios" / "cam_step_2000.toml")
    (tmp_path / "sb.toml").write_bytes(b"\xef\xbb\xbf" + sc.read_bytes())
    assert load_scenario(str(tmp_path / "sb.toml")).name == "cam_step_2000"
