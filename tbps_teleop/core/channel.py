"""Network impairment models: delay, jitter, loss, duplication, ordering, outages.

These are the models the offline simulator applies to its in-memory channel and the
netem proxy applies to live Zenoh traffic. Each is a frozen dataclass of parameters
plus vectorised sampling functions that take an explicit ``numpy.random.Generator``:
no hidden global state, and the same seed gives the same decisions.

Times are seconds in the parameters; the simulator works in integer nanoseconds so
that tick times and arrivals compare exactly (no floating-point ties).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from tbps_teleop.core.compiler import Array, IntArray, kernel
from tbps_teleop.core.models import load_trace

#: Arrival time of a message that never arrives (lost), ns.
NEVER = np.iinfo(np.int64).max


#: Shape of the ``pareto`` jitter (tc-netem's pareto table uses the same heavy tail).
PARETO_SHAPE = 3.0


def _pareto_std(u_tail: Array) -> Array:
    """Standardised Pareto(α = 3) quantile at tail probability ``1 − u`` (mean 0, sd 1)."""
    a = PARETO_SHAPE
    mean, sd = a / (a - 1.0), math.sqrt(a / ((a - 1.0) ** 2 * (a - 2.0)))
    return (np.power(u_tail, -1.0 / a) - mean) / sd


@functools.cache
def _paretonormal_table() -> Array:
    """Quantile table of tc-netem's paretonormal mix, ``(0.25·N + 0.75·P)/√0.625``.

    ``P`` is the standardised Pareto above, so the mix has mean 0 and standard deviation
    1 exactly (the theoretical values: a sample's moments are unstable in this tail).
    2¹⁸ draws from a fixed seed, sorted: the table through which the Gaussian process is
    mapped, as netem's own tables are.
    """
    rng = np.random.default_rng(20260101)
    n = 1 << 18
    x = np.sort((0.25 * rng.standard_normal(n) + 0.75 * _pareto_std(rng.random(n))) / math.sqrt(0.625))
    return _table(x)


def _table(sorted_samples: Array) -> Array:
    """A quantile table: the sorted samples, read-only (order statistic ``i`` at ``(i + ½)/n``)."""
    sorted_samples.setflags(write=False)
    return sorted_samples


def _quantile(table: Array, u: Array) -> Array:
    """Empirical quantile: linear between order statistics placed at ``(i + ½)/n``
    (the grid is uniform, so the position is computed, not searched)."""
    x = table
    n = len(x)
    pos = np.clip(np.asarray(u, dtype=float) * n - 0.5, 0.0, n - 1.0)
    i = np.minimum(pos.astype(np.intp), n - 2)
    return x[i] + (pos - i) * (x[i + 1] - x[i])


def jitter_samples(path: str | None) -> Array:
    """Quantile table (sorted samples, s) of a ``table`` jitter file:
    every number in it (``.npy``, or text separated by spaces, commas or newlines),
    read once per file version (path, mtime, size)."""
    if not path:
        raise ValueError("jitter dist 'table' needs a path to a sample file")
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"jitter table file not found: {p}")
    st = p.stat()
    return _read_samples(str(p.resolve()), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=8)
def _read_samples(path: str, mtime_ns: int, size: int) -> Array:
    p = Path(path)
    try:
        raw = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, delimiter="," if p.suffix == ".csv" else None)
    except ValueError as e:
        raise ValueError(f"jitter table {p}: not numbers ({e})") from None
    x = np.sort(np.asarray(raw, dtype=float).ravel())
    if x.size < 2 or not np.isfinite(x).all():
        raise ValueError(f"jitter table {p}: needs at least 2 finite samples, got {x.size}")
    return _table(x)


@dataclass(frozen=True)
class JitterParams:
    """Random delay variation added to the nominal delay.

    The process is a stationary AR(1) Gaussian ``z`` with lag-1 autocorrelation
    ``corr``, mapped through ``u = Φ(z)`` to the wanted marginal (a Gaussian copula), so
    the spread is exactly the configured one whatever the correlation (unlike
    tc-netem's ``(1−ρ)U + ρ·last``). For ``normal`` the values have lag-1 correlation
    exactly ``corr``; for the other marginals slightly less (the copula's).

    * ``normal``: ``scale·z`` (``scale`` = standard deviation, s).
    * ``uniform``: ``scale·(2u − 1)``, uniform on ``±scale`` s.
    * ``pareto``: ``scale·P⁻¹(u)`` with ``P`` a Pareto(α = 3) standardised to mean 0 and
      standard deviation 1: a heavy right tail, ``scale`` = standard deviation, s.
    * ``paretonormal``: tc-netem's mix ``0.25·normal + 0.75·pareto``, standardised, times
      ``scale`` (s), through a fixed quantile table.
    * ``table``: the empirical distribution of the samples in ``path`` (s, one per row,
      ``.npy`` or text), used as they are; ``scale`` is ignored.

    Attributes:
        dist: One of the kinds above, or ``none``.
        scale: Standard deviation (normal, pareto, paretonormal) or half-width (uniform), s.
        corr: Lag-1 autocorrelation of the Gaussian process, in ``[0, 1)``.
        path: Sample file of ``table``.
    """

    dist: Literal["none", "uniform", "normal", "pareto", "paretonormal", "table"] = "none"
    scale: float = 0.0
    corr: float = 0.0
    path: str | None = None

    def __post_init__(self) -> None:
        if self.dist == "table":
            if not self.path:
                raise ValueError("jitter dist 'table' needs a path to a sample file")
            try:
                jitter_samples(self.path)  # fail at configuration time, not mid-run
            except OSError as e:
                raise ValueError(str(e)) from None

    @property
    def active(self) -> bool:
        """Whether this adds anything."""
        if self.dist == "table":
            return True
        return self.dist != "none" and self.scale != 0.0

    def marginal(self, z: Array) -> Array:
        """Jitter values (s) for standard-normal values ``z`` (the copula's mapping)."""
        from scipy.special import ndtr

        z = np.asarray(z, dtype=float)
        if self.dist == "normal":
            return self.scale * z
        if self.dist == "uniform":
            return self.scale * (2.0 * ndtr(z) - 1.0)
        if self.dist == "pareto":
            return self.scale * _pareto_std(ndtr(-z))  # 1 − Φ(z), accurate in the tail
        if self.dist == "paretonormal":
            return self.scale * _quantile(_paretonormal_table(), ndtr(z))
        if self.dist == "table":
            return _quantile(jitter_samples(self.path), ndtr(z))
        return np.zeros_like(z)

    def sample(self, n: int, rng: np.random.Generator) -> Array:
        """``n`` consecutive jitter values, s."""
        if not self.active or n == 0:
            return np.zeros(n)
        from scipy.signal import lfilter  # lazy: the live processes rarely need it

        eps = rng.standard_normal(n)
        rho = self.corr
        if rho > 0.0:
            z0 = rng.standard_normal()
            z = lfilter([math.sqrt(1.0 - rho * rho)], [1.0, -rho], eps, zi=[rho * z0])[0]
        else:
            z = eps
        return self.marginal(z)


@dataclass(frozen=True)
class DelayParams:
    """One-way delay ``d(t)`` of a message sent at time ``t`` (s), before jitter.

    Kinds:

    * ``constant``: ``d = D``.
    * ``paper``: ``d = D + 0.1·D·cos(t)`` (paper Table I).
    * ``sine``: ``d = D + A·sin(2π f t + φ)`` (Sec. V: ``D = 0.1, A = 0.02, f = 1/2π``).
    * ``trace``: ``d`` interpolated from columns ``t, d`` of ``path``.

    Jitter is added, and the result clipped at 0.

    Attributes:
        kind: One of the kinds above.
        base: ``D``, s.
        amplitude: ``A``, s (``sine``).
        frequency: ``f``, Hz (``sine``).
        phase: ``φ``, rad (``sine``).
        path: Trace file (``trace``).
        jitter: Random variation added on top.
    """

    kind: Literal["constant", "paper", "sine", "trace"] = "paper"
    base: float = 0.0
    amplitude: float = 0.0
    frequency: float = 1.0 / (2.0 * math.pi)
    phase: float = 0.0
    path: str | None = None
    jitter: JitterParams = JitterParams()

    def nominal(self, t: Array) -> Array:
        """Deterministic part of the delay at send times ``t`` (s), s."""
        t = np.asarray(t, dtype=float)
        if self.kind == "constant":
            return np.full(t.shape, self.base)
        if self.kind == "paper":
            return self.base + 0.1 * self.base * np.cos(t)
        if self.kind == "sine":
            return self.base + self.amplitude * np.sin(2.0 * math.pi * self.frequency * t + self.phase)
        if self.kind == "trace":
            data = load_trace(self.path)
            return np.interp(t, data[:, 0], data[:, 1])
        raise ValueError(f"unknown delay kind {self.kind!r}")

    def nominal_at(self, t: float) -> float:
        """:meth:`nominal` at one time ``t`` (s), s, without arrays (the proxy's per-message path)."""
        if self.kind == "constant":
            return float(self.base)
        if self.kind == "paper":
            return self.base + 0.1 * self.base * math.cos(t)
        if self.kind == "sine":
            return self.base + self.amplitude * math.sin(2.0 * math.pi * self.frequency * t + self.phase)
        return float(self.nominal(np.array([t]))[0])

    def sample(self, t: Array, rng: np.random.Generator) -> Array:
        """Delays (s, ≥ 0) of messages sent at consecutive times ``t`` (s)."""
        return np.maximum(self.nominal(t) + self.jitter.sample(len(t), rng), 0.0)

    def upper_bound(self) -> float:
        """A bound on the nominal delay (s), ignoring unbounded jitter tails."""
        if self.kind == "trace":
            return float(np.max(load_trace(self.path)[:, 1]))
        return self.base + abs(self.amplitude) + 0.1 * abs(self.base)


@dataclass(frozen=True)
class LossParams:
    """Message loss.

    Kinds:

    * ``none``.
    * ``bernoulli``: each message lost with probability ``p``.
    * ``gilbert_elliott``: tc-netem's ``gemodel p r 1-h 1-k``: per message the state
      moves first (good→bad with ``p``, bad→good with ``r``), then one draw loses it
      with ``loss_bad`` (``1−h``) in bad or ``loss_good`` (``1−k``) in good. Long-run
      loss ``[p·loss_bad + r·loss_good]/(p + r)``; mean bad run ``1/r`` messages.

    Attributes:
        kind: One of the kinds above.
        p: Loss probability (``bernoulli``) or P(good→bad).
        r: P(bad→good).
        loss_bad: Loss probability in the bad state (``1−h``).
        loss_good: Loss probability in the good state (``1−k``).
    """

    kind: Literal["none", "bernoulli", "gilbert_elliott"] = "none"
    p: float = 0.0
    r: float = 1.0
    loss_bad: float = 1.0
    loss_good: float = 0.0

    def sample(self, n: int, rng: np.random.Generator) -> NDArray[np.bool_]:
        """Loss decisions for ``n`` consecutive messages (True = lost)."""
        if self.kind == "none" or n == 0:
            return np.zeros(n, dtype=bool)
        if self.kind == "bernoulli":
            return rng.random(n) < self.p
        bad = gilbert_elliott_states(n, self.p, self.r, rng)
        return rng.random(n) < np.where(bad, self.loss_bad, self.loss_good)


def gilbert_elliott_states(n: int, p: float, r: float, rng: np.random.Generator) -> NDArray[np.bool_]:
    """Bad-state flags of a two-state Markov chain over ``n`` messages.

    The chain starts good; before message ``i`` it moves good→bad with ``p`` and
    bad→good with ``r``. Runs are drawn as geometric lengths, so the cost is per run.
    """
    out = np.zeros(n, dtype=bool)
    i, bad = 0, False
    while i < n:
        q = r if bad else p
        run = n - i if q <= 0.0 else int(rng.geometric(q)) - 1  # messages before the move
        if bad:
            out[i : i + run] = True
        i += run
        if i < n:
            bad = not bad
            out[i] = bad
            i += 1
    return out


@dataclass(frozen=True)
class LinkParams:
    """One direction of the network.

    Attributes:
        delay: Delay model.
        loss: Loss model.
        duplicate: Probability that a delivered message is sent twice; the copy has
            its own jitter draw.
        order: ``timestamp`` releases each message at its own due time (reorders
            when the delay falls faster than the send period, like netem's tfifo);
            ``fifo`` never reorders (a message waits for the one before it, like TCP).
        outages: ``(start, duration)`` pairs, s: messages due inside are dropped.
    """

    delay: DelayParams = DelayParams()
    loss: LossParams = LossParams()
    duplicate: float = 0.0
    order: Literal["timestamp", "fifo"] = "timestamp"
    outages: tuple[tuple[float, float], ...] = ()

    @property
    def deterministic(self) -> bool:
        """True when no draw affects :meth:`arrivals` (no jitter, loss or duplication)."""
        return not self.delay.jitter.active and self.loss.kind == "none" and self.duplicate == 0.0

    def arrivals(self, t_send_ns: IntArray, rng: np.random.Generator) -> IntArray:
        """Arrival times (ns) of messages sent at ``t_send_ns``: shape ``(n, 2)``.

        Column 0 is the message, column 1 its duplicate; :data:`NEVER` where a copy
        does not exist or is lost. Draw order (delays, losses, duplicates, copy
        jitter) is fixed, so one seed gives one realisation.
        """
        n = len(t_send_ns)
        t = t_send_ns * 1e-9
        d = self.delay.sample(t, rng)
        lost = self.loss.sample(n, rng)
        dup = (rng.random(n) < self.duplicate) & ~lost
        d_copy = np.maximum(self.delay.nominal(t) + self.delay.jitter.sample(n, rng), 0.0)
        out = np.full((n, 2), NEVER, dtype=np.int64)
        out[:, 0] = np.where(lost, NEVER, t_send_ns + np.round(d * 1e9).astype(np.int64))
        out[:, 1] = np.where(dup, t_send_ns + np.round(d_copy * 1e9).astype(np.int64), NEVER)
        if self.order == "fifo":
            first = out[:, 0].copy()
            delivered = first != NEVER
            running = np.maximum.accumulate(np.where(delivered, first, np.iinfo(np.int64).min))
            out[:, 0] = np.where(delivered, running, NEVER)
            out[:, 1] = np.where(dup, np.maximum(out[:, 1], out[:, 0]), NEVER)
        for start, duration in self.outages:
            lo, hi = round(start * 1e9), round((start + duration) * 1e9)
            out[(out >= lo) & (out < hi)] = NEVER
        return out


def freshest_index(arrival_ns: IntArray, recv_period_ns: int, n_recv: int, sender_first: bool) -> IntArray:
    """For each receiver tick, the index of the freshest message it holds (−1: none).

    Receiver tick ``k`` runs at ``k·recv_period_ns``. A message is usable at a tick
    that is later than its arrival, or at the same instant if the sender's tick is
    processed first (``sender_first``). The receiver keeps the highest sequence number
    seen, so late, duplicated and reordered messages never replace a newer one.

    Args:
        arrival_ns: Arrival times from :meth:`LinkParams.arrivals`, shape ``(n, c)``.
        recv_period_ns: Receiver period, ns.
        n_recv: Number of receiver ticks.
        sender_first: Tie rule (True: arrival == tick time counts).
    """
    out = np.empty(n_recv, np.int64)
    _freshest(
        np.ascontiguousarray(arrival_ns, np.int64).reshape(len(arrival_ns), -1), recv_period_ns, sender_first, out
    )
    return out


@kernel
def _freshest(arrival_ns: IntArray, recv_period_ns: int, sender_first: bool, out: IntArray) -> None:
    """:func:`freshest_index` into ``out`` (``(n_recv,)``): each copy's first usable
    tick gets the highest sequence number usable there, then a running maximum."""
    out[:] = -1
    n_recv = out.shape[0]
    for seq in range(arrival_ns.shape[0]):
        for c in range(arrival_ns.shape[1]):
            a = arrival_ns[seq, c]
            if a == NEVER:
                continue
            k = -(-a // recv_period_ns) if sender_first else a // recv_period_ns + 1
            if k < n_recv and out[k] < seq:
                out[k] = seq
    for k in range(1, n_recv):
        if out[k] < out[k - 1]:
            out[k] = out[k - 1]
