"""Operating-point inputs (validated) and the output keys of one converged point
(docs/design.md §6.1).

Every request crosses :class:`OperatingPoint` (pydantic): speed, throttle (equivalent
diameter) or target BMEP, cams, spark (a number or "mbt"), CMV, ambient state and φ. The cam
limits come from the engine spec, so :meth:`OperatingPoint.check_against` validates a point
against a particular engine with one-line errors.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from enginecal.engines.spec import EngineSpec

OUTPUT_KEYS: tuple[str, ...] = (
    "bmep_kpa",
    "imep_gross_kpa",
    "imep_net_kpa",
    "pmep_kpa",
    "fmep_kpa",
    "torque_nm",
    "power_kw",
    "bsfc_g_per_kwh",
    "fuel_flow_kg_per_h",
    "air_flow_kg_per_h",
    "vol_eff",
    "residual_fraction",
    "map_kpa",
    "p_behind_cmv_kpa",
    "mfb10_deg",
    "mfb50_deg",
    "mfb90_deg",
    "burn_0_10_deg",
    "burn_10_90_deg",
    "peak_pressure_bar",
    "peak_pressure_deg",
    "dpdtheta_max_bar_per_deg",
    "nox_ei_g_per_kg",
    "exhaust_temp_k",
    "converged",
    "cycles",
    "wall_time_s",
)
"""JSON keys of a converged operating point, exactly as docs/design.md §6.1 lists them."""

RPM_RANGE = (500.0, 7000.0)
THROTTLE_DIA_CM_RANGE = (0.3, 4.2)
SPARK_RANGE_BTDC = (0.0, 50.0)


class OperatingPoint(BaseModel):
    """One steady operating point of the engine (inputs of the high-fidelity simulation)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rpm: float = Field(ge=RPM_RANGE[0], le=RPM_RANGE[1], description="engine speed [rev/min]")
    throttle_dia_cm: float | None = Field(
        None, ge=THROTTLE_DIA_CM_RANGE[0], le=THROTTLE_DIA_CM_RANGE[1],
        description="equivalent throttle diameter [cm] (4.2 = WOT)",
    )
    bmep_kpa: float | None = Field(
        None, gt=0.0, le=2000.0, description="target BMEP [kPa] (the throttle is solved for)"
    )
    icl_atdc: float | None = Field(
        None, description="intake lobe centreline [deg ATDC gas exchange]; None = default"
    )
    ecl_btdc: float | None = Field(
        None, description="exhaust lobe centreline [deg BTDC gas exchange]; None = default"
    )
    spark_btdc: float | Literal["mbt"] = Field(
        "mbt", description="spark advance [deg BTDC firing], 0..50, or 'mbt'"
    )
    cmv: Literal["unblocked", "blocked"] = "unblocked"
    p_amb_kpa: float = Field(101.325, gt=0.0, le=200.0, description="ambient pressure [kPa]")
    t_amb_k: float = Field(298.15, ge=200.0, le=350.0, description="ambient temperature [K]")
    phi: float = Field(1.0, ge=0.7, le=1.3, description="fuel-air equivalence ratio [-]")

    @model_validator(mode="after")
    def _one_load_input(self) -> OperatingPoint:
        if (self.throttle_dia_cm is None) == (self.bmep_kpa is None):
            raise ValueError(
                "throttle_dia_cm/bmep_kpa: give exactly one of them (throttle diameter in cm, "
                "or a target BMEP in kPa)"
            )
        if isinstance(self.spark_btdc, float) and not (
            SPARK_RANGE_BTDC[0] <= self.spark_btdc <= SPARK_RANGE_BTDC[1]
        ):
            raise ValueError(
                f"spark_btdc: {self.spark_btdc}: must be within 0..50 deg BTDC or 'mbt'"
            )
        return self

    def check_against(self, spec: EngineSpec) -> OperatingPoint:
        """Validate the cam positions against the engine's centreline limits; return self."""
        for name, value, valve in (
            ("icl_atdc", self.icl_atdc, spec.valves.intake),
            ("ecl_btdc", self.ecl_btdc, spec.valves.exhaust),
        ):
            lo, hi = valve.centreline_limits_deg
            if value is not None and not lo <= value <= hi:
                raise ValueError(
                    f"{name}: {value}: must be within the cam phasing range {lo:g}..{hi:g} deg"
                )
        return self

    def cams(self, spec: EngineSpec) -> tuple[float, float]:
        """(icl_atdc, ecl_btdc) with the spec's defaults filled in [deg]."""
        icl = spec.valves.intake.default_centreline if self.icl_atdc is None else self.icl_atdc
        ecl = spec.valves.exhaust.default_centreline if self.ecl_btdc is None else self.ecl_btdc
        return float(icl), float(ecl)
