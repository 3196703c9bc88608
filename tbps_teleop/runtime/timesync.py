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
from collections import deque

#: Samples per block; the estimate is the best block minimum over :data:`WINDOW` blocks.
BLOCK = 256
#: Blocks kept.
WINDOW = 8


class OffsetEstimator:
    """Sliding minimum-delay estimate of the peer's clock offset θ = peer − own, s."""

    def __init__(self) -> None:
        self._blocks: deque[tuple[float, float]] = deque(maxlen=WINDOW)  # (δ, θ) of each kept block
        self._best_delay, self._best_theta = math.inf, math.nan  # the current block's best sample
        self._kept_delay, self._kept_theta = math.inf, math.nan  # the best kept block's
        self._n = 0
        self.offset = math.nan  # θ, s (NaN until the first sample)
        self.delay = math.nan  # δ of the sample behind it, s
        self.samples = 0

    def add(self, t1: float, t3: float, held: float, t4: float) -> None:
        """One exchange: our echoed stamp ``t1``, the peer's stamp ``t3`` and hold
        ``held``, our arrival time ``t4`` (s). Non-finite or negative-delay samples are
        ignored."""
        delay = (t4 - t1) - held
        if not (0.0 <= delay < math.inf and -math.inf < t3 < math.inf):  # (NaN fails too)
            return
        if delay < self._best_delay:
            self._best_delay, self._best_theta = delay, ((t3 - held - t1) + (t3 - t4)) / 2
        self._n += 1
        self.samples += 1
        if self._n >= BLOCK:
            self._blocks.append((self._best_delay, self._best_theta))
            self._best_delay, self._best_theta, self._n = math.inf, math.nan, 0
            self._kept_delay, self._kept_theta = min(self._blocks, key=lambda b: b[0])  # the first of equal delays
        if self._best_delay < self._kept_delay:
            self.delay, self.offset = self._best_delay, self._best_theta
        else:
            self.delay, self.offset = self._kept_delay, self._kept_theta
