"""The split of engines/spec.py: facade names, the one SI descriptor, the one error type."""

from __future__ import annotations

import math
from typing import ClassVar

import pytest

import enginecal.engines as engines_pkg
import enginecal.engines.spec as spec_mod
from enginecal.constants import J_PER_MJ, M3_PER_L, M_PER_MM, PA_PER_KPA
from enginecal.engines import load_engine
from enginecal.engines.errors import EngineSpecError
from enginecal.engines.fields import SourcedSection, converted, spec_field
from enginecal.errors import EnginecalError

# Every name `enginecal.engines.spec` exported before the split.
OLD_EXPORTS = [
    "DEFAULT_ENGINE_FILE", "Chamber", "Combustion", "EngineSpec", "EngineSpecError", "Exhaust",
    "ExhaustValves", "Friction", "Fuel", "Geometry", "HeatTransfer", "Intake", "IntakeValves",
    "Valves", "default_engine_text", "engine_from_dict", "format_validation_error", "load_engine",
]


@pytest.mark.parametrize("name", OLD_EXPORTS)
def test_every_old_name_is_still_importable_from_both_places(name: str) -> None:
    assert getattr(spec_mod, name) is getattr(engines_pkg, name)
    assert name in spec_mod.__all__ and name in engines_pkg.__all__


def test_engine_spec_error_is_an_enginecal_error_with_lines() -> None:
    err = EngineSpecError(["a.b: 1: must be > 2", "c: x\ny: must be a number"], path="e.toml")
    assert isinstance(err, EnginecalError) and isinstance(err, ValueError)
    assert err.lines == ["a.b: 1: must be > 2", "c: x y: must be a number"]
    assert str(err) == "a.b: 1: must be > 2\nc: x y: must be a number"
    assert (err.field, err.value, err.allowed) == ("a.b", "1", "must be > 2")
    assert str(err.path) == "e.toml"


UNIT_FACTORS = {"_mm": ("_m", M_PER_MM), "_l": ("_m3", M3_PER_L), "_kpa": ("_pa", PA_PER_KPA),
                "_mj_per_kg": ("_j_per_kg", J_PER_MJ)}


def _converted_attributes(section) -> list[tuple[str, converted]]:
    return [(name, attr) for cls in type(section).__mro__ for name, attr in vars(cls).items()
            if isinstance(attr, converted)]


def test_si_attributes_are_derived_by_the_one_descriptor() -> None:
    spec = load_engine()
    sections = [spec.geometry, spec.chamber, spec.valves.intake, spec.valves.exhaust,
                spec.intake, spec.exhaust, spec.fuel, spec.friction, spec.combustion,
                spec.variability]
    checked = 0
    for section in sections:
        for name, attr in _converted_attributes(section):
            sources = (attr.source,) if isinstance(attr.source, str) else attr.source
            value = getattr(section, name)
            raw = [getattr(section, s) for s in sources]
            if raw == [None]:
                assert value is None, name
                continue
            expect = tuple(
                tuple(v * attr.factor for v in r) if isinstance(r, tuple) else r * attr.factor
                for r in raw
            )
            got = value if len(sources) > 1 else (value,)
            assert got == expect, name
            assert attr.__doc__ and "[" in attr.__doc__, name
            checked += 1
    assert checked >= 30
    # every field in mm / l / kPa has its SI twin with the constants' factor
    for section in sections:
        for field in type(section).model_fields:
            for suffix, (si_suffix, factor) in UNIT_FACTORS.items():
                if field.endswith(suffix) and getattr(section, field) is not None:
                    si = field.removesuffix(suffix) + si_suffix
                    if si.startswith("spark_plug_") and "body" not in si:
                        continue  # the three plug coordinates are one tuple attribute
                    value = getattr(section, si)
                    raw = getattr(section, field)
                    if isinstance(raw, tuple):
                        assert value == tuple(v * factor for v in raw), si
                    else:
                        assert value == raw * factor, si


def test_converted_handles_tuples_none_and_several_sources() -> None:
    class Pipe(SourcedSection):
        length_mm: float = spec_field("length", "mm", gt=0)
        width_mm: float = spec_field("width", "mm", gt=0)
        table_mm: tuple[float, ...] | None = spec_field("table", "mm", default=None)
        length_m = converted("length_mm", M_PER_MM, "m")
        table_m = converted("table_mm", M_PER_MM, "m")
        size_m = converted(("length_mm", "width_mm"), M_PER_MM, "m", "Both [m].")

    p = Pipe(length_mm=450.0, width_mm=20.0)
    assert p.length_m == 450.0 * M_PER_MM and p.table_m is None
    assert p.size_m == (0.45, 0.02) and Pipe.size_m.__doc__ == "Both [m]."
    assert "length_m" not in p.model_dump()
    q = Pipe(length_mm=1.0, width_mm=1.0, table_mm=(1.0, 2.0))
    assert q.table_m == (1e-3, 2e-3)
    assert math.isclose(Pipe(length_mm=1.0, width_mm=1.0).length_m, 1e-3)


def test_plausible_ranges_do_not_enter_the_spec_hash() -> None:
    spec = load_engine()
    assert spec.spec_hash() == "803374f558f13dd0936e1ece3f1342fdfc5f92a90438424761468c16f6c05914"


def test_a_section_added_with_defaults_keeps_the_spec_hash() -> None:
    """How new sections (e.g. the transient ones) join EngineSpec without invalidating data."""
    from pydantic import Field

    from enginecal.engines import EngineSpec, default_engine_text

    class Extra(SourcedSection):
        inertia_kg_m2: float = spec_field("inertia", "kg m²", gt=0, default=0.15)

    class Bigger(EngineSpec):
        extra: Extra = Field(default_factory=Extra)
        _hash_if_not_default: ClassVar[tuple[str, ...]] = (*EngineSpec._hash_if_not_default,
                                                           "extra")

    import tomllib

    raw = tomllib.loads(default_engine_text())
    base = load_engine().spec_hash()
    assert Bigger.model_validate(raw).spec_hash() == base
    raw["extra"] = {"inertia_kg_m2": 0.15}
    assert Bigger.model_validate(raw).spec_hash() == base  # written out, still the default
    raw["extra"] = {"inertia_kg_m2": 0.2}
    assert Bigger.model_validate(raw).spec_hash() != base


def test_transient_sections_are_optional_and_count_in_the_hash_only_when_changed() -> None:
    """[actuators], [driveline], [vehicle] (issue 13): sourced defaults when absent, the spec
    hash of the bundled data unchanged, a changed value is a different engine, bad keys are one
    line."""
    import tomllib

    from enginecal.engines import EngineSpec, EngineSpecError, default_engine_text

    raw = tomllib.loads(default_engine_text())
    base = EngineSpec.model_validate(raw)
    assert base.actuators.icl_time_constant_s > 0 and base.vehicle.mass_kg > 0
    assert base.actuators.sources and base.vehicle.sources  # defaults carry their sources
    raw["actuators"] = {"icl_time_constant_s": 0.25,
                        "sources": {"icl_time_constant_s": "measured on our phaser"}}
    changed = EngineSpec.model_validate(raw)
    assert changed.actuators.icl_time_constant_s == 0.25
    assert changed.actuators.sources["icl_time_constant_s"] == "measured on our phaser"
    assert changed.spec_hash() != base.spec_hash()
    raw["actuators"] = {"icl_time_constant": 0.25}
    with pytest.raises((EngineSpecError, ValueError)) as err:
        from enginecal.engines.loader import engine_from_dict

        engine_from_dict(raw)
    assert "actuators" in str(err.value) and "\n" not in str(err.value).strip()
