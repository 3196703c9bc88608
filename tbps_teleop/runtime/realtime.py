"""A fixed-rate loop on the process's monotonic clock: deadlines, bounded catch-up,
lateness statistics.

Tick ``k`` is due at ``t0 + k·period``. When the loop is late it runs the missed ticks
back to back (the device simulation always steps by its nominal period, so the
physics stays consistent), at most ``max_catchup`` of them; beyond that it drops
them (counted in ``skipped``) and re-anchors the schedule.
"""

from __future__ import annotations

import array
import math
import os
import threading
import time
from collections.abc import Callable, Sequence, Set
from dataclasses import dataclass, field

import numpy as np

from tbps_teleop.core.config import ConfigError

#: Ticks the lateness and work rings hold (the percentiles' window).
RING = 4096


@dataclass
class LoopStats:
    """Loop timing since start.

    Attributes:
        ticks: Ticks run.
        late: Ticks that started more than ``late_threshold`` after their deadline.
        overruns: Ticks whose work took longer than one period.
        skipped: Ticks dropped because the loop fell more than ``max_catchup`` behind.
        lateness: Ring of the most recent lateness values, s (start − deadline); tick
            ``k`` at index ``k % RING``.
        work: Ring of the most recent work durations, s, indexed as ``lateness``.
    """

    ticks: int = 0
    late: int = 0
    overruns: int = 0
    skipped: int = 0
    # C doubles in a Python array: the loop stores one float per tick at about a list's
    # cost, and the summary reads them without a copy (numpy.frombuffer).
    lateness: array.array = field(default_factory=lambda: array.array("d", bytes(8 * RING)))
    work: array.array = field(default_factory=lambda: array.array("d", bytes(8 * RING)))

    def summary(self) -> dict[str, float | int]:
        """Counters plus median/p99/max of lateness and work over the ring, s."""
        n = min(self.ticks, RING)
        if n:
            rings = np.empty((2, n))
            rings[0], rings[1] = np.frombuffer(self.lateness)[:n], np.frombuffer(self.work)[:n]
            (lat50, wrk50), (lat99, wrk99), (lat_max, _) = quantiles(rings, (0.5, 0.99, 1.0))
        else:
            lat50 = wrk50 = lat99 = wrk99 = lat_max = 0.0
        return {
            "ticks": self.ticks,
            "late": self.late,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "lateness_p50_s": lat50,
            "lateness_p99_s": lat99,
            "lateness_max_s": lat_max,
            "work_p50_s": wrk50,
            "work_p99_s": wrk99,
        }


def quantiles(a: np.ndarray, qs: Sequence[float]) -> list[list[float]]:
    """Quantiles ``qs`` (each in [0, 1]) of each row of ``a`` (``(rows, n)``, n ≥ 1):
    ``out[j][r]`` is row ``r``'s quantile ``qs[j]``, the same values as
    ``numpy.quantile``'s default (linear interpolation between the order statistics at
    ``q·(n − 1)``), from one partial sort instead of a full one per quantile."""
    n = a.shape[1]
    pos = [q * (n - 1) for q in qs]
    lo = [math.floor(p) for p in pos]
    hi = [min(i + 1, n - 1) for i in lo]
    part = np.partition(a, sorted({*lo, *hi}), axis=1)
    out = []
    for p, i, j in zip(pos, lo, hi, strict=True):
        t = p - i
        below, above = part[:, i], part[:, j]
        d = above - below
        # numpy's own interpolation, exact at both ends: from above when t ≥ 1/2
        out.append((above - d * (1 - t) if t >= 0.5 else below + d * t).tolist())
    return out


class Rate:
    """Deadline scheduler for a loop of fixed ``period`` (s).

    Use::

        rate = Rate(0.001)
        while running:
            rate.wait()        # returns when the next tick is due (or at once if late)
            ...work...
            rate.done()        # records the work time

    Args:
        period: Tick period, s.
        max_catchup: Most ticks run back to back after a stall before dropping.
        late_threshold: Lateness above which a tick counts as late, s.
        clock: Monotonic clock, s (injectable for tests).
        sleep: Sleep function, s.
    """

    def __init__(
        self,
        period: float,
        max_catchup: int = 20,
        late_threshold: float = 0.0005,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period!r}")
        self.period = period
        self.max_catchup = max_catchup
        self.late_threshold = late_threshold
        self.clock = clock
        self._sleep = sleep
        self.stats = LoopStats()
        self.t0 = clock()
        self._k = 0  # index of the next tick
        self._start = self.t0

    def wait(self) -> float:
        """Sleep until the next tick is due; return its lateness (s, ≥ 0)."""
        period = self.period
        due = self.t0 + self._k * period
        now = self.clock()
        if now < due:
            self._sleep(due - now)
            now = self.clock()
        late = now - due
        if late >= period:  # a tick or more behind: caught up, or dropped beyond max_catchup
            behind = int(late / period)
            if behind > self.max_catchup:
                drop = behind - self.max_catchup
                self.stats.skipped += drop
                self._k += drop
                late = now - (self.t0 + self._k * period)
        lateness = late if late > 0.0 else 0.0
        stats = self.stats
        stats.lateness[stats.ticks % RING] = lateness
        if lateness > self.late_threshold:
            stats.late += 1
        self._start = now
        self._k += 1
        stats.ticks += 1
        return lateness

    def done(self) -> float:
        """Mark the end of this tick's work; return its duration, s."""
        work = self.clock() - self._start
        stats = self.stats
        stats.work[(stats.ticks - 1) % RING] = work
        if work > self.period:
            stats.overruns += 1
        return work


def request_realtime(priority: int) -> str | None:
    """Ask the OS to run the calling thread with ``SCHED_FIFO`` at ``priority`` (1–98).

    A real-time thread is woken at its deadline even when the cores are busy with
    other work (a browser, the other processes), which is what keeps a 1 kHz loop's
    lateness below a millisecond on a loaded machine. The loop sleeps every tick, so it
    never monopolises a core; Linux also caps real-time threads at
    ``/proc/sys/kernel/sched_rt_runtime_us`` (95 % by default).

    Returns:
        None if granted, else why not (e.g. "not permitted": run as root, give the
        interpreter ``CAP_SYS_NICE`` or raise ``ulimit -r``).
    """
    if not hasattr(os, "sched_setscheduler"):
        return "not supported on this OS"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return "not permitted (needs root, CAP_SYS_NICE or ulimit -r >= the priority)"
    except OSError as e:
        return str(e)
    return None


def parse_cpus(text: str, flag: str = "--cpus") -> frozenset[int]:
    """The cores of a list such as ``0``, ``2,3`` or ``0-1,4`` (Linux's numbering).

    Raises:
        ConfigError: naming ``flag``, for a list that does not parse, or a core this
            process may not run on (outside its ``sched_getaffinity``).
    """
    cpus: set[int] = set()
    try:
        for part in text.split(","):
            lo, dash, hi = part.strip().partition("-")
            first, last = int(lo), int(hi if dash else lo)
            if first < 0 or last < first:
                raise ValueError(part)
            cpus.update(range(first, last + 1))
    except ValueError:
        raise ConfigError(f"{flag} {text!r}: not a list of cores (e.g. 0, 2,3 or 0-1)") from None
    allowed = os.sched_getaffinity(0)
    if not cpus <= allowed:
        outside = ",".join(map(str, sorted(cpus - allowed)))
        mine = ",".join(map(str, sorted(allowed)))
        raise ConfigError(f"{flag} {text!r}: {outside} not among the cores this process may run on ({mine})")
    return frozenset(cpus)


def pin_process(cpus: Set[int], pid: int | None = None) -> None:
    """Run every thread of process ``pid`` (None: this one) on ``cpus`` only, and the
    threads it starts later (they inherit their creator's cores): Zenoh's, the callbacks',
    the control loop.

    On a VM, waking a thread on another core is an inter-processor interrupt through the
    hypervisor; a process whose threads share one core has none of those between its
    control loop, its packet callback and Zenoh's threads (what it saves:
    ``bench/affinity.py``). A pinned thread cannot move to another core when its own is
    busy.
    """
    for tid in os.listdir(f"/proc/{'self' if pid is None else pid}/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except ProcessLookupError:  # the thread ended meanwhile
            continue


class ThreadRaiser:
    """Raises every thread that calls it to ``SCHED_FIFO`` at ``priority``, once per thread.

    The control loop is a real-time thread, but it needs the GIL, and other threads of
    the process take it too (Zenoh's callback threads, the recorder's writer). One of
    them preempted by an ordinary process while it holds the GIL stalls the loop until
    the OS runs it again, milliseconds on a busy machine (priority inversion through
    the GIL). Callers put ``raiser()`` at the top of every callback; it does nothing
    until :meth:`enable` (called once the loop itself was granted ``SCHED_FIFO``).
    """

    def __init__(self) -> None:
        self.priority = 0
        self._raised: set[int] = set()
        self.refused: str | None = None

    def enable(self, priority: int) -> None:
        """From now on, raise each calling thread to ``priority`` (1–98)."""
        self.priority = priority

    def __call__(self) -> None:
        if not self.priority:
            return
        tid = threading.get_ident()  # (not get_native_id: that is a system call on every callback)
        if tid in self._raised:
            return
        self._raised.add(tid)
        why = request_realtime(self.priority)
        if why is not None:
            self.refused = why
