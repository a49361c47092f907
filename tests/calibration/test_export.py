"""DCM 2.0 / CDFX / CSV export: round trips through our readers and the independent dcmreader."""

from __future__ import annotations

import math

import numpy as np
import pytest

from enginecal.calibration import calibrate, export_maps, load_labels, read_cdfx, read_dcm
from enginecal.calibration.export import maps_for_export
from enginecal.calibration.synthetic import full_load_bmep_kpa, synthetic_models
from enginecal.errors import EnginecalError


@pytest.fixture(scope="module")
def maps_file(tmp_path_factory):
    res = calibrate(synthetic_models(), [1000.0, 1500.0, 2000.0, 3000.0, 4000.0, 5000.0,
                                         6000.0, 6500.0],
                    [50.0, 300.0, 600.0, 800.0], full_load=(
                        np.array([1000.0, 2000.0, 4000.0, 6000.0]),
                        full_load_bmep_kpa(np.array([1000.0, 2000.0, 4000.0, 6000.0]))),
                    n_candidates=64, n_starts=1, limits=None)
    d = tmp_path_factory.mktemp("maps")
    return res.write(d, figures=False)["maps"], res.table


def _expected(table, objective="fuel+stability"):
    _, maps = maps_for_export(table, load_labels(), objective)
    return {m.label: m for m in maps}


def test_dcm_round_trip_our_reader(maps_file, tmp_path):
    path, table = maps_file
    out = export_maps(path, "dcm", tmp_path / "maps.dcm")
    text = out.read_text(encoding="utf-8")
    assert "KONSERVIERUNG_FORMAT 2.0" in text and text.count("KENNFELD ") == 7
    for kw in ("LANGNAME", "EINHEIT_X", "EINHEIT_Y", "EINHEIT_W", "ST/X", "ST/Y", "WERT"):
        assert kw in text
    # 7 speeds (6500 rpm lies beyond the full-load curve: no cell there, the axis stops at
    # 6000) and 6 values per line: ST/X and each WERT row wrap onto a second line
    assert text.count("  ST/X ") == 2 * 7
    got = read_dcm(out)
    exp = _expected(table)
    assert set(got) == set(exp)
    for label, m in exp.items():
        g = got[label]
        assert g.values.shape == (4, 7)
        assert np.allclose(g.x, m.x) and np.allclose(g.y, m.y)
        assert np.allclose(g.values, m.values, rtol=1e-9, equal_nan=True)
        assert g.unit_x == "rpm" and g.unit_y == "kPa"
    icl = got["KF_ICL_SOLL"]
    # 1000 rpm / 800 kPa is above full load: marked (nan), never extrapolated
    assert math.isnan(icl.values[3, 0]) and np.isfinite(icl.values[:3]).all()
    assert 6500.0 not in icl.x
    valid = got["KF_CAL_VALID"].values
    assert np.array_equal(valid, np.isfinite(icl.values).astype(float))
    assert got["KF_ICL_SOLL"].unit_w == "degCA ATDC"


def test_dcm_round_trip_through_dcmreader(maps_file, tmp_path):
    dcm_reader = pytest.importorskip("dcmReader.dcm_reader")
    path, table = maps_file
    out = export_maps(path, "dcm", tmp_path / "maps.dcm")
    r = dcm_reader.DcmReader()
    r.read(str(out))
    maps = {m.name: m for m in r.get_characteristic_maps()}
    exp = _expected(table)
    assert set(maps) == set(exp)
    for label, m in exp.items():
        d = maps[label]
        assert d.x_dimension == m.x.size and d.y_dimension == m.y.size
        assert d.description == m.langname and d.unit_values == m.unit_w
        assert d.unit_x == "rpm" and d.unit_y == "kPa"
        assert np.allclose(sorted(float(v) for v in d.values), m.y)
        for j, yv in enumerate(m.y):
            row = d.values[next(k for k in d.values if float(k) == yv)]
            assert np.allclose([float(k) for k in row], m.x)
            assert np.allclose(np.array([float(v) for v in row.values()]), m.values[j],
                               rtol=1e-9, equal_nan=True)


def test_cdfx_round_trip(maps_file, tmp_path):
    path, table = maps_file
    out = export_maps(path, "cdfx", tmp_path / "maps.cdfx")
    text = out.read_text(encoding="utf-8")
    assert "CDF200.XSD" in text and "<CATEGORY>STD_AXIS</CATEGORY>" in text
    got = read_cdfx(out)
    exp = _expected(table)
    assert set(got) == set(exp)
    for label, m in exp.items():
        assert np.allclose(got[label].values, m.values, rtol=1e-9, equal_nan=True)
        assert np.allclose(got[label].x, m.x) and np.allclose(got[label].y, m.y)
        assert got[label].unit_w == m.unit_w


def test_csv_leaves_out_cells_without_set_points(maps_file, tmp_path):
    from enginecal.io import read_table

    path, table = maps_file
    out = export_maps(path, "csv", tmp_path / "maps.csv", objective="fuel")
    t = read_table(out)
    sel = (table["objective"] == "fuel") & table["in_domain"]
    assert len(t["rpm"]) == sel.sum() == 7 * 4 - 1  # the cell above full load is left out
    assert not np.any((t["rpm"] == 1000) & (t["bmep_kpa"] == 800))
    assert np.allclose(t["KF_ZW_SOLL"], table["spark_btdc"][sel], rtol=1e-12)
    assert set(np.unique(t["KF_CMV_SOLL"])) <= {0.0, 1.0}


def test_user_labels_override_and_marker(maps_file, tmp_path):
    path, _ = maps_file
    lab = tmp_path / "labels.toml"
    lab.write_text('[export]\nabove_full_load = -1\nvalues_per_line = 100\n'
                   '[maps.icl_atdc]\nlabel = "MY_ICL"\nunit = "grad KW"\n'
                   '[maps.bsfc_g_per_kwh]\nexport = false\n', encoding="utf-8")
    out = export_maps(path, "dcm", tmp_path / "m.dcm", labels=lab)
    got = read_dcm(out)
    assert "MY_ICL" in got and "KF_ICL_SOLL" not in got and "KF_BSFC_OPT" not in got
    assert got["MY_ICL"].unit_w == "grad KW"
    v = got["MY_ICL"].values
    assert v[3, 0] == -1.0 and not np.isnan(v).any()
    assert np.array_equal(got["KF_CAL_VALID"].values, (v != -1.0).astype(float))
    assert out.read_text().count("  ST/X ") == 6  # no wrapping at 100 values per line


@pytest.mark.parametrize("text, msg", [
    ('[maps.speed]\nlabel = "X"\n', r"^--labels: maps\.speed: allowed"),
    ('[maps.icl_atdc]\nlabel = "1BAD"\n', r"^labels\.maps\.icl_atdc\.label: '1BAD'"),
    ('[maps.icl_atdc]\nlabel = "KF_ECL_SOLL"\n', r"KF_ECL_SOLL.: already used by maps\.icl_atdc"),
    ('[export]\nabove_full_load = "zero"\n', r"^labels\.export\.above_full_load"),
    ('[export]\ncolour = 1\n', r"^--labels: export\.colour"),
    ('not toml = = 1\n', r"^--labels: .*not valid TOML"),
])
def test_bad_labels_are_one_line(tmp_path, text, msg):
    p = tmp_path / "l.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(EnginecalError, match=msg) as err:
        load_labels(p)
    assert "\n" not in str(err.value)


def test_export_refuses_bad_format_and_overwriting_its_input(maps_file, tmp_path):
    path, _ = maps_file
    with pytest.raises(EnginecalError, match=r"^--format: 'xls'"):
        export_maps(path, "xls", tmp_path / "m.xls")
    with pytest.raises(EnginecalError, match=r"^--out: .*extension"):
        export_maps(path, "dcm", tmp_path / "m.txt")
    with pytest.raises(EnginecalError, match=r"^--objective: 'speed'"):
        export_maps(path, "dcm", tmp_path / "m.dcm", objective="speed")
    before = path.read_bytes()
    with pytest.raises(EnginecalError, match=r"^--out: "):
        export_maps(path, "csv", path.with_suffix(".csv").with_name("maps.parquet"))
    assert path.read_bytes() == before


def test_reader_errors_name_file_and_line(tmp_path):
    p = tmp_path / "b.dcm"
    p.write_text("KONSERVIERUNG_FORMAT 2.0\nKENNFELD A 2 1\n  ST/X 1 2\n  ST/Y 5\n"
                 "  WERT 1 x\nEND\n", encoding="utf-8")
    with pytest.raises(EnginecalError, match=r"^dcm: .*b\.dcm:5: not a number"):
        read_dcm(p)
    p.write_text("KONSERVIERUNG_FORMAT 2.0\nKENNFELD A 3 1\n  ST/X 1 2\n  ST/Y 5\n"
                 "  WERT 1 2\nEND\n", encoding="utf-8")
    with pytest.raises(EnginecalError, match=r"sizes do not match"):
        read_dcm(p)
    q = tmp_path / "b.cdfx"
    q.write_text("<MSRSW><SW-INSTANCE>", encoding="utf-8")
    with pytest.raises(EnginecalError, match=r"^cdfx: .*not valid XML"):
        read_cdfx(q)
