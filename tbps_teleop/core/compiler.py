"""The compiled-kernel decorator of the core and the runtime, and its on-disk cache.

Every compiled function of :mod:`tbps_teleop.core` (the stabilizers' hooks and ticks,
the channel, the models, the nodes, the simulator's event loop) and of
:mod:`tbps_teleop.runtime` (the packet reader and writer, the clock-offset estimate, the
live sides' ticks) is decorated with :data:`kernel`. numba caches each function's
machine code keyed on its own file only, but a kernel inlines hooks and helpers from
other files; so the cache directory itself is keyed on a digest of every module of the
core and the runtime (:func:`cache_dir`), and an edit to any of them can never run stale
code. No module outside those two holds a kernel that inlines another file's.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

#: The array type of every kernel argument: float64, any shape.
Array = NDArray[np.float64]
#: An int64 kernel argument (indices, counters), any shape.
IntArray = NDArray[np.int64]


def cache_dir(roots: Sequence[Path] | None = None) -> str:
    """Where compiled kernels are cached: ``$TELEOP_CACHE_DIR`` (default
    ``~/.cache/teleop/numba``) / a digest of the numba version and of every module under
    ``roots`` (default: the core, this package, and the runtime), each by its folder's
    name, its path in it and its contents, whichever of them holds kernels: a new module
    is covered without being listed, and a copy of the tree elsewhere has the same key."""
    here = Path(__file__).resolve().parent
    digest = hashlib.blake2b(numba.__version__.encode(), digest_size=8)
    for root in roots if roots is not None else (here, here.parent / "runtime"):
        for f in sorted(root.rglob("*.py")):
            digest.update(f"{root.name}/{f.relative_to(root).as_posix()}".encode() + f.read_bytes())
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


def bind(dispatcher: Any, *args: object) -> Callable[..., Any]:
    """The machine code of ``dispatcher`` (a :data:`kernel`) for arguments of the numba
    types of ``args``, compiled or loaded from the cache now: a callable that skips the
    dispatcher's typing of every argument on every call (a few hundred instructions per
    array; ``bench/tick_instructions.py``).

    The caller must pass arguments of those types on every call: numba's unboxing does
    not check an array's dtype, dimensions or layout, and another array would be read as
    the wrong memory. Only buffers the caller owns, or has checked (:func:`is_carray`),
    go in; scalars are converted as the dispatcher would (a bool, an int, a float).
    """
    return dispatcher.compile(tuple(dispatcher.typeof_pyval(a) for a in args))


_FLOAT64 = np.dtype(np.float64)


def is_carray(a: object, ndim: int) -> bool:
    """Whether ``a`` is a float64 ``numpy.ndarray`` (not a subclass) of ``ndim``
    dimensions, C-contiguous, aligned and writeable: what a :func:`bind` call bound for
    such an array may be given."""
    return type(a) is np.ndarray and a.dtype == _FLOAT64 and a.ndim == ndim and a.flags.carray
