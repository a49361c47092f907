"""Engine-spec sections of the transient plant: ``[actuators]``, ``[driveline]``, ``[vehicle]``.

Each section is a strict, closed pydantic model whose every value has a complete default and a
``sources`` note saying where the value comes from, so an engine TOML without these sections
still describes a complete transient plant. A TOML section overrides any subset of the values;
its ``sources`` table (keys must be fields of the section) replaces the notes of the fields it
names.

* ``[actuators]``: first-order lags with rate limits of the electronic throttle and of the two
  cam phasers (dissertation eq. 6-12), the charge-motion valve's switching time.
* ``[driveline]``: engine (crank + flywheel) inertia, gear ratios, the engaged gear, final
  drive, driveline efficiency and wheel inertia.
* ``[vehicle]``: mass, wheel radius, rolling and aerodynamic drag, road grade.

Together they give the rotational dynamics (6-13), dN/dt = 60/(2π I_eff)·(T_eng − T_ext).
"""

from __future__ import annotations

import math
from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = ["Actuators", "Driveline", "TransientSections", "Vehicle", "transient_sections"]

G_M_PER_S2 = 9.80665  # standard gravity [m/s²]


def _f(description: str, default: float, unit: str = "", **limits) -> float:
    return Field(default, description=description,
                 json_schema_extra={"unit": unit} if unit else None, **limits)


class _Sourced(BaseModel):
    """Strict, closed, frozen section with a ``sources`` table {field: note}."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False,
                              validate_default=True)

    DEFAULT_SOURCES: ClassVar[dict[str, str]] = {}
    sources: dict[str, str] | None = None

    @field_validator("sources")
    @classmethod
    def _known_keys(cls, value: dict[str, str] | None) -> dict[str, str] | None:
        if value is None:
            return value
        allowed = [n for n in cls.model_fields if n != "sources"]
        for key, note in value.items():
            if key not in allowed:
                raise ValueError(f"sources.{key}: unknown key: sources keys must be fields of "
                                 f"this section: {', '.join(allowed)}")
            if not str(note).strip():
                raise ValueError(f"sources.{key}: {note!r}: must be a non-empty note")
        return value

    @model_validator(mode="after")
    def _fill_sources(self):
        merged = dict(self.DEFAULT_SOURCES)
        merged.update(self.sources or {})
        object.__setattr__(self, "sources", merged)
        return self

    def source(self, name: str) -> str:
        """Where the value of field ``name`` comes from."""
        return (self.sources or {})[name]


class Actuators(_Sourced):
    """``[actuators]``: actuator dynamics of the transient plant (6-12) with rate limits.

    Each continuous actuator follows dx/dt = (x_cmd − x)/τ with |dx/dt| ≤ rate limit; the CMV
    moves between unblocked (0) and blocked (1) at 1/switching time.
    """

    throttle_time_constant_s: float = _f("electronic throttle first-order time constant",
                                         0.02, "s", gt=0, le=1)
    throttle_rate_limit_deg_per_s: float = _f("throttle plate slew-rate limit", 1000.0,
                                              "deg/s", gt=0)
    icl_time_constant_s: float = _f("intake cam phaser first-order time constant", 0.1, "s",
                                    gt=0, le=5)
    icl_rate_limit_deg_per_s: float = _f("intake cam phaser slew-rate limit (crank degrees)",
                                         150.0, "deg/s", gt=0)
    ecl_time_constant_s: float = _f("exhaust cam phaser first-order time constant", 0.1, "s",
                                    gt=0, le=5)
    ecl_rate_limit_deg_per_s: float = _f("exhaust cam phaser slew-rate limit (crank degrees)",
                                         150.0, "deg/s", gt=0)
    cmv_switching_time_s: float = _f("charge-motion valve full-travel switching time", 0.15,
                                     "s", gt=0, le=5)
    throttle_min_deg: float = _f("lowest commandable plate angle", 0.0, "deg", ge=0, le=90)
    throttle_max_deg: float = _f("highest commandable plate angle (WOT)", 80.0, "deg", gt=0,
                                 le=90)

    DEFAULT_SOURCES = {
        "throttle_time_constant_s": "assumption: electronic throttle bodies settle a step in "
        "60-100 ms (3 time constants incl. the slew), position loop ~20 ms",
        "throttle_rate_limit_deg_per_s": "assumption: typical ETC DC-motor slew, closed to WOT "
        "(80 deg) in about 80 ms",
        "icl_time_constant_s": "dissertation eq. 6-12 (first-order phaser); value an "
        "assumption: hydraulic vane phasers at warm oil respond in 0.1-0.3 s",
        "icl_rate_limit_deg_per_s": "assumption: hydraulic vane phaser, 100-200 crank deg/s "
        "at warm oil and mid speed",
        "ecl_time_constant_s": "dissertation eq. 6-12 (first-order phaser); value an "
        "assumption, as for the intake phaser",
        "ecl_rate_limit_deg_per_s": "assumption: as the intake phaser",
        "cmv_switching_time_s": "assumption: vacuum or electric CMV actuators switch in "
        "0.1-0.2 s",
        "throttle_min_deg": "enginecal convention: plate angle 0 = closed (throttle table)",
        "throttle_max_deg": "dissertation chapter 7 input bound (throttle 0-80 deg), the "
        "throttle table's WOT angle",
    }

    @model_validator(mode="after")
    def _throttle_range(self):
        if not self.throttle_min_deg < self.throttle_max_deg:
            raise ValueError(f"throttle_min_deg: {self.throttle_min_deg}: must be below "
                             f"throttle_max_deg ({self.throttle_max_deg})")
        return self


class Driveline(_Sourced):
    """``[driveline]``: inertias and ratios between the crankshaft and the wheels."""

    engine_inertia_kg_m2: float = _f("crankshaft + flywheel + clutch inertia", 0.18, "kg m^2",
                                     gt=0, le=5)
    gear_ratios: list[float] = Field(
        [3.54, 2.05, 1.38, 1.03, 0.81],
        description="transmission ratios, first gear first [-]", min_length=1)
    gear: int = Field(3, description="engaged gear (1 = first)", ge=1)
    final_drive_ratio: float = _f("final-drive (differential) ratio", 3.94, "", gt=0, le=10)
    efficiency: float = _f("transmission + final-drive efficiency", 0.92, "", gt=0, le=1)
    wheel_inertia_kg_m2: float = _f("inertia of the four wheels with tyres and half shafts",
                                    3.2, "kg m^2", ge=0, le=50)

    DEFAULT_SOURCES = {
        "engine_inertia_kg_m2": "assumption: 2.4 L I4 crank train + dual-mass flywheel "
        "0.15-0.25 kg m^2",
        "gear_ratios": "assumption: typical 5-speed manual of a 2.4 L mid-size car",
        "gear": "assumption: third gear, in which the chapter 7 tip-in near 3300 rpm runs "
        "at about 80 km/h",
        "final_drive_ratio": "assumption: typical final drive of such a car",
        "efficiency": "assumption: manual transmission + final drive 0.90-0.95",
        "wheel_inertia_kg_m2": "assumption: 0.8 kg m^2 per 16-17 inch wheel with tyre",
    }

    @model_validator(mode="after")
    def _gear_exists(self):
        if self.gear > len(self.gear_ratios):
            raise ValueError(f"gear: {self.gear}: must be 1..{len(self.gear_ratios)} "
                             "(one of gear_ratios)")
        if any(not (0.0 < r <= 10.0) for r in self.gear_ratios):
            raise ValueError(f"gear_ratios: {self.gear_ratios}: each must be within (0, 10]")
        return self

    def overall_ratio(self, gear: int | None = None) -> float:
        """Engine-to-wheel speed ratio of a gear (default: the engaged one) [-]."""
        g = self.gear if gear is None else gear
        return self.gear_ratios[g - 1] * self.final_drive_ratio


class Vehicle(_Sourced):
    """``[vehicle]``: road loads of the car the engine drives."""

    mass_kg: float = _f("vehicle test mass (with driver)", 1550.0, "kg", gt=0, le=40000)
    wheel_radius_m: float = _f("dynamic rolling radius of the driven wheels", 0.31, "m", gt=0,
                               le=1.5)
    rolling_resistance_coefficient: float = _f("tyre rolling-resistance coefficient", 0.010,
                                               "", ge=0, le=0.1)
    drag_coefficient: float = _f("aerodynamic drag coefficient c_d", 0.30, "", ge=0, le=2)
    frontal_area_m2: float = _f("frontal area", 2.2, "m^2", gt=0, le=15)
    air_density_kg_per_m3: float = _f("air density for the drag force", 1.184, "kg/m^3", gt=0,
                                      le=2)
    grade_pct: float = _f("road grade (rise/run × 100)", 0.0, "%", ge=-30, le=30)

    DEFAULT_SOURCES = {
        "mass_kg": "assumption: mid-size sedan with a 2.4 L I4, 1450 kg curb + driver",
        "wheel_radius_m": "assumption: 215/60 R16 tyre, dynamic radius ~0.31 m",
        "rolling_resistance_coefficient": "assumption: passenger-car tyre on asphalt "
        "0.008-0.012",
        "drag_coefficient": "assumption: mid-size sedan c_d 0.28-0.32",
        "frontal_area_m2": "assumption: mid-size sedan 2.1-2.3 m^2",
        "air_density_kg_per_m3": "ISO 2533 at 25 degC, 101.325 kPa",
        "grade_pct": "assumption: level road",
    }

    def road_force_n(self, speed_m_per_s: float) -> float:
        """Rolling + aerodynamic + grade resistance at a vehicle speed [N] (speed [m/s] ≥ 0)."""
        a = math.atan(self.grade_pct / 100.0)
        v = max(speed_m_per_s, 0.0)
        roll = self.rolling_resistance_coefficient * self.mass_kg * G_M_PER_S2 * math.cos(a)
        aero = 0.5 * self.air_density_kg_per_m3 * self.drag_coefficient * self.frontal_area_m2
        return roll + aero * v * v + self.mass_kg * G_M_PER_S2 * math.sin(a)


class TransientSections(BaseModel):
    """The three transient sections together (what ``EngineSpec`` will carry)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    actuators: Actuators = Field(default_factory=Actuators)
    driveline: Driveline = Field(default_factory=Driveline)
    vehicle: Vehicle = Field(default_factory=Vehicle)


def transient_sections(spec=None, data: dict | None = None) -> TransientSections:
    """The transient sections of an engine: the spec's own when it has them, else ``data``
    (a parsed TOML mapping with optional ``actuators`` / ``driveline`` / ``vehicle`` tables),
    else the sourced defaults."""
    if spec is not None and all(hasattr(spec, k) for k in ("actuators", "driveline", "vehicle")):
        return TransientSections(actuators=spec.actuators, driveline=spec.driveline,
                                 vehicle=spec.vehicle)
    data = data or {}
    return TransientSections(**{k: v for k, v in data.items()
                                if k in ("actuators", "driveline", "vehicle")})
