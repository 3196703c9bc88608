"""The compiled-kernel decorator of the core and its on-disk cache.

Every compiled function of :mod:`tbps_teleop.core` (the stabilizers' hooks and ticks,
the channel, the models, the nodes, the simulator's event loop) is decorated with
:data:`kernel`. numba caches each function's machine code keyed on its own file only,
but a kernel inlines hooks and helpers from other files; so the cache directory itself
is keyed on a digest of every module of the core (:func:`cache_dir`), and an edit to
any of them can never run stale code. The one kernel outside the core, the packet
reader of :mod:`tbps_teleop.runtime.wire`, inlines only helpers of its own file, which
numba's own key covers.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
import numpy as np
from numpy.typing import NDArray

#: The array type of every kernel argument: float64, any shape.
Array = NDArray[np.float64]
#: An int64 kernel argument (indices, counters), any shape.
IntArray = NDArray[np.int64]


def cache_dir(root: Path | None = None) -> str:
    """Where compiled kernels are cached: ``$TELEOP_CACHE_DIR`` (default
    ``~/.cache/teleop/numba``) / a digest of the numba version and of every module under
    ``root`` (default: this package, the core), path and contents, whichever of them
    holds kernels: a new module is covered without being listed."""
    root = root or Path(__file__).resolve().parent
    digest = hashlib.blake2b(numba.__version__.encode(), digest_size=8)
    for f in sorted(root.rglob("*.py")):
        digest.update(f.relative_to(root).as_posix().encode() + f.read_bytes())
    base = os.environ.get("TELEOP_CACHE_DIR") or str(Path.home() / ".cache" / "teleop" / "numba")
    return str(Path(base) / digest.hexdigest())


numba.config.CACHE_DIR = cache_dir()

#: Decorator of every compiled function: no Python objects, IEEE semantics (a division
#: by zero gives ±inf or NaN as in numpy, never an exception), no fast-math reordering
#: (results equal numpy's to the bit), compiled once and cached on disk. Kernels are
#: inlined into their callers, and allocate nothing: with numba's reference counting
#: off (``_nrt=False``) an array passed down a call costs nothing, which halves the
#: simulator's event loop (``docs/benchmarks.md``); callers pass every buffer in.
kernel = numba.njit(cache=True, error_model="numpy", inline="always", _nrt=False)
