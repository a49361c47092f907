"""The sections of an engine description: one pydantic model per TOML table.

``[geometry]`` :class:`Geometry`, ``[chamber]`` :class:`Chamber`, ``[valves.intake]``
:class:`IntakeValves`, ``[valves.exhaust]`` :class:`ExhaustValves`, ``[intake]``
:class:`Intake`, ``[exhaust]`` :class:`Exhaust`, ``[fuel]`` :class:`Fuel`, ``[heat_transfer]``
:class:`HeatTransfer`, ``[friction]`` :class:`Friction`, ``[combustion]`` :class:`Combustion`,
``[variability]`` :class:`Variability`, and the whole engine :class:`EngineSpec`.

TOML values carry their unit in the name (``bore_mm``); SI attributes for the solvers
(``bore_m`` [m], ``plenum_volume_m3`` [m³]) are derived by :class:`~enginecal.engines.fields.
converted` with the factors of :mod:`enginecal.constants`.

Each number has hard bounds (physically possible at all) and, where it matters, a plausible
range for the engines this toolkit models — passenger-car, motorcycle and small industrial
spark-ignition engines, from hand-held tool engines (about 35 mm bore, e.g. 25 cm³ four-stroke
trimmer engines) to large gas engines (about 200 mm bore). Ranges follow the typical design data
of Heywood, *Internal Combustion Engine Fundamentals* (1988), ch. 1-2, widened to cover the
extremes quoted with each field. A 10 m bore or a compression ratio of 1000 is refused with one
line naming the field, the value and the range.

Crank-angle conventions (docs/conventions.md): θ = 0 at firing TDC of cylinder 1, cycle
0..720 deg, gas-exchange TDC at 360 deg. ``icl_atdc`` is the intake lobe centreline in deg
after gas-exchange TDC, ``ecl_btdc`` the exhaust lobe centreline in deg before it.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

from pydantic import Field, ValidationError, field_validator

from enginecal.constants import J_PER_MJ, M3_PER_L, M_PER_MM, PA_PER_KPA
from enginecal.engines.errors import (
    EngineSpecError,
    Issue,
    issue,
    num_text,
    raise_if,
    validation_error_lines,
)
from enginecal.engines.fields import (
    MAX_ARRAY_LENGTH,
    MAX_NAME_CHARS,
    MAX_TEXT_CHARS,
    FloatArray,
    IntArray,
    Section,
    SourcedSection,
    canonical_json,
    check_one_line_name,
    check_same_length,
    check_strictly_increasing,
    converted,
    interp,
    spec_field,
)
from enginecal.engines.sections_transient import Actuators, Driveline, Vehicle

__all__ = [
    "Chamber",
    "Combustion",
    "EngineSpec",
    "Exhaust",
    "ExhaustValves",
    "Friction",
    "Fuel",
    "Geometry",
    "HeatTransfer",
    "Intake",
    "IntakeValves",
    "Valves",
    "Variability",
]

# Plausible ranges shared by the pipes and volumes of the intake and exhaust systems: a 50 cm³
# scooter to a 16-cylinder engine with long tuned pipes.
_PIPE_LENGTH = (1, 10_000, "pipes of 1 mm to 10 m")
_PIPE_DIAMETER = (3, 300, "pipes of 3 mm to 300 mm")
_VOLUME = (0.01, 100, "volumes of 10 cm³ to 100 l")


class Geometry(SourcedSection):
    """Cranktrain and cylinder geometry ``[geometry]``."""

    # Plausible ranges: hand-held four-stroke tool engines have ~35 mm bore and ~27 mm stroke,
    # Formula 1 and superbike engines ~100 mm bore at stroke/bore ~0.4-0.55, long-stroke
    # industrial gas engines stroke/bore up to ~1.5 and bores up to ~200 mm.
    bore_mm: float = spec_field(
        "cylinder bore",
        "mm",
        gt=0,
        plausible=(25, 200, "tool engines ~35 mm to large gas engines ~200 mm"),
    )
    stroke_mm: float = spec_field(
        "piston stroke",
        "mm",
        gt=0,
        plausible=(15, 250, "tool engines ~27 mm to large gas engines ~250 mm"),
    )
    conrod_mm: float = spec_field(
        "connecting-rod length, big-end to small-end centres",
        "mm",
        gt=0,
        plausible=(30, 600, "2.5 to 8 crank radii of the plausible strokes"),
    )
    compression_ratio: float = spec_field(
        "geometric compression ratio (V_d + V_c)/V_c",
        gt=1,
        plausible=(5, 18, "knock limits production SI engines to about 8 to 14"),
    )
    n_cylinders: int = spec_field("number of cylinders", ge=1, le=16)
    firing_order: IntArray = spec_field("cylinder numbers in firing order (1-based)", max_length=16)

    def _cross_issues(self) -> list[Issue]:
        issues = []
        if not self.conrod_mm > self.stroke_mm / 2:
            issues.append(
                issue(
                    "conrod_mm",
                    self.conrod_mm,
                    f"must be > crank radius stroke_mm/2 ({num_text(self.stroke_mm / 2)})",
                    "mm",
                )
            )
        elif self._plausible("stroke_mm", "conrod_mm") and not (
            2.5 <= self.conrod_mm / (self.stroke_mm / 2) <= 8.0
        ):
            # Heywood (1988) §2.2: R = l/a is 3 to 4 for small and medium engines; below 2.5
            # the rod angle exceeds ~24 deg, above 8 only large slow engines.
            issues.append(
                issue(
                    "conrod_mm",
                    self.conrod_mm,
                    "conrod_mm/(stroke_mm/2) = "
                    f"{self.conrod_mm / (self.stroke_mm / 2):.3g} must be >= 2.5 and <= 8",
                    "mm",
                )
            )
        if self._plausible("bore_mm", "stroke_mm") and not (
            0.3 <= self.stroke_mm / self.bore_mm <= 2.0
        ):
            # racing engines reach stroke/bore ~0.4, long-stroke industrial engines ~1.5
            issues.append(
                issue(
                    "stroke_mm",
                    self.stroke_mm,
                    f"stroke_mm/bore_mm = {self.stroke_mm / self.bore_mm:.3g} must be >= 0.3 "
                    "and <= 2 (racing ~0.4 to long-stroke industrial ~1.5)",
                    "mm",
                )
            )
        n = self.n_cylinders
        if sorted(self.firing_order) != list(range(1, n + 1)):
            issues.append(
                issue(
                    "firing_order",
                    list(self.firing_order),
                    f"must be a permutation of 1..{n} (each cylinder exactly once)",
                )
            )
        return issues

    bore_m = converted("bore_mm", M_PER_MM, "m", "Bore [m].")
    stroke_m = converted("stroke_mm", M_PER_MM, "m", "Stroke [m].")
    conrod_m = converted("conrod_mm", M_PER_MM, "m", "Connecting-rod length [m].")

    @property
    def crank_radius_m(self) -> float:
        """Crank radius a = S/2 [m]."""
        return 0.5 * self.stroke_mm * M_PER_MM

    @property
    def piston_area_m2(self) -> float:
        """Piston (bore) area π B²/4 [m²]."""
        return math.pi * self.bore_m**2 / 4.0

    @property
    def displacement_per_cyl_m3(self) -> float:
        """Swept volume of one cylinder V_d = π B² S/4 [m³]."""
        return self.piston_area_m2 * self.stroke_m

    @property
    def displacement_m3(self) -> float:
        """Total swept volume n_cyl·V_d [m³]."""
        return self.n_cylinders * self.displacement_per_cyl_m3

    @property
    def clearance_volume_m3(self) -> float:
        """Clearance volume of one cylinder V_c = V_d/(r_c − 1) [m³]."""
        return self.displacement_per_cyl_m3 / (self.compression_ratio - 1.0)

    @property
    def firing_interval_deg(self) -> float:
        """Crank angle between successive firings, 720/n_cyl [deg CA]."""
        return 720.0 / self.n_cylinders

    @property
    def firing_tdc_deg(self) -> tuple[float, ...]:
        """Firing-TDC crank angle of cylinder k at index k−1, cylinder 1 at 0 [deg CA, 0..720)."""
        pos = {cyl: i for i, cyl in enumerate(self.firing_order)}
        p1 = pos[1]
        return tuple(
            ((pos[k] - p1) % self.n_cylinders) * self.firing_interval_deg
            for k in range(1, self.n_cylinders + 1)
        )


class Chamber(SourcedSection):
    """Combustion-chamber shape and spark-plug position ``[chamber]``.

    Coordinates: z = 0 is the deck (head-gasket) plane, +z up into the head, x toward the
    exhaust side, origin on the bore axis. Roof surface
    z = max(0, roof_height − tan(α)·|x − ridge_offset|), α = roof_angle_intake_deg for
    x < ridge_offset and roof_angle_exhaust_deg otherwise. A flat head is the same formula with
    roof_height_mm = 0. The deck clearance is derived elsewhere so that the chamber volume at
    TDC equals the clearance volume.
    """

    head: Literal["pent_roof", "flat"] = spec_field("cylinder-head roof shape")
    roof_angle_intake_deg: float = spec_field(
        "angle of the intake-side roof plane to the deck plane", "deg", ge=0, lt=60
    )
    roof_angle_exhaust_deg: float = spec_field(
        "angle of the exhaust-side roof plane to the deck plane", "deg", ge=0, lt=60
    )
    roof_height_mm: float = spec_field(
        "ridge height above the deck plane (0 for flat)",
        "mm",
        ge=0,
        plausible=(0, 100, "at most the largest bore radius times tan 60 deg, ~100 mm"),
    )
    ridge_offset_mm: float = spec_field("ridge x position (toward exhaust > 0)", "mm")
    crown: Literal["flat", "dome"] = spec_field("piston-crown shape")
    crown_height_mm: float = spec_field(
        "pop-up dome height above the flat crown",
        "mm",
        ge=0,
        plausible=(0, 50, "pop-up domes are a few mm; at most a quarter of the largest bore"),
    )
    crown_radius_mm: float = spec_field(
        "base radius of the centred spherical-cap dome",
        "mm",
        gt=0,
        plausible=(0, 100, "at most the largest bore radius"),
    )
    spark_plug_x_mm: float = spec_field("spark-gap x (toward the exhaust side)", "mm")
    spark_plug_y_mm: float = spec_field("spark-gap y", "mm")
    spark_plug_z_mm: float = spec_field(
        "spark-gap height above the deck plane",
        "mm",
        plausible=(-50, 100, "from a piston bowl below the deck up to the highest roof"),
    )
    spark_plug_body_radius_mm: float = spec_field(
        "radius of the plug body around the gap (0 = ignore)", "mm", ge=0
    )

    def _cross_issues(self) -> list[Issue]:
        issues = []
        if self.head == "pent_roof":
            if self.roof_height_mm <= 0:
                issues.append(
                    issue(
                        "roof_height_mm",
                        self.roof_height_mm,
                        "must be > 0 for a pent_roof head",
                        "mm",
                    )
                )
            for name in ("roof_angle_intake_deg", "roof_angle_exhaust_deg"):
                if getattr(self, name) <= 0:
                    issues.append(
                        issue(
                            name,
                            getattr(self, name),
                            "must be > 0 and < 60 for a pent_roof head",
                            "deg",
                        )
                    )
        elif self.roof_height_mm != 0:
            issues.append(
                issue("roof_height_mm", self.roof_height_mm, "must be 0 for a flat head", "mm")
            )
        if self.crown == "flat" and self.crown_height_mm != 0:
            issues.append(
                issue("crown_height_mm", self.crown_height_mm, "must be 0 for a flat crown", "mm")
            )
        if self.crown == "dome" and not 0 < self.crown_height_mm <= self.crown_radius_mm:
            issues.append(
                issue(
                    "crown_height_mm",
                    self.crown_height_mm,
                    f"must be > 0 and <= crown_radius_mm ({num_text(self.crown_radius_mm)}) "
                    "for a dome (at most a hemisphere)",
                    "mm",
                )
            )
        return issues

    def roof_z_mm(self, x_mm: float) -> float:
        """Height of the head roof above the deck plane at x [mm] (x toward exhaust) [mm]."""
        dx = x_mm - self.ridge_offset_mm
        alpha = self.roof_angle_intake_deg if dx < 0 else self.roof_angle_exhaust_deg
        return max(0.0, self.roof_height_mm - math.tan(math.radians(alpha)) * abs(dx))

    @property
    def roof_angle_intake_rad(self) -> float:
        """Intake-side roof angle [rad]."""
        return math.radians(self.roof_angle_intake_deg)

    @property
    def roof_angle_exhaust_rad(self) -> float:
        """Exhaust-side roof angle [rad]."""
        return math.radians(self.roof_angle_exhaust_deg)

    roof_height_m = converted("roof_height_mm", M_PER_MM, "m", "Ridge height above the deck [m].")
    ridge_offset_m = converted("ridge_offset_mm", M_PER_MM, "m", "Ridge x position [m].")
    crown_height_m = converted("crown_height_mm", M_PER_MM, "m", "Dome height above the crown [m].")
    crown_radius_m = converted("crown_radius_mm", M_PER_MM, "m", "Dome base radius [m].")
    spark_plug_position_m = converted(
        ("spark_plug_x_mm", "spark_plug_y_mm", "spark_plug_z_mm"),
        M_PER_MM,
        "m",
        "Spark-gap position (x, y, z) [m].",
    )
    spark_plug_body_radius_m = converted(
        "spark_plug_body_radius_mm", M_PER_MM, "m", "Plug-body radius [m] (0 = ignored)."
    )


class _ValveSet(SourcedSection):
    """Fields shared by ``[valves.intake]`` and ``[valves.exhaust]``.

    ``cd_in`` is the flow coefficient for flow INTO the cylinder, ``cd_out`` for flow OUT OF
    the cylinder, both referred to the inner-seat area count·π D²/4 and tabulated against
    lift/diameter ``cd_lift_over_d``. The table starts at L/D = 0 with Cd = 0 (a closed valve
    does not leak) and must reach the L/D of max lift.
    """

    count: int = spec_field("valves of this kind per cylinder", ge=1, le=4)
    diameter_mm: float = spec_field(
        "inner seat diameter",
        "mm",
        gt=0,
        plausible=(8, 90, "about 0.25 to 0.5 of the plausible bores"),
    )
    stem_diameter_mm: float = spec_field(
        "valve stem diameter",
        "mm",
        gt=0,
        plausible=(2, 15, "4.5 to 8 mm in cars and motorcycles, up to ~15 mm in large engines"),
    )
    max_lift_mm: float = spec_field(
        "maximum valve lift",
        "mm",
        gt=0,
        plausible=(1, 30, "about 0.25 to 0.35 of the valve diameter"),
    )
    event_lift_mm: float = spec_field(
        "lift at which the timing events are quoted",
        "mm",
        gt=0,
        plausible=(0.01, 2, "timing is quoted at small lift, typically 0.1 to 1 mm"),
    )
    lift_profile: Literal["polynomial", "table"] = spec_field("lift-curve shape")
    lift_table_deg: FloatArray | None = spec_field(
        "lift-table angles from the lobe centreline (used when lift_profile = 'table')",
        "deg CA",
        default=None,
        max_length=MAX_ARRAY_LENGTH,
    )
    lift_table_mm: FloatArray | None = spec_field(
        "lift-table lifts (used when lift_profile = 'table')",
        "mm",
        default=None,
        max_length=MAX_ARRAY_LENGTH,
    )
    cd_lift_over_d: FloatArray = spec_field(
        "Cd table abscissa: lift / diameter", min_length=2, max_length=MAX_ARRAY_LENGTH
    )
    cd_in: FloatArray = spec_field(
        "Cd into the cylinder, on the inner-seat area", min_length=2, max_length=MAX_ARRAY_LENGTH
    )
    cd_out: FloatArray = spec_field(
        "Cd out of the cylinder, on the inner-seat area", min_length=2, max_length=MAX_ARRAY_LENGTH
    )
    centreline_limits_deg: FloatArray = spec_field(
        "[lo, hi] allowed lobe centreline (sampling range)", "deg CA", min_length=2, max_length=2
    )
    # Vane and helical cam phasers of production engines span about 40 to 80 deg CA in total
    # (e.g. ±15 deg CA on the dissertation's engine); ±40 deg CA is already beyond them.
    phaser_authority_deg: float = spec_field(
        "cam-phaser authority ± about the default centreline",
        "deg CA",
        ge=0,
        le=90,
        plausible=(0, 40, "vane/helical phasers span ~40 to 80 deg CA in total"),
    )

    def _cross_issues(self) -> list[Issue]:
        issues: list[Issue] = []
        d = self.diameter_mm
        if not self.stem_diameter_mm < d:
            issues.append(
                issue(
                    "stem_diameter_mm",
                    self.stem_diameter_mm,
                    f"must be > 0 and < diameter_mm ({num_text(d)})",
                    "mm",
                )
            )
        if not self.max_lift_mm < d:
            issues.append(
                issue(
                    "max_lift_mm",
                    self.max_lift_mm,
                    f"must be > 0 and < diameter_mm ({num_text(d)})",
                    "mm",
                )
            )
        elif self.max_lift_mm > 0.5 * d:
            # beyond L/D ~0.3 the curtain area exceeds the seat area and Cd stops rising;
            # no real cam lifts a valve by more than half its diameter
            issues.append(
                issue(
                    "max_lift_mm",
                    self.max_lift_mm,
                    f"must be <= diameter_mm/2 ({num_text(0.5 * d)}): real cams lift a valve "
                    "0.25 to 0.35 of its diameter",
                    "mm",
                )
            )
        if not self.event_lift_mm < self.max_lift_mm:
            issues.append(
                issue(
                    "event_lift_mm",
                    self.event_lift_mm,
                    f"must be > 0 and < max_lift_mm ({num_text(self.max_lift_mm)})",
                    "mm",
                )
            )
        dur = self.event_duration_deg
        if not 0 < dur < 360:
            issues.append(
                issue(
                    self._event_fields[0],
                    getattr(self, self._event_fields[0]),
                    f"event duration {self._duration_formula} = {num_text(dur)} must be "
                    "> 0 and < 360",
                    "deg CA",
                )
            )
        issues += self._check_cd_table()
        issues += self._check_lift_table()
        issues += self._check_centreline()
        return issues

    def _check_cd_table(self) -> list[Issue]:
        x = self.cd_lift_over_d
        issues = check_strictly_increasing("cd_lift_over_d", x)
        if x[0] != 0:
            issues.append(issue("cd_lift_over_d", x, "must start at 0 (closed valve)"))
        elif x[-1] > 1:
            issues.append(issue("cd_lift_over_d", x, "entries must be <= 1 (lift / diameter)"))
        elif self.max_lift_mm <= 0.5 * self.diameter_mm and x[-1] < self.max_lift_over_d:
            issues.append(
                issue(
                    "cd_lift_over_d",
                    x,
                    "must reach max_lift_mm/diameter_mm "
                    f"({self.max_lift_mm / self.diameter_mm:.4g}) without extrapolation",
                )
            )
        for name in ("cd_in", "cd_out"):
            values = getattr(self, name)
            if len(values) != len(x):
                issues += check_same_length(name, values, "cd_lift_over_d", len(x))
                continue
            for i, (xi, cd) in enumerate(zip(x, values, strict=True)):
                if xi == 0 and cd != 0:
                    issues.append(
                        issue(
                            f"{name}[{i}]",
                            cd,
                            "must be 0 at cd_lift_over_d = 0 (a closed valve does not leak)",
                        )
                    )
                elif xi != 0 and not 0 < cd <= 1.2:
                    issues.append(issue(f"{name}[{i}]", cd, "must be > 0 and <= 1.2"))
        return issues

    def _check_lift_table(self) -> list[Issue]:
        deg, mm = self.lift_table_deg, self.lift_table_mm
        issues: list[Issue] = []
        if self.lift_profile == "table" and (deg is None or mm is None):
            for name, v in (("lift_table_deg", deg), ("lift_table_mm", mm)):
                if v is None:
                    issues.append(Issue(name, "missing", "required when lift_profile = 'table'"))
            return issues
        if deg is None and mm is None:
            return issues
        if deg is None or mm is None:
            missing = "lift_table_deg" if deg is None else "lift_table_mm"
            other = "lift_table_mm" if deg is None else "lift_table_deg"
            return [Issue(missing, "missing", f"required together with {other}")]
        if len(deg) < 3:
            issues.append(issue("lift_table_deg", deg, "must have at least 3 values"))
        issues += check_strictly_increasing("lift_table_deg", deg)
        if any(not -180 <= a <= 180 for a in deg):
            issues.append(issue("lift_table_deg", deg, "entries must be in [-180, 180]", "deg CA"))
        issues += check_same_length("lift_table_mm", mm, "lift_table_deg", len(deg))
        for i, v in enumerate(mm):
            if not 0 <= v <= self.max_lift_mm:
                issues.append(
                    issue(
                        f"lift_table_mm[{i}]",
                        v,
                        f"must be >= 0 and <= max_lift_mm ({num_text(self.max_lift_mm)})",
                        "mm",
                    )
                )
        if mm and abs(max(mm) - self.max_lift_mm) > 0.01:
            issues.append(
                issue(
                    "lift_table_mm",
                    mm,
                    f"peak must equal max_lift_mm ({num_text(self.max_lift_mm)}) within 0.01",
                    "mm",
                )
            )
        return issues

    def _check_centreline(self) -> list[Issue]:
        lo, hi = self.centreline_limits_deg
        issues: list[Issue] = []
        if not (0 <= lo < hi <= 360):
            issues.append(
                issue(
                    "centreline_limits_deg",
                    [lo, hi],
                    "must be [lo, hi] with 0 <= lo < hi <= 360",
                    "deg CA",
                )
            )
            return issues
        c, auth = self.default_centreline, self.phaser_authority_deg
        if not lo <= c <= hi:
            issues.append(
                issue(
                    "centreline_limits_deg",
                    [lo, hi],
                    f"must contain the default centreline {num_text(c)} (from the timing events)",
                    "deg CA",
                )
            )
        elif not (lo <= c - auth and c + auth <= hi):
            issues.append(
                issue(
                    "phaser_authority_deg",
                    auth,
                    f"default centreline {num_text(c)} ± authority must stay inside "
                    f"centreline_limits_deg [{num_text(lo)}, {num_text(hi)}]",
                    "deg CA",
                )
            )
        return issues

    # Provided by the subclasses: the two event fields, the duration formula (for messages),
    # event_duration_deg, default_centreline and centreline_cycle_deg().
    _event_fields: ClassVar[tuple[str, str]]
    _duration_formula: ClassVar[str]

    # SI and derived properties
    diameter_m = converted("diameter_mm", M_PER_MM, "m", "Inner seat diameter [m].")
    stem_diameter_m = converted("stem_diameter_mm", M_PER_MM, "m", "Stem diameter [m].")
    max_lift_m = converted("max_lift_mm", M_PER_MM, "m", "Maximum lift [m].")
    event_lift_m = converted(
        "event_lift_mm", M_PER_MM, "m", "Lift at which timing events are quoted [m]."
    )

    @property
    def seat_area_m2(self) -> float:
        """Cd reference area: count·π D²/4 over all valves of this kind [m²]."""
        return self.count * math.pi * self.diameter_m**2 / 4.0

    @property
    def max_lift_over_d(self) -> float:
        """L/D at maximum lift [-]."""
        return self.max_lift_mm / self.diameter_mm

    lift_table_m = converted(
        "lift_table_mm", M_PER_MM, "m", "Lift table [m] (None when not given)."
    )

    @property
    def default_centreline_cycle_deg(self) -> float:
        """Absolute cycle angle of the default lobe centreline [deg CA, 0..720]."""
        return self.centreline_cycle_deg(self.default_centreline)


class IntakeValves(_ValveSet):
    """``[valves.intake]``; events in the dissertation's form (IVO deg BTDC, IVC deg ABDC).

    ``default_centreline`` is icl_atdc (deg after gas-exchange TDC).
    """

    open_btdc: float = spec_field(
        "IVO before gas-exchange TDC (at event_lift_mm)", "deg CA", ge=-180, le=180
    )
    close_abdc: float = spec_field(
        "IVC after intake BDC (at event_lift_mm)", "deg CA", ge=-180, le=180
    )

    _event_fields: ClassVar[tuple[str, str]] = ("open_btdc", "close_abdc")
    _duration_formula: ClassVar[str] = "open_btdc + 180 + close_abdc"

    @property
    def event_duration_deg(self) -> float:
        """IVO to IVC at event lift: open_btdc + 180 + close_abdc [deg CA]."""
        return self.open_btdc + 180.0 + self.close_abdc

    @property
    def default_centreline(self) -> float:
        """Default icl_atdc = 90 + (close_abdc − open_btdc)/2 [deg CA after gas-exchange TDC]."""
        return 90.0 + 0.5 * (self.close_abdc - self.open_btdc)

    def centreline_cycle_deg(self, centreline: float) -> float:
        """Absolute cycle angle 360 + icl_atdc [deg CA]."""
        return 360.0 + centreline

    @property
    def open_cycle_deg(self) -> float:
        """IVO as absolute cycle angle 360 − open_btdc [deg CA]."""
        return 360.0 - self.open_btdc

    @property
    def close_cycle_deg(self) -> float:
        """IVC as absolute cycle angle 540 + close_abdc [deg CA]."""
        return 540.0 + self.close_abdc


class ExhaustValves(_ValveSet):
    """``[valves.exhaust]``; events in the dissertation's form (EVO deg BBDC, EVC deg ATDC).

    ``default_centreline`` is ecl_btdc (deg before gas-exchange TDC).
    """

    open_bbdc: float = spec_field(
        "EVO before expansion BDC (at event_lift_mm)", "deg CA", ge=-180, le=180
    )
    close_atdc: float = spec_field(
        "EVC after gas-exchange TDC (at event_lift_mm)", "deg CA", ge=-180, le=180
    )

    _event_fields: ClassVar[tuple[str, str]] = ("open_bbdc", "close_atdc")
    _duration_formula: ClassVar[str] = "open_bbdc + 180 + close_atdc"

    @property
    def event_duration_deg(self) -> float:
        """EVO to EVC at event lift: open_bbdc + 180 + close_atdc [deg CA]."""
        return self.open_bbdc + 180.0 + self.close_atdc

    @property
    def default_centreline(self) -> float:
        """Default ecl_btdc = 90 + (open_bbdc − close_atdc)/2 [deg CA before gas-exchange TDC]."""
        return 90.0 + 0.5 * (self.open_bbdc - self.close_atdc)

    def centreline_cycle_deg(self, centreline: float) -> float:
        """Absolute cycle angle 360 − ecl_btdc [deg CA]."""
        return 360.0 - centreline

    @property
    def open_cycle_deg(self) -> float:
        """EVO as absolute cycle angle 180 − open_bbdc [deg CA]."""
        return 180.0 - self.open_bbdc

    @property
    def close_cycle_deg(self) -> float:
        """EVC as absolute cycle angle 360 + close_atdc [deg CA]."""
        return 360.0 + self.close_atdc


class Valves(Section):
    """``[valves]``: the intake and exhaust valve sets."""

    intake: IntakeValves
    exhaust: ExhaustValves

    @property
    def overlap_deg(self) -> float:
        """Valve overlap at event lift: intake open_btdc + exhaust close_atdc [deg CA]."""
        return self.intake.open_btdc + self.exhaust.close_atdc


class Intake(SourcedSection):
    """Intake system ``[intake]``: inlet duct → air box → throttle → plenum → runners → CMV → ports.

    The throttle is an orifice of equivalent diameter d_eq = throttle_bore·sqrt(f(angle)), with
    f = ``throttle_area_fraction`` (flow area relative to wide-open throttle, 1 at the last
    angle) and discharge coefficient ``throttle_cd``. Port dimensions are per valve (each
    cylinder has ``valves.intake.count`` ports merging into its runner).
    """

    inlet_duct_length_mm: float = spec_field(
        "inlet duct, ambient to air box", "mm", gt=0, plausible=_PIPE_LENGTH
    )
    inlet_duct_diameter_mm: float = spec_field(
        "inlet duct diameter", "mm", gt=0, plausible=_PIPE_DIAMETER
    )
    air_box_volume_l: float = spec_field(
        "air-box (filter housing) volume", "l", gt=0, plausible=_VOLUME
    )
    throttle_bore_mm: float = spec_field(
        "throttle-body bore = equivalent diameter at WOT",
        "mm",
        gt=0,
        plausible=(8, 150, "carburettor/throttle bodies of 12 to ~100 mm"),
    )
    throttle_angle_deg: FloatArray = spec_field(
        "throttle-table plate angle (0 = closed)", "deg", min_length=2, max_length=MAX_ARRAY_LENGTH
    )
    throttle_area_fraction: FloatArray = spec_field(
        "throttle flow area / WOT flow area at each angle",
        min_length=2,
        max_length=MAX_ARRAY_LENGTH,
    )
    throttle_cd: float = spec_field("throttle orifice discharge coefficient", gt=0, le=1.2)
    plenum_volume_l: float = spec_field("intake plenum volume", "l", gt=0, plausible=_VOLUME)
    runner_length_mm: float = spec_field(
        "intake runner length, plenum to port", "mm", gt=0, plausible=_PIPE_LENGTH
    )
    runner_diameter_mm: float = spec_field(
        "intake runner diameter", "mm", gt=0, plausible=_PIPE_DIAMETER
    )
    port_length_mm: float = spec_field(
        "intake port length (per valve)", "mm", gt=0, plausible=(5, 500, "ports are a few cm long")
    )
    port_diameter_mm: float = spec_field(
        "intake port diameter (per valve)", "mm", gt=0, plausible=_PIPE_DIAMETER
    )
    cmv_distance_from_valve_mm: float = spec_field(
        "charge-motion-valve position upstream of the intake valves",
        "mm",
        ge=0,
        plausible=(0, 10_000, "at the valve to 10 m upstream"),
    )
    cmv_blocked_area_fraction: float = spec_field(
        "CMV open flow-area fraction when blocked", gt=0, lt=1
    )
    cmv_cd: float = spec_field("CMV orifice discharge coefficient (blocked)", gt=0, le=1.2)
    wall_temperature_k: float = spec_field(
        "intake pipe wall temperature",
        "K",
        ge=200,
        le=1500,
        plausible=(230, 500, "ambient (cold start at -40 °C) to a hot under-bonnet intake"),
    )

    def _cross_issues(self) -> list[Issue]:
        issues = check_strictly_increasing("throttle_angle_deg", self.throttle_angle_deg)
        ang, frac = self.throttle_angle_deg, self.throttle_area_fraction
        if ang[0] != 0 or ang[-1] > 90:
            issues.append(
                issue("throttle_angle_deg", ang, "must start at 0 (closed) and end <= 90", "deg")
            )
        if len(frac) != len(ang):
            issues += check_same_length(
                "throttle_area_fraction", frac, "throttle_angle_deg", len(ang)
            )
        else:
            issues += check_strictly_increasing("throttle_area_fraction", frac)
            for i, f in enumerate(frac):
                if not 0 < f <= 1:
                    issues.append(
                        issue(
                            f"throttle_area_fraction[{i}]",
                            f,
                            "must be > 0 (leakage at 0 deg) and <= 1",
                        )
                    )
            if frac[-1] != 1:
                issues.append(
                    issue(
                        "throttle_area_fraction",
                        frac,
                        "must end at 1 (the last angle is wide-open throttle)",
                    )
                )
        path = self.port_length_mm + self.runner_length_mm
        if self.cmv_distance_from_valve_mm > path:
            issues.append(
                issue(
                    "cmv_distance_from_valve_mm",
                    self.cmv_distance_from_valve_mm,
                    f"must be <= port_length_mm + runner_length_mm ({num_text(path)})",
                    "mm",
                )
            )
        return issues

    inlet_duct_length_m = converted("inlet_duct_length_mm", M_PER_MM, "m", "Inlet duct length [m].")
    inlet_duct_diameter_m = converted(
        "inlet_duct_diameter_mm", M_PER_MM, "m", "Inlet duct diameter [m]."
    )
    air_box_volume_m3 = converted("air_box_volume_l", M3_PER_L, "m³", "Air-box volume [m³].")
    plenum_volume_m3 = converted("plenum_volume_l", M3_PER_L, "m³", "Plenum volume [m³].")
    throttle_bore_m = converted(
        "throttle_bore_mm", M_PER_MM, "m", "Throttle bore (WOT equivalent diameter) [m]."
    )

    @property
    def throttle_bore_area_m2(self) -> float:
        """Throttle bore area π d²/4 [m²]."""
        return math.pi * self.throttle_bore_m**2 / 4.0

    def throttle_equivalent_diameter_m(self, angle_deg: float) -> float:
        """Equivalent orifice diameter at a plate angle [m] (angle [deg], clipped to the table).

        d_eq = throttle_bore·sqrt(f(angle)), f linearly interpolated in the table.
        """
        f = interp(angle_deg, self.throttle_angle_deg, self.throttle_area_fraction)
        return self.throttle_bore_m * math.sqrt(f)

    def throttle_angle_for_diameter_deg(self, diameter_m: float) -> float:
        """Plate angle giving an equivalent diameter [deg] (diameter [m], clipped to the table).

        Inverse of :meth:`throttle_equivalent_diameter_m` (the area table is strictly
        increasing, so it is invertible).
        """
        f = (diameter_m / self.throttle_bore_m) ** 2
        return interp(f, self.throttle_area_fraction, self.throttle_angle_deg)

    runner_length_m = converted("runner_length_mm", M_PER_MM, "m", "Runner length [m].")
    runner_diameter_m = converted("runner_diameter_mm", M_PER_MM, "m", "Runner diameter [m].")
    port_length_m = converted("port_length_mm", M_PER_MM, "m", "Port length [m].")
    port_diameter_m = converted("port_diameter_mm", M_PER_MM, "m", "Port diameter (per valve) [m].")
    cmv_distance_from_valve_m = converted(
        "cmv_distance_from_valve_mm",
        M_PER_MM,
        "m",
        "CMV distance upstream of the intake valves [m].",
    )


class Exhaust(SourcedSection):
    """Exhaust system ``[exhaust]``: ports → runners (4-into-1) → down pipe → catalyst → tail pipe.

    Port dimensions are per valve (``valves.exhaust.count`` ports per cylinder).
    """

    port_length_mm: float = spec_field(
        "exhaust port length (per valve)", "mm", gt=0, plausible=(5, 500, "ports are a few cm long")
    )
    port_diameter_mm: float = spec_field(
        "exhaust port diameter (per valve)", "mm", gt=0, plausible=_PIPE_DIAMETER
    )
    runner_length_mm: float = spec_field(
        "exhaust runner length, port to collector", "mm", gt=0, plausible=_PIPE_LENGTH
    )
    runner_diameter_mm: float = spec_field(
        "exhaust runner diameter", "mm", gt=0, plausible=_PIPE_DIAMETER
    )
    downpipe_length_mm: float = spec_field(
        "down-pipe length (collector to catalyst)", "mm", gt=0, plausible=_PIPE_LENGTH
    )
    downpipe_diameter_mm: float = spec_field(
        "down-pipe diameter", "mm", gt=0, plausible=_PIPE_DIAMETER
    )
    catalyst_volume_l: float = spec_field(
        "catalyst / silencer volume between down pipe and tail pipe (expansion chamber)",
        "l",
        gt=0,
        plausible=_VOLUME,
    )
    tailpipe_length_mm: float = spec_field(
        "tail-pipe length to ambient", "mm", gt=0, plausible=_PIPE_LENGTH
    )
    tailpipe_diameter_mm: float = spec_field(
        "tail-pipe diameter", "mm", gt=0, plausible=_PIPE_DIAMETER
    )
    wall_temperature_k: float = spec_field(
        "exhaust pipe wall temperature",
        "K",
        ge=200,
        le=1500,
        plausible=(230, 1300, "cold start to glowing manifolds (~1200 K)"),
    )

    port_length_m = converted("port_length_mm", M_PER_MM, "m", "Port length [m].")
    port_diameter_m = converted("port_diameter_mm", M_PER_MM, "m", "Port diameter (per valve) [m].")
    runner_length_m = converted("runner_length_mm", M_PER_MM, "m", "Runner length [m].")
    catalyst_volume_m3 = converted(
        "catalyst_volume_l", M3_PER_L, "m³", "Catalyst / silencer volume [m³]."
    )
    runner_diameter_m = converted("runner_diameter_mm", M_PER_MM, "m", "Runner diameter [m].")
    downpipe_length_m = converted("downpipe_length_mm", M_PER_MM, "m", "Down-pipe length [m].")
    downpipe_diameter_m = converted(
        "downpipe_diameter_mm", M_PER_MM, "m", "Down-pipe diameter [m]."
    )
    tailpipe_length_m = converted("tailpipe_length_mm", M_PER_MM, "m", "Tail-pipe length [m].")
    tailpipe_diameter_m = converted(
        "tailpipe_diameter_mm", M_PER_MM, "m", "Tail-pipe diameter [m]."
    )


class Fuel(SourcedSection):
    """Fuel ``[fuel]`` (thermodynamic surrogate species and heating value)."""

    name: str = spec_field("fuel name", max_length=MAX_NAME_CHARS)
    species: Literal["C8H18"] = spec_field("surrogate species for thermodynamic properties")
    lhv_mj_per_kg: float = spec_field(
        "lower heating value",
        "MJ/kg",
        gt=0,
        le=150,
        plausible=(15, 125, "methanol ~20, gasoline ~43, hydrogen ~120 MJ/kg"),
    )
    default_phi: float = spec_field("default fuel/air equivalence ratio", ge=0.5, le=2.0)

    @field_validator("name")
    @classmethod
    def _name_one_line(cls, value: str) -> str:
        raise_if(check_one_line_name(value))
        return value

    lhv_j_per_kg = converted("lhv_mj_per_kg", J_PER_MJ, "J/kg", "Lower heating value [J/kg].")


_WALL = (250, 1000, "head and liner ~400-500 K, piston crown up to ~600 K, exhaust valve ~1000 K")


class HeatTransfer(SourcedSection):
    """In-cylinder heat transfer ``[heat_transfer]`` (Woschni correlation, wall temperatures).

    h = c1 (p/1000)^0.8 T^t_exponent B^−0.2 w^0.8 [W/m²K] (p [Pa], T [K], B [m]),
    w = c2 S̄_p + c3 (V_d T_r/(p_r V_r)) (p − p_mot), p_mot = p_r (V_r/V)^n_motored.
    Woschni (SAE 670931) gives C1 = 3.26, C2 = 2.28 (closed) / 6.18 (gas exchange),
    C3 = 3.24e-3 m/(s·K); the plausible ranges allow a recalibration by a factor of ~5.
    """

    woschni_c1: float = spec_field(
        "Woschni C1 (p in kPa, B in m)", gt=0, plausible=(0.5, 20, "Woschni: 3.26")
    )
    woschni_t_exponent: float = spec_field("exponent on gas temperature", ge=-1, le=0)
    woschni_c2_closed: float = spec_field(
        "C2 on mean piston speed, closed valves", gt=0, plausible=(0.2, 20, "Woschni: 2.28")
    )
    woschni_c2_exchange: float = spec_field(
        "C2 on mean piston speed, gas exchange", gt=0, plausible=(0.2, 50, "Woschni: 6.18")
    )
    woschni_c3_m_per_s_k: float = spec_field(
        "C3 combustion term", "m/(s·K)", ge=0, plausible=(0, 0.05, "Woschni: 3.24e-3")
    )
    woschni_n_motored: float = spec_field(
        "polytropic exponent of the motored pressure", gt=1, le=1.67
    )
    wall_temperature_head_k: float = spec_field(
        "cylinder-head wall temperature", "K", ge=200, le=1500, plausible=_WALL
    )
    wall_temperature_liner_k: float = spec_field(
        "liner wall temperature", "K", ge=200, le=1500, plausible=_WALL
    )
    wall_temperature_piston_k: float = spec_field(
        "piston-crown temperature", "K", ge=200, le=1500, plausible=_WALL
    )


class Friction(SourcedSection):
    """Friction ``[friction]``: Chen–Flynn FMEP = a + b·p_max + c·S̄_p + d·S̄_p².

    Plausible ranges: a whole-engine FMEP of 50-300 kPa at 1-25 m/s mean piston speed
    (Heywood 1988 ch. 13) bounds each term; the defaults are a = 40 kPa, b = 0.005,
    c = 9 kPa·s/m, d = 0.09 kPa·s²/m².
    """

    chen_flynn_a_kpa: float = spec_field(
        "constant term", "kPa", ge=0, plausible=(0, 300, "FMEP is at most a few hundred kPa")
    )
    chen_flynn_b: float = spec_field(
        "coefficient on peak cylinder pressure",
        ge=0,
        plausible=(0, 0.05, "0.05 x 10 MPa peak pressure is already 500 kPa"),
    )
    chen_flynn_c_kpa_s_per_m: float = spec_field(
        "coefficient on mean piston speed",
        "kPa·s/m",
        ge=0,
        plausible=(0, 50, "50 kPa·s/m x 10 m/s is already 500 kPa"),
    )
    chen_flynn_d_kpa_s2_per_m2: float = spec_field(
        "coefficient on mean piston speed squared",
        "kPa·s²/m²",
        ge=0,
        plausible=(0, 2, "2 kPa·s²/m² x (15 m/s)² is already 450 kPa"),
    )

    chen_flynn_a_pa = converted("chen_flynn_a_kpa", PA_PER_KPA, "Pa", "Constant term [Pa].")
    chen_flynn_c_pa_s_per_m = converted(
        "chen_flynn_c_kpa_s_per_m",
        PA_PER_KPA,
        "Pa·s/m",
        "Coefficient on mean piston speed [Pa·s/m].",
    )
    chen_flynn_d_pa_s2_per_m2 = converted(
        "chen_flynn_d_kpa_s2_per_m2",
        PA_PER_KPA,
        "Pa·s²/m²",
        "Coefficient on mean piston speed squared [Pa·s²/m²].",
    )


class Combustion(SourcedSection):
    """Quasi-dimensional combustion ``[combustion]``: turbulence tuning, kernel, flame speed.

    Laminar flame speed (Metghalchi–Keck form): S_L = [bm + bphi (φ − phi_m)²]
    (T_u/298)^(alpha0 + alpha1 (φ−1)) (p/1 atm)^(beta0 + beta1 (φ−1))
    (1 − dilution_coeff·x_dil^dilution_exponent) [m/s]. Metghalchi & Keck (Combust. Flame 48,
    1982) give B_m 0.26-0.37 m/s, B_φ −0.85 to −1.4 m/s, α 1.56-2.18, β −0.16 to −0.22 for
    iso-octane, propane and methanol; Rhodes & Keck (SAE 850047) the dilution term 2.06·x^0.77.
    The plausible ranges widen these to any SI fuel (hydrogen: S_L up to ~3 m/s).
    """

    c_beta: float = spec_field(
        "turbulence production constant C_β",
        gt=0,
        plausible=(0.01, 100, "order-one tuning constant"),
    )
    c_m_unblocked: float = spec_field(
        "rapid-distortion constant C_M, CMV unblocked",
        gt=0,
        plausible=(0.01, 100, "order-one tuning constant"),
    )
    c_m_blocked: float = spec_field(
        "rapid-distortion constant C_M, CMV blocked",
        gt=1,
        plausible=(1, 100, "order-one tuning constant"),
    )
    kernel_radius_mm: float = spec_field("initial flame-kernel radius at spark", "mm", gt=0, le=10)
    flame_speed_bm_m_per_s: float = spec_field(
        "B_m", "m/s", gt=0, plausible=(0.05, 5, "hydrocarbons 0.26-0.37, hydrogen ~3 m/s")
    )
    flame_speed_bphi_m_per_s: float = spec_field(
        "B_φ", "m/s", le=0, plausible=(-10, 0, "Metghalchi-Keck -0.85 to -1.4 m/s")
    )
    flame_speed_phi_m: float = spec_field("φ_m of the peak flame speed", gt=0.5, le=2)
    flame_speed_alpha0: float = spec_field(
        "temperature exponent at φ = 1", plausible=(0, 5, "Metghalchi-Keck 1.56-2.18")
    )
    flame_speed_alpha1: float = spec_field(
        "temperature exponent slope on (φ − 1)", plausible=(-5, 5, "Metghalchi-Keck -0.8")
    )
    flame_speed_beta0: float = spec_field(
        "pressure exponent at φ = 1", plausible=(-2, 1, "Metghalchi-Keck -0.16 to -0.22")
    )
    flame_speed_beta1: float = spec_field(
        "pressure exponent slope on (φ − 1)", plausible=(-2, 2, "Metghalchi-Keck 0.22")
    )
    dilution_coeff: float = spec_field(
        "dilution coefficient", ge=0, plausible=(0, 10, "Rhodes-Keck 2.06")
    )
    dilution_exponent: float = spec_field(
        "dilution exponent", gt=0, plausible=(0.1, 5, "Rhodes-Keck 0.77")
    )

    def _cross_issues(self) -> list[Issue]:
        if self.c_m_blocked < self.c_m_unblocked:
            return [
                issue(
                    "c_m_blocked",
                    self.c_m_blocked,
                    f"must be >= c_m_unblocked ({num_text(self.c_m_unblocked)})",
                )
            ]
        return []

    kernel_radius_m = converted("kernel_radius_mm", M_PER_MM, "m", "Initial kernel radius [m].")


class Variability(SourcedSection):
    """Cycle-to-cycle variability of the virtual test cell ``[variability]``.

    Per cycle, independent normal draws perturb the turbulence intensity at spark
    (u'₀ × (1 + σ_u ξ₁)), the flame-kernel centre (offset along the pent-roof ridge, σ_plug ξ₂),
    the kernel radius (r_k × (1 + σ_r ξ₃), clipped ≥ 0.2 r_k) and the mixture strength
    (φ × (1 + σ_φ ξ₄)) — the physically motivated perturbations of docs/physics.md §10 (Curto-Risso
    et al. 2011, Ghaderi Masouleh et al. 2019, Bates SAE 892086) — and the residual of each cycle
    carries its temperature and unburned fuel into the next (Daw et al., SAE 962086).
    """

    sigma_u_prime: float = spec_field("relative σ of u' at spark", ge=0, le=0.5)
    sigma_plug_offset_mm: float = spec_field("σ of the kernel-centre offset", "mm", ge=0, le=10)
    sigma_kernel_radius: float = spec_field("relative σ of the kernel radius", ge=0, le=1)
    sigma_phi: float = spec_field("relative σ of the equivalence ratio", ge=0, le=0.2)

    sigma_plug_offset_m = converted(
        "sigma_plug_offset_mm", M_PER_MM, "m", "σ of the kernel-centre offset [m]."
    )


# ---------------------------------------------------------------------------------------------
# The engine
# ---------------------------------------------------------------------------------------------


class EngineSpec(Section):
    """A complete, validated engine description (one TOML file).

    Immutable; built by :func:`enginecal.load_engine` (or ``EngineSpec.model_validate`` of
    the TOML's dict). Every field carries its unit in its name (``bore_mm`` [mm],
    ``wall_temperature_k`` [K], ``..._deg`` [deg CA]) and a plausible range; SI values are
    derived (``geometry.bore_m`` [m], ``geometry.displacement_m3`` [m³], ...). Every field
    records the source of its value; the crank-angle conventions are in docs/conventions.md.

    Parameters
    ----------
    name : str
        Engine name, one line, at most 200 characters.
    description : str
        Free text, at most 10 000 characters.
    geometry, chamber, valves, intake, exhaust, fuel
        Required TOML tables: cylinder geometry [mm], combustion-chamber shape [mm], intake /
        exhaust valves and cams [mm, deg], pipes and volumes [mm, L, K], fuel.
    heat_transfer, friction, combustion, variability
        Required TOML tables: Woschni constants and wall temperatures [K], Chen–Flynn
        friction (docs/physics.md §6, §8.1), combustion constants (C_M, C_β, kernel;
        docs/physics.md §2) and cycle-to-cycle variability (docs/physics.md §10).
    actuators, driveline, vehicle
        Optional tables of the transient plant (docs/design.md §6.7); sourced defaults, left
        out of :meth:`spec_hash` while at their default.

    Raises
    ------
    EngineSpecError
        One ``<field>: <value>: <allowed>`` line per problem, including the cross-section
        checks (ridge, crown and spark plug inside the bore; valve seats fit in the head).

    Checked in tests/engines/test_spec.py: the bundled engine has the dissertation's Table 2-1
    values and derived geometry, every field has a source, bad input gives one line each,
    the hash tracks changes and the spec is immutable; tests/engines/test_hostile_input.py
    tries absurd and malformed files.

    Examples
    --------
    >>> import enginecal as ec
    >>> spec = ec.load_engine()
    >>> spec.geometry.bore_mm, spec.geometry.stroke_mm, spec.geometry.n_cylinders
    (87.5, 101.0, 4)
    >>> round(spec.geometry.displacement_m3 * 1e3, 3)  # [L]
    2.429
    >>> spec.updated({"geometry.nope": 1})
    Traceback (most recent call last):
    enginecal.engines.errors.EngineSpecError: geometry.nope: unknown field path
    """

    name: str = spec_field("engine name", max_length=MAX_NAME_CHARS)
    description: str = spec_field("free text", default="", max_length=MAX_TEXT_CHARS)
    geometry: Geometry
    chamber: Chamber
    valves: Valves
    intake: Intake
    exhaust: Exhaust
    fuel: Fuel
    heat_transfer: HeatTransfer
    friction: Friction
    combustion: Combustion
    variability: Variability
    # transient plant (docs/design.md §6.1, §6.7): optional in the TOML, sourced defaults
    actuators: Actuators = Field(default_factory=Actuators)
    driveline: Driveline = Field(default_factory=Driveline)
    vehicle: Vehicle = Field(default_factory=Vehicle)

    @field_validator("name")
    @classmethod
    def _name_one_line(cls, value: str) -> str:
        raise_if(check_one_line_name(value))
        return value

    def _cross_issues(self) -> list[Issue]:
        g, c = self.geometry, self.chamber
        r = g.bore_mm / 2
        rt = num_text(r)
        issues = []
        if not abs(c.ridge_offset_mm) < r:
            issues.append(
                issue(
                    "chamber.ridge_offset_mm",
                    c.ridge_offset_mm,
                    f"must be inside the bore: |x| < bore_mm/2 ({rt})",
                    "mm",
                )
            )
        if c.crown == "dome" and c.crown_radius_mm > r:
            issues.append(
                issue(
                    "chamber.crown_radius_mm",
                    c.crown_radius_mm,
                    f"must be > 0 and <= bore_mm/2 ({rt})",
                    "mm",
                )
            )
        if not math.hypot(c.spark_plug_x_mm, c.spark_plug_y_mm) < r:
            issues.append(
                issue(
                    "chamber.spark_plug_x_mm",
                    c.spark_plug_x_mm,
                    "spark gap must be inside the bore: "
                    f"sqrt(spark_plug_x_mm² + spark_plug_y_mm²) < {rt}",
                    "mm",
                )
            )
        elif not c.spark_plug_z_mm < (z_roof := c.roof_z_mm(c.spark_plug_x_mm)):
            issues.append(
                issue(
                    "chamber.spark_plug_z_mm",
                    c.spark_plug_z_mm,
                    f"must be below the roof surface at spark_plug_x_mm (z < {z_roof:.4g})",
                    "mm",
                )
            )
        if not c.spark_plug_body_radius_mm < r / 2:
            issues.append(
                issue(
                    "chamber.spark_plug_body_radius_mm",
                    c.spark_plug_body_radius_mm,
                    f"must be >= 0 and < bore_mm/4 ({num_text(r / 2)})",
                    "mm",
                )
            )
        vi, ve = self.valves.intake, self.valves.exhaust
        if not vi.diameter_mm + ve.diameter_mm < g.bore_mm:
            issues.append(
                issue(
                    "valves.intake.diameter_mm",
                    vi.diameter_mm,
                    "intake + exhaust valve diameters "
                    f"({num_text(vi.diameter_mm + ve.diameter_mm)}) must be < "
                    f"geometry.bore_mm ({num_text(g.bore_mm)})",
                    "mm",
                )
            )
        elif row := next(
            (v for v in (vi, ve) if v.count > 1 and not v.count * v.diameter_mm < g.bore_mm), None
        ):
            # the valves of one kind sit side by side on their side of the roof
            kind = "intake" if row is vi else "exhaust"
            issues.append(
                issue(
                    f"valves.{kind}.diameter_mm",
                    row.diameter_mm,
                    f"count × diameter ({row.count} × {num_text(row.diameter_mm)} = "
                    f"{num_text(row.count * row.diameter_mm)}) must be < geometry.bore_mm "
                    f"({num_text(g.bore_mm)}): the valves of one kind sit side by side",
                    "mm",
                )
            )
        elif (
            seats := vi.count * vi.diameter_mm**2 + ve.count * ve.diameter_mm**2
        ) >= 0.8 * g.bore_mm**2:
            # the seats must fit in the head: round seats cover at most ~60 % of the bore area
            # in real four- and five-valve heads, 80 % leaves no room for the plug
            issues.append(
                issue(
                    "valves.intake.diameter_mm",
                    vi.diameter_mm,
                    f"valve seat area (count·diameter² summed = {seats:.4g} mm²) must be < "
                    f"0.8 × geometry.bore_mm² ({0.8 * g.bore_mm**2:.4g} mm²)",
                    "mm",
                )
            )
        return issues

    _hash_if_not_default: ClassVar[tuple[str, ...]] = ("actuators", "driveline", "vehicle")
    """Top-level sections added after data were stamped with spec hashes (e.g. the transient
    ``[actuators]``, ``[driveline]``, ``[vehicle]``): while such a section equals its default it
    is left out of :meth:`spec_hash`, so adding it keeps every existing hash."""

    def spec_hash(self) -> str:
        """sha256 (hex) of the canonical JSON of the validated model (provenance key).

        Sections named in ``_hash_if_not_default`` count only when they differ from their
        default.
        """
        fields = type(self).model_fields
        omit = [
            name for name in self._hash_if_not_default
            if getattr(self, name) == fields[name].get_default(call_default_factory=True)
        ]
        return hashlib.sha256(canonical_json(self, omit).encode("utf-8")).hexdigest()

    def updated(self, changes: Mapping[str, Any]) -> EngineSpec:
        """A new validated spec with dotted-path changes, e.g. ``{"geometry.bore_mm": 90.0}``.

        Parameters
        ----------
        changes : mapping of str to value
            Dotted field path -> new value, in the field's unit (``geometry.bore_mm`` [mm]).

        Returns
        -------
        EngineSpec
            The changed, re-validated spec (``self`` is unchanged).

        Raises
        ------
        EngineSpecError
            When a path is unknown or the result is invalid (one line per problem).

        Examples
        --------
        >>> import enginecal as ec
        >>> spec = ec.load_engine()
        >>> spec.updated({"geometry.bore_mm": 90.0}).geometry.bore_mm
        90.0
        """
        data = self.model_dump()
        for path, value in changes.items():
            node: Any = data
            parts = path.split(".")
            for part in parts[:-1]:
                if not isinstance(node, dict) or part not in node:
                    raise EngineSpecError([f"{path}: unknown field path"])
                node = node[part]
            if not isinstance(node, dict) or parts[-1] not in node:
                raise EngineSpecError([f"{path}: unknown field path"])
            node[parts[-1]] = value
        try:
            return EngineSpec.model_validate(data)
        except ValidationError as err:
            raise EngineSpecError(validation_error_lines(err, EngineSpec)) from err
