"""The netem proxy: subscribes to ``teleop/S/<dir>/tx``, impairs, republishes to
``teleop/S/<dir>/rx``. Payloads are forwarded as opaque bytes.

Threads: zenoh's subscriber callbacks decide each message's fate (:class:`Impairer`)
and push its release times on one heap; one release thread sleeps until the earliest
due time and publishes. A queryable serves and changes the settings; a telemetry
thread publishes statistics. The proxy owns only queues and impairment state.
"""

from __future__ import annotations

import contextlib
import dataclasses
import heapq
import itertools
import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import msgpack
import numpy as np
import zenoh

from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.config import ConfigError
from tbps_teleop.netem import settings as st
from tbps_teleop.netem.engine import Decision, Impairer
from tbps_teleop.netem.settings import DIRECTIONS, NetemSettings
from tbps_teleop.runtime.args import output_file
from tbps_teleop.runtime.auth import Authenticator, AuthError, ReplayGuard, open_request
from tbps_teleop.runtime.link import Keys
from tbps_teleop.runtime.realtime import ThreadRaiser, request_realtime


@dataclass
class DirectionStats:
    """Counters and recent timing of one direction."""

    received: int = 0
    sent: int = 0
    dropped: int = 0
    duplicated: int = 0
    applied: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    residual: deque[float] = field(default_factory=lambda: deque(maxlen=2000))

    def copy(self) -> DirectionStats:
        """A copy to summarise outside the proxy's lock (the deques copied, ~10 µs)."""
        return dataclasses.replace(self, applied=self.applied.copy(), residual=self.residual.copy())

    def summary(self, queue: int, configured: float) -> dict[str, Any]:
        applied = np.fromiter(self.applied, float)
        residual = np.fromiter(self.residual, float)
        p50, p99 = np.percentile(residual, [50, 99]) if len(residual) else (None, None)
        return {
            "received": self.received,
            "sent": self.sent,
            "dropped": self.dropped,
            "duplicated": self.duplicated,
            "loss_rate": self.dropped / self.received if self.received else 0.0,
            "queue": queue,
            "configured_delay_s": configured,
            "applied_delay_mean_s": float(applied.mean()) if len(applied) else None,
            "applied_delay_last_s": float(applied[-1]) if len(applied) else None,
            "residual_p50_s": None if p50 is None else float(p50),
            "residual_p99_s": None if p99 is None else float(p99),
        }


class Proxy:
    """The running proxy of one session.

    Args:
        session: An open zenoh session.
        keys: The session's key expressions.
        settings: Initial settings.
        log: Optional decision log (JSON lines), one line per message.
        clock: Monotonic clock, s.
        auth: Checks the tags of control requests.
        rt_priority: ``SCHED_FIFO`` priority asked for the release thread (0: none; if the
            OS refuses, ``rt_refused`` says why and it runs normally). Once granted, the
            threads that run the proxy's callbacks get it too (:class:`ThreadRaiser`):
            they take the lock and the GIL the release thread needs, and one preempted by
            an ordinary process while holding them would hold back every release.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        settings: NetemSettings,
        log: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
        auth: Authenticator | None = None,
        rt_priority: int = 0,
    ) -> None:
        self.session = session
        self.auth = auth if auth is not None else Authenticator(keys.session)
        self.replay = ReplayGuard()
        self.refused = 0  # requests refused for a bad tag, a stale time or a replay
        self.rt_priority = rt_priority  # SCHED_FIFO priority of the release thread (0: normal scheduling)
        self.rt_refused: str | None = None
        self.raiser = ThreadRaiser()  # the threads sharing the lock and GIL with the release thread
        self.keys = keys
        self.clock = clock
        self.start = clock()
        self.settings = settings
        self.lock = threading.Lock()  # the heap, the engines, the statistics and the settings
        # Held while the release thread sleeps; released to wake it early (a message due
        # sooner, or closing). A plain lock: its timed acquire is one C call, where a
        # Condition's wait is a few µs of Python at every release.
        self._wake = threading.Lock()
        self._wake.acquire()
        self.heap: list[tuple[float, int, str, bytes, int]] = []
        self.counter = itertools.count()
        self.engines = {
            d: Impairer(
                getattr(settings, d).link(),
                seed=_seed(settings.seed, i),
                rate=getattr(settings, d).rate,
                start=self.start,
            )
            for i, d in enumerate(DIRECTIONS)
        }
        self.stats = {d: DirectionStats() for d in DIRECTIONS}
        self.log = log
        if log is not None:  # one header line: the proxy clock's zero on this machine's monotonic clock
            log.write(json.dumps({"dir": "meta", "start_monotonic": self.start}) + "\n")
        self.running = True
        self.pubs = {
            d: session.declare_publisher(
                keys.rx(d),
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME,
                express=True,
            )
            for d in DIRECTIONS
        }
        for d in DIRECTIONS:
            session.declare_subscriber(keys.tx(d), self._on_message(d))
        session.declare_queryable(f"teleop/{keys.session}/netem/config", self._on_query)
        self.tel = session.declare_publisher(keys.telemetry("netem"), congestion_control=zenoh.CongestionControl.DROP)
        self.token = session.liveliness().declare_token(keys.alive("netem"))
        self.releaser = threading.Thread(target=self._release_loop, name="netem-release", daemon=True)
        self.releaser.start()

    # ------------------------------------------------------------------ data path
    def _on_message(self, direction: str) -> Callable[[zenoh.Sample], None]:
        eng, stats = self.engines[direction], self.stats[direction]
        heap, lock, counter, clock, raiser, push = (
            self.heap,
            self.lock,
            self.counter,
            self.clock,
            self.raiser,
            heapq.heappush,
        )

        def cb(sample: zenoh.Sample) -> None:
            raiser()
            now = clock()
            data = sample.payload.to_bytes()
            with lock:
                dec = eng.decide(now, len(data))
                stats.received += 1
                if dec.dropped:
                    stats.dropped += 1
                if dec.duplicated:
                    stats.duplicated += 1
                if dec.delay == dec.delay:  # not NaN: it was delayed
                    stats.applied.append(dec.delay)
                head = heap[0][0] if heap else math.inf
                releases = dec.releases
                for due in releases:
                    push(heap, (due, next(counter), direction, data, dec.index))
                if releases and min(releases) < head:  # due before the release thread's wake-up
                    self._wake_releaser()
                if self.log is not None:
                    self._log(direction, dec)

        return cb

    def _wake_releaser(self) -> None:
        """Wake the release thread now (it then sleeps again until the earliest due time)."""
        with contextlib.suppress(RuntimeError):  # already woken, not yet asleep again: it will look at the heap
            self._wake.release()

    def _log(self, direction: str, dec: Decision) -> None:
        assert self.log is not None
        row = {
            "dir": direction,
            "i": dec.index,
            "arrival": round(dec.arrival - self.start, 9),
            "delay": None if math.isnan(dec.delay) else round(dec.delay, 9),
            "dropped": dec.dropped,
            "duplicated": dec.duplicated,
            "releases": [round(r - self.start, 9) for r in dec.releases],
        }
        self.log.write(json.dumps(row) + "\n")

    def _release_loop(self) -> None:
        """Publish each queued message at its due time.

        The thread sleeps until the earliest due time (a timed acquire of a lock the
        callbacks release only when a message arrives that is due sooner), then publishes
        everything due. It never spins: its cost is one wake-up per release time, and its
        lateness is the OS's wake-up latency (``live.realtime`` scheduling makes that small
        under load; ``docs/benchmarks.md``).
        """
        if self.rt_priority:
            self.rt_refused = request_realtime(self.rt_priority)
            if self.rt_refused is None:
                self.raiser.enable(self.rt_priority)
        heap, lock, wake, clock = self.heap, self.lock, self._wake, self.clock
        pubs, stats, engines = self.pubs, self.stats, self.engines
        while self.running:
            with lock:
                wait = heap[0][0] - clock() if heap else None
            if wait is None:
                wake.acquire()  # nothing queued: until a message (or closing) wakes it
            elif wait > 0:
                wake.acquire(timeout=wait)  # at the earliest due time, or sooner when woken
            batch = []
            with lock:
                if not self.running:
                    return
                now = clock()
                while heap and heap[0][0] <= now:  # everything due goes out together
                    due, _, direction, data, index = heapq.heappop(heap)
                    eng = engines[direction]
                    if (eng.link.outages or eng.blackouts) and eng.in_outage(due):  # a blackout begun while queued
                        stats[direction].dropped += 1
                        if self.log is not None:
                            self.log.write(
                                json.dumps(
                                    {
                                        "dir": direction,
                                        "i": index,
                                        "dropped": True,
                                        "at_release": round(due - self.start, 9),
                                    }
                                )
                                + "\n"
                            )
                        continue
                    batch.append((due, direction, data))
            for due, direction, data in batch:
                pubs[direction].put(data)
                sent = clock()
                s = stats[direction]
                s.sent += 1
                s.residual.append(sent - due)

    # ------------------------------------------------------------------ control
    def apply(self, update: dict[str, Any]) -> NetemSettings:
        """Merge a partial update atomically; raises :class:`ConfigError` (old settings kept).

        ``{"blackout": {"duration": s, "direction": "both"|"l2f"|"f2l", "start": s}}`` adds an
        outage starting at ``start`` s after the proxy started (default: now).
        """
        update = dict(update)
        blackout = update.pop("blackout", None)
        with self.lock:
            new = st.merge(self.settings, update) if update else self.settings
            if blackout is not None:
                dirs, duration = blackout_args(blackout)
            for d in DIRECTIONS:
                self.engines[d].configure(getattr(new, d).link(), getattr(new, d).rate)
            if blackout is not None:
                begin = self.start + blackout["start"] if "start" in blackout else self.clock()
                for d in dirs:
                    self.engines[d].blackout(begin, duration)
            self.settings = new
            return new

    def snapshot(self) -> dict[str, Any]:
        """Current settings and statistics (JSON-serialisable).

        Only copies are taken under the lock the data path shares (tens of µs); the
        percentiles and the settings' dictionary are computed after it is released, so a
        snapshot never holds back a release."""
        with self.lock:
            rel = self.clock() - self.start
            queued = {d: 0 for d in DIRECTIONS}
            for e in self.heap:
                queued[e[2]] += 1
            settings, refused = self.settings, self.refused
            stats = {d: self.stats[d].copy() for d in DIRECTIONS}
        return {
            "settings": cfgmod.to_dict(settings),
            "t": rel,
            "refused": refused,
            "stats": {
                d: stats[d].summary(queued[d], float(getattr(settings, d).delay.nominal(np.array([rel]))[0]))
                for d in DIRECTIONS
            },
        }

    def _on_query(self, query: zenoh.Query) -> None:
        self.raiser()
        with query:
            try:
                raw = query.payload.to_bytes() if query.payload is not None else b""
                try:
                    req = open_request(self.auth, "netem", raw, self.replay)
                except AuthError:
                    self.refused += 1
                    raise
                update = req.get("update")
                if update is not None:
                    self.apply(update)
                query.reply(query.key_expr, json.dumps(self.snapshot()).encode())
            except ConfigError as e:
                query.reply_err(json.dumps({"error": str(e)}).encode())

    def publish_telemetry(self) -> None:
        self.raiser()
        snap = self.snapshot()
        msg = {"v": 1, "role": "netem", "session": self.keys.session, "netem": snap}
        self.tel.put(self.auth.seal("telemetry", msgpack.packb(msg)))

    def close(self) -> None:
        with self.lock:
            self.running = False
        self._wake_releaser()
        self.releaser.join(timeout=2.0)
        self.token.undeclare()


def blackout_args(b: Any) -> tuple[tuple[str, ...], float]:
    """The directions and duration (s) of a ``blackout`` request or timeline event,
    ``{duration: s, direction: both|l2f|f2l}``; :class:`ConfigError` if malformed."""
    if not isinstance(b, dict):
        raise ConfigError("blackout: expected {duration: s, direction: both|l2f|f2l}")
    duration = b.get("duration")
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not 0 < duration <= 3600:
        raise ConfigError(f"blackout.duration: must be in (0, 3600] s, got {duration!r}")
    start = b.get("start", 0.0)
    if isinstance(start, bool) or not isinstance(start, (int, float)) or start < 0:
        raise ConfigError(f"blackout.start: must be >= 0 s, got {start!r}")
    if set(b) - {"duration", "direction", "start"}:
        raise ConfigError(f"blackout: unknown keys {sorted(set(b) - {'duration', 'direction', 'start'})}")
    direction = b.get("direction", "both")
    if direction not in ("both", *DIRECTIONS):
        raise ConfigError(f"blackout.direction: must be both, l2f or f2l, got {direction!r}")
    return (DIRECTIONS if direction == "both" else (direction,)), float(duration)


def _seed(seed: int, i: int) -> int:
    return int(np.random.SeedSequence([seed, i]).generate_state(1)[0])


def open_log(path: str | None) -> TextIO | None:
    """Open the decision log for writing; :class:`ConfigError` if impossible."""
    if path is None:
        return None
    try:
        return output_file("--log", path).open("w", buffering=1 << 16)
    except OSError as e:
        raise ConfigError(f"--log {path}: {e.strerror or e}") from None
