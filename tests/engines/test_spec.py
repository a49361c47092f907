"""EngineSpec: the bundled default engine, derived SI values, and one-line validation errors."""

from __future__ import annotations

import copy
import json
import math
import tomllib
from collections.abc import Callable
from typing import Any

import pytest
from pydantic import BaseModel, ValidationError

from enginecal.engines import (
    EngineSpec,
    EngineSpecError,
    default_engine_text,
    engine_from_dict,
    format_validation_error,
    load_engine,
)


@pytest.fixture(scope="module")
def spec() -> EngineSpec:
    return load_engine()


@pytest.fixture()
def raw() -> dict[str, Any]:
    """The default engine as a plain dict (fresh copy per test)."""
    return tomllib.loads(default_engine_text())


def _errors(raw: dict[str, Any], change: Callable[[dict[str, Any]], None]) -> list[str]:
    d = copy.deepcopy(raw)
    change(d)
    with pytest.raises(EngineSpecError) as info:
        engine_from_dict(d)
    return info.value.lines


# --------------------------------------------------------------------------------------------
# The default engine
# --------------------------------------------------------------------------------------------


def test_default_engine_has_the_dissertation_table_2_1_values(spec: EngineSpec) -> None:
    g, vi, ve = spec.geometry, spec.valves.intake, spec.valves.exhaust
    assert (g.bore_mm, g.stroke_mm, g.compression_ratio, g.n_cylinders) == (87.5, 101.0, 9.4, 4)
    assert g.firing_order == (1, 3, 4, 2)
    assert (vi.max_lift_mm, ve.max_lift_mm) == (8.25, 6.52)
    assert (vi.open_btdc, vi.close_abdc, ve.open_bbdc, ve.close_atdc) == (1.0, 51.0, 51.0, 9.0)
    assert (vi.phaser_authority_deg, ve.phaser_authority_deg) == (15.0, 15.0)
    assert spec.intake.throttle_bore_mm == 42.0
    assert "Table 2-1" in g.sources["bore_mm"]
    assert "Table 2-1" in vi.sources["max_lift_mm"]


def test_default_engine_derived_geometry(spec: EngineSpec) -> None:
    g = spec.geometry
    vd = math.pi / 4 * 0.0875**2 * 0.101  # [m³] π B² S / 4
    assert g.bore_m == pytest.approx(0.0875)
    assert g.stroke_m == pytest.approx(0.101)
    assert g.conrod_m == pytest.approx(0.155)
    assert g.crank_radius_m == pytest.approx(0.0505)
    assert g.displacement_per_cyl_m3 == pytest.approx(vd, rel=1e-12)
    assert g.displacement_m3 == pytest.approx(4 * vd, rel=1e-12)
    assert round(g.displacement_m3 * 1e3, 3) == 2.429  # [l] dissertation: 2.4 L, 2429 cc
    assert g.clearance_volume_m3 == pytest.approx(vd / 8.4, rel=1e-12)
    assert g.clearance_volume_m3 * 1e6 == pytest.approx(72.30, abs=0.01)  # [cm³]
    # V_max / V_min must give back the compression ratio
    assert (vd + g.clearance_volume_m3) / g.clearance_volume_m3 == pytest.approx(9.4)
    # firing order 1-3-4-2: cylinder 3 fires 180 deg after cylinder 1, then 4, then 2
    assert g.firing_tdc_deg == (0.0, 540.0, 180.0, 360.0)


def test_default_engine_valve_timing(spec: EngineSpec) -> None:
    vi, ve = spec.valves.intake, spec.valves.exhaust
    assert vi.default_centreline == 115.0  # icl_atdc
    assert ve.default_centreline == 111.0  # ecl_btdc
    assert vi.event_duration_deg == 232.0
    assert ve.event_duration_deg == 240.0
    assert vi.default_centreline_cycle_deg == 475.0  # 360 + icl
    assert ve.default_centreline_cycle_deg == 249.0  # 360 - ecl
    # the centreline is the midpoint of the two events
    assert (vi.open_cycle_deg + vi.close_cycle_deg) / 2 == vi.default_centreline_cycle_deg
    assert (ve.open_cycle_deg + ve.close_cycle_deg) / 2 == ve.default_centreline_cycle_deg
    assert vi.close_cycle_deg - vi.open_cycle_deg == vi.event_duration_deg
    assert spec.valves.overlap_deg == 10.0  # IVO 1 BTDC + EVC 9 ATDC
    assert vi.max_lift_m == pytest.approx(8.25e-3)
    assert vi.diameter_m == pytest.approx(0.034)
    assert vi.seat_area_m2 == pytest.approx(2 * math.pi * 0.034**2 / 4)
    assert vi.cd_lift_over_d[-1] >= vi.max_lift_over_d


def test_default_engine_si_helpers(spec: EngineSpec) -> None:
    assert spec.intake.plenum_volume_m3 == pytest.approx(3.5e-3)
    assert spec.intake.air_box_volume_m3 == pytest.approx(8e-3)
    assert spec.intake.runner_diameter_m == pytest.approx(0.040)
    assert spec.exhaust.tailpipe_length_m == pytest.approx(1.5)
    assert spec.fuel.lhv_j_per_kg == pytest.approx(44.3e6)
    assert spec.friction.chen_flynn_a_pa == pytest.approx(40e3)
    assert spec.friction.chen_flynn_c_pa_s_per_m == pytest.approx(9e3)
    assert spec.combustion.kernel_radius_m == pytest.approx(1e-3)
    assert spec.chamber.spark_plug_position_m == pytest.approx((0.0, 0.0, 0.013))
    # roof meets the deck (almost exactly) at the bore edge: 17.7 - 43.75 tan 22°
    assert spec.chamber.roof_z_mm(0.0) == 17.7
    assert spec.chamber.roof_z_mm(-43.75) == pytest.approx(
        17.7 - 43.75 * math.tan(math.radians(22))
    )


def test_throttle_table_maps_80_deg_to_the_full_bore(spec: EngineSpec) -> None:
    it = spec.intake
    assert it.throttle_equivalent_diameter_m(80.0) == pytest.approx(0.042)
    assert it.throttle_equivalent_diameter_m(0.0) == pytest.approx(0.042 * math.sqrt(0.002))
    for angle in (3.0, 17.0, 45.0, 72.5):
        d = it.throttle_equivalent_diameter_m(angle)
        assert it.throttle_angle_for_diameter_deg(d) == pytest.approx(angle)


def _sections(model: BaseModel, path: str = "") -> list[tuple[str, BaseModel]]:
    out = []
    for name in type(model).model_fields:
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            out.append((f"{path}{name}", value))
            out.extend(_sections(value, f"{path}{name}."))
    return out


def test_every_field_of_every_section_has_a_source(spec: EngineSpec) -> None:
    sections = _sections(spec)
    # 10 sections + valves.intake + valves.exhaust (in [valves]) + the transient plant's
    # [actuators], [driveline], [vehicle] (issue 13; sourced defaults when absent from the TOML)
    assert len(sections) == 15
    checked = 0
    for path, section in sections:
        fields = [n for n in type(section).model_fields if n != "sources"]
        if all(isinstance(getattr(section, n), BaseModel) for n in fields):
            continue  # a pure container ([valves]) whose children carry the sources
        assert section.sources, f"[{path}] has no sources table"
        for name in fields:
            note = section.sources.get(name, "")
            assert note.strip(), f"{path}.{name} has no sources note"
            checked += 1
    assert checked >= 100


# --------------------------------------------------------------------------------------------
# Errors: one line each, naming field, value and the allowed range
# --------------------------------------------------------------------------------------------


def _set(section: str, key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def change(d: dict[str, Any]) -> None:
        node = d
        for part in section.split("."):
            node = node[part]
        node[key] = value

    return change


BAD_INPUTS = [
    (
        "negative bore",
        _set("geometry", "bore_mm", -87.5),
        "geometry.bore_mm: -87.5: must be > 0 [mm]",
    ),
    (
        "compression ratio 1",
        _set("geometry", "compression_ratio", 1.0),
        "geometry.compression_ratio: 1.0: must be > 1",
    ),
    (
        "compression ratio 0.5",
        _set("geometry", "compression_ratio", 0.5),
        "geometry.compression_ratio: 0.5: must be > 1",
    ),
    (
        "string for a number",
        _set("geometry", "stroke_mm", "abc"),
        "geometry.stroke_mm: 'abc': must be a number",
    ),
    (
        "numeric string",
        _set("valves.exhaust", "max_lift_mm", "6.52"),
        "valves.exhaust.max_lift_mm: '6.52': must be a number",
    ),
    (
        "bool for a number",
        _set("fuel", "lhv_mj_per_kg", True),
        "fuel.lhv_mj_per_kg: True: must be a number",
    ),
    (
        "float for an integer",
        _set("geometry", "n_cylinders", 4.0),
        "geometry.n_cylinders: 4.0: must be an integer",
    ),
    (
        "lift above diameter",
        _set("valves.intake", "max_lift_mm", 36.0),
        "valves.intake.max_lift_mm: 36.0: must be > 0 and < diameter_mm (34) [mm]",
    ),
    (
        "unknown key",
        _set("chamber", "colour", "red"),
        "chamber.colour: unknown key: allowed keys are sources, head, roof_angle_intake_deg, "
        "roof_angle_exhaust_deg, roof_height_mm, ridge_offset_mm, crown, crown_height_mm, "
        "crown_radius_mm, spark_plug_x_mm, spark_plug_y_mm, spark_plug_z_mm, "
        "spark_plug_body_radius_mm",
    ),
    (
        "firing order repeats a cylinder",
        _set("geometry", "firing_order", [1, 3, 3, 2]),
        "geometry.firing_order: [1, 3, 3, 2] (4 values): must be a permutation of 1..4 "
        "(each cylinder exactly once)",
    ),
    (
        "firing order too short",
        _set("geometry", "firing_order", [1, 3, 4]),
        "geometry.firing_order: [1, 3, 4] (3 values): must be a permutation of 1..4 "
        "(each cylinder exactly once)",
    ),
    (
        "unequal Cd table",
        _set("valves.exhaust", "cd_out", [0.0, 0.2, 0.4]),
        "valves.exhaust.cd_out: [0.0, 0.2, 0.4] (3 values): must have the same length as "
        "cd_lift_over_d (10 values)",
    ),
    (
        "unequal throttle table",
        _set("intake", "throttle_area_fraction", [0.002, 1.0]),
        "intake.throttle_area_fraction: [0.002, 1.0] (2 values): must have the same length as "
        "throttle_angle_deg (12 values)",
    ),
    (
        "Cd out of range",
        _set("valves.intake", "cd_in", [0.0, 0.07, 0.14, 0.2, 0.26, 0.36, 0.44, 1.5, 0.52, 0.53]),
        "valves.intake.cd_in[7]: 1.5: must be > 0 and <= 1.2",
    ),
    (
        "unsorted abscissa",
        _set(
            "valves.intake",
            "cd_lift_over_d",
            [0.0, 0.025, 0.05, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35],
        ),
        "valves.intake.cd_lift_over_d: [0.0, 0.025, 0.05, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35] "
        "(10 values): must be strictly increasing (entry 3 = 0.05 is not > entry 2 = 0.05)",
    ),
    (
        "centreline limits reversed",
        _set("valves.exhaust", "centreline_limits_deg", [131, 91]),
        "valves.exhaust.centreline_limits_deg: [131.0, 91.0] (2 values): must be [lo, hi] with "
        "0 <= lo < hi <= 360 [deg CA]",
    ),
    (
        "default outside limits",
        _set("valves.intake", "centreline_limits_deg", [120, 135]),
        "valves.intake.centreline_limits_deg: [120.0, 135.0] (2 values): must contain the default "
        "centreline 115 (from the timing events) [deg CA]",
    ),
    (
        "unknown literal",
        _set("chamber", "head", "hemi"),
        "chamber.head: 'hemi': must be one of 'pent_roof' or 'flat'",
    ),
    (
        "sources key not a field",
        _set("geometry.sources", "colour", "a note"),
        "geometry.sources.colour: unknown key: sources keys must be fields of this section: "
        "bore_mm, stroke_mm, conrod_mm, compression_ratio, n_cylinders, firing_order",
    ),
    (
        "conrod shorter than crank radius",
        _set("geometry", "conrod_mm", 40.0),
        "geometry.conrod_mm: 40.0: must be > crank radius stroke_mm/2 (50.5) [mm]",
    ),
    (
        "stem thicker than valve",
        _set("valves.exhaust", "stem_diameter_mm", 30.0),
        "valves.exhaust.stem_diameter_mm: 30.0: must be > 0 and < diameter_mm (28) [mm]",
    ),
    (
        "c_m_blocked not above 1",
        _set("combustion", "c_m_blocked", 1.0),
        "combustion.c_m_blocked: 1.0: must be > 1",
    ),
    ("cd in (0, 1.2]", _set("intake", "cmv_cd", 0.0), "intake.cmv_cd: 0.0: must be > 0 and <= 1.2"),
    (
        "wall temperature",
        _set("heat_transfer", "wall_temperature_head_k", 100.0),
        "heat_transfer.wall_temperature_head_k: 100.0: must be >= 200 and <= 1500 [K]",
    ),
    (
        "nan",
        _set("geometry", "bore_mm", float("nan")),
        "geometry.bore_mm: nan: must be a finite number",
    ),
    (
        "item not a number",
        _set("geometry", "firing_order", [1, "3", 4, 2]),
        "geometry.firing_order[1]: '3': must be an integer",
    ),
    (
        "plug above the roof",
        _set("chamber", "spark_plug_z_mm", 20.0),
        "chamber.spark_plug_z_mm: 20.0: must be below the roof surface at spark_plug_x_mm "
        "(z < 17.7) [mm]",
    ),
    (
        "plug outside the bore",
        _set("chamber", "spark_plug_x_mm", 50.0),
        "chamber.spark_plug_x_mm: 50.0: spark gap must be inside the bore: "
        "sqrt(spark_plug_x_mm² + spark_plug_y_mm²) < 43.75 [mm]",
    ),
    (
        "valves do not fit the bore",
        _set("valves.intake", "diameter_mm", 60.0),
        "valves.intake.diameter_mm: 60.0: intake + exhaust valve diameters (88) must be < "
        "geometry.bore_mm (87.5) [mm]",
    ),
    (
        "phaser beyond limits",
        _set("valves.intake", "phaser_authority_deg", 25.0),
        "valves.intake.phaser_authority_deg: 25.0: default centreline 115 ± authority must stay "
        "inside centreline_limits_deg [95, 135] [deg CA]",
    ),
    (
        "closed valve leaks",
        _set("valves.exhaust", "cd_in", [0.1, 0.07, 0.14, 0.2, 0.26, 0.36, 0.44, 0.49, 0.51, 0.52]),
        "valves.exhaust.cd_in[0]: 0.1: must be 0 at cd_lift_over_d = 0 (a closed valve does not "
        "leak)",
    ),
]


@pytest.mark.parametrize(
    ("change", "expected"), [b[1:] for b in BAD_INPUTS], ids=[b[0] for b in BAD_INPUTS]
)
def test_bad_input_gives_one_line(raw: dict[str, Any], change, expected: str) -> None:
    lines = _errors(raw, change)
    assert lines == [expected]


def test_missing_key_and_missing_section(raw: dict[str, Any]) -> None:
    assert _errors(raw, lambda d: d["geometry"].pop("bore_mm")) == [
        "geometry.bore_mm: missing: required, a number > 0 [mm]"
    ]
    assert _errors(raw, lambda d: d.pop("friction")) == ["friction: missing: required, a table"]
    assert _errors(raw, lambda d: d.__setitem__("geometry", 5)) == [
        "geometry: 5: must be a table (TOML [section] or {...})"
    ]


def test_several_errors_give_one_line_each(raw: dict[str, Any]) -> None:
    def change(d: dict[str, Any]) -> None:
        d["geometry"]["bore_mm"] = -1.0
        d["geometry"]["stroke_mm"] = "x"
        d["chamber"]["colour"] = "red"
        d["fuel"]["default_phi"] = 5.0

    lines = _errors(raw, change)
    assert len(lines) == 4
    assert all("\n" not in line for line in lines)
    assert [line.split(":")[0] for line in lines] == [
        "geometry.bore_mm",
        "geometry.stroke_mm",
        "chamber.colour",
        "fuel.default_phi",
    ]
    assert lines[3] == "fuel.default_phi: 5.0: must be >= 0.5 and <= 2"


def test_error_is_a_value_error_with_the_lines_as_message(raw: dict[str, Any]) -> None:
    raw["geometry"]["bore_mm"] = -1.0
    with pytest.raises(ValueError, match=r"^geometry\.bore_mm: -1\.0: must be > 0 \[mm\]$"):
        engine_from_dict(raw)


def test_format_validation_error_on_a_raw_pydantic_error(raw: dict[str, Any]) -> None:
    raw["valves"]["intake"]["max_lift_mm"] = 40.0
    raw["geometry"]["bore_mm"] = "big"
    with pytest.raises(ValidationError) as info:
        EngineSpec.model_validate(raw)
    assert format_validation_error(info.value) == [
        "geometry.bore_mm: 'big': must be a number",
        "valves.intake.max_lift_mm: 40.0: must be > 0 and < diameter_mm (34) [mm]",
    ]


def test_cd_table_must_cover_max_lift(raw: dict[str, Any]) -> None:
    vi = raw["valves"]["intake"]
    for key in ("cd_lift_over_d", "cd_in", "cd_out"):
        vi[key] = vi[key][:7]  # up to L/D 0.2 < 8.25/34
    assert _errors(raw, lambda d: None) == [
        "valves.intake.cd_lift_over_d: [0.0, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2] (7 values): "
        "must reach max_lift_mm/diameter_mm (0.2426) without extrapolation"
    ]


def test_lift_table_profile(raw: dict[str, Any]) -> None:
    vi = raw["valves"]["intake"]
    vi["lift_profile"] = "table"
    assert _errors(raw, lambda d: None) == [
        "valves.intake.lift_table_deg: missing: required when lift_profile = 'table'",
        "valves.intake.lift_table_mm: missing: required when lift_profile = 'table'",
    ]
    vi["lift_table_deg"] = [-120.0, -60.0, 0.0, 60.0, 120.0]
    vi["lift_table_mm"] = [0.0, 4.0, 8.25, 4.0, 0.0]
    spec = engine_from_dict(raw)
    assert spec.valves.intake.lift_table_m == pytest.approx((0.0, 4e-3, 8.25e-3, 4e-3, 0.0))
    vi["lift_table_mm"] = [0.0, 4.0, 9.0, 4.0]
    assert _errors(raw, lambda d: None) == [
        "valves.intake.lift_table_mm: [0.0, 4.0, 9.0, 4.0] (4 values): must have the same "
        "length as lift_table_deg (5 values)",
        "valves.intake.lift_table_mm[2]: 9.0: must be >= 0 and <= max_lift_mm (8.25) [mm]",
        "valves.intake.lift_table_mm: [0.0, 4.0, 9.0, 4.0] (4 values): peak must equal "
        "max_lift_mm (8.25) within 0.01 [mm]",
    ]


def test_flat_head_and_flat_crown(raw: dict[str, Any]) -> None:
    ch = raw["chamber"]
    ch.update(head="flat", crown="flat", crown_height_mm=0.0, spark_plug_z_mm=-1.0)
    assert _errors(raw, lambda d: None) == [
        "chamber.roof_height_mm: 17.7: must be 0 for a flat head [mm]"
    ]
    ch["roof_height_mm"] = 0.0
    spec = engine_from_dict(raw)
    assert spec.chamber.roof_z_mm(10.0) == 0.0
    ch["spark_plug_z_mm"] = 0.5
    assert _errors(raw, lambda d: None) == [
        "chamber.spark_plug_z_mm: 0.5: must be below the roof surface at spark_plug_x_mm "
        "(z < 0) [mm]"
    ]


# --------------------------------------------------------------------------------------------
# Strictness, round trip, hash, immutability
# --------------------------------------------------------------------------------------------


def test_int_is_accepted_where_a_float_belongs(raw: dict[str, Any], spec: EngineSpec) -> None:
    raw["geometry"]["stroke_mm"] = 101
    s = engine_from_dict(raw)
    assert isinstance(s.geometry.stroke_mm, float)
    assert s.spec_hash() == spec.spec_hash()  # 101 and 101.0 are the same engine


def test_round_trip_through_dict_and_json(spec: EngineSpec) -> None:
    assert engine_from_dict(spec.model_dump()) == spec
    again = engine_from_dict(json.loads(spec.model_dump_json()))
    assert again == spec
    assert again.spec_hash() == spec.spec_hash()


def test_spec_hash_is_sha256_of_canonical_json_and_tracks_changes(spec: EngineSpec) -> None:
    h = spec.spec_hash()
    assert len(h) == 64 and int(h, 16) >= 0
    assert load_engine().spec_hash() == h
    bigger = spec.updated({"geometry.bore_mm": 88.0})
    assert bigger.geometry.bore_mm == 88.0
    assert bigger.spec_hash() != h
    assert hash(bigger) != hash(spec)
    assert {spec: 1}[load_engine()] == 1  # usable as a cache key


def test_updated_validates_and_rejects_unknown_paths(spec: EngineSpec) -> None:
    with pytest.raises(EngineSpecError) as info:
        spec.updated({"geometry.bore_mm": -1.0})
    assert info.value.lines == ["geometry.bore_mm: -1.0: must be > 0 [mm]"]
    with pytest.raises(EngineSpecError) as info:
        spec.updated({"geometry.bore": 90.0})
    assert info.value.lines == ["geometry.bore: unknown field path"]


def test_spec_is_immutable(spec: EngineSpec) -> None:
    with pytest.raises(ValidationError):
        spec.geometry.bore_mm = 90.0  # type: ignore[misc]
    assert isinstance(spec.geometry.firing_order, tuple)


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def test_load_engine_from_a_path(tmp_path) -> None:
    path = tmp_path / "my_engine.toml"
    path.write_text(default_engine_text().replace("bore_mm = 87.5\n", "bore_mm = 88.0\n"))
    assert load_engine(path).geometry.bore_mm == 88.0
    assert load_engine(str(path)).geometry.bore_mm == 88.0


def test_load_engine_file_errors_are_one_line_naming_the_file(tmp_path) -> None:
    missing = tmp_path / "nope.toml"
    with pytest.raises(EngineSpecError) as info:
        load_engine(missing)
    assert info.value.lines == [f"{missing}: file not found"]

    broken = tmp_path / "broken.toml"
    broken.write_text("[geometry]\nbore_mm = = 87.5\n")
    with pytest.raises(EngineSpecError) as info:
        load_engine(broken)
    assert len(info.value.lines) == 1
    assert info.value.lines[0].startswith(f"{broken}: invalid TOML: ")
    assert "line 2" in info.value.lines[0]

    with pytest.raises(EngineSpecError) as info:
        load_engine(tmp_path)
    assert len(info.value.lines) == 1
    assert info.value.lines[0].startswith(f"{tmp_path}: cannot read: ")


def test_load_engine_validation_errors_carry_the_path(tmp_path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(default_engine_text().replace("bore_mm = 87.5\n", "bore_mm = -87.5\n"))
    with pytest.raises(EngineSpecError) as info:
        load_engine(path)
    assert info.value.lines == ["geometry.bore_mm: -87.5: must be > 0 [mm]"]
    assert info.value.path == path


def test_an_engine_file_saved_with_a_utf8_bom_loads_as_without(tmp_path):
    """Windows editors save UTF-8 with a byte-order mark, which TOML parsers refuse; the
    loader drops it, so the spec (and its hash) are those of the file without it."""
    text = default_engine_text()
    (tmp_path / "plain.toml").write_text(text, encoding="utf-8")
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    plain = load_engine(tmp_path / "plain.toml")
    bom = load_engine(tmp_path / "bom.toml")
    assert bom.spec_hash() == plain.spec_hash() == load_engine().spec_hash()
