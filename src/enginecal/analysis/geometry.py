"""The cylinder geometry of a pressure analysis: from options, a geometry-only file or an engine.

A pressure analysis needs only the slider-crank of the measured cylinder: bore, stroke,
connecting-rod length and compression ratio. :func:`resolve_geometry` takes them, in this
order of precedence, from

1. explicit values (the CLI's ``--bore-mm``, ``--stroke-mm``, ``--rod-mm``,
   ``--compression-ratio``), which override
2. a **geometry-only TOML file** (``--geometry``; :class:`GeometryInput`)::

       # my single-cylinder research engine
       bore_mm = 79.5
       stroke_mm = 95.5
       rod_mm = 159.0
       compression_ratio = 11.0

   (the four keys at the top level or in one ``[geometry]`` table; ``conrod_mm`` is accepted
   for ``rod_mm``), or
3. the geometry block of an engine TOML file (``--engine``), or
4. the bundled default engine — only when nothing else is given, and then announced
   (``GeometryInfo.assumed``), since a user's engine rarely has the default's geometry.

Every value is checked for plausibility (a 10 m bore is refused): the ranges are in
:data:`GEOMETRY_LIMITS`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from enginecal.analysis.pressure import CylinderGeometry
from enginecal.constants import M_PER_MM
from enginecal.errors import EnginecalError, bad, one_line

__all__ = ["GEOMETRY_KEYS", "GEOMETRY_LIMITS", "GeometryInfo", "GeometryInput",
           "read_geometry_file", "resolve_geometry"]

GEOMETRY_KEYS = ("bore_mm", "stroke_mm", "rod_mm", "compression_ratio")
"""The keys of a geometry-only file (``conrod_mm`` is accepted for ``rod_mm``)."""

GEOMETRY_LIMITS: dict[str, tuple[float, float]] = {
    "bore_mm": (20.0, 1000.0),
    "stroke_mm": (20.0, 2500.0),
    "rod_mm": (30.0, 6000.0),
    "compression_ratio": (3.0, 40.0),
}
"""Accepted ranges, inclusive: model engines to marine two-strokes; any real engine fits."""

ROD_TO_CRANK_LIMITS = (1.5, 10.0)
"""Accepted rod length / crank radius l/a (real engines: about 3 to 4.5)."""

OPTION_NAMES = {"bore_mm": "--bore-mm", "stroke_mm": "--stroke-mm", "rod_mm": "--rod-mm",
                "compression_ratio": "--compression-ratio"}


def _limit_text(key: str) -> str:
    lo, hi = GEOMETRY_LIMITS[key]
    unit = " mm" if key.endswith("_mm") else ""
    return f"a finite number from {lo:g} to {hi:g}{unit}"


def check_geometry_value(key: str, value: Any, field: str | None = None) -> float:
    """``value`` as float if it is a finite number within :data:`GEOMETRY_LIMITS` [key]."""
    name = field or key
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise bad(name, one_line(repr(value), 60), _limit_text(key))
    v = float(value)
    lo, hi = GEOMETRY_LIMITS[key]
    if not (math.isfinite(v) and lo <= v <= hi):
        raise bad(name, f"{v:g}", _limit_text(key))
    return v


def _check_rod(stroke_mm: float, rod_mm: float, field: str) -> None:
    ratio = rod_mm / (0.5 * stroke_mm)
    lo, hi = ROD_TO_CRANK_LIMITS
    if not lo <= ratio <= hi:
        raise bad(field, f"{rod_mm:g}",
                  f"rod length / crank radius is {ratio:.3g} for stroke {stroke_mm:g} mm: "
                  f"{lo:g} to {hi:g} is accepted ({lo * stroke_mm / 2:g} to "
                  f"{hi * stroke_mm / 2:g} mm)")


class GeometryInput(BaseModel):
    """A geometry-only file: bore, stroke, rod length [mm] and compression ratio [-].

    Unknown keys, text, booleans, NaN / inf and implausible magnitudes are refused.
    """

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    bore_mm: float
    stroke_mm: float
    rod_mm: float
    compression_ratio: float

    @model_validator(mode="before")
    @classmethod
    def _alias(cls, data: Any) -> Any:
        if isinstance(data, dict) and "conrod_mm" in data and "rod_mm" not in data:
            data = dict(data)
            data["rod_mm"] = data.pop("conrod_mm")
        return data

    @model_validator(mode="after")
    def _plausible(self) -> GeometryInput:
        for key in GEOMETRY_KEYS:
            check_geometry_value(key, getattr(self, key), f"geometry.{key}")
        _check_rod(self.stroke_mm, self.rod_mm, "geometry.rod_mm")
        return self

    def to_cylinder(self) -> CylinderGeometry:
        """The SI :class:`~enginecal.analysis.pressure.CylinderGeometry` [m]."""
        return CylinderGeometry(bore_m=self.bore_mm * M_PER_MM, stroke_m=self.stroke_mm * M_PER_MM,
                                conrod_m=self.rod_mm * M_PER_MM,
                                compression_ratio=self.compression_ratio)


def _validation_lines(exc: ValidationError, prefix: str) -> list[str]:
    lines = []
    for e in exc.errors():
        loc = ".".join(str(x) for x in e.get("loc", ()))
        field = f"{prefix}.{loc}" if loc else prefix
        if e.get("type") == "extra_forbidden":
            lines.append(f"{field}: unknown key: a geometry file has only "
                         f"{', '.join(GEOMETRY_KEYS)}")
        elif e.get("type") == "missing":
            lines.append(f"{field}: missing: {_limit_text(str(loc))}")
        elif e.get("type") == "value_error" and isinstance(e.get("ctx", {}).get("error"),
                                                           EnginecalError):
            lines.extend(e["ctx"]["error"].lines)
        else:
            shown = one_line(repr(e.get("input")), 60)
            key = str(loc) if str(loc) in GEOMETRY_LIMITS else None
            lines.append(f"{field}: {shown}: "
                         f"{_limit_text(key) if key else one_line(e.get('msg', 'invalid'))}")
    return lines


def read_geometry_file(path: str | Path, field: str = "geometry") -> GeometryInput:
    """Read a geometry-only TOML file (see the module docstring) → :class:`GeometryInput`."""
    from enginecal.io import check_input_file

    p = check_input_file(path, field)
    shown = one_line(repr(str(p)), 200)
    try:
        data = tomllib.loads(p.read_bytes().decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise bad(field, shown, "not UTF-8 text (a TOML file is needed)") from None
    except tomllib.TOMLDecodeError as exc:
        raise bad(field, shown, f"invalid TOML ({one_line(exc, 160)})") from None
    except OSError as exc:
        raise bad(field, shown, f"cannot be read ({one_line(exc.strerror or exc)})") from None
    if set(data) == {"geometry"} and isinstance(data["geometry"], dict):
        data = data["geometry"]
    tables = sorted(k for k, v in data.items() if isinstance(v, dict))
    if tables:
        raise bad(field, shown, f"has the table(s) [{'], ['.join(tables)[:120]}]: a "
                  f"geometry-only file has just {', '.join(GEOMETRY_KEYS)} (an engine file "
                  "goes to --engine)")
    try:
        return GeometryInput.model_validate(data)
    except ValidationError as exc:
        raise EnginecalError.many(_validation_lines(exc, field)) from None


@dataclass(frozen=True)
class GeometryInfo:
    """Which geometry an analysis used and where it came from (for the JSON output).

    ``source`` is ``"options"``, ``"geometry file"``, ``"engine file"`` or
    ``"bundled engine"``; ``path`` the file (None for options / the bundled engine);
    ``engine`` the engine name for the two engine sources; ``overridden`` the keys set by
    options over a file; ``assumed`` is true when the bundled engine was used without being
    asked for.
    """

    bore_mm: float
    stroke_mm: float
    rod_mm: float
    compression_ratio: float
    displacement_cc: float
    source: str
    path: str | None = None
    engine: str | None = None
    overridden: tuple[str, ...] = ()
    assumed: bool = False

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict."""
        d = asdict(self)
        d["overridden"] = list(self.overridden)
        return d

    @property
    def announcement(self) -> str | None:
        """The warning line when the geometry was assumed, else None."""
        if not self.assumed:
            return None
        return (f"geometry: not given: using the bundled engine {self.engine!r} "
                f"(bore {self.bore_mm:g} mm, stroke {self.stroke_mm:g} mm, rod {self.rod_mm:g} "
                f"mm, compression ratio {self.compression_ratio:g}); for your engine give "
                "--bore-mm, --stroke-mm, --rod-mm and --compression-ratio, or --geometry FILE")


def resolve_geometry(
    *,
    bore_mm: float | None = None,
    stroke_mm: float | None = None,
    rod_mm: float | None = None,
    compression_ratio: float | None = None,
    geometry_file: str | Path | None = None,
    engine_file: str | Path | None = None,
) -> tuple[CylinderGeometry, GeometryInfo]:
    """The analysis geometry and where it came from (precedence: see the module docstring).

    Parameters
    ----------
    bore_mm, stroke_mm, rod_mm : float, optional
        Bore, stroke and connecting-rod length [mm].
    compression_ratio : float, optional
        Geometric compression ratio [-].
    geometry_file : path-like, optional
        A geometry-only TOML file.
    engine_file : path-like, optional
        An engine TOML file (its ``[geometry]`` block is used).

    Returns
    -------
    (CylinderGeometry, GeometryInfo)
    """
    given = {k: v for k, v in (("bore_mm", bore_mm), ("stroke_mm", stroke_mm),
                               ("rod_mm", rod_mm), ("compression_ratio", compression_ratio))
             if v is not None}
    for k, v in given.items():
        check_geometry_value(k, v, k)
    if geometry_file is not None and engine_file is not None:
        raise bad("geometry", "given with --engine",
                  "one source of geometry: --geometry FILE or --engine FILE (options override "
                  "either)")
    base: dict[str, float] | None = None
    source, path, engine, assumed = "options", None, None, False
    if geometry_file is not None:
        g = read_geometry_file(geometry_file)
        base = {k: getattr(g, k) for k in GEOMETRY_KEYS}
        source, path = "geometry file", str(geometry_file)
    elif engine_file is not None or not given:
        from enginecal.engines.spec import load_engine

        spec = load_engine(engine_file)
        eg = spec.geometry
        base = {"bore_mm": float(eg.bore_mm), "stroke_mm": float(eg.stroke_mm),
                "rod_mm": float(eg.conrod_mm), "compression_ratio": float(eg.compression_ratio)}
        engine = str(spec.name)
        if engine_file is not None:
            source, path = "engine file", str(engine_file)
        else:
            source, assumed = "bundled engine", True
    if base is None:
        missing = [OPTION_NAMES[k] for k in GEOMETRY_KEYS if k not in given]
        if missing:
            raise bad("geometry", f"{', '.join(missing)} missing",
                      "give all four of --bore-mm, --stroke-mm, --rod-mm, "
                      "--compression-ratio, or --geometry FILE / --engine FILE to fill the rest")
        values = dict(given)
    else:
        values = {**base, **given}
    overridden = tuple(k for k in GEOMETRY_KEYS if base is not None and k in given)
    _check_rod(values["stroke_mm"], values["rod_mm"],
               "rod_mm" if "rod_mm" in given or "stroke_mm" in given else "geometry.rod_mm")
    geo = CylinderGeometry(bore_m=values["bore_mm"] * M_PER_MM,
                           stroke_m=values["stroke_mm"] * M_PER_MM,
                           conrod_m=values["rod_mm"] * M_PER_MM,
                           compression_ratio=values["compression_ratio"])
    info = GeometryInfo(
        bore_mm=values["bore_mm"], stroke_mm=values["stroke_mm"], rod_mm=values["rod_mm"],
        compression_ratio=values["compression_ratio"],
        displacement_cc=geo.displacement_m3 * 1e6, source=source, path=path, engine=engine,
        overridden=overridden, assumed=assumed,
    )
    return geo, info
