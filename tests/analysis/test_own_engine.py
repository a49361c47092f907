"""Analysis of a user's own single-cylinder engine: geometry sources, plausibility warnings,
motored and incomplete cycles, separate γ / Rassweiler–Withrow / pegging indices.

The test engine is a single-cylinder research engine whose geometry differs from the bundled
engine's (bore 79.5 mm, stroke 95.5 mm, rod 159 mm, compression ratio 11); its records come
from :mod:`enginecal.analysis.synthetic` (continuous single-zone Wiebe cycles and the ideal
Otto cycle with closed-form work).
"""

from __future__ import annotations

import numpy as np
import pytest

from enginecal.analysis.checks import plausibility_warnings, stitched_boundaries
from enginecal.analysis.geometry import GeometryInput, read_geometry_file, resolve_geometry
from enginecal.analysis.pressure import CylinderGeometry, analyze_cycle, analyze_cycles
from enginecal.analysis.synthetic import ideal_otto_cycle, synthetic_record
from enginecal.engines.spec import load_engine
from enginecal.errors import EnginecalError

OWN_MM = {"bore_mm": 79.5, "stroke_mm": 95.5, "rod_mm": 159.0, "compression_ratio": 11.0}
STEP = 0.5
THETA = -360.0 + STEP * np.arange(int(720 / STEP))


@pytest.fixture(scope="module")
def geo():
    return GeometryInput(**OWN_MM).to_cylinder()


@pytest.fixture(scope="module")
def bundled():
    return CylinderGeometry.from_spec(load_engine())


def _codes(warnings):
    return [w["code"] for w in warnings]


def _warnings(rec, geo, **kw):
    spark_btdc = kw.pop("spark_btdc", None)
    tdc = kw.pop("tdc_offset_deg", 0.0)
    per, summ = analyze_cycles(**rec, geometry=geo, tdc_offset_deg=tdc,
                               spark_deg=None if spark_btdc is None else -spark_btdc, **kw)
    return per, summ, plausibility_warnings(rec, per, summ, geo, tdc_offset_deg=tdc,
                                            spark_btdc=spark_btdc, analysis_kw=kw)


# ------------------------------------------------------------------------------ physics


def test_own_geometry_imep_against_analytic_work(geo, bundled):
    """IMEP of the ideal cycle of the test engine = its closed-form ∮ p dV / V_d; with the
    bundled engine's geometry the IMEP is off by 1 % and the indicated work by 30 %."""
    assert bundled.bore_m != geo.bore_m and bundled.compression_ratio != geo.compression_ratio
    p, wg, wn = ideal_otto_cycle(geo, THETA, p_intake_pa=55e3, p_exhaust_pa=103e3)
    r = analyze_cycle(THETA, p, geo)
    vd = geo.displacement_m3
    assert r["imep_gross_kpa"] == pytest.approx(wg / vd / 1e3, rel=1e-3)
    assert r["imep_net_kpa"] == pytest.approx(wn / vd / 1e3, rel=1e-3)
    assert r["pmep_kpa"] == pytest.approx(48.0, rel=1e-2)
    wrong = analyze_cycle(THETA, p, bundled)
    assert abs(wrong["imep_net_kpa"] / (wn / vd / 1e3) - 1.0) > 0.01
    assert abs(wrong["imep_net_kpa"] * 1e3 * bundled.displacement_m3 / wn - 1.0) > 0.25


def test_synthetic_record_is_continuous_and_fired(geo):
    rec = synthetic_record(geo, cycles=6, seed=3, noise_pa=100.0)
    per, summ, warnings = _warnings(rec, geo, spark_btdc=25.0)
    assert summ["cycles"] == 6 and summ["cov_imep_basis"] == "net"
    assert all(r["combustion"] == "fired" and r["pressure_ratio_max"] > 2.0 for r in per)
    assert 400.0 < summ["imep_net_mean_kpa"] < 900.0
    assert -5.0 < summ["mfb50_mean_deg"] < 20.0
    assert warnings == []
    assert stitched_boundaries(rec) == []


# ------------------------------------------------------------------------------ geometry


def test_geometry_from_options(geo):
    g, info = resolve_geometry(**OWN_MM)
    assert g == geo
    assert info.source == "options" and not info.assumed and info.announcement is None
    assert info.displacement_cc == pytest.approx(np.pi / 4 * 7.95**2 * 9.55, rel=1e-12)


@pytest.mark.parametrize("text", [
    "bore_mm = 79.5\nstroke_mm = 95.5\nrod_mm = 159.0\ncompression_ratio = 11.0\n",
    "[geometry]\nbore_mm = 79.5\nstroke_mm = 95.5\nconrod_mm = 159\ncompression_ratio = 11\n",
])
def test_geometry_only_file(tmp_path, geo, text):
    path = tmp_path / "cell.toml"
    path.write_text(text)
    assert read_geometry_file(path).to_cylinder() == geo
    g, info = resolve_geometry(geometry_file=path)
    assert g == geo and info.source == "geometry file" and info.path == str(path)
    g2, info2 = resolve_geometry(geometry_file=path, compression_ratio=12.5)
    assert g2.compression_ratio == 12.5 and g2.bore_m == geo.bore_m
    assert info2.overridden == ("compression_ratio",)


def test_geometry_engine_file_and_bundled_announced(tmp_path):
    spec = load_engine()
    g, info = resolve_geometry()
    assert g == CylinderGeometry.from_spec(spec)
    assert info.source == "bundled engine" and info.assumed and info.engine == spec.name
    assert info.announcement.startswith("geometry: not given: using the bundled engine")
    assert "--bore-mm" in info.announcement and "\n" not in info.announcement
    from enginecal.engines.spec import default_engine_text

    path = tmp_path / "engine.toml"
    path.write_text(default_engine_text())
    _, info = resolve_geometry(engine_file=path)
    assert info.source == "engine file" and not info.assumed and info.announcement is None
    _, info = resolve_geometry(engine_file=path, bore_mm=90.0)
    assert info.bore_mm == 90.0 and info.overridden == ("bore_mm",)


@pytest.mark.parametrize(("kw", "start"), [
    ({"bore_mm": 10000.0}, "bore_mm: 10000: a finite number from 20 to 1000 mm"),
    ({"bore_mm": float("nan")}, "bore_mm: nan: "),
    ({"compression_ratio": 1000.0}, "compression_ratio: 1000: "),
    ({"compression_ratio": 0.5}, "compression_ratio: 0.5: "),
    ({"bore_mm": 79.5}, "geometry: --stroke-mm, --rod-mm, --compression-ratio missing: "),
    ({**OWN_MM, "rod_mm": 50.0}, "rod_mm: 50: rod length / crank radius"),
])
def test_geometry_option_errors(kw, start):
    with pytest.raises(EnginecalError) as e:
        resolve_geometry(**kw)
    assert str(e.value).startswith(start) and "\n" not in str(e.value)


@pytest.mark.parametrize(("text", "start"), [
    ("bore_mm = 10_000.0\nstroke_mm = 95.5\nrod_mm = 159.0\ncompression_ratio = 11.0\n",
     "geometry.bore_mm: 10000: "),
    ("bore_mm = nan\nstroke_mm = 95.5\nrod_mm = 159.0\ncompression_ratio = 11.0\n",
     "geometry.bore_mm: nan: "),
    ("bore_mm = '79.5'\nstroke_mm = 95.5\nrod_mm = 159.0\ncompression_ratio = 11.0\n",
     "geometry.bore_mm: '79.5': "),
    ("bore_mm = 79.5\nstroke_mm = 95.5\nrod_mm = 159.0\ncompression_ratio = 11.0\nrpm = 2\n",
     "geometry.rpm: unknown key: "),
    ("bore_mm = 79.5\nstroke_mm = 95.5\nrod_mm = 159.0\n",
     "geometry.compression_ratio: missing: "),
    ("bore_mm = 79.5\n[valves]\nx = 1\n", "geometry: "),
    ("bore_mm = = 1\n", "geometry: "),
])
def test_geometry_file_errors(tmp_path, text, start):
    path = tmp_path / "g.toml"
    path.write_text(text)
    with pytest.raises(EnginecalError) as e:
        resolve_geometry(geometry_file=path)
    assert str(e.value).startswith(start), str(e.value)
    assert len(e.value.lines) == 1


def test_full_engine_toml_is_not_a_geometry_file(tmp_path):
    from enginecal.engines.spec import default_engine_text

    path = tmp_path / "engine.toml"
    path.write_text(default_engine_text())
    with pytest.raises(EnginecalError, match=r"a geometry-only file .* goes to --engine"):
        resolve_geometry(geometry_file=path)
    with pytest.raises(EnginecalError, match=r"^geometry: given with --engine"):
        resolve_geometry(geometry_file=path, engine_file=path)


# ------------------------------------------------------------------------------ warnings


def test_0_to_720_record_without_tdc_offset_is_detected(geo):
    rec = synthetic_record(geo, cycles=6, seed=4, tdc_at_deg=360.0)
    assert rec["crank_deg"].min() == 0.0 and rec["crank_deg"].max() == 719.5
    _, summ, warnings = _warnings(rec, geo)
    assert summ["imep_gross_mean_kpa"] < 0.0
    assert _codes(warnings) == ["tdc_offset"]  # not also "motored": a consequence of it
    assert "try --tdc-offset-deg 360" in warnings[0]["message"]
    assert "0..720" in warnings[0]["message"]
    _, fixed, warnings = _warnings(rec, geo, tdc_offset_deg=360.0)
    assert warnings == []
    ref = synthetic_record(geo, cycles=6, seed=4)
    _, s_ref = analyze_cycles(**ref, geometry=geo)
    assert fixed["imep_gross_mean_kpa"] == pytest.approx(s_ref["imep_gross_mean_kpa"], rel=1e-9)
    assert fixed["imep_net_mean_kpa"] == pytest.approx(s_ref["imep_net_mean_kpa"], rel=1e-9)


def test_spark_advance_of_the_wrong_sign(geo):
    rec = synthetic_record(geo, cycles=4, seed=5, burn_start_deg=-20.0)
    _, _, warnings = _warnings(rec, geo, spark_btdc=-25.0)
    assert _codes(warnings) == ["spark_sign"]
    assert "did you mean --spark-btdc 25?" in warnings[0]["message"]
    assert _warnings(rec, geo, spark_btdc=25.0)[2] == []
    # a genuinely retarded spark (after TDC, burn after it) is not flagged
    late = synthetic_record(geo, cycles=4, seed=5, burn_start_deg=12.0)
    assert _warnings(late, geo, spark_btdc=-10.0)[2] == []


def test_motored_cycles_have_no_mfb(geo):
    motored = synthetic_record(geo, cycles=4, motored=True)
    per, summ, warnings = _warnings(motored, geo, spark_btdc=20.0)
    assert all(r["combustion"] == "motored" for r in per)
    assert all(np.isnan(r[k]) for r in per for k in ("mfb10_deg", "mfb50_deg", "mfb90_deg",
                                                     "mfb50_hr_deg", "burn_10_90_deg"))
    assert summ["motored_cycles"] == 4 and np.isnan(summ["mfb50_mean_deg"])
    assert abs(summ["imep_gross_mean_kpa"]) < 1.0  # adiabatic motored cycle: no work
    assert _codes(warnings) == ["motored"]
    assert "all cycles are motored" in warnings[0]["message"]
    # a misfire among fired cycles: counted, the others keep their MFB
    fired = synthetic_record(geo, cycles=6, seed=6)
    cyc = np.concatenate([fired["cycle"], motored["cycle"][:THETA.size] + 6])
    mixed = {"cycle": cyc,
             "crank_deg": np.concatenate([fired["crank_deg"], motored["crank_deg"][:THETA.size]]),
             "pressure_pa": np.concatenate([fired["pressure_pa"],
                                            motored["pressure_pa"][:THETA.size]])}
    per, summ, warnings = _warnings(mixed, geo)
    assert summ["motored_cycles"] == 1 and np.isfinite(summ["mfb50_mean_deg"])
    assert "motored" in _codes(warnings)
    assert "1 of 7 cycles are motored" in warnings[_codes(warnings).index("motored")]["message"]


def test_stitched_blocks_are_detected(geo):
    rec = synthetic_record(geo, cycles=8, seed=7, noise_pa=300.0)
    assert stitched_boundaries(rec) == []
    shifted = dict(rec, pressure_pa=np.where(rec["cycle"] > 5, rec["pressure_pa"] + 25e3,
                                             rec["pressure_pa"]))
    b = stitched_boundaries(shifted)
    assert [(s["after_cycle"], s["before_cycle"]) for s in b] == [(5, 6)]
    assert b[0]["pressure_jump_kpa"] == pytest.approx(25.0, abs=2.0)
    _, _, warnings = _warnings(shifted, geo)
    assert _codes(warnings) == ["stitched"]
    assert warnings[0]["message"].startswith("cycle: boundary 5→6: the record is not continuous")
    # a second block whose crank angle was zeroed elsewhere: a crank-angle gap
    phase = dict(rec, crank_deg=np.where(rec["cycle"] > 3, rec["crank_deg"] + 10.0,
                                         rec["crank_deg"]))
    b = stitched_boundaries(phase)
    assert [(s["after_cycle"], s["before_cycle"]) for s in b] == [(3, 4)]
    assert b[0]["crank_gap_deg"] == pytest.approx(10.5)
    # identical discontinuous boundaries (ideal cycles) are the record's nature, not a stitch
    p, _, _ = ideal_otto_cycle(geo, THETA)
    ideal = {"cycle": np.repeat(np.arange(5), THETA.size), "crank_deg": np.tile(THETA, 5),
             "pressure_pa": np.tile(p, 5)}
    assert stitched_boundaries(ideal) == []


def test_incomplete_last_and_first_cycle_dropped_and_counted(geo):
    rec = synthetic_record(geo, cycles=8, seed=8)
    _, full = analyze_cycles(**rec, geometry=geo)
    cut = ~((rec["cycle"] == 8) & (rec["crank_deg"] > 100.0))
    data = {k: v[cut] for k, v in rec.items()}
    per, summ, warnings = _warnings(data, geo)
    assert summ["cycles"] == 7 and summ["incomplete_cycles"] == 1
    assert summ["dropped_cycles"] == [8] and [r["cycle"] for r in per] == list(range(1, 8))
    assert summ["cov_imep_basis"] == "net" and np.isfinite(summ["imep_net_mean_kpa"])
    first7 = {k: v[rec["cycle"] <= 7] for k, v in rec.items()}
    _, ref = analyze_cycles(**first7, geometry=geo)
    assert summ["imep_net_mean_kpa"] == pytest.approx(ref["imep_net_mean_kpa"], rel=1e-12)
    assert summ["cov_imep_pct"] == pytest.approx(ref["cov_imep_pct"], rel=1e-12)
    assert full["incomplete_cycles"] == 0 and full["dropped_cycles"] == []
    assert _codes(warnings) == ["incomplete"]
    assert "8 (921 of 1440 samples)" in warnings[0]["message"]
    # a record that starts mid-cycle
    late = ~((rec["cycle"] == 1) & (rec["crank_deg"] < -100.0))
    _, summ = analyze_cycles(**{k: v[late] for k, v in rec.items()}, geometry=geo)
    assert summ["dropped_cycles"] == [1] and summ["cycles"] == 7
    # drop_incomplete=False keeps the old behaviour: gross IMEP for everything
    _, kept = analyze_cycles(**data, geometry=geo, drop_incomplete=False)
    assert kept["cycles"] == 8 and kept["cov_imep_basis"] == "gross"


# ------------------------------------------------------------------------------ indices


def test_gamma_rw_and_peg_indices_are_separate(geo):
    rec = synthetic_record(geo, cycles=1, seed=9)
    th, p = rec["crank_deg"], rec["pressure_pa"]
    base = analyze_cycle(th, p, geo, gamma=1.32, polytropic_n=1.32)
    rw = analyze_cycle(th, p, geo, gamma=1.32, polytropic_n=1.25)
    hr = analyze_cycle(th, p, geo, gamma=1.38, polytropic_n=1.32)
    assert rw["mfb50_deg"] != pytest.approx(base["mfb50_deg"], abs=1e-3)
    assert rw["mfb50_hr_deg"] == base["mfb50_hr_deg"]
    assert hr["mfb50_hr_deg"] != pytest.approx(base["mfb50_hr_deg"], abs=1e-3)
    assert hr["mfb50_deg"] == base["mfb50_deg"]
    # pegging with its own index: the true index recovers the offset, the RW one is untouched
    shifted = p + 15e3
    peg_true = analyze_cycle(th, shifted, geo, peg="polytropic", polytropic_n=1.25,
                             peg_polytropic_n=1.32)
    peg_rw = analyze_cycle(th, shifted, geo, peg="polytropic", polytropic_n=1.25)
    assert peg_true["peg_offset_kpa"] == pytest.approx(-15.0, abs=0.2)
    assert abs(peg_rw["peg_offset_kpa"] + 15.0) > 1.0
    assert peg_true["mfb50_deg"] == pytest.approx(rw["mfb50_deg"], abs=0.05)
    with pytest.raises(EnginecalError, match=r"^peg_polytropic_n: "):
        analyze_cycle(th, p, geo, peg_polytropic_n=0.9)
