"""Export of the set-point maps to the ECU calibration exchange formats, and readers for them.

* **DCM 2.0** (ETAS/DAMOS "Konservierungsformat"): ``KONSERVIERUNG_FORMAT 2.0``, a
  ``FUNKTIONEN`` block, one ``KENNFELD <label> <nx> <ny>`` per map with ``LANGNAME``,
  ``FUNKTION``, ``EINHEIT_X/Y/W``, the ``ST/X`` breakpoints and, per Y breakpoint, one ``ST/Y``
  line followed by the ``WERT`` values of that row (X runs fastest); ``ST/X`` and ``WERT``
  rows wrap after ``values_per_line`` values.
* **ASAM CDF 2.0** (CDFX, MSRSW XML): one ``SW-INSTANCE`` of category ``MAP`` per map, values
  as one ``VG`` per Y breakpoint in ``SW-VALUES-PHYS``, both axes as ``STD_AXIS``
  ``SW-AXIS-CONT`` (X first).
* **CSV**: one row per calibrated cell (``rpm``, ``bmep_kpa`` and one column per map label).

X = engine speed [rev/min], Y = BMEP [kPa]. Label names, long names and units come from a
small TOML file (``enginecal/calibration/data/labels.toml``, overridable key by key with a
user file). Cells without a calibrated set point — above full load, or outside the networks'
validity domain — are never extrapolated: DCM and CDFX write the ``above_full_load`` marker
there (``nan`` by default, or a number) and the ``valid`` map (1/0) marks them; CSV leaves
them out. Files are written atomically (:mod:`enginecal.io`).

:func:`read_dcm` and :func:`read_cdfx` read KENNFELD / MAP objects back (round-trip tests;
the tests also read our DCM with the independent ``dcmreader`` package).
"""

from __future__ import annotations

import math
import os
import re
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from enginecal.errors import bad

__all__ = ["EXPORT_FORMATS", "MapData", "cdfx_text", "dcm_text", "export_maps",
           "load_labels", "maps_for_export", "read_cdfx", "read_dcm"]

EXPORT_FORMATS: tuple[str, ...] = ("dcm", "cdfx", "csv")
MAP_KEYS: tuple[str, ...] = ("cmv", "icl_atdc", "ecl_btdc", "spark_btdc", "bsfc_g_per_kwh",
                             "cov_imep_pct", "valid")
"""Maps that can be exported (``[maps.<key>]`` in the labels TOML)."""

_LABEL_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\[\]]*$")
_DTD = ('<!DOCTYPE MSRSW PUBLIC "-//ASAM//DTD CALIBRATION DATA FORMAT:V2.0.0:LAI:IAI:XML:'
        'CDF200.XSD//EN" "cdf_v2.0.0.sl.dtd">')


@dataclass
class MapData:
    """One map: label, texts, axes and values ``(len(y), len(x))`` (X runs fastest)."""

    label: str
    langname: str
    unit_x: str
    unit_y: str
    unit_w: str
    x: np.ndarray
    y: np.ndarray
    values: np.ndarray


# =============================================================================================
# Labels
# =============================================================================================


def _default_labels_text() -> str:
    return resources.files("enginecal.calibration").joinpath("data/labels.toml").read_text(
        encoding="utf-8")


def load_labels(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """The bundled labels, overridden key by key by the TOML file ``path`` (if given).

    Checked: map keys among :data:`MAP_KEYS`, labels are DCM identifiers and distinct,
    ``above_full_load`` is ``"nan"`` or a number, ``values_per_line`` ≥ 1, ``digits`` 6–17.
    """
    labels = tomllib.loads(_default_labels_text())
    if path is not None:
        from enginecal.io import check_input_file

        p = check_input_file(path, "--labels")
        try:
            user = tomllib.loads(p.read_text(encoding="utf-8-sig"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise bad("--labels", repr(str(p)), f"not valid TOML ({str(exc).splitlines()[0]})"
                      ) from None
        for sect in user:
            if sect not in ("export", "axes", "maps"):
                raise bad("--labels", f"section [{sect}]", "allowed: [export], [axes.*], "
                          "[maps.*]")
            if not isinstance(user[sect], dict):
                raise bad("--labels", f"{sect} = {user[sect]!r}", "a table")
            for key, val in user[sect].items():
                if sect == "export":
                    if key not in labels["export"]:
                        raise bad("--labels", f"export.{key}",
                                  "allowed: " + ", ".join(labels["export"]))
                    labels["export"][key] = val
                    continue
                allowed = MAP_KEYS if sect == "maps" else ("rpm", "bmep_kpa")
                if key not in allowed or not isinstance(val, dict):
                    raise bad("--labels", f"{sect}.{key}", "allowed: " + ", ".join(
                        f"[{sect}.{a}]" for a in allowed))
                base = labels[sect].setdefault(key, {})
                for k2, v2 in val.items():
                    ok_keys = ("label", "langname", "unit", "export") if sect == "maps" \
                        else ("unit",)
                    if k2 not in ok_keys:
                        raise bad("--labels", f"{sect}.{key}.{k2}",
                                  "allowed: " + ", ".join(ok_keys))
                    base[k2] = v2
    _check_labels(labels)
    return labels


def _check_labels(labels: dict[str, Any]) -> None:
    seen: dict[str, str] = {}
    for key, m in labels["maps"].items():
        lab = m.get("label")
        if not isinstance(lab, str) or not _LABEL_RE.match(lab):
            raise bad(f"labels.maps.{key}.label", repr(lab),
                      "a DCM name: letters, digits, _ . [ ] (not starting with a digit)")
        if lab in seen:
            raise bad(f"labels.maps.{key}.label", repr(lab), f"already used by maps.{seen[lab]}")
        seen[lab] = key
        for k in ("langname", "unit"):
            if not isinstance(m.get(k, ""), str):
                raise bad(f"labels.maps.{key}.{k}", repr(m.get(k)), "a text")
        if not isinstance(m.get("export", True), bool):
            raise bad(f"labels.maps.{key}.export", repr(m.get("export")), "true or false")
    ex = labels["export"]
    marker = ex.get("above_full_load")
    if not (marker == "nan" or (isinstance(marker, int | float) and not isinstance(marker, bool)
                                and math.isfinite(marker))):
        raise bad("labels.export.above_full_load", repr(marker), '"nan" or a finite number')
    vpl = ex.get("values_per_line")
    if not (isinstance(vpl, int) and not isinstance(vpl, bool) and 1 <= vpl <= 1000):
        raise bad("labels.export.values_per_line", repr(vpl), "an integer 1..1000")
    dg = ex.get("digits")
    if not (isinstance(dg, int) and not isinstance(dg, bool) and 6 <= dg <= 17):
        raise bad("labels.export.digits", repr(dg), "an integer 6..17")
    if not isinstance(ex.get("function"), str) or (ex["function"] and not _LABEL_RE.match(
            ex["function"])):
        raise bad("labels.export.function", repr(ex.get("function")), "a DCM name or \"\"")


# =============================================================================================
# Table → maps
# =============================================================================================


def _pick_objective(table: dict[str, np.ndarray], objective: str | None) -> str:
    objs = sorted(set(np.asarray(table["objective"]).astype(str)))
    if objective is None:
        if not objs:
            raise bad("maps", "no rows", "a maps table with at least one cell")
        return "fuel+stability" if "fuel+stability" in objs else objs[0]
    if objective not in objs:
        raise bad("--objective", repr(objective), "the table has " + (", ".join(objs) or
                                                                      "no objective"))
    return objective


def maps_for_export(table: dict[str, np.ndarray], labels: dict[str, Any],
                    objective: str | None = None) -> tuple[str, list[MapData]]:
    """The maps of one objective on the full rectangular grid (NaN where no set point)."""
    from enginecal.calibration.plots import grid_of

    obj = _pick_objective(table, objective)
    ax = labels["axes"]
    out = []
    for key in MAP_KEYS:
        m = labels["maps"].get(key)
        if m is None or not m.get("export", True):
            continue
        col = "cmv" if key in ("cmv", "valid") else key
        r, b, Z = grid_of(table, obj, col)
        if key == "valid":
            Z = np.isfinite(Z).astype(float)
        out.append(MapData(m["label"], m.get("langname", ""), ax["rpm"]["unit"],
                           ax["bmep_kpa"]["unit"], m.get("unit", ""), r, b, Z))
    return obj, out


def _num(v: float, digits: int, marker: Any) -> str:
    if not math.isfinite(v):
        v = marker if marker != "nan" else float("nan")
        if not math.isfinite(v):
            return "nan"
    s = f"{float(v):.{digits}g}"
    if "." not in s and "e" not in s and "n" not in s:
        s += ".0"
    return s


def _text(s: str) -> str:
    return " ".join(str(s).replace('"', "'").split())


# =============================================================================================
# DCM 2.0
# =============================================================================================


def dcm_text(maps: list[MapData], labels: dict[str, Any], comment: str = "") -> str:
    """DCM 2.0 text of ``maps``."""
    from enginecal import __version__

    ex = labels["export"]
    digits, per, marker, fkt = ex["digits"], ex["values_per_line"], ex["above_full_load"], \
        ex["function"]
    lines = [f"* DCM 2.0 written by enginecal {__version__}", '* encoding="UTF-8"']
    lines += [f"* {_text(c)}" for c in comment.splitlines() if c.strip()]
    lines += ["KONSERVIERUNG_FORMAT 2.0", ""]
    if fkt:
        lines += ["FUNKTIONEN", f'  FKT {fkt} "{__version__}" "Optimal set-point maps"', "END",
                  ""]

    def rows(key: str, vals: np.ndarray) -> list[str]:
        txt = [_num(float(v), digits, marker) for v in vals]
        return [f"  {key} " + " ".join(txt[i:i + per]) for i in range(0, len(txt), per)]

    for m in maps:
        lines.append(f"KENNFELD {m.label} {m.x.size} {m.y.size}")
        lines.append(f'  LANGNAME "{_text(m.langname)}"')
        if fkt:
            lines.append(f"  FUNKTION {fkt}")
        lines += [f'  EINHEIT_X "{_text(m.unit_x)}"', f'  EINHEIT_Y "{_text(m.unit_y)}"',
                  f'  EINHEIT_W "{_text(m.unit_w)}"']
        lines += rows("ST/X", m.x)
        for j, yv in enumerate(m.y):
            lines.append(f"  ST/Y {_num(float(yv), digits, marker)}")
            lines += rows("WERT", m.values[j])
        lines += ["END", ""]
    return "\n".join(lines)


def _floats(parts: list[str], path: str, lineno: int) -> list[float]:
    try:
        return [float(p) for p in parts]
    except ValueError:
        raise bad("dcm", f"{path}:{lineno}", f"not a number in {' '.join(parts)[:60]!r}"
                  ) from None


def read_dcm(path: str | os.PathLike[str]) -> dict[str, MapData]:
    """KENNFELD blocks of a DCM 2.0 file by label (wrapped ST/X and WERT rows accepted; other
    blocks are skipped). One-line errors name the file and line."""
    from enginecal.io import check_input_file

    p = check_input_file(path, "dcm")
    shown = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        text = p.read_text(encoding="latin-1")
    out: dict[str, MapData] = {}
    seen_format = False
    cur: dict[str, Any] | None = None
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line[0] in "*!.":
            continue
        key, _, rest = line.partition(" ")
        rest = rest.strip()
        if not seen_format:
            if key != "KONSERVIERUNG_FORMAT":
                raise bad("dcm", f"{shown}:{lineno}", "KONSERVIERUNG_FORMAT must come first")
            seen_format = True
            continue
        if cur is None:
            if key == "KENNFELD":
                parts = rest.split()
                if len(parts) != 3 or not parts[1].isdigit() or not parts[2].isdigit():
                    raise bad("dcm", f"{shown}:{lineno}", "KENNFELD <name> <nx> <ny>")
                cur = {"label": parts[0], "nx": int(parts[1]), "ny": int(parts[2]), "x": [],
                       "y": [], "rows": [], "langname": "", "EINHEIT_X": "", "EINHEIT_Y": "",
                       "EINHEIT_W": "", "line": lineno}
            continue
        if key == "END":
            x = np.array(cur["x"], float)
            ok = (x.size == cur["nx"] and len(cur["y"]) == cur["ny"]
                  and all(len(r) == cur["nx"] for r in cur["rows"]))
            if not ok:
                raise bad("dcm", f"{shown}:{cur['line']}", f"KENNFELD {cur['label']}: sizes "
                          f"do not match its header {cur['nx']} x {cur['ny']}")
            out[cur["label"]] = MapData(cur["label"], cur["langname"], cur["EINHEIT_X"],
                                        cur["EINHEIT_Y"], cur["EINHEIT_W"], x,
                                        np.array(cur["y"], float),
                                        np.array(cur["rows"], float).reshape(cur["ny"],
                                                                             cur["nx"]))
            cur = None
        elif key == "LANGNAME":
            cur["langname"] = rest.strip('"')
        elif key in ("EINHEIT_X", "EINHEIT_Y", "EINHEIT_W"):
            cur[key] = rest.strip('"')
        elif key == "ST/X":
            cur["x"] += _floats(rest.split(), shown, lineno)
        elif key == "ST/Y":
            cur["y"] += _floats(rest.split(), shown, lineno)
            cur["rows"].append([])
        elif key == "WERT":
            if not cur["rows"]:
                raise bad("dcm", f"{shown}:{lineno}", "WERT before ST/Y")
            cur["rows"][-1] += _floats(rest.split(), shown, lineno)
    if not seen_format:
        raise bad("dcm", shown, "not a DCM file (no KONSERVIERUNG_FORMAT)")
    if cur is not None:
        raise bad("dcm", f"{shown}:{cur['line']}", f"KENNFELD {cur['label']} has no END")
    return out


# =============================================================================================
# CDFX (ASAM CDF 2.0)
# =============================================================================================


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib: str) -> ET.Element:
    e = ET.SubElement(parent, tag, attrib)
    if text is not None:
        e.text = text
    return e


def cdfx_text(maps: list[MapData], labels: dict[str, Any], name: str = "enginecal_export"
              ) -> str:
    """ASAM CDF 2.0 XML of ``maps`` (MAP instances with STD_AXIS axes)."""
    ex = labels["export"]
    digits, marker = ex["digits"], ex["above_full_load"]
    root = ET.Element("MSRSW")
    _sub(root, "SHORT-NAME", name)
    _sub(root, "CATEGORY", "CDF20")
    system = _sub(_sub(root, "SW-SYSTEMS"), "SW-SYSTEM")
    _sub(system, "SHORT-NAME", "engine_ecu")
    tree = _sub(_sub(system, "SW-INSTANCE-SPEC"), "SW-INSTANCE-TREE")
    _sub(tree, "SHORT-NAME", "calibration")
    _sub(tree, "CATEGORY", "NO_VCD")
    space = {"{http://www.w3.org/XML/1998/namespace}space": "preserve"}
    for m in maps:
        inst = _sub(tree, "SW-INSTANCE")
        _sub(inst, "SHORT-NAME", m.label)
        _sub(inst, "LONG-NAME", _text(m.langname))
        _sub(inst, "CATEGORY", "MAP")
        cont = _sub(inst, "SW-VALUE-CONT")
        _sub(cont, "UNIT-DISPLAY-NAME", m.unit_w, **space)
        phys = _sub(cont, "SW-VALUES-PHYS")
        for j, yv in enumerate(m.y):
            vg = _sub(phys, "VG")
            _sub(vg, "LABEL", _num(float(yv), digits, marker))
            for v in m.values[j]:
                _sub(vg, "V", _num(float(v), digits, marker))
        axes = _sub(inst, "SW-AXIS-CONTS")
        for unit, vals in ((m.unit_x, m.x), (m.unit_y, m.y)):
            ac = _sub(axes, "SW-AXIS-CONT")
            _sub(ac, "CATEGORY", "STD_AXIS")
            _sub(ac, "UNIT-DISPLAY-NAME", unit, **space)
            ap = _sub(ac, "SW-VALUES-PHYS")
            for v in vals:
                _sub(ap, "V", _num(float(v), digits, marker))
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    return f'<?xml version="1.0" encoding="UTF-8"?>\n{_DTD}\n{body}\n'


def read_cdfx(path: str | os.PathLike[str]) -> dict[str, MapData]:
    """MAP instances (STD_AXIS axes) of a CDFX file by SHORT-NAME."""
    from enginecal.io import check_input_file

    p = check_input_file(path, "cdfx")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise bad("cdfx", str(p), f"not valid XML ({exc})") from None
    if root.tag != "MSRSW":
        raise bad("cdfx", str(p), f"root element {root.tag!r}: MSRSW expected")
    out = {}
    for inst in root.iter("SW-INSTANCE"):
        if (inst.findtext("CATEGORY") or "").strip() != "MAP":
            continue
        label = (inst.findtext("SHORT-NAME") or "").strip()
        try:
            cont = inst.find("SW-VALUE-CONT")
            rows = [[float(v.text) for v in vg.findall("V")]
                    for vg in cont.find("SW-VALUES-PHYS").findall("VG")]
            axes = inst.find("SW-AXIS-CONTS").findall("SW-AXIS-CONT")
            x = np.array([float(v.text) for v in axes[0].find("SW-VALUES-PHYS").findall("V")])
            y = np.array([float(v.text) for v in axes[1].find("SW-VALUES-PHYS").findall("V")])
            vals = np.array(rows, dtype=float)
            if vals.shape != (y.size, x.size):
                raise ValueError(f"values {vals.shape} vs axes ({y.size}, {x.size})")
        except (AttributeError, IndexError, TypeError, ValueError) as exc:
            raise bad("cdfx", f"{p}: {label}", f"malformed MAP ({exc})") from None
        out[label] = MapData(label, (inst.findtext("LONG-NAME") or "").strip(),
                             axes[0].findtext("UNIT-DISPLAY-NAME") or "",
                             axes[1].findtext("UNIT-DISPLAY-NAME") or "",
                             cont.findtext("UNIT-DISPLAY-NAME") or "", x, y, vals)
    return out


# =============================================================================================
# Export
# =============================================================================================


def export_maps(maps: Any, fmt: str, out: str | os.PathLike[str], *,
                labels: str | os.PathLike[str] | dict[str, Any] | None = None,
                objective: str | None = None) -> Path:
    """Write the maps of one objective to ``out`` as ``fmt`` (dcm | cdfx | csv).

    Parameters
    ----------
    maps : path or table
        ``maps.parquet`` (or CSV) written by :func:`enginecal.calibration.calibrate`, or its
        table (dict of columns).
    objective : str, optional
        ``fuel`` or ``fuel+stability``; default ``fuel+stability`` when the table has it.
    fmt : {"dcm", "cdfx", "csv"}
        DCM 2.0, ASAM CDF 2.0 (CDFX) or one CSV row per cell.
    out : path-like
        Output file (``.dcm``; ``.cdfx`` / ``.xml``; ``.csv``); never one of the inputs.
    labels : path or dict, optional
        Labels TOML (overrides the bundled one key by key) or a dict from :func:`load_labels`.

    Returns
    -------
    pathlib.Path
        The written file (atomic). It holds the maps over rpm [rev/min] × BMEP [kPa] of CMV
        (0 = unblocked, 1 = blocked), ICL [deg ATDC], ECL [deg BTDC], spark [deg BTDC], bsfc
        [g/kWh], COV of IMEP [%] and a validity map, with the units of the labels; cells
        without a set point are NaN (or the labels' marker) and left out of the CSV.

    Raises
    ------
    EnginecalError
        One line: an unknown format or objective, an unreadable maps file, bad labels, an
        output equal to the input or with the wrong suffix.

    Checked in tests/calibration/test_export.py: DCM round trips through our reader and the
    independent ``dcmreader``, CDFX round trips, CSV leaves out cells without set points,
    user labels override the bundled ones (docs/design.md §6.6).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import enginecal as ec
    >>> table = {"objective": ["fuel", "fuel"], "rpm": [2000.0, 3000.0],
    ...          "bmep_kpa": [200.0, 200.0], "in_domain": [True, True],
    ...          "cmv": ["unblocked", "blocked"], "icl_atdc": [115.0, 120.0],
    ...          "ecl_btdc": [111.0, 105.0], "spark_btdc": [28.0, 26.0],
    ...          "bsfc_g_per_kwh": [330.0, 310.0], "cov_imep_pct": [1.5, 1.2]}
    >>> tmp = tempfile.TemporaryDirectory()
    >>> out = ec.export_maps(table, "csv", pathlib.Path(tmp.name) / "maps.csv")
    >>> print(out.read_text().splitlines()[1])
    2000,200,0,115,111,28,330,1.5
    >>> try:
    ...     ec.export_maps(table, "xls", pathlib.Path(tmp.name) / "maps.xls")
    ... except ec.EnginecalError as err:
    ...     print(err)
    --format: 'xls': one of dcm, cdfx, csv
    >>> tmp.cleanup()
    """
    from enginecal.calibration.maps import read_maps
    from enginecal.io import atomic_write_text, check_output_path, write_table

    fmt = str(fmt).strip().lower()
    if fmt not in EXPORT_FORMATS:
        raise bad("--format", repr(fmt), "one of " + ", ".join(EXPORT_FORMATS))
    inputs = []
    if isinstance(maps, str | os.PathLike):
        inputs.append(maps)
        table = read_maps(maps)
    else:
        table = maps
    suffix = {"dcm": [".dcm"], "cdfx": [".cdfx", ".xml"], "csv": [".csv"]}[fmt]
    dest = check_output_path(out, "--out", inputs=inputs, suffixes=suffix)
    lab = labels if isinstance(labels, dict) else load_labels(labels)
    obj, mlist = maps_for_export(table, lab, objective)
    if fmt == "dcm":
        return atomic_write_text(dest, dcm_text(mlist, lab, comment=f"objective: {obj}"),
                                 "--out")
    if fmt == "cdfx":
        return atomic_write_text(dest, cdfx_text(mlist, lab), "--out")
    sel = (np.asarray(table["objective"]).astype(str) == obj) & np.asarray(
        table["in_domain"], bool)
    cols: dict[str, Any] = {"rpm": np.asarray(table["rpm"], float)[sel],
                            "bmep_kpa": np.asarray(table["bmep_kpa"], float)[sel]}
    for key in MAP_KEYS:
        m = lab["maps"].get(key)
        if m is None or not m.get("export", True) or key == "valid":
            continue
        if key == "cmv":
            cols[m["label"]] = (np.asarray(table["cmv"]).astype(str)[sel] == "blocked"
                                ).astype(float)
        else:
            cols[m["label"]] = np.asarray(table[key], float)[sel]
    return write_table(dest, cols, "--out")
