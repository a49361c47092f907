"""The one reader (and writer) of measured cylinder-pressure data: CSV, Parquet and ASAM MDF4.

:func:`read_pressure_file` reads any of the three formats through :func:`enginecal.io.read_table`
(MDF4 through asammdf, channels by name) and returns the long form
``{"cycle": int64, "crank_deg": float, "pressure_pa": float}``, ready for
``analyze_cycles(**data, geometry=geo)``. :func:`read_pressure_table` (CSV / Parquet only) and
:func:`read_pressure_mdf` (MDF4 only) are thin aliases of it.

Accepted layout (every format): one row (sample) per crank angle, columns or channels

* ``cycle`` — integer cycle number (any integers, the order of first appearance is kept);
* ``crank_deg`` — crank angle [deg], increasing within each cycle, either −360…+360 or 0…720
  with θ = 0 at firing TDC after subtracting the TDC offset (see
  :mod:`enginecal.analysis.pressure`);
* ``pressure_kpa``, ``pressure_bar`` or ``pressure_pa`` — cylinder pressure (the first present
  wins, in that order), or any column named by ``pressure_channel`` with its ``pressure_unit``.

Other column names can be given by ``cycle_channel`` / ``crank_channel`` / ``pressure_channel``
(MDF channels or table columns alike).

One validation (:func:`validate_pressure_data`) applies to every format; bad input raises a
one-line :class:`enginecal.errors.EnginecalError` ``<field>: <value>: <what is allowed>``: a
missing, empty, truncated or unreadable file, a directory, a missing channel or column, text
where numbers belong, a crank angle that does not increase within a cycle, NaN or infinite
values, and fewer than ``min_cycles`` cycles (cycle statistics need at least 2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from enginecal.constants import PA_PER_BAR, PA_PER_KPA
from enginecal.errors import EnginecalError, bad
from enginecal.io import check_input_file, read_table, table_format, write_table

__all__ = [
    "FORMATS",
    "PRESSURE_COLUMNS",
    "PRESSURE_UNITS",
    "numeric_column",
    "read_pressure_file",
    "read_pressure_mdf",
    "read_pressure_table",
    "validate_pressure_data",
    "write_pressure_mdf",
]

PRESSURE_UNITS = {"kPa": PA_PER_KPA, "bar": PA_PER_BAR, "Pa": 1.0}
"""Accepted pressure units and their factor to Pa."""
PRESSURE_COLUMNS = {"pressure_kpa": "kPa", "pressure_bar": "bar", "pressure_pa": "Pa"}
"""Default pressure column names (tried in this order) and their units."""
FORMATS = ("csv", "parquet", "mdf")
_FORMAT_EXTS = {"csv": ".csv", "parquet": ".parquet", "mdf": ".mf4"}
_UNITS_LOWER = {k.lower(): k for k in PRESSURE_UNITS}


def _unit_scale(pressure_unit: str) -> float:
    unit = _UNITS_LOWER.get(str(pressure_unit).strip().lower())
    if unit is None:
        raise bad("pressure_unit", repr(pressure_unit), "one of kPa, bar, Pa")
    return PRESSURE_UNITS[unit]


def numeric_column(values, field: str) -> np.ndarray:
    """A column as a float array; text or booleans give ``<field>: non-numeric value ...``."""
    a = np.asarray(values)
    if a.dtype.kind in "iuf":
        return a.astype(float).ravel()
    if a.dtype.kind == "O":
        try:
            return np.array([float("nan") if v is None else _to_float(v) for v in a.ravel()])
        except (TypeError, ValueError):
            pass
    first = next((v for v in a.ravel() if not isinstance(v, int | float | np.number)), a.dtype)
    raise bad(field, f"non-numeric value {str(first)[:40]!r}", "numbers only")


def _to_float(v) -> float:
    if isinstance(v, bool | np.bool_ | str | bytes):
        raise TypeError(v)
    return float(v)


def validate_pressure_data(cycle, crank_deg, pressure, *, pressure_field: str = "pressure_kpa",
                           min_cycles: int = 2):
    """Check long-form data (shared by every format); return (cycle int64, crank, pressure).

    Parameters
    ----------
    cycle, crank_deg, pressure : array_like
        Equal-length columns: cycle number (integers), crank angle [deg] increasing within
        each cycle, pressure (any unit; only finiteness is checked).
    pressure_field : str
        Name of the pressure column in error messages.
    min_cycles : int
        Fewest cycles accepted (2: cycle statistics need at least two).

    Returns
    -------
    tuple of numpy.ndarray
        ``(cycle int64, crank_deg float, pressure float)``.
    """
    cyc = numeric_column(cycle, "cycle")
    th = numeric_column(crank_deg, "crank_deg")
    p = numeric_column(pressure, pressure_field)
    if not (cyc.size == th.size == p.size):
        raise bad("cycle", f"{cyc.size}/{th.size}/{p.size} rows", "equal-length columns")
    if cyc.size == 0:
        raise bad("cycle", "no rows (empty file)", f"at least {max(min_cycles, 1)} cycles are "
                  "needed")
    if not np.all(np.isfinite(cyc)):
        raise bad("cycle", "non-finite value", "integer cycle numbers")
    if np.any(cyc != np.round(cyc)):
        raise bad("cycle", f"{cyc[np.argmax(cyc != np.round(cyc))]:g}", "integer cycle numbers")
    if np.any(np.abs(cyc) > 2.0**53):
        raise bad("cycle", f"{cyc[np.argmax(np.abs(cyc) > 2.0**53)]:g}",
                  "integer cycle numbers of at most 2^53")
    cyc = cyc.astype(np.int64)
    if not np.all(np.isfinite(th)):
        where = int(cyc[np.argmax(~np.isfinite(th))])
        raise bad("crank_deg", f"non-finite value in cycle {where}", "finite crank angles only")
    ids, first = np.unique(cyc, return_index=True)
    ids = ids[np.argsort(first)]
    if ids.size < min_cycles:
        raise bad("cycle", f"{ids.size} cycle{'s' if ids.size != 1 else ''}",
                  f"at least {min_cycles} cycles are needed for cycle statistics")
    order = np.argsort(cyc, kind="stable")
    sorted_ids, starts, counts = np.unique(cyc[order], return_index=True, return_counts=True)
    pos = {int(c): (int(s), int(n)) for c, s, n in zip(sorted_ids, starts, counts, strict=True)}
    for cid in ids:
        s, n = pos[int(cid)]
        rows = order[s: s + n]
        tm = th[rows]
        d = np.diff(tm)
        # one wrap of a 0..720 record (…, 719.5, 0, 0.5, …) is allowed: cyclic order
        wraps = d < -360.0
        if np.count_nonzero(wraps) == 1:
            j = int(np.argmax(wraps)) + 1
            unwrapped = np.concatenate([tm[:j], tm[j:] + 720.0])
            d = np.diff(unwrapped)
            if unwrapped[-1] - unwrapped[0] >= 720.0:  # the wrapped part overlaps the start
                d[j - 1] = 0.0
        if np.any(d <= 0.0):
            i = int(np.argmax(d <= 0.0))
            raise bad("crank_deg", f"{tm[i + 1]:g} after {tm[i]:g}",
                      f"must increase within each cycle (cycle {cid})")
        pm = p[rows]
        if np.any(np.isnan(pm)):
            k = int(np.count_nonzero(np.isnan(pm)))
            raise bad(pressure_field, f"NaN in cycle {cid}",
                      f"{k} of {pm.size} samples; finite pressures only")
    if not np.all(np.isfinite(p)):
        raise bad(pressure_field, "infinite value", "finite pressures only")
    return cyc, th, p


def _checked_file(path: Path, field: str) -> Path:
    """The input checks of :func:`enginecal.io.check_input_file`, the path shown unquoted."""
    try:
        return check_input_file(path, field)
    except EnginecalError as exc:
        raise bad(field, str(path), exc.allowed) from None


def read_pressure_file(
    path,
    format: str | None = None,
    *,
    cycle_channel: str | None = None,
    crank_channel: str | None = None,
    pressure_channel: str | None = None,
    pressure_unit: str | None = None,
    min_cycles: int = 2,
    field: str = "path",
) -> dict:
    """Read a CSV, Parquet or MDF4 pressure file → {"cycle", "crank_deg", "pressure_pa"}.

    Parameters
    ----------
    path : path-like
        ``.csv``, ``.parquet`` / ``.pq`` or ``.mf4`` / ``.mdf``.
    format : {"csv", "parquet", "mdf"}, optional
        Overrides the extension.
    cycle_channel, crank_channel : str, optional
        Column / channel names of the cycle number and the crank angle [deg] (default
        ``cycle``, ``crank_deg``).
    pressure_channel : str, optional
        Column / channel of the pressure (default: the first of ``pressure_kpa``,
        ``pressure_bar``, ``pressure_pa``, or ``pressure_kpa`` for MDF4).
    pressure_unit : {"kPa", "bar", "Pa"}, optional
        Unit of the pressure column used; it overrides the unit its name implies (default:
        that unit; kPa for other names).
    min_cycles : int
        Fewest cycles accepted.
    field : str
        Name of the file in error messages.

    Returns
    -------
    dict
        ``cycle`` (int64), ``crank_deg`` [deg] and ``pressure_pa`` [Pa] arrays.

    Raises
    ------
    EnginecalError
        One line: a missing, empty, binary or truncated file, a missing column or channel, a
        bad unit, non-finite values, fewer than ``min_cycles`` cycles.

    Checked in tests/analysis/test_io.py and tests/analysis/test_reader_bad_input.py: CSV,
    Parquet and MDF4 read the same, other column names and units are converted, malformed and
    truncated files are one-line errors.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> import enginecal as ec
    >>> tmp = tempfile.TemporaryDirectory()
    >>> f = pathlib.Path(tmp.name) / "trace.csv"
    >>> th = np.arange(-360.0, 360.0, 1.0)
    >>> _ = ec.write_table(f, {"cycle": np.repeat([1, 2], th.size), "crank_deg": np.tile(th, 2),
    ...                        "pressure_kpa": np.full(2 * th.size, 100.0)})
    >>> rec = ec.read_pressure_file(f)
    >>> sorted(rec), float(rec["pressure_pa"][0])
    (['crank_deg', 'cycle', 'pressure_pa'], 100000.0)
    >>> try:
    ...     ec.read_pressure_file(f, min_cycles=3)
    ... except ec.EnginecalError as err:
    ...     print(err)
    cycle: 2 cycles: at least 3 cycles are needed for cycle statistics
    >>> tmp.cleanup()
    """
    path = Path(path)
    scale = _unit_scale(pressure_unit) if pressure_unit is not None else None
    if format is None:
        try:
            fmt = table_format(path, field)
        except EnginecalError:
            raise bad("format", f"unknown extension {path.suffix or '(none)'!r}",
                      "use .csv, .parquet, .mf4 or pass format csv|parquet|mdf") from None
    else:
        fmt = str(format).strip().lower()
        if fmt not in FORMATS:
            raise bad("format", repr(format), "one of csv, parquet, mdf")
    _checked_file(path, field)
    cols = _read_columns(path, fmt, field)
    names = sorted(str(n) for n in cols)
    listing = ", ".join(names) or "(none)"
    kind = "channel" if fmt == "mdf" else "column"

    def pick(opt_field: str, given: str | None, default: str) -> np.ndarray:
        name = default if given is None else given
        if name not in cols:
            if given is None:
                raise bad(default, f"missing {kind}",
                          f"{_required(fmt)}; the file has {listing}")
            raise bad(opt_field, f"{kind} {name!r} not found", f"available {kind}s: {listing}")
        return cols[name]

    cyc = pick("cycle_channel", cycle_channel, "cycle")
    th = pick("crank_channel", crank_channel, "crank_deg")
    if pressure_channel is None:
        pname = next((c for c in PRESSURE_COLUMNS if c in cols), None)
        if pname is None:
            if fmt == "mdf":
                pick("pressure_channel", None, "pressure_kpa")
            raise bad("pressure_kpa", "missing column (nor pressure_bar or pressure_pa)",
                      f"{_required(fmt)}; the file has {listing}")
        if scale is None:
            scale = PRESSURE_UNITS[PRESSURE_COLUMNS[pname]]
    else:
        pname = pressure_channel
        pick("pressure_channel", pressure_channel, pressure_channel)
        if scale is None:
            scale = PRESSURE_UNITS[PRESSURE_COLUMNS.get(pname, "kPa")]
    cyc, th, p = validate_pressure_data(cyc, th, cols[pname], pressure_field=pname,
                                        min_cycles=min_cycles)
    return {"cycle": cyc, "crank_deg": th, "pressure_pa": p * scale}


def _required(fmt: str) -> str:
    what = "channels" if fmt == "mdf" else "columns"
    return f"{what} cycle, crank_deg and pressure_kpa or pressure_bar are required"


def _read_columns(path: Path, fmt: str, field: str) -> dict:
    """All columns of ``path`` read as format ``fmt`` (which may override the extension)."""
    from enginecal.io import TABLE_SUFFIXES

    if TABLE_SUFFIXES.get(path.suffix.lower()) == fmt:
        return _read(path, field)
    import tempfile

    # a format override: read through a link whose extension names the format
    with tempfile.TemporaryDirectory(prefix="enginecal-") as tmp:
        link = Path(tmp) / f"data{_FORMAT_EXTS[fmt]}"
        try:
            link.symlink_to(path.resolve())
        except OSError as exc:
            raise bad(field, str(path), f"cannot be read as {fmt} ({exc.strerror})") from None
        try:
            return read_table(link, field)
        except EnginecalError as exc:
            if exc.field == field:
                raise bad(field, str(path), exc.allowed) from None
            raise


def _read(path: Path, field: str) -> dict:
    try:
        return read_table(path, field)
    except EnginecalError as exc:
        if exc.field == field:  # show the path unquoted, as every pressure error does
            raise bad(field, str(path), exc.allowed) from None
        raise


def read_pressure_table(path) -> dict:
    """Read a long-form CSV or Parquet table → {"cycle", "crank_deg", "pressure_pa"} arrays.

    The CSV / Parquet case of :func:`read_pressure_file` (same columns, same checks); other
    extensions give ``path: <name>: a .csv or .parquet file``.
    """
    path = Path(path)
    if path.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise bad("path", path.name, "a .csv or .parquet file")
    return read_pressure_file(path)


def read_pressure_mdf(
    path,
    *,
    cycle_channel: str = "cycle",
    crank_channel: str = "crank_deg",
    pressure_channel: str = "pressure_kpa",
    pressure_unit: str = "kPa",
    min_cycles: int = 2,
) -> dict:
    """Read an ASAM MDF4 file, channels by name → the long form (pressure in Pa).

    The MDF4 case of :func:`read_pressure_file`. The three channels must have the same number
    of samples (one channel group); ``pressure_unit`` (kPa | bar | Pa) is the unit of
    ``pressure_channel``.
    """
    return read_pressure_file(
        path, "mdf", cycle_channel=cycle_channel, crank_channel=crank_channel,
        pressure_channel=pressure_channel, pressure_unit=pressure_unit, min_cycles=min_cycles,
    )


def write_pressure_mdf(path, cycle, crank_deg, pressure_pa) -> Path:
    """Write long-form data atomically to an MDF4 file: channels cycle, crank_deg [deg],
    pressure_kpa [kPa] in one channel group; the master channel is the sample index.

    Returns
    -------
    Path
        ``path``.
    """
    cyc = np.asarray(cycle).ravel().astype(np.int64)
    th = np.asarray(crank_deg, dtype=float).ravel()
    p_kpa = np.asarray(pressure_pa, dtype=float).ravel() / PA_PER_KPA
    if not (cyc.size == th.size == p_kpa.size):
        raise bad("cycle", f"{cyc.size}/{th.size}/{p_kpa.size} rows", "equal-length columns")
    return write_table(path, {"cycle": cyc, "crank_deg": th, "pressure_kpa": p_kpa},
                       field="out")
