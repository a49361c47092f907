"""Thermodynamic properties of the two-zone cylinder gases (docs/physics.md §5.2, §5.3).

Three layers, all numpy + numba (Cantera is used only offline, by
``scripts/build_thermo_tables.py``, which writes the data files read here):

1. **Species** (``data/nasa7.json``, copied from Cantera 3.2's ``nasa_gas.yaml`` = NASA TM-4513,
   McBride, Gordon & Reno 1993): NASA 7-coefficient polynomials [S33]
   ``cp/R = a1 + a2T + a3T² + a4T³ + a5T⁴``,
   ``h/RT = a1 + a2T/2 + a3T²/3 + a4T³/4 + a5T⁴/5 + a6/T``,
   ``s0/R = a1 lnT + a2T + a3T²/2 + a4T³/3 + a5T⁴/4 + a7``.
   Enthalpies are **absolute** (formation included; elements in their standard state have h = 0
   at 298.15 K), so ``u_b − u_u`` carries the heat of combustion (docs/physics.md §5.1). The
   standard pressure of this data set is ``P_REF_PA`` = 101325 Pa (Cantera's value for
   ``nasa_gas.yaml``).
   Checked against NIST-JANAF (Chase 1998) cp and H − H(298.15) within 0.5 %.
2. **Frozen mixtures**: air (``AIR_MOLE_FRACTIONS``), the stoichiometry of a CnHm fuel, the frozen
   residual (complete-combustion products at φ; rich: CO and H2 from the water–gas shift with
   K = 3.5) and ``UnburnedMixture(phi, x_res)`` = fuel vapour + air + residual. A frozen
   mixture's mass-based NASA coefficients ``coeffs`` (2, 7) are the mole-fraction averages of the
   species coefficients (exact for an ideal-gas mixture: cp/R_mix = Σ x_i cp_i/R_u), with the
   ideal **mixing entropy −Σ x_i ln x_i added to a7**, so that ``s0`` is the mixture's specific
   entropy at P_REF_PA and ``s(T, p) = s0(T) − R ln(p/P_REF_PA)`` is its absolute entropy.
   Scalar ``@njit(cache=True)`` kernels ``nasa7_*`` evaluate these coefficients in the cylinder's
   inner loop.
3. **Equilibrium burned gas** (``data/burned_equilibrium.npz``): Cantera ``equilibrate('TP')`` of
   iso-octane–air products (15 C/H/O/N/Ar species) on a uniform (φ, T, ln p) grid;
   ``BurnedGasTable.load().at_phi(phi)`` gives a ``BurnedSlice`` whose ``data`` array feeds the
   bilinear ``@njit`` kernels ``burned_u_r``, ``burned_props``, ``burned_t_from_u``,
   ``burned_t_from_h`` and ``burned_t_p_from_u_v``.

Units: SI throughout; specific quantities per kg unless the name says per mol.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from types import MappingProxyType

import numpy as np
from numba import njit

from enginecal.constants import GAS_CONSTANT_J_PER_MOL_K as _R_U
from enginecal.constants import P_STANDARD_PA

# --------------------------------------------------------------------------------------------
# Constants and data files
# --------------------------------------------------------------------------------------------

#: Molar gas constant R_u [J/mol/K] (CODATA 2018, exact; the value Cantera 3.2 uses); the one
#: definition is ``enginecal.constants.GAS_CONSTANT_J_PER_MOL_K``.
GAS_CONSTANT_J_PER_MOL_K = _R_U
#: Standard-state pressure of the NASA data in nasa7.json [Pa] (checked on load); the one
#: definition is ``enginecal.constants.P_STANDARD_PA``.
P_REF_PA = P_STANDARD_PA
#: Dry air by mole [-]: O2 0.2095, N2 0.7809, Ar 0.0096 (the 0.0093 Ar and ~0.0004 CO2 of dry
#: air are lumped into Ar so the fractions sum to 1; docs/physics.md §5.3 quotes
#: 0.2095/0.7809/0.0093).
AIR_MOLE_FRACTIONS: Mapping[str, float] = MappingProxyType(
    {"O2": 0.2095, "N2": 0.7809, "AR": 0.0096}
)
#: Water–gas shift constant K = x_CO x_H2O / (x_CO2 x_H2) for the frozen rich residual [-].
#: Heywood (1988) convention, UNSOURCED here; the NASA data give K = 3.5 near 1700–1800 K
#: (tests/physics/test_thermo.py checks that).
WGS_K = 3.5
#: Default fuel species (iso-octane surrogate, "C8H18,isooctane" in nasa_gas.yaml).
DEFAULT_FUEL = "C8H18"

_BUNDLED_DATA_DIR = Path(__file__).resolve().parent / "data"
_data_dir = _BUNDLED_DATA_DIR

_ALIASES = {"Ar": "AR", "ar": "AR", "C8H18,isooctane": "C8H18", "IC8H18": "C8H18"}

# Guards of the Newton inversions [K].
_T_LO_K = 100.0
_T_HI_K = 6000.0


def set_data_dir(path: str | Path | None = None) -> None:
    """Read nasa7.json / burned_equilibrium.npz from ``path`` (None: the bundled data folder).

    Parameters
    ----------
    path : str or Path, optional
        Folder holding the data files; None restores the bundled folder.

    Returns
    -------
    None
        Clears the cached species data and table. Used by scripts/build_thermo_tables.py, which
        writes the files before it reads them back. No physics, hence nothing to check against.

    Examples
    --------
    >>> set_data_dir(None)        # the bundled data (the default)
    """
    global _data_dir
    _data_dir = _BUNDLED_DATA_DIR if path is None else Path(path)
    _nasa_doc.cache_clear()
    _species_table.cache_clear()
    _load_table.cache_clear()


@cache
def _nasa_doc() -> dict:
    path = _data_dir / "nasa7.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run `make tables`")
    doc = json.loads(path.read_text())
    if abs(doc["p_ref_pa"] - P_REF_PA) > 1e-6:
        raise ValueError(f"nasa7.json: p_ref_pa: {doc['p_ref_pa']}: must be {P_REF_PA}")
    return doc


class _Species:
    __slots__ = ("coeffs", "composition", "molar_mass", "name", "t_max", "t_mid", "t_min")

    def __init__(self, name: str, d: dict):
        self.name = name
        self.molar_mass = float(d["molar_mass_kg_per_mol"])
        self.t_mid = float(d["t_mid_k"])
        self.t_min = float(d["t_min_k"])
        self.t_max = float(d["t_max_k"])
        self.coeffs = np.array([d["low"], d["high"]], dtype=np.float64)
        self.composition = {k: float(v) for k, v in d["composition"].items()}


@cache
def _species_table() -> dict[str, _Species]:
    return {name: _Species(name, d) for name, d in _nasa_doc()["species"].items()}


def species_names() -> tuple[str, ...]:
    """Names of the species in nasa7.json (enginecal spelling: "AR", "C8H18", ...).

    Returns
    -------
    tuple of str
        The species, in file order.

    Checked against the species list written by scripts/build_thermo_tables.py (tests).

    Examples
    --------
    >>> species_names()[:4]
    ('N2', 'O2', 'AR', 'CO2')
    """
    return tuple(_species_table())


def _species(name: str) -> _Species:
    table = _species_table()
    key = _ALIASES.get(name, name)
    if key not in table:
        raise ValueError(f"species: {name!r}: one of {', '.join(table)}")
    return table[key]


def element_molar_mass_kg_per_mol(element: str) -> float:
    """Atomic weight of an element, Cantera's (IUPAC) values.

    Parameters
    ----------
    element : str
        One of C, H, O, N, Ar.

    Returns
    -------
    float
        Atomic weight [kg/mol].

    Checked against the IUPAC standard atomic weights (C 12.011 g/mol, H 1.008 g/mol).

    Examples
    --------
    >>> round(element_molar_mass_kg_per_mol("C") * 1e3, 3)   # [g/mol]
    12.011
    """
    masses = _nasa_doc()["element_molar_mass_kg_per_mol"]
    if element not in masses:
        raise ValueError(f"element: {element!r}: one of {', '.join(masses)}")
    return float(masses[element])


def species_composition(name: str) -> dict[str, float]:
    """Atoms per molecule of a species.

    Parameters
    ----------
    name : str
        Species name (aliases such as "IC8H18" accepted).

    Returns
    -------
    dict of str to float
        {element: atoms per molecule} [-].

    Checked against the chemical formula (element conservation tests use it).

    Examples
    --------
    >>> species_composition("C8H18")
    {'C': 8.0, 'H': 18.0}
    """
    return dict(_species(name).composition)


def molar_mass_kg_per_mol(name: str) -> float:
    """Molar mass of a species (Cantera, from IUPAC atomic weights).

    Parameters
    ----------
    name : str
        Species name.

    Returns
    -------
    float
        Molar mass [kg/mol].

    Checked against the sum of the IUPAC atomic weights of its formula (CO2: 44.009 g/mol).

    Examples
    --------
    >>> molar_mass_kg_per_mol("CO2")
    0.044009
    """
    return _species(name).molar_mass


def _coeff_rows(sp: _Species, t: np.ndarray) -> np.ndarray:
    return np.where((t <= sp.t_mid)[..., None], sp.coeffs[0], sp.coeffs[1])


def _out(v: np.ndarray, t_k) -> float | np.ndarray:
    return float(v) if np.ndim(t_k) == 0 else v


def species_cp_j_per_mol_k(name: str, t_k) -> float | np.ndarray:
    """Molar isobaric heat capacity cp(T) of a species from its NASA-7 fit.

    Parameters
    ----------
    name : str
        Species name.
    t_k : float or array_like
        Temperature [K] (the polynomials are valid over 200–6000 K and evaluated as they are
        outside).

    Returns
    -------
    float or numpy.ndarray
        cp [J/(mol K)], the shape of ``t_k``.

    Checked against NIST-JANAF (Chase 1998) cp within 0.5 % at 300, 1000, 2000 K (N2, O2, Ar,
    CO2; e.g. CO2 cp(1000 K) = 54.308 J/(mol K)).

    Examples
    --------
    >>> round(species_cp_j_per_mol_k("CO2", 1000.0), 2)
    54.32
    """
    sp = _species(name)
    t = np.asarray(t_k, dtype=np.float64)
    a = _coeff_rows(sp, t)
    v = a[..., 0] + t * (a[..., 1] + t * (a[..., 2] + t * (a[..., 3] + t * a[..., 4])))
    return _out(GAS_CONSTANT_J_PER_MOL_K * v, t_k)


def species_h_j_per_mol(name: str, t_k) -> float | np.ndarray:
    """Absolute molar enthalpy h(T) of a species (formation included, NASA datum).

    Parameters
    ----------
    name : str
        Species name.
    t_k : float or array_like
        Temperature [K].

    Returns
    -------
    float or numpy.ndarray
        h [J/mol].

    Checked against NIST-JANAF H(T) − H(298.15 K) within 0.5 % at 1000 and 2000 K and the JANAF
    formation enthalpy of CO2 (−393.52 kJ/mol) at 298.15 K.

    Examples
    --------
    >>> round(species_h_j_per_mol("CO2", 298.15) / 1e3, 1)   # [kJ/mol]
    -393.5
    """
    sp = _species(name)
    t = np.asarray(t_k, dtype=np.float64)
    a = _coeff_rows(sp, t)
    poly = a[..., 3] / 4 + t * a[..., 4] / 5
    poly = a[..., 2] / 3 + t * poly
    poly = a[..., 1] / 2 + t * poly
    v = t * (a[..., 0] + t * poly) + a[..., 5]
    return _out(GAS_CONSTANT_J_PER_MOL_K * v, t_k)


def species_s0_j_per_mol_k(name: str, t_k) -> float | np.ndarray:
    """Standard molar entropy s0(T) of a species at P_REF_PA = 101325 Pa.

    Parameters
    ----------
    name : str
        Species name.
    t_k : float or array_like
        Temperature [K].

    Returns
    -------
    float or numpy.ndarray
        s0 [J/(mol K)].

    Checked against the NASA-7 identity d s0/dT = cp/T by finite difference, the mixture sum
    against Cantera's entropy (thermo_reference.json), and JANAF s0(N2, 298.15 K) = 191.61.

    Examples
    --------
    >>> round(species_s0_j_per_mol_k("N2", 298.15), 2)
    191.61
    """
    sp = _species(name)
    t = np.asarray(t_k, dtype=np.float64)
    a = _coeff_rows(sp, t)
    v = (
        a[..., 0] * np.log(t)
        + t * (a[..., 1] + t * (a[..., 2] / 2 + t * (a[..., 3] / 3 + t * a[..., 4] / 4)))
        + a[..., 6]
    )
    return _out(GAS_CONSTANT_J_PER_MOL_K * v, t_k)


# --------------------------------------------------------------------------------------------
# Composition: air, fuel stoichiometry, frozen residual
# --------------------------------------------------------------------------------------------


def _check_air(air: Mapping[str, float] | None) -> dict[str, float]:
    air = dict(AIR_MOLE_FRACTIONS if air is None else air)
    for k, v in air.items():
        if k not in ("O2", "N2", "AR") or not (v >= 0.0):
            raise ValueError(f"air: {k}={v}: mole fractions of O2, N2, AR, each >= 0")
    total = sum(air.values())
    if abs(total - 1.0) > 1e-6 or air.get("O2", 0.0) <= 0.0:
        raise ValueError(f"air: {air}: mole fractions must sum to 1 and include O2 > 0")
    return {k: v / total for k, v in air.items()}


def air_molar_mass_kg_per_mol(air: Mapping[str, float] | None = None) -> float:
    """Molar mass of air.

    Parameters
    ----------
    air : mapping, optional
        Mole fractions of O2, N2, AR (default AIR_MOLE_FRACTIONS).

    Returns
    -------
    float
        M_air [kg/mol] (0.028963 for AIR_MOLE_FRACTIONS).

    Checked against docs/physics.md §5.3 (28.96 g/mol) and ``enginecal.constants``'
    28.965 g/mol for CIPM dry air within 0.01 %.

    Examples
    --------
    >>> round(air_molar_mass_kg_per_mol() * 1e3, 3)   # [g/mol]
    28.963
    """
    return sum(x * molar_mass_kg_per_mol(k) for k, x in _check_air(air).items())


def _check_fuel(n_c: float, n_h: float) -> None:
    if not (n_c >= 0.0 and n_h >= 0.0 and n_c + n_h > 0.0):
        raise ValueError(f"fuel: C{n_c}H{n_h}: atom counts n_c, n_h must be >= 0, not both 0")


def stoich_o2_mol_per_mol_fuel(n_c: float = 8.0, n_h: float = 18.0) -> float:
    """O2 for complete combustion of one CnHm molecule, n + m/4.

    Parameters
    ----------
    n_c, n_h : float
        Carbon and hydrogen atoms per fuel molecule (default iso-octane C8H18).

    Returns
    -------
    float
        O2 [mol per mol fuel].

    Checked against the atom balance CnHm + (n + m/4) O2 → n CO2 + m/2 H2O.

    Examples
    --------
    >>> stoich_o2_mol_per_mol_fuel(8.0, 18.0)
    12.5
    """
    _check_fuel(n_c, n_h)
    return n_c + 0.25 * n_h


def stoich_afr(
    n_c: float = 8.0, n_h: float = 18.0, air: Mapping[str, float] | None = None
) -> float:
    """Stoichiometric air/fuel mass ratio of a CnHm fuel.

    (A/F)_st = (n + m/4)/x_O2 · M_air / (n M_C + m M_H).

    Parameters
    ----------
    n_c, n_h : float
        Atoms per fuel molecule (default C8H18).
    air : mapping, optional
        Mole fractions of O2, N2, AR (default AIR_MOLE_FRACTIONS).

    Returns
    -------
    float
        (A/F)_st [-].

    Checked against docs/physics.md §5.3 (computed with Cantera): 15.12 for iso-octane in dry
    air with Ar, 15.03 for air = O2 + 3.76 N2.

    Examples
    --------
    >>> round(stoich_afr(), 2)
    15.13
    """
    a = _check_air(air)
    o2 = stoich_o2_mol_per_mol_fuel(n_c, n_h)
    m_fuel = n_c * element_molar_mass_kg_per_mol("C") + n_h * element_molar_mass_kg_per_mol("H")
    return o2 / a["O2"] * air_molar_mass_kg_per_mol(a) / m_fuel


def fuel_atoms(fuel: str = DEFAULT_FUEL) -> tuple[float, float]:
    """(n_c, n_h) of a hydrocarbon species in nasa7.json.

    Parameters
    ----------
    fuel : str
        Species name (default C8H18).

    Returns
    -------
    tuple of float
        (n_c, n_h) [-]; a species with other elements raises ValueError.

    Checked against the species formula.

    Examples
    --------
    >>> fuel_atoms("C8H18")
    (8.0, 18.0)
    """
    comp = species_composition(fuel)
    if set(comp) - {"C", "H"}:
        raise ValueError(f"fuel: {fuel!r}: must be a hydrocarbon CnHm")
    return comp.get("C", 0.0), comp.get("H", 0.0)


def max_phi(n_c: float = 8.0, n_h: float = 18.0) -> float:
    """Richest φ with enough oxygen to burn all carbon to CO, 2(n + m/4)/n (∞ for H2).

    Parameters
    ----------
    n_c, n_h : float
        Atoms per fuel molecule.

    Returns
    -------
    float
        φ_max [-].

    Checked against the oxygen balance of CnHm + (n + m/4)/φ O2 → n CO + ... at the limit.

    Examples
    --------
    >>> max_phi(8.0, 18.0)
    3.125
    """
    o2 = stoich_o2_mol_per_mol_fuel(n_c, n_h)
    return math.inf if n_c == 0.0 else 2.0 * o2 / n_c


def residual_moles_per_mol_fuel(
    phi: float,
    n_c: float = 8.0,
    n_h: float = 18.0,
    k_wgs: float = WGS_K,
    air: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """Frozen complete-combustion products of CnHm + air at φ.

    Lean / stoichiometric (φ <= 1): n CO2 + m/2 H2O + (n + m/4)(1/φ − 1) O2 + N2 + AR.
    Rich (φ > 1): no O2; CO c, CO2 n − c, H2O F + c, H2 E − c from the C, H, O balances, with
    E = 2(n + m/4)(φ − 1)/φ the oxygen-atom deficit and F = 2(n + m/4)/φ − 2n, and the water–gas
    shift K = x_CO x_H2O / (x_CO2 x_H2) = k_wgs (Heywood (1988) convention, UNSOURCED here):
    (K − 1) c² − β c + K n E = 0, β = F + K(n + E), taking the root that vanishes with E in the
    cancellation-free form c = 2KnE / (β + sqrt(β² − 4(K − 1)KnE)). N2 and AR pass through.

    Parameters
    ----------
    phi : float
        Fuel/air equivalence ratio [-], > 0 and below :func:`max_phi`.
    n_c, n_h : float
        Atoms per fuel molecule (default C8H18).
    k_wgs : float
        Water–gas shift constant [-].
    air : mapping, optional
        Mole fractions of O2, N2, AR.

    Returns
    -------
    dict of str to float
        {species: mol per mol fuel} for CO2, H2O, CO, H2, O2, N2, AR.

    Checked against element conservation with the reactants (tests), the WGS ratio equal to
    k_wgs, and continuity at φ = 1.

    Examples
    --------
    >>> n = residual_moles_per_mol_fuel(1.0)
    >>> n["CO2"], n["H2O"], n["O2"]
    (8.0, 9.0, 0.0)
    """
    if not (phi > 0.0 and phi < max_phi(n_c, n_h)):
        raise ValueError(f"phi: {phi}: must be > 0 and < {max_phi(n_c, n_h):.6g} (C to CO limit)")
    if not (k_wgs > 0.0):
        raise ValueError(f"k_wgs: {k_wgs}: must be > 0")
    a_air = _check_air(air)
    o2_st = stoich_o2_mol_per_mol_fuel(n_c, n_h)
    o2 = o2_st / phi
    out = {"CO2": 0.0, "H2O": 0.0, "CO": 0.0, "H2": 0.0, "O2": 0.0}
    if phi <= 1.0:
        out["CO2"] = n_c
        out["H2O"] = 0.5 * n_h
        out["O2"] = o2 - o2_st
    else:
        e_def = 2.0 * o2_st * (phi - 1.0) / phi
        f_ = 2.0 * o2 - 2.0 * n_c
        beta = f_ + k_wgs * (n_c + e_def)
        disc = beta * beta - 4.0 * (k_wgs - 1.0) * k_wgs * n_c * e_def
        co = 2.0 * k_wgs * n_c * e_def / (beta + math.sqrt(disc)) if disc >= 0.0 else -1.0
        if not (beta > 0.0 and 0.0 <= co <= min(n_c, e_def) and f_ + co >= 0.0):
            raise ValueError(f"k_wgs: {k_wgs}: no non-negative rich product set at phi {phi}")
        out["CO2"] = n_c - co
        out["CO"] = co
        out["H2O"] = f_ + co
        out["H2"] = e_def - co
    out["N2"] = o2 * a_air.get("N2", 0.0) / a_air["O2"]
    out["AR"] = o2 * a_air.get("AR", 0.0) / a_air["O2"]
    return out


def frozen_residual_mole_fractions(
    phi: float,
    n_c: float = 8.0,
    n_h: float = 18.0,
    k_wgs: float = WGS_K,
    air: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """Mole fractions of the frozen residual (complete-combustion products) at φ.

    Parameters
    ----------
    phi, n_c, n_h, k_wgs, air
        As :func:`residual_moles_per_mol_fuel`.

    Returns
    -------
    dict of str to float
        {species: x_i} [-], summing to 1. This is also the composition the burned-gas table build
        starts each equilibrium from and the residual of thermo_reference.json.

    Checked against element conservation and the WGS ratio (tests).

    Examples
    --------
    >>> x = frozen_residual_mole_fractions(1.0)
    >>> round(sum(x.values()), 12), round(x["CO2"], 4)
    (1.0, 0.1247)
    """
    n = residual_moles_per_mol_fuel(phi, n_c, n_h, k_wgs, air)
    total = sum(n.values())
    return {k: v / total for k, v in n.items()}


# --------------------------------------------------------------------------------------------
# Frozen mixtures
# --------------------------------------------------------------------------------------------


def _mass_to_mole(y: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, float]:
    n = y / m
    mix = 1.0 / n.sum()
    return n * mix, mix


class GasMixture:
    """Frozen ideal-gas mixture of nasa7.json species with mass-based NASA-7 coefficients.

    ``GasMixture(mass_fractions)`` with a mapping {species: Y_i} (sum 1 within 1e-6; it is
    renormalised). Attributes: ``species`` (tuple), ``y`` and ``x`` (mass / mole fractions,
    arrays in species order), ``molar_mass_kg_per_mol``, ``r_j_per_kg_k`` (R_u/M),
    ``coeffs`` (2, 7) C-contiguous float64 (row 0 for T <= t_mid_k, row 1 above) in units of
    R_mix: cp/R_mix = a1 + a2 T + ..., h/(R_mix T) = ... + a6/T, s0/R_mix = ... + a7, with the
    ideal mixing entropy −Σ x_i ln x_i included in a7 (so s0 is the mixture's entropy at
    P_REF_PA), and ``t_mid_k``. All species here share T_mid = 1000 K; single-range species
    (Ar) carry the same set twice. Species with different T_mid raise ValueError (no refit).

    The Python methods (cp, h, u, s0 and their unit-named forms) sum the species functions;
    the njit kernels ``nasa7_*`` evaluate ``coeffs``. Checked: the two agree to 1e-12 and match
    Cantera's mixture cp, h, u, s (thermo_reference.json) to 1e-6.

    Examples
    --------
    >>> n2 = GasMixture({"N2": 1.0})
    >>> round(float(n2.cp_j_per_kg_k(300.0)), 1), round(float(n2.gamma(300.0)), 3)  # [J/(kg K)]
    (1039.7, 1.4)
    """

    def __init__(self, mass_fractions: Mapping[str, float]):
        items = [(_species(k).name, float(v)) for k, v in mass_fractions.items()]
        merged: dict[str, float] = {}
        for k, v in items:
            if not (v >= 0.0):
                raise ValueError(f"mass_fractions.{k}: {v}: must be >= 0")
            merged[k] = merged.get(k, 0.0) + v
        merged = {k: v for k, v in merged.items() if v > 0.0}
        total = sum(merged.values())
        if not merged or abs(total - 1.0) > 1e-6:
            raise ValueError(f"mass_fractions: sum {total}: must sum to 1 (within 1e-6)")
        self.species: tuple[str, ...] = tuple(merged)
        sps = [_species(k) for k in self.species]
        self.y = np.array([merged[k] / total for k in self.species])
        self._m = np.array([s.molar_mass for s in sps])
        self.x, self.molar_mass_kg_per_mol = _mass_to_mole(self.y, self._m)
        self.r_j_per_kg_k = GAS_CONSTANT_J_PER_MOL_K / self.molar_mass_kg_per_mol
        mids = {s.t_mid for s in sps if not np.array_equal(s.coeffs[0], s.coeffs[1])}
        if len(mids) > 1:
            raise ValueError(f"species: {self.species}: T_mid differ {sorted(mids)}: need one")
        self.t_mid_k = mids.pop() if mids else 1000.0
        c = np.einsum("i,ijk->jk", self.x, np.array([s.coeffs for s in sps]))
        c[:, 6] -= float(np.sum(self.x * np.log(self.x)))
        self.coeffs = np.ascontiguousarray(c, dtype=np.float64)

    @classmethod
    def from_mole_fractions(cls, mole_fractions: Mapping[str, float]) -> GasMixture:
        """Mixture from mole fractions {species: x_i} (sum 1 within 1e-6)."""
        names = list(mole_fractions)
        x = np.array([float(mole_fractions[k]) for k in names])
        if np.any(~(x >= 0.0)) or abs(x.sum() - 1.0) > 1e-6:
            raise ValueError(f"mole_fractions: {dict(mole_fractions)}: each >= 0, sum 1")
        m = np.array([molar_mass_kg_per_mol(k) for k in names])
        y = x * m / np.sum(x * m)
        return cls(dict(zip(names, y, strict=True)))

    @property
    def mass_fractions(self) -> dict[str, float]:
        """{species: Y_i} [-]."""
        return dict(zip(self.species, self.y.tolist(), strict=True))

    @property
    def mole_fractions(self) -> dict[str, float]:
        """{species: x_i} [-]."""
        return dict(zip(self.species, self.x.tolist(), strict=True))

    def _sum(self, fn, t_k) -> np.ndarray:
        t = np.asarray(t_k, dtype=np.float64)
        return sum(
            yi / mi * fn(k, t) for k, yi, mi in zip(self.species, self.y, self._m, strict=True)
        )

    def cp_j_per_kg_k(self, t_k) -> float | np.ndarray:
        """Specific isobaric heat capacity Σ Y_i cp_i/M_i [J/kg/K]; t_k [K] scalar or array."""
        return _out(self._sum(species_cp_j_per_mol_k, t_k), t_k)

    def h_j_per_kg(self, t_k) -> float | np.ndarray:
        """Absolute specific enthalpy Σ Y_i h_i/M_i [J/kg] (NASA datum); t_k [K]."""
        return _out(self._sum(species_h_j_per_mol, t_k), t_k)

    def u_j_per_kg(self, t_k) -> float | np.ndarray:
        """Absolute specific internal energy h − R T [J/kg]; t_k [K]."""
        t = np.asarray(t_k, dtype=np.float64)
        return _out(self._sum(species_h_j_per_mol, t) - self.r_j_per_kg_k * t, t_k)

    def s0_j_per_kg_k(self, t_k) -> float | np.ndarray:
        """Entropy at P_REF_PA with ideal mixing, Σ Y_i s0_i/M_i − R Σ x_i ln x_i [J/kg/K]."""
        mix = -self.r_j_per_kg_k * float(np.sum(self.x * np.log(self.x)))
        return _out(self._sum(species_s0_j_per_mol_k, t_k) + mix, t_k)

    def s_j_per_kg_k(self, t_k, p_pa) -> float | np.ndarray:
        """Absolute specific entropy s0(T) − R ln(p/P_REF_PA) [J/kg/K]; t_k [K], p_pa [Pa]."""
        p = np.asarray(p_pa, dtype=np.float64)
        v = np.asarray(self.s0_j_per_kg_k(t_k)) - self.r_j_per_kg_k * np.log(p / P_REF_PA)
        return float(v) if v.ndim == 0 else v

    def gamma(self, t_k) -> float | np.ndarray:
        """Ratio of specific heats cp/(cp − R) [-] at t_k [K]."""
        cp = np.asarray(self.cp_j_per_kg_k(t_k))
        return _out(cp / (cp - self.r_j_per_kg_k), t_k)

    # Short names (per kg, same as the unit-named methods).
    def cp(self, t_k):
        """Alias of cp_j_per_kg_k [J/kg/K]."""
        return self.cp_j_per_kg_k(t_k)

    def h(self, t_k):
        """Alias of h_j_per_kg [J/kg]."""
        return self.h_j_per_kg(t_k)

    def u(self, t_k):
        """Alias of u_j_per_kg [J/kg]."""
        return self.u_j_per_kg(t_k)

    def s0(self, t_k):
        """Alias of s0_j_per_kg_k [J/kg/K]."""
        return self.s0_j_per_kg_k(t_k)

    def t_from_u_k(self, u_j_per_kg: float, t_guess_k: float = 1000.0) -> float:
        """Temperature [K] with u(T) = u_j_per_kg [J/kg] (kernel ``nasa7_t_from_u``)."""
        return nasa7_t_from_u(self.coeffs, self.t_mid_k, self.r_j_per_kg_k, u_j_per_kg, t_guess_k)

    def t_from_h_k(self, h_j_per_kg: float, t_guess_k: float = 1000.0) -> float:
        """Temperature [K] with h(T) = h_j_per_kg [J/kg] (kernel ``nasa7_t_from_h``)."""
        return nasa7_t_from_h(self.coeffs, self.t_mid_k, self.r_j_per_kg_k, h_j_per_kg, t_guess_k)

    def t_from_s0_k(self, s0_j_per_kg_k: float, t_guess_k: float = 1000.0) -> float:
        """Temperature [K] with s0(T) = s0_j_per_kg_k [J/kg/K] (kernel ``nasa7_t_from_s0``)."""
        return nasa7_t_from_s0(
            self.coeffs, self.t_mid_k, self.r_j_per_kg_k, s0_j_per_kg_k, t_guess_k
        )


def air_mixture(air: Mapping[str, float] | None = None) -> GasMixture:
    """Frozen air as a :class:`GasMixture`.

    Parameters
    ----------
    air : mapping, optional
        Mole fractions of O2, N2, AR (default AIR_MOLE_FRACTIONS).

    Returns
    -------
    GasMixture
        The mixture.

    Checked against R_air = 287.05 J/(kg K) (ISO 2533) within 0.01 % and γ(300 K) = 1.400.

    Examples
    --------
    >>> air = air_mixture()
    >>> round(float(air.r_j_per_kg_k), 2), round(air.gamma(300.0), 3)
    (287.07, 1.4)
    """
    return GasMixture.from_mole_fractions(_check_air(air))


class UnburnedMixture(GasMixture):
    """Unburned cylinder charge: fuel vapour + air + frozen residual, by mass.

    ``UnburnedMixture(phi, x_res, fuel="C8H18")``: phi = fuel/air equivalence ratio of the fresh
    charge [-] (> 0, below the C→CO limit); x_res = residual mass fraction [-] in [0, 1); the
    residual is ``frozen_residual_mole_fractions(phi)`` (same φ, so the charge's elements are those
    of fuel + air at φ and the burned-gas table applies for any x_res). Fresh charge:
    fuel/air mass ratio = phi/stoich_afr. Extra attributes: ``phi``, ``x_res``, ``fuel``,
    ``afr_stoich``, ``fuel_air_ratio``, ``fuel_mass_fraction`` (of the whole charge).
    Checked: mass fractions equal Cantera's ``set_equivalence_ratio`` + residual mix, and cp, h,
    u, s equal Cantera's mixture values (thermo_reference.json), see GasMixture.

    Examples
    --------
    >>> charge = UnburnedMixture(1.0, 0.10)
    >>> round(charge.fuel_mass_fraction, 4), round(float(charge.gamma(300.0)), 3)
    (0.0558, 1.357)
    """

    def __init__(self, phi: float, x_res: float = 0.0, fuel: str = DEFAULT_FUEL):
        n_c, n_h = fuel_atoms(fuel)
        if not (phi > 0.0 and phi < max_phi(n_c, n_h)):
            raise ValueError(f"phi: {phi}: must be > 0 and < {max_phi(n_c, n_h):.6g}")
        if not (0.0 <= x_res < 1.0):
            raise ValueError(f"x_res: {x_res}: residual mass fraction must be in [0, 1)")
        self.phi = float(phi)
        self.x_res = float(x_res)
        self.fuel = _species(fuel).name
        self.afr_stoich = stoich_afr(n_c, n_h)
        self.fuel_air_ratio = self.phi / self.afr_stoich
        y: dict[str, float] = {}

        def add(k: str, v: float) -> None:
            y[k] = y.get(k, 0.0) + v

        fresh = 1.0 - self.x_res
        y_fuel = fresh * self.fuel_air_ratio / (1.0 + self.fuel_air_ratio)
        add(self.fuel, y_fuel)
        for k, v in _air_mass_fractions():
            add(k, (fresh - y_fuel) * v)
        if self.x_res > 0.0:
            for k, v in _residual_mass_fractions(self.phi, n_c, n_h):
                add(k, self.x_res * v)
        self.fuel_mass_fraction = y_fuel
        super().__init__(y)


@cache
def _air_mass_fractions() -> tuple[tuple[str, float], ...]:
    """Default air's mass fractions, computed once (an engine builds thousands of charges)."""
    return tuple(air_mixture().mass_fractions.items())


@cache
def _residual_mass_fractions(phi: float, n_c: float, n_h: float) -> tuple[tuple[str, float], ...]:
    """Mass fractions of `frozen_residual_mole_fractions` (phi, n_c, n_h), computed once per
    mixture (the same numbers as building the GasMixture each time)."""
    res = GasMixture.from_mole_fractions(
        {k: v for k, v in frozen_residual_mole_fractions(phi, n_c, n_h).items() if v > 0})
    return tuple(res.mass_fractions.items())


# --------------------------------------------------------------------------------------------
# NASA-7 scalar kernels (mass based; coeffs from GasMixture.coeffs)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def nasa7_cp_mass(coeffs, t_mid, r, t):
    """cp(T) = r (a1 + a2 T + a3 T² + a4 T³ + a5 T⁴) of a frozen mixture (njit kernel).

    Parameters
    ----------
    coeffs : numpy.ndarray
        (2, 7) float64 NASA-7 coefficients (row 0 for T <= t_mid, row 1 above; Cantera's rule),
        e.g. :attr:`GasMixture.coeffs`.
    t_mid : float
        Switch temperature [K].
    r : float
        Specific gas constant R_mix [J/(kg K)].
    t : float
        Temperature [K].

    Returns
    -------
    float
        cp [J/(kg K)].

    Checked against the species sum Σ Y_i cp_i/M_i (GasMixture.cp_j_per_kg_k) to 1e-12 and
    Cantera's mixture cp.

    Examples
    --------
    >>> air = air_mixture()
    >>> round(nasa7_cp_mass(air.coeffs, air.t_mid_k, air.r_j_per_kg_k, 300.0), 1)
    1004.7
    """
    j = 0 if t <= t_mid else 1
    poly = coeffs[j, 3] + t * coeffs[j, 4]
    poly = coeffs[j, 2] + t * poly
    poly = coeffs[j, 1] + t * poly
    return r * (coeffs[j, 0] + t * poly)


@njit(cache=True)
def nasa7_h_mass(coeffs, t_mid, r, t):
    """Absolute h(T) = r T (a1 + a2 T/2 + ... + a5 T⁴/5 + a6/T) of a frozen mixture.

    Parameters
    ----------
    coeffs, t_mid, r, t
        As :func:`nasa7_cp_mass` (t [K]).

    Returns
    -------
    float
        h [J/kg], NASA datum (elements in their standard state have h = 0 at 298.15 K).

    Checked against the species sum Σ Y_i h_i/M_i to 1e-12 relative and Cantera's mixture h.

    Examples
    --------
    >>> air = air_mixture()
    >>> abs(nasa7_h_mass(air.coeffs, air.t_mid_k, air.r_j_per_kg_k, 298.15)) < 1.0   # [J/kg]
    True
    """
    j = 0 if t <= t_mid else 1
    poly = coeffs[j, 3] * 0.25 + t * coeffs[j, 4] * 0.2
    poly = coeffs[j, 2] / 3.0 + t * poly
    poly = coeffs[j, 1] * 0.5 + t * poly
    poly = coeffs[j, 0] + t * poly
    return r * (t * poly + coeffs[j, 5])


@njit(cache=True)
def nasa7_u_mass(coeffs, t_mid, r, t):
    """Absolute u(T) = h(T) − r T of a frozen ideal-gas mixture.

    Parameters
    ----------
    coeffs, t_mid, r, t
        As :func:`nasa7_cp_mass` (t [K]).

    Returns
    -------
    float
        u [J/kg].

    Checked against the species sum and du/dT = cp − r by finite difference (tests).

    Examples
    --------
    >>> air = air_mixture()
    >>> args = (air.coeffs, air.t_mid_k, air.r_j_per_kg_k)
    >>> round((nasa7_u_mass(*args, 301.0) - nasa7_u_mass(*args, 299.0)) / 2.0)   # cv [J/(kg K)]
    718
    """
    return nasa7_h_mass(coeffs, t_mid, r, t) - r * t


@njit(cache=True)
def nasa7_s0_mass(coeffs, t_mid, r, t):
    """s0(T) = r (a1 ln T + a2 T + a3 T²/2 + a4 T³/3 + a5 T⁴/4 + a7) at P_REF_PA.

    With :attr:`GasMixture.coeffs`, a7 includes the ideal mixing entropy.

    Parameters
    ----------
    coeffs, t_mid, r, t
        As :func:`nasa7_cp_mass` (t [K]).

    Returns
    -------
    float
        s0 [J/(kg K)].

    Checked against GasMixture.s0_j_per_kg_k to 1e-12 and Cantera's mixture entropy at
    101325 Pa to 1e-6.

    Examples
    --------
    >>> air = air_mixture()
    >>> round(nasa7_s0_mass(air.coeffs, air.t_mid_k, air.r_j_per_kg_k, 300.0))
    6870
    """
    j = 0 if t <= t_mid else 1
    poly = coeffs[j, 3] / 3.0 + t * coeffs[j, 4] * 0.25
    poly = coeffs[j, 2] * 0.5 + t * poly
    poly = coeffs[j, 1] + t * poly
    return r * (coeffs[j, 0] * math.log(t) + t * poly + coeffs[j, 6])


@njit(cache=True)
def _nasa7_invert(coeffs, t_mid, r, target, t_guess, kind):
    # kind 0: u(T) (slope cp − r), 1: h(T) (slope cp), 2: s0(T) (slope cp/T). All increasing.
    lo = _T_LO_K
    hi = _T_HI_K
    t = t_guess
    if not (t > lo and t < hi):
        t = 1000.0
    for _ in range(100):
        cp = nasa7_cp_mass(coeffs, t_mid, r, t)
        if kind == 0:
            f = nasa7_u_mass(coeffs, t_mid, r, t) - target
            slope = cp - r
        elif kind == 1:
            f = nasa7_h_mass(coeffs, t_mid, r, t) - target
            slope = cp
        else:
            f = nasa7_s0_mass(coeffs, t_mid, r, t) - target
            slope = cp / t
        if f > 0.0:
            hi = t
        else:
            lo = t
        if slope > 0.0:
            tn = t - f / slope
        else:
            tn = 0.5 * (lo + hi)
        if not (tn > lo and tn < hi):
            tn = 0.5 * (lo + hi)
        if abs(tn - t) <= 1e-10 * t:
            return tn
        t = tn
    return t


@njit(cache=True)
def nasa7_t_from_u(coeffs, t_mid, r, u, t_guess):
    """Temperature with u(T) = u: Newton on :func:`nasa7_u_mass`, bracketed in 100–6000 K.

    Falls back to bisection when a Newton step leaves the current bracket; converges to 1e-10
    relative. A target outside [u(100 K), u(6000 K)] returns the nearer bound.

    Parameters
    ----------
    coeffs, t_mid, r
        As :func:`nasa7_cp_mass`.
    u : float
        Target specific internal energy [J/kg].
    t_guess : float
        Start [K] (replaced by 1000 K outside the bracket).

    Returns
    -------
    float
        T [K].

    Checked against the forward function: it inverts nasa7_u_mass (tests).

    Examples
    --------
    >>> air = air_mixture()
    >>> args = (air.coeffs, air.t_mid_k, air.r_j_per_kg_k)
    >>> round(nasa7_t_from_u(*args, nasa7_u_mass(*args, 800.0), 1000.0), 6)
    800.0
    """
    return _nasa7_invert(coeffs, t_mid, r, u, t_guess, 0)


@njit(cache=True)
def nasa7_t_from_h(coeffs, t_mid, r, h, t_guess):
    """Temperature with h(T) = h; same method and guards as :func:`nasa7_t_from_u`.

    Parameters
    ----------
    coeffs, t_mid, r
        As :func:`nasa7_cp_mass`.
    h : float
        Target specific enthalpy [J/kg].
    t_guess : float
        Start [K].

    Returns
    -------
    float
        T [K].

    Checked against the forward function: it inverts nasa7_h_mass (tests).

    Examples
    --------
    >>> air = air_mixture()
    >>> args = (air.coeffs, air.t_mid_k, air.r_j_per_kg_k)
    >>> round(nasa7_t_from_h(*args, nasa7_h_mass(*args, 800.0), 1000.0), 6)
    800.0
    """
    return _nasa7_invert(coeffs, t_mid, r, h, t_guess, 1)


@njit(cache=True)
def nasa7_t_from_s0(coeffs, t_mid, r, s0, t_guess):
    """Temperature with s0(T) = s0; same method and guards as :func:`nasa7_t_from_u`.

    For an isentropic change of a frozen mixture from (T1, p1) to p2 use
    s0 = s0(T1) + r ln(p2/p1).

    Parameters
    ----------
    coeffs, t_mid, r
        As :func:`nasa7_cp_mass`.
    s0 : float
        Target standard entropy [J/(kg K)].
    t_guess : float
        Start [K].

    Returns
    -------
    float
        T [K].

    Checked against the forward function: it inverts nasa7_s0_mass (tests).

    Examples
    --------
    >>> import math
    >>> air = air_mixture()
    >>> args = (air.coeffs, air.t_mid_k, air.r_j_per_kg_k)
    >>> s0 = nasa7_s0_mass(*args, 300.0) + air.r_j_per_kg_k * math.log(10.0)  # compress 10:1
    >>> round(nasa7_t_from_s0(*args, s0, 500.0))                              # isentropic T2 [K]
    574
    """
    return _nasa7_invert(coeffs, t_mid, r, s0, t_guess, 2)


# --------------------------------------------------------------------------------------------
# Equilibrium burned-gas table
# --------------------------------------------------------------------------------------------

#: Property indices along the first axis of BurnedSlice.data.
IU = 0  # specific internal energy u [J/kg] (absolute)
IR = 1  # specific gas constant R [J/kg/K]
IS = 2  # specific entropy s(T, p) [J/kg/K] (absolute, incl. mixing)
ILNX_O = 3  # ln x_O (burned_props returns x_O)
ILNX_OH = 4  # ln x_OH (burned_props returns x_OH)
ILNX_H = 5  # ln x_H (burned_props returns x_H)
ILNX_NO = 6  # ln x_NO (burned_props returns x_NO)
IX_N2 = 7  # x_N2
IX_O2 = 8  # x_O2
N_PROP = 9
#: Names of the stored arrays in burned_equilibrium.npz, in index order.
PROP_NAMES = (
    "u_j_per_kg",
    "r_j_per_kg_k",
    "s_j_per_kg_k",
    "lnx_O",
    "lnx_OH",
    "lnx_H",
    "lnx_NO",
    "x_N2",
    "x_O2",
)


@njit(cache=True)
def _cell_t(t_k, t0, dt, nt):
    # Cell index clipped to [0, nt-2]; the fraction is NOT clipped (linear extrapolation).
    ft = (t_k - t0) / dt
    if ft >= 0.0 and ft < nt - 1.0:
        i = int(ft)
    elif ft >= nt - 1.0:
        i = nt - 2
    else:
        i = 0
    return i, ft - i  # a NaN temperature takes cell 0 and propagates as NaN


@njit(cache=True)
def _cell_p(p_pa, lnp0, dlnp, np_):
    # ln p clamped into the grid (properties held at the edge value outside).
    if p_pa > 0.0:
        fp = (math.log(p_pa) - lnp0) / dlnp
    else:
        fp = 0.0
    if not (fp > 0.0):
        fp = 0.0
    elif fp > np_ - 1.0:
        fp = np_ - 1.0
    j = int(fp)
    if j > np_ - 2:
        j = np_ - 2
    return j, fp - j


@njit(cache=True)
def burned_u_r(data, t0, dt, nt, lnp0, dlnp, np_, t_k, p_pa):
    """Equilibrium burned gas u, R and their T-slopes at (T, p), from a :class:`BurnedSlice`.

    Bilinear in (T, ln p); du/dT and dR/dT are the slopes of the T cell (at fixed p). Outside
    the grid T is extrapolated linearly from the edge cell (u stays strictly increasing, so
    Newton inversions keep a slope) and ln p is clamped to the edge. No allocation.

    Parameters
    ----------
    data, t0, dt, nt, lnp0, dlnp, np_
        ``BurnedSlice.args``: data (N_PROP, nt, np_) and grid T = t0 + i dt [K],
        ln p = lnp0 + j dlnp [ln Pa] (nt, np_ ints).
    t_k : float
        Temperature [K].
    p_pa : float
        Pressure [Pa].

    Returns
    -------
    tuple of float
        (u [J/kg], R [J/(kg K)], du/dT [J/(kg K)], dR/dT [J/(kg K²)]).

    Checked against Cantera's TP equilibrium at off-grid points, and through the Newton
    inversions against Cantera's HP flame temperature and UV end states
    (thermo_reference.json).

    Examples
    --------
    >>> sl = BurnedGasTable.load().at_phi(1.0)
    >>> u, r, dudt, drdt = burned_u_r(*sl.args, 2500.0, 5e6)
    >>> round(r, 1)                   # R of the dissociating products [J/(kg K)]
    291.5
    """
    i, wt = _cell_t(t_k, t0, dt, nt)
    j, wp = _cell_p(p_pa, lnp0, dlnp, np_)
    u0 = data[IU, i, j] + wp * (data[IU, i, j + 1] - data[IU, i, j])
    u1 = data[IU, i + 1, j] + wp * (data[IU, i + 1, j + 1] - data[IU, i + 1, j])
    r0 = data[IR, i, j] + wp * (data[IR, i, j + 1] - data[IR, i, j])
    r1 = data[IR, i + 1, j] + wp * (data[IR, i + 1, j + 1] - data[IR, i + 1, j])
    return u0 + wt * (u1 - u0), r0 + wt * (r1 - r0), (u1 - u0) / dt, (r1 - r0) / dt


@njit(cache=True)
def burned_props(data, t0, dt, nt, lnp0, dlnp, np_, t_k, p_pa, out):
    """Fill ``out[N_PROP]`` with every burned-gas property at (T, p).

    Same interpolation and extrapolation as :func:`burned_u_r`. No allocation.

    Parameters
    ----------
    data, t0, dt, nt, lnp0, dlnp, np_
        ``BurnedSlice.args``.
    t_k : float
        Temperature [K].
    p_pa : float
        Pressure [Pa].
    out : numpy.ndarray
        (N_PROP,) float64, filled in place: out[IU] u [J/kg], out[IR] R [J/(kg K)], out[IS]
        s [J/(kg K)], out[ILNX_O], out[ILNX_OH], out[ILNX_H], out[ILNX_NO] the mole fractions
        x_O, x_OH, x_H, x_NO [-] (ln x interpolated, then exponentiated; 1e-30 floor from the
        table), out[IX_N2], out[IX_O2] x_N2, x_O2 [-] (clipped to [0, 1]).

    Returns
    -------
    None

    Checked against Cantera's TP equilibrium at off-grid points and x_NO at the HP flame state.

    Examples
    --------
    >>> import numpy as np
    >>> sl = BurnedGasTable.load().at_phi(1.0)
    >>> out = np.empty(N_PROP)
    >>> burned_props(*sl.args, 2500.0, 5e6, out)
    >>> round(float(out[ILNX_NO]) * 1e3, 2)   # equilibrium x_NO [1e-3]
    2.94
    """
    i, wt = _cell_t(t_k, t0, dt, nt)
    j, wp = _cell_p(p_pa, lnp0, dlnp, np_)
    for k in range(data.shape[0]):
        v0 = data[k, i, j] + wp * (data[k, i, j + 1] - data[k, i, j])
        v1 = data[k, i + 1, j] + wp * (data[k, i + 1, j + 1] - data[k, i + 1, j])
        v = v0 + wt * (v1 - v0)
        if k >= ILNX_O and k <= ILNX_NO:
            v = math.exp(v)
        elif k >= IX_N2:
            if v < 0.0:
                v = 0.0
            elif v > 1.0:
                v = 1.0
        out[k] = v


@njit(cache=True)
def burned_t_from_u(data, t0, dt, nt, lnp0, dlnp, np_, u, p_pa, t_guess):
    """Temperature of equilibrium burned gas with u(T, p) = u at p.

    Newton on the piecewise-linear u(T) of :func:`burned_u_r`, bracketed in 100–6000 K with
    bisection fall-back; converges to 1e-10 relative (exact on the interpolant).

    Parameters
    ----------
    data, t0, dt, nt, lnp0, dlnp, np_
        ``BurnedSlice.args``.
    u : float
        Target specific internal energy [J/kg].
    p_pa : float
        Pressure [Pa].
    t_guess : float
        Start [K].

    Returns
    -------
    float
        T [K].

    Checked against the forward function (it inverts burned_u_r, tests); used for the UV end
    states compared with Cantera.

    Examples
    --------
    >>> sl = BurnedGasTable.load().at_phi(1.0)
    >>> u = burned_u_r(*sl.args, 2500.0, 5e6)[0]
    >>> round(burned_t_from_u(*sl.args, u, 5e6, 2000.0), 3)
    2500.0
    """
    lo = _T_LO_K
    hi = _T_HI_K
    t = t_guess
    if not (t > lo and t < hi):
        t = 2000.0
    for _ in range(100):
        uu, _r, du, _dr = burned_u_r(data, t0, dt, nt, lnp0, dlnp, np_, t, p_pa)
        f = uu - u
        if f > 0.0:
            hi = t
        else:
            lo = t
        tn = t - f / du if du > 0.0 else 0.5 * (lo + hi)
        if not (tn > lo and tn < hi):
            tn = 0.5 * (lo + hi)
        if abs(tn - t) <= 1e-10 * t:
            return tn
        t = tn
    return t


@njit(cache=True)
def burned_t_from_h(data, t0, dt, nt, lnp0, dlnp, np_, h, p_pa, t_guess):
    """Temperature of equilibrium burned gas with h = u + R T = h at p.

    Newton with slope du/dT + R + T dR/dT, guards as :func:`burned_t_from_u`.

    Parameters
    ----------
    data, t0, dt, nt, lnp0, dlnp, np_
        ``BurnedSlice.args``.
    h : float
        Target specific enthalpy [J/kg].
    p_pa : float
        Pressure [Pa].
    t_guess : float
        Start [K].

    Returns
    -------
    float
        T [K].

    Checked against Cantera's HP adiabatic flame temperature (thermo_reference.json; 2271 K in
    docs/physics.md §5.3).

    Examples
    --------
    >>> sl = BurnedGasTable.load().at_phi(1.0)
    >>> u, r, _, _ = burned_u_r(*sl.args, 2500.0, 5e6)
    >>> round(burned_t_from_h(*sl.args, u + r * 2500.0, 5e6, 2000.0), 3)
    2500.0
    """
    lo = _T_LO_K
    hi = _T_HI_K
    t = t_guess
    if not (t > lo and t < hi):
        t = 2000.0
    for _ in range(100):
        uu, r, du, dr = burned_u_r(data, t0, dt, nt, lnp0, dlnp, np_, t, p_pa)
        f = uu + r * t - h
        slope = du + r + t * dr
        if f > 0.0:
            hi = t
        else:
            lo = t
        tn = t - f / slope if slope > 0.0 else 0.5 * (lo + hi)
        if not (tn > lo and tn < hi):
            tn = 0.5 * (lo + hi)
        if abs(tn - t) <= 1e-10 * t:
            return tn
        t = tn
    return t


@njit(cache=True)
def burned_t_p_from_u_v(data, t0, dt, nt, lnp0, dlnp, np_, u, v, t_guess):
    """(T, p) of equilibrium burned gas with internal energy u and specific volume v.

    Solves u(T, p) = u together with p = R(T, p) T / v: Newton in T at the current p, p updated
    from the state equation each step (u depends only weakly on p); guards as
    :func:`burned_t_from_u`. Converges to 1e-10 relative in T and p.

    Parameters
    ----------
    data, t0, dt, nt, lnp0, dlnp, np_
        ``BurnedSlice.args``.
    u : float
        Specific internal energy [J/kg].
    v : float
        Specific volume [m³/kg].
    t_guess : float
        Start [K].

    Returns
    -------
    tuple of float
        (T [K], p [Pa]).

    Checked against Cantera's UV equilibrium end states (thermo_reference.json).

    Examples
    --------
    >>> sl = BurnedGasTable.load().at_phi(1.0)
    >>> u, r, _, _ = burned_u_r(*sl.args, 2500.0, 5e6)
    >>> t, p = burned_t_p_from_u_v(*sl.args, u, r * 2500.0 / 5e6, 2000.0)
    >>> round(t, 3), round(p / 1e6, 6)     # [K], [MPa]
    (2500.0, 5.0)
    """
    lo = _T_LO_K
    hi = _T_HI_K
    t = t_guess
    if not (t > lo and t < hi):
        t = 2000.0
    r = burned_u_r(data, t0, dt, nt, lnp0, dlnp, np_, t, 1.0e5)[1]
    p = r * t / v
    for _ in range(200):
        uu, r, du, _dr = burned_u_r(data, t0, dt, nt, lnp0, dlnp, np_, t, p)
        f = uu - u
        if f > 0.0:
            hi = t
        else:
            lo = t
        tn = t - f / du if du > 0.0 else 0.5 * (lo + hi)
        if not (tn > lo and tn < hi):
            tn = 0.5 * (lo + hi)
        pn = r * tn / v
        if abs(tn - t) <= 1e-10 * t and abs(pn - p) <= 1e-10 * p:
            return tn, pn
        t = tn
        p = pn
    return t, p


@njit(cache=True)
def _burned_props_many(data, t0, dt, nt, lnp0, dlnp, np_, t_k, p_pa, out):
    tmp = np.empty(data.shape[0])
    for n in range(t_k.size):
        burned_props(data, t0, dt, nt, lnp0, dlnp, np_, t_k[n], p_pa[n], tmp)
        for k in range(data.shape[0]):
            out[k, n] = tmp[k]


class BurnedSlice:
    """Equilibrium burned-gas table at one φ, laid out for the njit kernels.

    Attributes: ``phi`` [-], ``data`` C-contiguous float64 (N_PROP, n_t, n_p) in PROP_NAMES order
    (ln x for O, OH, H, NO), ``t0_k``, ``dt_k`` [K], ``n_t``, ``lnp0`` [ln Pa], ``dlnp``, ``n_p``,
    and ``args`` = (data, t0_k, dt_k, n_t, lnp0, dlnp, n_p), the first seven arguments of every
    ``burned_*`` kernel. The methods are Python conveniences around those kernels.
    Checked: see :func:`burned_u_r`.

    Examples
    --------
    >>> sl = BurnedGasTable.load().at_phi(1.0)
    >>> sl.t_max_k, round(sl.p_min_pa), round(sl.p_max_pa / 1e5)   # [K], [Pa], [bar]
    (3600.0, 5000, 300)
    """

    def __init__(self, phi, data, t0_k, dt_k, lnp0, dlnp):
        self.phi = float(phi)
        self.data = np.ascontiguousarray(data, dtype=np.float64)
        self.t0_k = float(t0_k)
        self.dt_k = float(dt_k)
        self.n_t = int(self.data.shape[1])
        self.lnp0 = float(lnp0)
        self.dlnp = float(dlnp)
        self.n_p = int(self.data.shape[2])
        self.args = (self.data, self.t0_k, self.dt_k, self.n_t, self.lnp0, self.dlnp, self.n_p)

    @property
    def t_max_k(self) -> float:
        """Highest grid temperature [K]."""
        return self.t0_k + (self.n_t - 1) * self.dt_k

    @property
    def p_min_pa(self) -> float:
        """Lowest grid pressure [Pa]."""
        return math.exp(self.lnp0)

    @property
    def p_max_pa(self) -> float:
        """Highest grid pressure [Pa]."""
        return math.exp(self.lnp0 + (self.n_p - 1) * self.dlnp)

    def u_r(self, t_k: float, p_pa: float) -> tuple[float, float, float, float]:
        """(u [J/kg], R [J/kg/K], du/dT [J/kg/K], dR/dT [J/kg/K²]) at t_k [K], p_pa [Pa]."""
        return burned_u_r(*self.args, float(t_k), float(p_pa))

    def props(self, t_k, p_pa) -> dict[str, float | np.ndarray]:
        """All properties at t_k [K], p_pa [Pa] (scalars or broadcastable arrays).

        Keys: u_j_per_kg, r_j_per_kg_k, s_j_per_kg_k, x_O, x_OH, x_H, x_NO, x_N2, x_O2.
        """
        t, p = np.broadcast_arrays(
            np.asarray(t_k, dtype=np.float64), np.asarray(p_pa, dtype=np.float64)
        )
        out = np.empty((N_PROP, t.size))
        _burned_props_many(
            *self.args, np.ascontiguousarray(t.ravel()), np.ascontiguousarray(p.ravel()), out
        )
        names = [n.replace("lnx_", "x_") for n in PROP_NAMES]
        if t.ndim == 0:
            return {k: float(out[i, 0]) for i, k in enumerate(names)}
        return {k: out[i].reshape(t.shape) for i, k in enumerate(names)}

    def t_from_u_k(self, u_j_per_kg: float, p_pa: float, t_guess_k: float = 2000.0) -> float:
        """Temperature [K] with u(T, p) = u_j_per_kg [J/kg] (kernel burned_t_from_u)."""
        return burned_t_from_u(*self.args, float(u_j_per_kg), float(p_pa), float(t_guess_k))

    def t_from_h_k(self, h_j_per_kg: float, p_pa: float, t_guess_k: float = 2000.0) -> float:
        """Temperature [K] with h(T, p) = h_j_per_kg [J/kg] (kernel burned_t_from_h)."""
        return burned_t_from_h(*self.args, float(h_j_per_kg), float(p_pa), float(t_guess_k))

    def t_p_from_u_v(
        self, u_j_per_kg: float, v_m3_per_kg: float, t_guess_k: float = 2000.0
    ) -> tuple[float, float]:
        """(T [K], p [Pa]) with u = u_j_per_kg [J/kg], v = v_m3_per_kg [m³/kg]."""
        return burned_t_p_from_u_v(
            *self.args, float(u_j_per_kg), float(v_m3_per_kg), float(t_guess_k)
        )


def _uniform_step(name: str, grid: np.ndarray) -> float:
    d = np.diff(grid)
    if grid.ndim != 1 or grid.size < 2 or not np.allclose(d, d[0], rtol=1e-9, atol=0.0):
        raise ValueError(f"burned_equilibrium.npz: {name}: grid must be uniform")
    return float((grid[-1] - grid[0]) / (grid.size - 1))


class BurnedGasTable:
    """Chemical-equilibrium burned gas of iso-octane–air (data/burned_equilibrium.npz).

    Built by scripts/build_thermo_tables.py with Cantera ``equilibrate('TP')`` over N2, O2, AR,
    CO2, H2O, CO, H2, OH, H, O, N, NO, NO2, N2O, HO2 at the element composition of fuel + air at
    φ (AIR_MOLE_FRACTIONS). Attributes: ``phi`` (n_phi,), ``t_k`` (n_t,) [K], ``lnp`` (n_p,)
    [ln Pa], ``p_pa`` [Pa], ``data`` (n_phi, N_PROP, n_t, n_p), ``metadata`` (dict).
    Grids (bundled file): φ 0.6–1.5 by 0.05, T 200–3600 K by 50 K, p 0.05–300 bar, 30 points
    uniform in ln p. ``load()`` is cached. Checked: see burned_u_r.

    Examples
    --------
    >>> table = BurnedGasTable.load()
    >>> float(table.phi[0]), float(table.phi[-1]), float(table.t_k[-1])
    (0.6, 1.5, 3600.0)
    """

    def __init__(self, phi, t_k, lnp, data, metadata: dict):
        self.phi = np.asarray(phi, dtype=np.float64)
        self.t_k = np.asarray(t_k, dtype=np.float64)
        self.lnp = np.asarray(lnp, dtype=np.float64)
        self.p_pa = np.exp(self.lnp)
        self.data = np.asarray(data, dtype=np.float64)
        self.metadata = metadata
        self.dt_k = _uniform_step("t_k", self.t_k)
        self.dlnp = _uniform_step("lnp", self.lnp)
        if self.phi.ndim != 1 or np.any(np.diff(self.phi) <= 0.0):
            raise ValueError("burned_equilibrium.npz: phi: grid must be increasing")
        want = (self.phi.size, N_PROP, self.t_k.size, self.lnp.size)
        if self.data.shape != want:
            raise ValueError(f"burned_equilibrium.npz: data shape {self.data.shape}: need {want}")

    @classmethod
    def load(cls) -> BurnedGasTable:
        """The bundled table (cached; reread after set_data_dir)."""
        return _load_table()

    def at_phi(self, phi: float) -> BurnedSlice:
        """Slice at φ [-], linear between the two neighbouring φ nodes (exact on a node).

        phi must lie within the table's φ range (0.6–1.5 for the bundled table).
        """
        g = self.phi
        if not (g[0] - 1e-12 <= phi <= g[-1] + 1e-12):
            raise ValueError(f"phi: {phi}: must be within the table range [{g[0]:g}, {g[-1]:g}]")
        k = int(np.searchsorted(g, phi, side="right")) - 1
        k = min(max(k, 0), g.size - 2)
        w = (phi - g[k]) / (g[k + 1] - g[k])
        if abs(w) < 1e-9:
            d = self.data[k]
        elif abs(w - 1.0) < 1e-9:
            d = self.data[k + 1]
        else:
            d = (1.0 - w) * self.data[k] + w * self.data[k + 1]
        return BurnedSlice(phi, d, self.t_k[0], self.dt_k, self.lnp[0], self.dlnp)


@cache
def _load_table() -> BurnedGasTable:
    path = _data_dir / "burned_equilibrium.npz"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run `make tables`")
    with np.load(path, allow_pickle=False) as z:
        data = np.stack([z[name] for name in PROP_NAMES], axis=1)
        table = BurnedGasTable(z["phi"], z["t_k"], z["lnp"], data, json.loads(str(z["metadata"])))
    return table


# --------------------------------------------------------------------------------------------
# Python-level conveniences
# --------------------------------------------------------------------------------------------


def _check_state(name: str, value: float) -> None:
    if not (value > 0.0 and math.isfinite(value)):
        raise ValueError(f"{name}: {value}: must be a finite number > 0")


def adiabatic_flame_temperature_hp_k(phi: float, x_res: float, t_u_k: float, p_pa: float) -> float:
    """Constant-pressure adiabatic flame temperature of a charge, equilibrium products.

    h_b(T_ad, p) = h_u(t_u_k) with h_u from :class:`UnburnedMixture` (NASA-7) and h_b from the
    burned table (:func:`burned_t_from_h`).

    Parameters
    ----------
    phi : float
        Fuel/air equivalence ratio [-] (within the table, 0.6–1.5).
    x_res : float
        Residual mass fraction [-].
    t_u_k : float
        Unburned temperature [K].
    p_pa : float
        Pressure [Pa].

    Returns
    -------
    float
        T_ad [K].

    Checked against Cantera's equilibrate('HP') (thermo_reference.json, within 10 K) and
    docs/physics.md §5.3: 2271 K for stoichiometric iso-octane–air at 298.15 K, 1 atm.

    Examples
    --------
    >>> round(adiabatic_flame_temperature_hp_k(1.0, 0.0, 298.15, 101325.0))
    2271
    """
    _check_state("t_u_k", t_u_k)
    _check_state("p_pa", p_pa)
    mix = UnburnedMixture(phi, x_res)
    sl = BurnedGasTable.load().at_phi(phi)
    return sl.t_from_h_k(float(mix.h_j_per_kg(t_u_k)), p_pa, 2200.0)


def equilibrium_uv_state(
    phi: float, x_res: float, t0_k: float, p0_pa: float
) -> tuple[float, float]:
    """Constant-volume adiabatic combustion end state in chemical equilibrium.

    u_b(T, p) = u_u(t0_k) at the unburned specific volume v = R t0_k / p0_pa
    (:func:`burned_t_p_from_u_v`).

    Parameters
    ----------
    phi : float
        Fuel/air equivalence ratio [-].
    x_res : float
        Residual mass fraction [-].
    t0_k : float
        Unburned temperature [K].
    p0_pa : float
        Unburned pressure [Pa].

    Returns
    -------
    tuple of float
        (T [K], p [Pa]).

    Checked against Cantera's equilibrate('UV') (thermo_reference.json: within 10 K and 0.5 %).

    Examples
    --------
    >>> t, p = equilibrium_uv_state(1.0, 0.0, 600.0, 1e6)
    >>> 2700.0 < t < 3000.0 and 4e6 < p < 6e6
    True
    """
    _check_state("t0_k", t0_k)
    _check_state("p0_pa", p0_pa)
    mix = UnburnedMixture(phi, x_res)
    sl = BurnedGasTable.load().at_phi(phi)
    v = mix.r_j_per_kg_k * t0_k / p0_pa
    return sl.t_p_from_u_v(float(mix.u_j_per_kg(t0_k)), v, 2800.0)
