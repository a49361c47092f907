"""Update the ``NUMBA_DEPENDENCY_SHA256`` records of the compiled kernel modules.

After an edit of a source that a kernel inlines (see each module's ``NUMBA_DEPENDENCIES``),
tests/sim/test_kernel_caches.py fails; this rewrites the records, in dependency order (gasdyn
first: the engine kernel inlines gasdyn, whose record is part of its hash), which also makes
numba compile those kernels afresh.

    python scripts/update_numba_hashes.py
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from enginecal.cache import NUMBA_KERNEL_MODULES, numba_dependency_hash

ROOT = Path(__file__).resolve().parents[1] / "src"
_DEPS = re.compile(r"^NUMBA_DEPENDENCIES = (\([^)]*\))", re.M)
_HASH = re.compile(r'^NUMBA_DEPENDENCY_SHA256 = "[0-9a-f]*"', re.M)


def main() -> None:
    for module in NUMBA_KERNEL_MODULES:  # in dependency order
        rel = module.replace(".", "/") + ".py"
        path = ROOT / rel
        text = path.read_text()
        deps = ast.literal_eval(_DEPS.search(text).group(1))
        new = _HASH.sub(f'NUMBA_DEPENDENCY_SHA256 = "{numba_dependency_hash(deps)}"', text)
        if new != text:
            path.write_text(new)
            print(f"updated {rel}")


if __name__ == "__main__":
    main()
