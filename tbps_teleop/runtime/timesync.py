"""The peer's clock, estimated from the echo stamps every packet carries (NTP-style).

Each side stamps its packets with its own monotonic clock and echoes the stamp of the
freshest packet it received with how long it held it (:mod:`tbps_teleop.runtime.wire`). A packet
from the peer, sent at the peer's time ``t3`` (its stamp), echoing our stamp ``t1`` and
the hold ``h = t3 − t2`` (``t2``: when the peer received our packet, its clock), and
arriving at our time ``t4``, gives one sample::

    δ = (t4 − t1) − h                       round trip without the hold, s
    θ = ((t2 − t1) + (t3 − t4)) / 2         peer clock − own clock, s

The estimate is the θ of the sample with the smallest δ among the last
:data:`WINDOW` blocks of :data:`BLOCK` samples (the least queued exchange; a few seconds
at 1 kHz). It is exact when both directions take equally long and off by
``(d_out − d_back) / 2`` otherwise; behind a proxy with asymmetric delays it carries that
bias. Own times map to the peer's clock as ``t + θ``.
"""

from __future__ import annotations

import math

import numpy as np

from tbps_teleop.core.compiler import Array, kernel

#: Samples per block; the estimate is the best block minimum over :data:`WINDOW` blocks.
BLOCK = 256
#: Blocks kept.
WINDOW = 8

#: The estimator's state, one float64 array (:func:`add_sample`): the current block's
#: best delay and its θ, the best kept block's, samples in the current block, samples in
#: all, the estimate θ and the delay behind it, blocks kept, the oldest block's slot, then
#: the kept blocks' (δ, θ), a ring of :data:`WINDOW`.
BEST_DELAY, BEST_THETA, KEPT_DELAY, KEPT_THETA, N, SAMPLES, OFFSET, DELAY, KEPT, OLDEST = range(10)
RING = 10
STATE_SIZE = RING + 2 * WINDOW


def new_state() -> Array:
    """An estimator's state with no sample yet (:data:`STATE_SIZE` doubles)."""
    st = np.zeros(STATE_SIZE)
    st[[BEST_DELAY, KEPT_DELAY]] = math.inf
    st[[BEST_THETA, KEPT_THETA, OFFSET, DELAY]] = math.nan
    return st


@kernel
def add_sample(st: Array, t1: float, t3: float, held: float, t4: float) -> None:
    """One exchange into the state ``st`` (:func:`new_state`): our echoed stamp ``t1``,
    the peer's stamp ``t3`` and hold ``held``, our arrival time ``t4`` (s). Non-finite or
    negative-delay samples are ignored. Among equal block delays the oldest kept block
    wins."""
    delay = (t4 - t1) - held
    if not (0.0 <= delay < math.inf and -math.inf < t3 < math.inf):  # (NaN fails too)
        return
    if delay < st[BEST_DELAY]:
        st[BEST_DELAY], st[BEST_THETA] = delay, ((t3 - held - t1) + (t3 - t4)) / 2
    st[N] += 1.0
    st[SAMPLES] += 1.0
    if st[N] >= BLOCK:
        kept, oldest = int(st[KEPT]), int(st[OLDEST])
        slot = (oldest + kept) % WINDOW if kept < WINDOW else oldest
        st[RING + 2 * slot], st[RING + 2 * slot + 1] = st[BEST_DELAY], st[BEST_THETA]
        if kept < WINDOW:
            st[KEPT] = kept + 1
        else:
            st[OLDEST] = (oldest + 1) % WINDOW
        st[BEST_DELAY], st[BEST_THETA], st[N] = math.inf, math.nan, 0.0
        best = -1
        for j in range(int(st[KEPT])):  # oldest first: the first of equal delays
            b = (int(st[OLDEST]) + j) % WINDOW
            if best < 0 or st[RING + 2 * b] < st[RING + 2 * best]:
                best = b
        st[KEPT_DELAY], st[KEPT_THETA] = st[RING + 2 * best], st[RING + 2 * best + 1]
    if st[BEST_DELAY] < st[KEPT_DELAY]:
        st[DELAY], st[OFFSET] = st[BEST_DELAY], st[BEST_THETA]
    else:
        st[DELAY], st[OFFSET] = st[KEPT_DELAY], st[KEPT_THETA]


class OffsetEstimator:
    """Sliding minimum-delay estimate of the peer's clock offset θ = peer − own, s.

    Attributes:
        state: The estimate's state (:func:`new_state`): what :meth:`add` updates, and a
            compiled tick may update in place with :func:`add_sample`.
    """

    def __init__(self) -> None:
        self.state = new_state()

    def add(self, t1: float, t3: float, held: float, t4: float) -> None:
        """One exchange (:func:`add_sample`)."""
        add_sample(self.state, t1, t3, held, t4)

    @property
    def offset(self) -> float:
        """θ, s (NaN until the first sample)."""
        return float(self.state[OFFSET])

    @property
    def delay(self) -> float:
        """δ of the sample behind :attr:`offset`, s."""
        return float(self.state[DELAY])

    @property
    def samples(self) -> int:
        """Samples taken."""
        return int(self.state[SAMPLES])
