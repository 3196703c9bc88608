"""Wire format (msgpack, versioned) and the receiver rule shared by every process.

A packet is one msgpack map (``docs/protocol.md``)::

    {"ver": 1, "k": "l2f"|"f2l", "run": int, "seq": int, "t": float, "dt": float,
     "dof": int, <signal fields>: [float × dof], "echo": [t, held]}

* ``run``: the sender's start time in µs since the epoch (:func:`new_run`); a larger
  ``run`` means the peer restarted (its sequence numbers and cumulative energies start
  again from zero). Packets of an older run are stale.
* ``seq``: per-run sequence number, +1 per tick. ``t``: sender's monotonic clock, s.
  ``dt``: sender's period, s. ``dof``: 1..6.
* ``l2f`` signals: ``v`` (m/s), ``e_in``, ``e_hand``, ``e_lc`` (J, cumulative).
  ``f2l`` signals: ``f`` (N), ``e_ret`` (J, cumulative).
* ``echo``: the ``t`` of the freshest packet received from the peer and how long it
  was held before this packet was sent (s): the peer gets its round trip from it.

:func:`decode` checks everything (size, version, kind, types, DoF, finiteness, energy
signs) and raises :class:`MalformedPacket` naming the field; nothing unchecked reaches
a controller. :class:`Receiver` keeps the freshest packet per the stabilizer rule:
highest sequence number wins, stale and duplicate packets are dropped and counted.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import msgpack
import numpy as np

from teleop.stabilizers.base import F2L, L2F

VERSION = 1
#: Packets larger than this are refused before they are unpacked, bytes.
MAX_PACKET = 2048
Kind = Literal["l2f", "f2l"]
SIGNALS: dict[str, tuple[str, ...]] = {"l2f": L2F._fields, "f2l": F2L._fields}
ENERGIES = {"e_in", "e_hand", "e_lc", "e_ret"}


#: Largest forward jump of ``seq`` accepted within a run (≈ 2.8 h at 1 kHz); larger
#: jumps are far-future replays and count as malformed.
MAX_SEQ_JUMP = 10_000_000
#: How far in the future (µs, receiver's wall clock) a ``run`` may start.
MAX_RUN_SKEW_US = 3_600_000_000


def new_run() -> int:
    """A run id for a process starting now: wall-clock µs (increases across restarts)."""
    return time.time_ns() // 1000


class MalformedPacket(ValueError):
    """A packet that fails validation; ``str()`` names the field."""


@dataclass(frozen=True)
class Packet:
    """A validated packet.

    Attributes:
        kind: ``l2f`` or ``f2l``.
        run: Sender's run id.
        seq: Sequence number within the run.
        t: Sender clock at send, s.
        dt: Sender period, s.
        signals: ``L2F`` or ``F2L`` of 1-D arrays (length ``dof``).
        echo: ``(t, held)`` echo of the peer's clock, or None.
    """

    kind: Kind
    run: int
    seq: int
    t: float
    dt: float
    signals: L2F | F2L
    echo: tuple[float, float] | None = None

    @property
    def dof(self) -> int:
        return int(self.signals[0].shape[0])


def encode(
    kind: Kind,
    run: int,
    seq: int,
    t: float,
    dt: float,
    signals: L2F | F2L,
    echo: tuple[float, float] | None = None,
) -> bytes:
    """Serialise one packet (signals: 1-D arrays of length ``dof``)."""
    body: dict[str, Any] = {
        "ver": VERSION,
        "k": kind,
        "run": run,
        "seq": seq,
        "t": float(t),
        "dt": float(dt),
        "dof": len(signals[0]),
    }
    for name, value in zip(SIGNALS[kind], signals, strict=True):
        body[name] = [float(x) for x in value]
    if echo is not None:
        body["echo"] = [float(echo[0]), float(echo[1])]
    return msgpack.packb(body)


def _number(obj: dict[str, Any], key: str) -> float:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MalformedPacket(f"{key}: expected a number, got {type(v).__name__}")
    if not math.isfinite(v):
        raise MalformedPacket(f"{key}: not finite")
    return float(v)


def _integer(obj: dict[str, Any], key: str, lo: int, hi: int) -> int:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise MalformedPacket(f"{key}: expected an integer, got {type(v).__name__}")
    if not lo <= v <= hi:
        raise MalformedPacket(f"{key}: {v} outside [{lo}, {hi}]")
    return v


def decode(data: bytes, kind: Kind, dof: int) -> Packet:
    """Validate and decode one packet of ``kind`` with ``dof`` degrees of freedom.

    Raises:
        MalformedPacket: naming the first field that is wrong.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MalformedPacket("payload: not bytes")
    if len(data) > MAX_PACKET:
        raise MalformedPacket(f"payload: {len(data)} bytes > {MAX_PACKET}")
    try:
        obj = msgpack.unpackb(
            bytes(data), raw=False, strict_map_key=True, max_array_len=64, max_map_len=32,
            max_str_len=64, max_bin_len=0, max_ext_len=0,
        )  # fmt: skip
    except Exception as e:  # msgpack raises several types for bad input
        raise MalformedPacket(f"payload: not msgpack ({type(e).__name__})") from None
    if not isinstance(obj, dict):
        raise MalformedPacket("payload: not a map")
    if obj.get("ver") != VERSION:
        raise MalformedPacket(f"ver: protocol version {obj.get('ver')!r}, expected {VERSION}")
    if obj.get("k") != kind:
        raise MalformedPacket(f"k: kind {obj.get('k')!r}, expected {kind!r}")
    run = _integer(obj, "run", 0, 2**63 - 1)
    seq = _integer(obj, "seq", 0, 2**63 - 1)
    t = _number(obj, "t")
    dt = _number(obj, "dt")
    if not 0 < dt <= 1.0:
        raise MalformedPacket(f"dt: {dt} outside (0, 1] s")
    if _integer(obj, "dof", 1, 6) != dof:
        raise MalformedPacket(f"dof: {obj['dof']}, expected {dof}")
    values = []
    for name in SIGNALS[kind]:
        arr = obj.get(name)
        if not isinstance(arr, list) or len(arr) != dof:
            raise MalformedPacket(f"{name}: expected a list of {dof} numbers")
        if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in arr):
            raise MalformedPacket(f"{name}: expected numbers")
        a = np.array(arr, dtype=float)
        if not np.isfinite(a).all():
            raise MalformedPacket(f"{name}: not finite")
        if name in ENERGIES and (a < 0).any():
            raise MalformedPacket(f"{name}: negative energy")
        values.append(a)
    echo = None
    if "echo" in obj:
        e = obj["echo"]
        if not (isinstance(e, list) and len(e) == 2):
            raise MalformedPacket("echo: expected [t, held]")
        echo_obj = {"echo.t": e[0], "echo.held": e[1]}
        echo = (_number(echo_obj, "echo.t"), _number(echo_obj, "echo.held"))
    signals: L2F | F2L = L2F(*values) if kind == "l2f" else F2L(*values)
    return Packet(kind=kind, run=run, seq=seq, t=t, dt=dt, signals=signals, echo=echo)


@dataclass
class LinkStats:
    """Counters of one receiving direction (all cumulative)."""

    received: int = 0
    accepted: int = 0
    stale: int = 0
    duplicate: int = 0
    malformed: int = 0
    lost: int = 0
    restarts: int = 0
    overrun: int = 0
    last_error: str = ""

    def as_dict(self) -> dict[str, int | str]:
        return dict(self.__dict__)


@dataclass
class Receiver:
    """Keeps the freshest valid packet of one direction; thread-safe.

    ``offer`` runs on the transport's thread (decode, validate, compare, store: no
    blocking); ``latest`` runs on the control loop. The rule is the stabilizers'
    one: the highest sequence number of the current run wins; a packet from a new
    ``run`` (the peer restarted) replaces everything and is counted in ``restarts``.

    A flood guard runs before any decoding: a token bucket of ``burst`` packets refilled
    at ``max_rate`` packets/s. Packets beyond it are dropped undecoded and counted in
    ``overrun``, so a flood costs the transport thread a counter update per packet
    instead of a decode (a legitimate peer sends at most a few kHz, duplicates included).

    Attributes:
        kind: Direction received.
        dof: Expected degrees of freedom.
        max_rate: Packets per second decoded at most, sustained.
        burst: Packets decoded at most in one burst.
    """

    kind: Kind
    dof: int
    max_rate: float = 5000.0
    burst: float = 200.0
    stats: LinkStats = field(default_factory=LinkStats)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _best: Packet | None = field(default=None, repr=False)
    _arrival: float = field(default=-math.inf, repr=False)
    _tokens: float = field(default=-1.0, repr=False)
    _refilled: float = field(default=0.0, repr=False)

    def offer(self, data: bytes, now: float) -> bool:
        """Consider one raw packet received at ``now`` (s); True if it became the freshest."""
        if self._tokens < 0:  # the first packet finds a full bucket
            self._tokens, self._refilled = self.burst, now
        self._tokens = min(self.burst, self._tokens + (now - self._refilled) * self.max_rate)
        self._refilled = now
        if self._tokens < 1.0:  # (offer runs on one transport thread: no lock needed here)
            self.stats.overrun += 1
            return False
        self._tokens -= 1.0
        try:
            pkt = decode(data, self.kind, self.dof)
        except MalformedPacket as e:
            with self._lock:
                self.stats.received += 1
                self.stats.malformed += 1
                self.stats.last_error = str(e)
            return False
        with self._lock:
            self.stats.received += 1
            best = self._best
            if pkt.run > new_run() + MAX_RUN_SKEW_US:
                self.stats.malformed += 1
                self.stats.last_error = "run: starts in the future"
                return False
            if best is not None and pkt.run == best.run:
                if pkt.seq == best.seq:
                    self.stats.duplicate += 1
                    return False
                if pkt.seq < best.seq:
                    self.stats.stale += 1
                    return False
                if pkt.seq - best.seq > MAX_SEQ_JUMP:
                    self.stats.malformed += 1
                    self.stats.last_error = f"seq: jump of {pkt.seq - best.seq}"
                    return False
                self.stats.lost += pkt.seq - best.seq - 1
            elif best is not None:
                if pkt.run < best.run:  # a late packet from before the peer restarted
                    self.stats.stale += 1
                    return False
                self.stats.restarts += 1
            self._best, self._arrival = pkt, now
            self.stats.accepted += 1
            return True

    def latest(self) -> tuple[Packet | None, float]:
        """The freshest packet and its arrival time (s; −inf if none yet)."""
        with self._lock:
            return self._best, self._arrival


class Baseline:
    """Turns the peer's per-run cumulative energies into effective budgets.

    * First packet ever: the energies the peer had already sent (to someone else, or
      before this process started) are not ours: they become the baseline,
      ``effective = received − received_at_first_contact``.
    * The peer restarted (new ``run``, energies back near zero): what was received
      before stays valid, ``effective = last_effective + received``.
    * Effective energies never decrease.

    So a restart of either side lets teleoperation resume without resetting the other
    side's stabilizer, and every invariant keeps holding with the effective values.
    """

    def __init__(self, kind: Kind) -> None:
        self.kind = kind
        self.names = [n for n in SIGNALS[kind] if n in ENERGIES]
        self.run: int | None = None
        self._offset: dict[str, np.ndarray] = {}
        self._last: dict[str, np.ndarray] = {}

    def apply(self, pkt: Packet) -> L2F | F2L:
        """The packet's signals with effective cumulative energies."""
        raw = pkt.signals._asdict()
        if self.run is None:
            self._offset = {n: -raw[n] for n in self.names}
            self._last = {n: np.zeros_like(raw[n]) for n in self.names}
        elif pkt.run != self.run:
            self._offset = {n: self._last[n].copy() for n in self.names}
        self.run = pkt.run
        for n in self.names:
            eff = np.maximum(raw[n] + self._offset[n], self._last[n])
            self._last[n] = eff
            raw[n] = eff
        return type(pkt.signals)(**raw)
