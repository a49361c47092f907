"""Post-processing of crank-angle-resolved data (cylinder-pressure analysis)."""

from enginecal.analysis.checks import plausibility_warnings
from enginecal.analysis.geometry import GeometryInfo, GeometryInput, resolve_geometry
from enginecal.analysis.io import (
    read_pressure_file,
    read_pressure_mdf,
    read_pressure_table,
    validate_pressure_data,
    write_pressure_mdf,
)
from enginecal.analysis.pressure import (
    CylinderGeometry,
    analyze_cycle,
    analyze_cycles,
)

__all__ = [
    "CylinderGeometry",
    "GeometryInfo",
    "GeometryInput",
    "analyze_cycle",
    "analyze_cycles",
    "plausibility_warnings",
    "read_pressure_file",
    "read_pressure_mdf",
    "read_pressure_table",
    "resolve_geometry",
    "validate_pressure_data",
    "write_pressure_mdf",
]
