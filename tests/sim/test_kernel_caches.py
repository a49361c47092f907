"""numba's ``cache=True`` keys a cached kernel on its own source file only: the kernels that
inline functions and constants of other files record those files' hash, and this test fails
until the record is updated after an edit (which, being an edit of the kernel's own file, makes
numba compile afresh instead of loading a stale kernel)."""

from __future__ import annotations

import importlib

import pytest

from enginecal.cache import numba_dependency_hash


@pytest.mark.parametrize("module", ["enginecal.sim.gasdyn", "enginecal.sim._engine_kernel",
                                    "enginecal.sim._cylinder_kernel"])
def test_numba_dependency_hash_is_current(module):
    mod = importlib.import_module(module)
    now = numba_dependency_hash(mod.NUMBA_DEPENDENCIES)
    assert now == mod.NUMBA_DEPENDENCY_SHA256, (
        f"{module}: a source its compiled kernels inline changed: set NUMBA_DEPENDENCY_SHA256 "
        f"= {now!r} (this also invalidates the stale numba cache)")
