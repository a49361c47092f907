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
    """One steady operating point of the engine (inputs of the high-fidelity simulation).

    Immutable and validated on construction (pydantic; unknown fields are refused). Give
    exactly one of ``throttle_dia_cm`` and ``bmep_kpa``.

    Parameters
    ----------
    rpm : float
        Engine speed [rev/min], 500..7000.
    throttle_dia_cm : float, optional
        Equivalent throttle diameter [cm], 0.3..4.2 (4.2 = wide open).
    bmep_kpa : float, optional
        Target BMEP [kPa], 0 < BMEP ≤ 2000; the throttle is solved for
        (:func:`enginecal.solve_bmep`).
    icl_atdc : float, optional
        Intake lobe centreline [deg ATDC gas exchange]; None = the spec's default. Checked
        against the spec's phasing range by :meth:`check_against`.
    ecl_btdc : float, optional
        Exhaust lobe centreline [deg BTDC gas exchange]; None = the spec's default.
    spark_btdc : float or "mbt"
        Spark advance [deg BTDC firing], 0..50, or "mbt" (default) for the spark of maximum
        brake torque (:func:`enginecal.solve_mbt`).
    cmv : {"unblocked", "blocked"}
        Charge-motion valve position.
    p_amb_kpa : float
        Ambient pressure [kPa], 0 < p ≤ 200 (default 101.325).
    t_amb_k : float
        Ambient temperature [K], 200..350 (default 298.15).
    phi : float
        Fuel-air equivalence ratio [-], 0.7..1.3 (default 1).

    Raises
    ------
    pydantic.ValidationError
        A ``ValueError`` naming the field for a value out of range, an unknown field, or
        neither / both of throttle and BMEP.

    The ranges are checked in tests/sim/test_engine.py (one-line errors for requests that
    cannot be met) and tests/test_public_api.py (a bad point is refused before an engine is
    built); conventions (crank angles, units) in docs/conventions.md.

    Examples
    --------
    >>> import enginecal as ec
    >>> op = ec.OperatingPoint(rpm=2000, throttle_dia_cm=1.6, spark_btdc=25)
    >>> op.spark_btdc, op.cmv, op.t_amb_k
    (25.0, 'unblocked', 298.15)
    >>> op.cams(ec.load_engine())
    (115.0, 111.0)
    >>> try:
    ...     ec.OperatingPoint(rpm=200, bmep_kpa=100)
    ... except ValueError as err:
    ...     print(err.errors()[0]["loc"], err.errors()[0]["msg"])
    ('rpm',) Input should be greater than or equal to 500
    >>> op.model_copy(update={"icl_atdc": 150.0}).check_against(ec.load_engine())
    Traceback (most recent call last):
    ValueError: icl_atdc: 150.0: must be within the cam phasing range 95..135 deg
    """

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
        """Validate the cam positions against the engine's centreline limits; return self.

        Parameters
        ----------
        spec : EngineSpec
            The engine whose ``valves.intake`` / ``valves.exhaust`` centreline limits [deg]
            apply.

        Returns
        -------
        OperatingPoint
            ``self`` (unchanged), for chaining.

        Raises
        ------
        ValueError
            One line naming the cam and the allowed range.
        """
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
