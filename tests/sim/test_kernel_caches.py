"""numba's ``cache=True`` keys a cached kernel on its own source file only: the kernels that
inline functions and constants of other files record those files' hash, and this test fails
until the record is updated after an edit (which, being an edit of the kernel's own file, makes
numba compile afresh instead of loading a stale kernel)."""

from __future__ import annotations

import importlib

import pytest

from enginecal.cache import NUMBA_KERNEL_MODULES, numba_dependency_hash


@pytest.mark.parametrize("module", NUMBA_KERNEL_MODULES)
def test_numba_dependency_hash_is_current(module):
    mod = importlib.import_module(module)
    now = numba_dependency_hash(mod.NUMBA_DEPENDENCIES)
    assert now == mod.NUMBA_DEPENDENCY_SHA256, (
        f"{module}: a source its compiled kernels inline changed: set NUMBA_DEPENDENCY_SHA256 "
        f"= {now!r} (this also invalidates the stale numba cache)")


def test_run_to_event_unpacks_the_kernel_arguments_in_their_order():
    """`run_to_event` unpacks ``net_args`` and ``state_args`` into names (so that the step's
    inlined blocks pay no reference counting); the names must be `NET_KERNEL_ARGS` and
    `STATE_KERNEL_ARGS` in order, or two arrays of one type would be silently swapped."""
    import inspect
    import re

    from enginecal.sim import _engine_kernel as EK
    from enginecal.sim.gasdyn import NET_KERNEL_ARGS, STATE_KERNEL_ARGS

    src = inspect.getsource(EK.run_to_event.py_func)
    for names, tup in ((NET_KERNEL_ARGS, "net_args"), (STATE_KERNEL_ARGS, "state_args")):
        m = re.search(r"\(\s*([\w\s,]+?),?\s*\)\s*=\s*" + tup + r"\b", src)
        assert m, f"no unpacking of {tup}"
        assert tuple(n.strip() for n in m.group(1).split(",") if n.strip()) == names
