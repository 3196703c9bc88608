"""What a live side would still run in Python per message if its whole tick were one
compiled call: ``bench/zenoh_floor.py --variant tick``.

A sender's tick is one compiled call that advances a state of 15 doubles and writes them
as the packet's 120 bytes, then the product's tag (BLAKE2b-128, made by
:meth:`tbps_teleop.runtime.auth.Authenticator.sealer` with a fixed bench key) and Zenoh's
``put``. A receiver checks the tag
(:meth:`tbps_teleop.runtime.auth.Authenticator.opener`) and reads the values with one
compiled call. This is a lower bound on the Python a compiled tick keeps: the loop's
scheduler, its statistics, the recording and the telemetry are left out.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from tbps_teleop.core.compiler import Array, kernel
from tbps_teleop.runtime.auth import Authenticator

#: Doubles per packet (120 bytes, the floor's payload).
N = 15


@kernel
def _fill(state: Array, out: Array, now: float) -> None:
    """One step of a first-order filter driven by ``now`` (s), written to ``out``."""
    for i in range(state.shape[0]):
        state[i] = 0.999 * state[i] + 1e-3 * now
        out[i] = state[i]


@kernel
def _read(values: Array, state: Array) -> float:
    """The received values copied into ``state``; their sum."""
    s = 0.0
    for i in range(values.shape[0]):
        state[i] = values[i]
        s += values[i]
    return s


def sender(purpose: str) -> Callable[[float], bytes]:
    """A tick at clock ``now`` (s): the tagged packet to put."""
    seal = Authenticator("floor", bytes(range(32))).sealer(purpose)
    state, out = np.zeros(N), np.zeros(N)

    def tick(now: float) -> bytes:
        _fill(state, out, now)
        return seal(out.tobytes())

    tick(0.0)  # compiled (or loaded) before the first window
    return tick


def receiver(purpose: str) -> Callable[[bytes], bool]:
    """What a packet's callback runs: True if its tag was right."""
    open_ = Authenticator("floor", bytes(range(32))).opener(purpose)
    state = np.zeros(N)
    frombuffer = np.frombuffer

    def take(data: bytes) -> bool:
        body = open_(data)
        if body is None:
            return False
        _read(frombuffer(body), state)
        return True

    if not take(sender(purpose)(0.0)):  # compiled before the first packet; the tag holds
        raise RuntimeError("compiled_tick: a packet's own tag was refused")
    return take
