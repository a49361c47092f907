"""The on-disk cache of derived data (flame-front tables, chamber quantities), keyed by the hash
of their inputs.

Building an engine spends seconds tabulating the flame-front area and enflamed volume of its
chamber (:func:`enginecal.physics.flame_geometry.build_flame_table`), and a test cell does it
again for each spark-kernel offset. The table depends only on the chamber's dimensions, the
flame centre, the grid sizes and the code that computes it, so it is kept on disk under the
sha256 of exactly those and loaded in milliseconds the next time (docs/conventions.md,
"File formats"). The chamber's derived quantities (deck clearance, plug-body volume by
quadrature, dome-to-head gap by minimisation, ...) are kept the same way: deriving them takes
only milliseconds, but needs scipy.integrate and scipy.optimize, whose import would cost
~0.3 s of every engine build (``enginecal simulate``: ~2 s in all).

* Folder: ``$ENGINECAL_CACHE_DIR``, else ``$XDG_CACHE_HOME/enginecal``, else
  ``~/.cache/enginecal``; ``ENGINECAL_CACHE_DIR=off`` disables the cache.
  Subfolders ``flame_tables`` and ``chambers``.
* Files are plain NPZ (no pickle), written atomically; a file that cannot be read (truncated,
  from another version, the wrong fields) is rebuilt and replaced, never trusted. A folder that
  cannot be written only costs the speed-up.
* The key includes the source of the physics module, so an edited model never reads data of
  the old one.

>>> import os
>>> os.environ["ENGINECAL_CACHE_DIR"] = "off"
>>> cache_dir() is None
True
>>> del os.environ["ENGINECAL_CACHE_DIR"]
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import numbers
import os
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any, TypeVar

__all__ = ["cache_dir", "cached_chamber_quantities", "cached_flame_table",
           "chamber_quantities_key", "flame_table_key"]

CACHE_VERSION = 1
"""Bumped when the cache's own file layout changes."""

_T = TypeVar("_T")


def cache_dir(kind: str = "") -> Path | None:
    """The cache folder (``kind`` a subfolder), or None when the cache is switched off."""
    env = os.environ.get("ENGINECAL_CACHE_DIR")
    if env is not None and env.strip().lower() in ("off", "0", "none", ""):
        return None
    if env:
        base = Path(env)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = (Path(xdg) if xdg else Path.home() / ".cache") / "enginecal"
    return base / kind if kind else base


@cache
def _source_hash(module: str) -> str:
    import importlib

    mod = importlib.import_module(module)
    return hashlib.sha256(Path(mod.__file__).read_bytes()).hexdigest()


#: The compiled kernel modules that record ``NUMBA_DEPENDENCIES`` / ``NUMBA_DEPENDENCY_SHA256``,
#: in dependency order (the engine kernel inlines gasdyn, whose record is part of its hash):
#: checked by tests/sim/test_kernel_caches.py, rewritten by scripts/update_numba_hashes.py.
NUMBA_KERNEL_MODULES = ("enginecal.sim.gasdyn", "enginecal.sim._engine_kernel",
                        "enginecal.sim._cylinder_kernel")


def numba_dependency_hash(dependencies: Sequence[str]) -> str:
    """SHA-256 over the named package sources (paths relative to the enginecal package, taken
    sorted, each path then its bytes): the ``NUMBA_DEPENDENCY_SHA256`` a compiled kernel module
    records for the sources its kernels inline, which numba's cache does not track."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for rel in sorted(dependencies):
        h.update(rel.encode())
        h.update((root / rel).read_bytes())
    return h.hexdigest()


def _cached(kind: str, key: str, build: Callable[[], _T], load: Callable[[Path], _T],
            save: Callable[[_T, Path], None]) -> _T:
    """``load`` the file ``<kind>/<key>.npz``, or ``build`` the value and ``save`` it there.

    Any failure to load (missing, truncated, foreign file) means a rebuild that replaces the
    file; any failure to write (read-only or full folder) only costs the speed-up.
    """
    from enginecal.errors import EnginecalError
    from enginecal.io import atomic_write

    folder = cache_dir(kind)
    if folder is None:
        return build()
    path = folder / f"{key}.npz"
    if path.is_file():
        try:
            return load(path)
        except Exception:  # unreadable in any way (BadZipFile, missing key, ...): rebuilt below
            pass
    value = build()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda tmp: save(value, tmp), "cache")
    except (OSError, EnginecalError):  # atomic_write reports an OSError as EnginecalError
        pass
    return value


# ----------------------------------------------------------------------------------------------
# flame tables
# ----------------------------------------------------------------------------------------------


def flame_table_key(chamber: Any, plug_xyz_m=None, **grid: int) -> str:
    """sha256 of the chamber's fields, the flame centre, the grid sizes and the source of
    :mod:`enginecal.physics.flame_geometry`."""
    import numpy as np

    fields = {f.name: getattr(chamber, f.name) for f in dataclasses.fields(chamber)}
    doc = {"v": CACHE_VERSION, "chamber": {k: np.asarray(v).tolist() if not isinstance(v, str)
                                           else v for k, v in fields.items()},
           "plug": None if plug_xyz_m is None else np.asarray(plug_xyz_m, float).tolist(),
           "grid": dict(sorted(grid.items())),
           "code": _source_hash("enginecal.physics.flame_geometry")}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _save_table(table, tmp: Path) -> None:
    with open(tmp, "wb") as f:  # a file object: np.savez would add ".npz" to a path
        table.save_npz(f)


def cached_flame_table(chamber: Any, plug_xyz_m=None, **grid: int):
    """:func:`~enginecal.physics.flame_geometry.build_flame_table` through the disk cache.

    Same arguments and the same table (bit for bit: the NPZ keeps float64 arrays as built).
    Checked in tests/test_cache.py: a hit equals a fresh build, a corrupt file is rebuilt, the
    key changes with the chamber, the flame centre and the grid.
    """
    from enginecal.physics.flame_geometry import FlameTable, build_flame_table

    return _cached("flame_tables", flame_table_key(chamber, plug_xyz_m, **grid),
                   lambda: build_flame_table(chamber, plug_xyz_m, **grid),
                   FlameTable.load_npz, _save_table)


# ----------------------------------------------------------------------------------------------
# chamber quantities
# ----------------------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """An input as the derivation reads it: a str, a float (every number goes through float()
    there) or a list of those; anything else raises TypeError (such input is not cached)."""
    if type(value) is str:
        return value
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return float(value)  # json writes repr(float): the exact value round-trips
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    raise TypeError(type(value).__name__)


def chamber_quantities_key(params: Mapping[str, Any]) -> str | None:
    """sha256 of the chamber inputs ``params`` (SI, as :class:`Chamber` takes them), the
    source of :mod:`enginecal.physics.flame_geometry`, which derives the quantities, and the
    numpy and scipy versions; None when an input is not a plain number or string (a bool,
    None, an object: not cached, so that the derivation sees it and raises its usual error)."""
    try:
        inputs = {str(k): _plain(v) for k, v in params.items()}
    except (TypeError, ValueError, OverflowError):  # OverflowError: float() of a huge int
        return None
    import numpy as np
    import scipy  # the package only (numba imports it anyway): the version, not the solvers

    # the quadrature and the minimiser are scipy's, the rest numpy's: another version may
    # give other last bits, so it gets its own entry
    doc = {"v": CACHE_VERSION, "chamber_inputs": inputs,
           "code": _source_hash("enginecal.physics.flame_geometry"),
           "libs": {"numpy": np.__version__, "scipy": scipy.__version__}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _load_quantities(path: Path, key: str, names: Sequence[str]) -> dict[str, float]:
    import numpy as np

    with np.load(path, allow_pickle=False) as z:
        if set(z.files) != {"key", *names} or str(z["key"]) != key:
            raise ValueError(f"{path}: not the chamber quantities of key {key}")
        out = {}
        for name in names:
            arr = z[name]
            if arr.shape != () or arr.dtype != np.float64 or np.isnan(arr):
                raise ValueError(f"{path}: {name}: not a float64 scalar")
            out[name] = float(arr)
    return out


def _save_quantities(values: Mapping[str, float], tmp: Path, key: str,
                     names: Sequence[str]) -> None:
    import numpy as np

    with open(tmp, "wb") as f:  # a file object: np.savez would add ".npz" to a path
        np.savez(f, key=np.array(key), **{k: np.float64(values[k]) for k in names})


def cached_chamber_quantities(params: Mapping[str, Any], derive: Callable[[], dict[str, float]],
                              names: Sequence[str]) -> dict[str, float]:
    """``derive()`` (the chamber's derived quantities {name: value} from ``params``) through the
    disk cache.

    ``params`` are the chamber's inputs (SI), ``names`` the quantities ``derive`` returns. A hit
    gives the values ``derive`` gave, bit for bit (float64 in the NPZ), without running it: the
    inputs passed its validation before, and the same inputs under the same source pass again.
    A miss runs ``derive``, which raises its one-line ValueError for invalid inputs (nothing is
    stored then). Inputs that are not plain numbers or strings bypass the cache.

    Checked in tests/test_cache.py: a hit equals ``ENGINECAL_CACHE_DIR=off``, a damaged file
    is rebuilt, the key follows every input, and a warm build imports no scipy.integrate.
    """
    key = chamber_quantities_key(params)
    if key is None:
        return derive()
    return _cached("chambers", key, derive,
                   lambda path: _load_quantities(path, key, names),
                   lambda values, tmp: _save_quantities(values, tmp, key, names))
