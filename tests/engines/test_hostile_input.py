"""Absurd but well-typed, non-finite, oversized and hostile engine descriptions: one line each.

Each case changes the bundled default engine in one place and expects exactly one error line
that names the field, shows the value and says what is allowed (issue 11 item 8).
"""

from __future__ import annotations

import copy
import os
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from enginecal.engines import (
    EngineSpecError,
    default_engine_text,
    engine_from_dict,
    load_engine,
)
from enginecal.errors import EnginecalError

SCOPE = "plausible for car, motorcycle and small industrial SI engines"


@pytest.fixture()
def raw() -> dict[str, Any]:
    return tomllib.loads(default_engine_text())


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def change(d: dict[str, Any]) -> None:
        *parents, key = path.split(".")
        node = d
        for part in parents:
            node = node[part]
        node[key] = value

    return change


def _many(path: str, **values: Any) -> Callable[[dict[str, Any]], None]:
    def change(d: dict[str, Any]) -> None:
        for key, value in values.items():
            _set(f"{path}.{key}", value)(d)

    return change


def _one_error(raw: dict[str, Any], change: Callable[[dict[str, Any]], None]) -> str:
    d = copy.deepcopy(raw)
    change(d)
    with pytest.raises(EngineSpecError) as info:
        engine_from_dict(d)
    lines = info.value.lines
    assert len(lines) == 1, lines
    assert "\n" not in lines[0] and len(lines[0]) < 600, lines[0]
    return lines[0]


# (id, change, expected start of the single line, text the line must also contain)
ABSURD = [
    ("10 m bore", _set("geometry.bore_mm", 10_000.0),
     "geometry.bore_mm: 10000.0: must be >= 25 and <= 200", SCOPE),
    ("compression ratio 1000", _set("geometry.compression_ratio", 1000.0),
     "geometry.compression_ratio: 1000.0: must be >= 5 and <= 18", "knock"),
    ("compression ratio 3", _set("geometry.compression_ratio", 3.0),
     "geometry.compression_ratio: 3.0: must be >= 5 and <= 18", SCOPE),
    ("1 mm stroke", _set("geometry.stroke_mm", 1.0),
     "geometry.stroke_mm: 1.0: must be >= 15 and <= 250", "[mm]"),
    ("stroke/bore 2.3", _many("geometry", stroke_mm=200.0, conrod_mm=400.0),
     "geometry.stroke_mm: 200.0: stroke_mm/bore_mm = 2.29 must be >= 0.3 and <= 2", "[mm]"),
    ("rod 2.2 crank radii", _set("geometry.conrod_mm", 110.0),
     "geometry.conrod_mm: 110.0: conrod_mm/(stroke_mm/2) = 2.18 must be >= 2.5 and <= 8", ""),
    ("rod 20 crank radii", _set("geometry.conrod_mm", 590.0),
     "geometry.conrod_mm: 590.0: conrod_mm/(stroke_mm/2) = 11.7 must be >= 2.5 and <= 8", ""),
    ("negative volume", _set("intake.plenum_volume_l", -3.5),
     "intake.plenum_volume_l: -3.5: must be > 0 [l]", ""),
    ("zero volume", _set("exhaust.catalyst_volume_l", 0.0),
     "exhaust.catalyst_volume_l: 0.0: must be > 0 [l]", ""),
    ("tiny volume", _set("intake.air_box_volume_l", 1e-9),
     "intake.air_box_volume_l: 1e-09: must be >= 0.01 and <= 100", "[l]"),
    ("valve bigger than the bore", _set("valves.intake.diameter_mm", 100.0),
     "valves.intake.diameter_mm: 100.0: must be >= 8 and <= 90", "[mm]"),
    ("two valves wider than the bore", _set("valves.intake.diameter_mm", 45.0),
     "valves.intake.diameter_mm: 45.0: count × diameter (2 × 45 = 90) must be < "
     "geometry.bore_mm (87.5)", "side by side"),
    ("lift of 0.6 diameters", _set("valves.intake.max_lift_mm", 20.0),
     "valves.intake.max_lift_mm: 20.0: must be <= diameter_mm/2 (17)", "[mm]"),
    ("timing quoted at 5 mm lift", _set("valves.exhaust.event_lift_mm", 5.0),
     "valves.exhaust.event_lift_mm: 5.0: must be >= 0.01 and <= 2", "[mm]"),
    ("phaser authority beyond a phaser",
     _many("valves.intake", phaser_authority_deg=60.0, centreline_limits_deg=[0.0, 360.0]),
     "valves.intake.phaser_authority_deg: 60.0: must be >= 0 and <= 40", "phasers"),
    ("phaser authority beyond the limits", _set("valves.exhaust.phaser_authority_deg", 80.0),
     "valves.exhaust.phaser_authority_deg: 80.0: default centreline 111 ± authority", ""),
    ("Cd table beyond L/D 1", _set("valves.intake.cd_lift_over_d",
                                   [0.0, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.25, 0.3, 5.0]),
     "valves.intake.cd_lift_over_d: [0.0, 0.025", "entries must be <= 1"),
    ("absurd magnitude", _set("combustion.flame_speed_alpha0", 1e300),
     "combustion.flame_speed_alpha0: 1e+300: must be >= 0 and <= 5", "Metghalchi"),
    ("absurd negative magnitude", _set("chamber.spark_plug_z_mm", -1e300),
     "chamber.spark_plug_z_mm: -1e+300: must be >= -50 and <= 100", "[mm]"),
    ("absurd wall temperature", _set("heat_transfer.wall_temperature_piston_k", 1400.0),
     "heat_transfer.wall_temperature_piston_k: 1400.0: must be >= 250 and <= 1000", "[K]"),
    ("absurd friction", _set("friction.chen_flynn_a_kpa", 5000.0),
     "friction.chen_flynn_a_kpa: 5000.0: must be >= 0 and <= 300", "[kPa]"),
    ("absurd heating value", _set("fuel.lhv_mj_per_kg", 140.0),
     "fuel.lhv_mj_per_kg: 140.0: must be >= 15 and <= 125", "hydrogen"),
    ("absurd Woschni constant", _set("heat_transfer.woschni_c1", 1e6),
     "heat_transfer.woschni_c1: 1000000.0: must be >= 0.5 and <= 20", "Woschni"),
    ("huge integer", _set("geometry.n_cylinders", 10**30),
     "geometry.n_cylinders: 1000000000000000000000000000000: must be >= 1 and <= 16", ""),
    ("inf", _set("geometry.bore_mm", float("inf")),
     "geometry.bore_mm: inf: must be a finite number", ""),
    ("-inf", _set("intake.throttle_cd", float("-inf")),
     "intake.throttle_cd: -inf: must be a finite number", ""),
    ("nan in a table", _set("valves.intake.cd_in",
                            [0.0, 0.07, float("nan"), 0.2, 0.26, 0.36, 0.44, 0.5, 0.52, 0.53]),
     "valves.intake.cd_in[2]: nan: must be a finite number", ""),
    ("unknown section", _set("turbo", {"boost_kpa": 100.0}),
     "turbo: unknown key: allowed keys are name, description, geometry", ""),
    ("unknown key in a subsection", _set("valves.intake.colour", "red"),
     "valves.intake.colour: unknown key: allowed keys are sources, count", ""),
    ("100 kB engine name", _set("name", "x" * 100_000),
     "name: 'xxxxxxxx", "must be at most 200 characters"),
    ("long description", _set("description", "y" * 20_000),
     "description: 'yyyyyyy", "must be at most 10000 characters"),
    ("long sources note", _set("geometry.sources.bore_mm", "z" * 5000),
     "geometry.sources.bore_mm: 'zzzz", "must be at most 2000 characters"),
    ("newline in the name", _set("name", "two\nlines"),
     "name: 'two\\nlines': must be printable text on one line", ""),
    ("NUL in the fuel name", _set("fuel.name", "gas\x00oline"),
     "fuel.name: 'gas\\x00oline': must be printable text on one line", ""),
    ("blank name", _set("name", "   "), "name: '   ': must be a non-empty string", ""),
    ("huge table", _set("valves.exhaust.cd_out", [0.5] * 100_000),
     "valves.exhaust.cd_out: [0.5, 0.5", "0.5, ...] (100000 values): must have 2 to 1000 values"),
    ("long firing order", _set("geometry.firing_order", list(range(1, 40))),
     "geometry.firing_order: [1, 2", "must have at most 16 values"),
]


@pytest.mark.parametrize(("change", "start", "contains"), [c[1:] for c in ABSURD],
                         ids=[c[0] for c in ABSURD])
def test_absurd_values_are_refused_with_one_line(raw, change, start: str, contains: str) -> None:
    line = _one_error(raw, change)
    assert line.startswith(start), line
    assert contains in line, line


def test_every_plausible_range_contains_the_default_engine() -> None:
    """The bounds refuse absurd engines, never the dissertation's (its hash is bundled data)."""
    spec = load_engine()
    checked = 0
    sections = [spec.geometry, spec.chamber, spec.valves.intake, spec.valves.exhaust, spec.intake,
                spec.exhaust, spec.fuel, spec.heat_transfer, spec.friction, spec.combustion]
    for section in sections:
        for name, info in type(section).model_fields.items():
            extra = info.json_schema_extra
            if isinstance(extra, dict) and "plausible" in extra:
                lo, hi = extra["plausible"]
                assert lo <= getattr(section, name) <= hi, name
                assert extra["plausible_source"].strip(), name
                checked += 1
    assert checked >= 40


@pytest.mark.parametrize(
    ("bore", "stroke", "rod", "cr"),
    [
        (35.0, 27.0, 60.0, 8.0),     # hand-held 25 cm³ tool engine
        (98.0, 39.7, 100.0, 13.5),   # short-stroke racing engine, stroke/bore 0.41
        (100.0, 150.0, 290.0, 11.0),  # long-stroke industrial gas engine
    ],
)
def test_small_racing_and_industrial_geometries_are_accepted(raw, bore, stroke, rod, cr) -> None:
    raw["geometry"].update(bore_mm=bore, stroke_mm=stroke, conrod_mm=rod, compression_ratio=cr)
    raw["chamber"].update(roof_height_mm=min(17.7, bore / 2 * 0.4), spark_plug_z_mm=1.0,
                          crown_radius_mm=min(32.0, bore / 2), crown_height_mm=2.0,
                          spark_plug_body_radius_mm=3.0)
    raw["valves"]["intake"].update(diameter_mm=0.38 * bore, max_lift_mm=0.1 * bore,
                                   stem_diameter_mm=5.0)
    raw["valves"]["exhaust"].update(diameter_mm=0.3 * bore, max_lift_mm=0.08 * bore,
                                    stem_diameter_mm=5.0)
    spec = engine_from_dict(raw)
    assert spec.geometry.bore_m == pytest.approx(bore * 1e-3)


@pytest.mark.parametrize(
    "name", ["[bold]x[/", "[red]engine[/red] ☠ <b>&amp;</b>", "Motor 2,4 l — Ünïcødé 🚗", "  x  "]
)
def test_unicode_and_markup_names_are_kept_as_plain_text(raw, name: str) -> None:
    raw["name"] = name
    raw["fuel"]["name"] = name
    spec = engine_from_dict(raw)
    assert spec.name == name and spec.fuel.name == name
    assert engine_from_dict(spec.model_dump()).name == name


def test_a_100_kB_name_is_refused_quickly(raw) -> None:
    raw["name"] = "é[b]" * 25_000
    t0 = time.perf_counter()
    line = _one_error(raw, lambda d: None)
    assert time.perf_counter() - t0 < 1.0
    assert len(line) < 200 and line.endswith("must be at most 200 characters")


def test_engine_spec_error_is_the_one_enginecal_error(raw) -> None:
    raw["geometry"]["bore_mm"] = 10_000.0
    with pytest.raises(EnginecalError) as info:
        engine_from_dict(raw)
    err = info.value
    assert isinstance(err, EngineSpecError) and isinstance(err, ValueError)
    assert err.field == "geometry.bore_mm"
    assert err.value == "10000.0"
    assert err.allowed.startswith("must be >= 25 and <= 200")
    assert str(err) == err.lines[0]


def test_not_a_mapping_is_one_line() -> None:
    with pytest.raises(EngineSpecError) as info:
        engine_from_dict([1, 2])  # type: ignore[arg-type]
    assert info.value.lines == ["(engine): [1, 2]: must be a table"]


# --------------------------------------------------------------------------------------------
# Hostile files
# --------------------------------------------------------------------------------------------


def _write(tmp_path: Path, data: bytes | str, name: str = "e.toml") -> Path:
    p = tmp_path / name
    if isinstance(data, str):
        p.write_text(data, encoding="utf-8")
    else:
        p.write_bytes(data)
    return p


def _file_error(path: Path) -> str:
    with pytest.raises(EngineSpecError) as info:
        load_engine(path)
    assert len(info.value.lines) == 1, info.value.lines
    return info.value.lines[0]


def test_empty_file(tmp_path) -> None:
    for text in ("", "\n  \n"):
        p = _write(tmp_path, text)
        assert _file_error(p).startswith(f"{p}: empty file: an engine TOML needs the tables")


def test_binary_and_truncated_files(tmp_path) -> None:
    p = _write(tmp_path, b"\x00\xff\xfe\x89PNG\r\n")
    assert _file_error(p) == f"{p}: not UTF-8 text (TOML must be UTF-8)"
    text = default_engine_text()
    p = _write(tmp_path, text[: text.index("cd_in = [") + 12])
    assert _file_error(p).startswith(f"{p}: invalid TOML: ")


def test_nan_and_inf_written_in_toml(tmp_path) -> None:
    text = default_engine_text()
    p = _write(tmp_path, text.replace("bore_mm = 87.5\n", "bore_mm = nan\n"))
    assert _file_error(p) == "geometry.bore_mm: nan: must be a finite number"
    p = _write(tmp_path, text.replace("compression_ratio = 9.4\n", "compression_ratio = +inf\n"))
    assert _file_error(p) == "geometry.compression_ratio: inf: must be a finite number"


def test_odd_paths(tmp_path) -> None:
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    assert _file_error(fifo) == f"{fifo}: not a regular file: an engine TOML file is needed"
    assert _file_error(Path("a\x00b.toml")) == "a b.toml: cannot read: embedded null byte"
    line = _file_error(tmp_path / ("x" * 5000))
    assert line.endswith(": cannot read: File name too long") and len(line) < 300


def test_integers_beyond_the_str_limit(raw, tmp_path) -> None:
    p = _write(tmp_path, default_engine_text().replace("n_cylinders = 4\n",
                                                       "n_cylinders = " + "9" * 5000 + "\n"))
    assert _file_error(p).startswith(f"{p}: invalid TOML: Exceeds the limit (4300 digits)")
    raw["geometry"]["n_cylinders"] = 10**5000
    line = _one_error(raw, lambda d: None)
    assert line == "geometry.n_cylinders: <integer of about 5000 digits>: must be >= 1 and <= 16"


def test_deeply_nested_and_oversized_files(tmp_path) -> None:
    p = _write(tmp_path, "x = " + "[" * 100_000 + "]" * 100_000)
    assert _file_error(p) == f"{p}: invalid TOML: nested too deeply"
    p = _write(tmp_path, "# " + "x" * (5 * 1024 * 1024))
    size = 5 * 1024 * 1024 + 2
    assert _file_error(p) == f"{p}: {size} bytes: an engine file must be at most 4194304 bytes"
