"""Physical constants and reference states used across enginecal — each defined once.

Every name carries its unit. Sources are in docs/constants.md; the values below are the
CODATA 2018 exact values or the standard reference states of SAE J1349 / ISO 1585.

>>> round(R_AIR_J_PER_KG_K, 2)
287.05
>>> P_AMB_REF_PA / 1e3 == P_AMB_REF_KPA
True
"""

from __future__ import annotations

__all__ = [
    "GAS_CONSTANT_J_PER_MOL_K",
    "J_PER_KWH",
    "J_PER_MJ",
    "M3_PER_CC",
    "M3_PER_L",
    "M_AIR_KG_PER_MOL",
    "M_PER_CM",
    "M_PER_MM",
    "PA_PER_BAR",
    "PA_PER_KPA",
    "P_AMB_REF_KPA",
    "P_AMB_REF_PA",
    "P_STANDARD_PA",
    "R_AIR_J_PER_KG_K",
    "S_PER_H",
    "T_AMB_REF_K",
    "T_STANDARD_K",
]

GAS_CONSTANT_J_PER_MOL_K = 8.31446261815324
"""Molar gas constant R_u [J/(mol K)] (CODATA 2018, exact: N_A·k_B)."""

M_AIR_KG_PER_MOL = 28.965e-3
"""Molar mass of dry air [kg/mol] (Picard et al. 2008, CIPM-2007 air composition)."""

R_AIR_J_PER_KG_K = 287.05
"""Specific gas constant of dry air [J/(kg K)] = R_u / M_air, rounded as in ISO 2533."""

P_STANDARD_PA = 101325.0
"""Standard atmosphere [Pa] (1 atm; ISO 2533 sea level, NASA-7 reference pressure)."""

T_STANDARD_K = 298.15
"""Standard thermochemical temperature [K] (25 °C; JANAF / NASA-7 reference)."""

P_AMB_REF_PA = P_STANDARD_PA
"""Reference ambient pressure [Pa] of the campaigns and the MAF sensor (docs/conventions.md)."""

P_AMB_REF_KPA = P_AMB_REF_PA / 1e3
"""Reference ambient pressure [kPa]."""

T_AMB_REF_K = T_STANDARD_K
"""Reference ambient temperature [K] of the campaigns and the MAF sensor (docs/conventions.md)."""

# Unit factors: multiply a value in the unit after ``_PER_`` to get the unit before it.
M_PER_MM = 1e-3
"""[m/mm]"""
M_PER_CM = 1e-2
"""[m/cm]"""
M3_PER_L = 1e-3
"""[m³/l]"""
M3_PER_CC = 1e-6
"""[m³/cm³]"""
PA_PER_KPA = 1e3
"""[Pa/kPa]"""
PA_PER_BAR = 1e5
"""[Pa/bar]"""
S_PER_H = 3600.0
"""[s/h]"""
J_PER_KWH = 3.6e6
"""[J/kWh]"""
J_PER_MJ = 1e6
"""[J/MJ]"""
