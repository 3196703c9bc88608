"""Per-direction impairment engine: the decisions, no I/O.

:class:`Impairer` takes a message's arrival time and size and returns when its
copies must be released (none if it is dropped). It applies, in this order::

    loss (Bernoulli or Gilbert–Elliott, state moves first)  → dropped?
    delay d = nominal(t) + jitter (AR(1) with exact marginal) → due = t + max(d, 0)
    duplicate (the copy draws its own jitter)
    rate limit (bytes/s: a message waits until the link is free)
    order: fifo (due = max(due, previous due)) or timestamp (each at its own due time)
    outages: a copy due inside a blackout is dropped

Every random draw comes from one ``numpy.random.Generator`` seeded per direction, drawn
:data:`BLOCK` messages at a time in a fixed order (the uniforms of the block, then its
standard normals), so the same seed and the same arrival sequence give the same
decisions (:class:`Decision` is the log line). A message takes three uniforms (loss
state, loss, duplicate) and two standard normals (the original's jitter, the copy's),
lost or not, so one message's fate never shifts another's draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.special  # noqa: F401  # loaded now: a lazy first import would stall the proxy ~0.4 s mid-run

from tbps_teleop.core.channel import JitterParams, LinkParams


class Decision(NamedTuple):
    """What the engine did with one message (one line of the decision log).

    Attributes:
        index: Arrival index in this direction.
        arrival: Arrival time, s (proxy clock).
        delay: Scheduled delay of the original, s (NaN if dropped before delay).
        dropped: Lost by the loss model or an outage.
        duplicated: A copy was made.
        releases: Release times of the copies that will be sent, s.
    """

    index: int
    arrival: float
    delay: float
    dropped: bool
    duplicated: bool
    releases: tuple[float, ...]


#: Messages whose random numbers are drawn at once (one call per kind of draw, not five
#: per message: the draws were half of a message's cost on the proxy's thread).
BLOCK = 1024


class JitterProcess:
    """Sequential version of :class:`tbps_teleop.core.channel.JitterParams`: a stationary AR(1)
    Gaussian ``z`` with lag-1 correlation ``corr`` mapped to the configured marginal."""

    def __init__(self, params: JitterParams, rng: np.random.Generator) -> None:
        self.params = params
        self.z = rng.standard_normal()

    def next(self, eps: float) -> float:
        """The next jitter value (s), driven by the standard normal ``eps``."""
        p = self.params
        if not p.active:
            return 0.0
        self.z = p.corr * self.z + math.sqrt(1.0 - p.corr * p.corr) * eps
        if p.dist == "normal":  # the common case, without array overhead
            return p.scale * self.z
        return float(p.marginal(self.z))


@dataclass
class Impairer:
    """One direction of the proxy.

    Args:
        link: Impairment parameters (swap with :meth:`configure`).
        seed: Seed of this direction's generator.
        rate: Rate limit, bytes/s (0: none).
        start: Proxy start time, s: time-varying delays and outages are relative to it.
    """

    link: LinkParams
    seed: int
    rate: float = 0.0
    start: float = 0.0
    rng: np.random.Generator = field(init=False)
    jitter: JitterProcess = field(init=False)
    copy_jitter: JitterProcess = field(init=False)
    bad: bool = field(default=False, init=False)
    last_due: float = field(default=-math.inf, init=False)
    link_free: float = field(default=-math.inf, init=False)
    index: int = field(default=0, init=False)
    blackouts: list[tuple[float, float]] = field(default_factory=list, init=False)
    _uniforms: list[float] = field(default_factory=list, init=False, repr=False)  # 3 per message
    _normals: list[float] = field(default_factory=list, init=False, repr=False)  # 2 per message
    _drawn: int = field(default=0, init=False, repr=False)  # messages of the block used
    _jittered: bool = field(default=False, init=False, repr=False)  # the jitter is active

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.jitter = JitterProcess(self.link.delay.jitter, self.rng)
        self.copy_jitter = JitterProcess(self.link.delay.jitter, self.rng)
        self._jittered = self.link.delay.jitter.active

    def configure(self, link: LinkParams, rate: float | None = None) -> None:
        """Swap parameters; the random state and queue order carry on."""
        self.link = link
        self.jitter.params = link.delay.jitter
        self.copy_jitter.params = link.delay.jitter
        self._jittered = link.delay.jitter.active
        if rate is not None:
            self.rate = rate

    def blackout(self, start: float, duration: float) -> None:
        """Drop everything due in ``[start, start + duration)`` (absolute times, s)."""
        self.blackouts.append((start, start + duration))

    def in_outage(self, t: float) -> bool:
        """Whether a copy due at ``t`` (s) falls in a configured outage or a blackout."""
        if not self.link.outages and not self.blackouts:
            return False
        rel = t - self.start
        if any(s <= rel < s + d for s, d in self.link.outages):
            return True
        return any(a <= t < b for a, b in self.blackouts)

    def _refill(self) -> int:
        """Draw the next block's random numbers; the offset of its first message (0)."""
        self._uniforms = self.rng.random(3 * BLOCK).tolist()
        self._normals = self.rng.standard_normal(2 * BLOCK).tolist()
        return 0

    def _lost(self, u_state: float, u_loss: float) -> bool:
        """The loss model's verdict on a message from its two uniforms (the state moves first)."""
        loss = self.link.loss
        if loss.kind == "none":
            return False
        if loss.kind == "bernoulli":
            return u_loss < loss.p
        self.bad = (u_state >= loss.r) if self.bad else (u_state < loss.p)
        return u_loss < (loss.loss_bad if self.bad else loss.loss_good)

    def decide(self, arrival: float, size: int = 0) -> Decision:
        """Decide the fate of a message arriving at ``arrival`` (s) of ``size`` bytes."""
        i = self.index
        self.index = i + 1
        link = self.link
        k = self._drawn
        if k == 0 or k == BLOCK:
            k = self._refill()
        self._drawn = k + 1
        u, e = self._uniforms, self._normals
        lost = False if link.loss.kind == "none" else self._lost(u[3 * k], u[3 * k + 1])
        if self._jittered:
            j, j_copy = self.jitter.next(e[2 * k]), self.copy_jitter.next(e[2 * k + 1])
        else:
            j = j_copy = 0.0
        if lost:
            return _decision(Decision, (i, arrival, math.nan, True, False, ()))
        d = link.delay
        nominal = d.base if d.kind == "constant" else d.nominal_at(arrival - self.start)
        delay = max(nominal + j, 0.0)
        duplicated = u[3 * k + 2] < link.duplicate
        if not duplicated and self.rate <= 0 and not link.outages and not self.blackouts:
            due = arrival + delay  # the common case: one copy, no rate limit, no outage
            if link.order == "fifo":
                due = max(due, self.last_due)
                self.last_due = due
            return _decision(Decision, (i, arrival, delay, False, False, (due,)))
        dues = [arrival + delay]
        if duplicated:
            dues.append(arrival + max(nominal + j_copy, 0.0))
        releases = []
        for due in dues:
            if self.rate > 0:
                due = max(due, self.link_free)
                self.link_free = due + size / self.rate
            if link.order == "fifo":
                due = max(due, self.last_due)
                self.last_due = due
            if not self.in_outage(due):
                releases.append(due)
        return Decision(i, arrival, delay, not releases, duplicated, tuple(releases))


#: A :class:`Decision` made from a tuple of its fields without the named tuple's own
#: ``__new__`` (a Python frame per message on the proxy's thread).
_decision = tuple.__new__
