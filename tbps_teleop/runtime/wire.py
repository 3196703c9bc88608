"""Wire format (version 2: authenticated fixed-layout msgpack arrays) and the receiver rule.

A packet is a 16-byte tag (:mod:`tbps_teleop.runtime.auth`) followed by one msgpack array
(``docs/protocol.md``)::

    tag ‖ [ver=2, kind, run, seq, t, dt, dof, [signal values], echo_t, echo_held]

* ``kind``: ``"l2f"`` or ``"f2l"``. ``run``: the sender's start time in µs since the
  epoch (:func:`new_run`): a new ``run`` means the peer restarted (its sequence numbers
  and cumulative energies start again from zero).
* ``seq``: per-run sequence number, +1 per tick. ``t``: sender's monotonic clock at
  send, s. ``dt``: sender's period, s. ``dof``: 1..6.
* signal values: the signals of the kind, field after field, ``dof`` values each:
  ``l2f``: ``v`` (m/s), ``e_in``, ``e_hand``, ``e_lc`` (J, cumulative), ``x`` (leader
  position, m); ``f2l``: ``f`` (N), ``e_ret`` (J, cumulative).
* ``echo_t``, ``echo_held``: the ``t`` of the freshest packet received from the peer and
  how long it was held before this send (s), or both nil: the peer gets its round trip.

:class:`Receiver` checks the tag before decoding (``auth``), then :func:`decode` checks
everything else (size, version, kind, types, DoF, finiteness, energy signs) and raises
:class:`MalformedPacket` naming the field; nothing unchecked reaches a controller.
The receiver keeps the freshest packet: the highest sequence number of the run it
follows; another run replaces it only once the followed run has been silent for
``timeout`` s (a restart, or a run that went away), so no run id, however large, can
lock the real peer out.
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, NoReturn

import msgspec
import numpy as np
from numpy.typing import NDArray

from tbps_teleop.core.compiler import Array, bind, kernel
from tbps_teleop.core.messages import F2L, L2F
from tbps_teleop.runtime.auth import TAG, Authenticator

VERSION = 2
#: Packets larger than this are refused before they are checked, bytes.
MAX_PACKET = 1024
Kind = Literal["l2f", "f2l"]
SIGNALS: dict[str, tuple[str, ...]] = {"l2f": L2F._fields, "f2l": F2L._fields}
ENERGIES = {"e_in", "e_hand", "e_lc", "e_ret"}
_ENERGY_ROWS = {k: tuple(i for i, n in enumerate(names) if n in ENERGIES) for k, names in SIGNALS.items()}
#: The energies' rows of each kind, ``[lo, hi)``: they follow each other.
_ENERGY_SPAN = {k: (rows[0], rows[-1] + 1) for k, rows in _ENERGY_ROWS.items()}
assert all(hi - lo == len(_ENERGY_ROWS[k]) for k, (lo, hi) in _ENERGY_SPAN.items())


#: Largest forward jump of ``seq`` accepted within a run (≈ 2.8 h at 1 kHz); larger
#: jumps are far-future replays and count as malformed.
MAX_SEQ_JUMP = 10_000_000


def new_run() -> int:
    """A run id for a process starting now: wall-clock µs."""
    return time.time_ns() // 1000


class MalformedPacket(ValueError):
    """A packet that fails validation; ``str()`` names the field."""


class Packet(NamedTuple):
    """A validated packet (immutable).

    Attributes:
        kind: ``l2f`` or ``f2l``.
        run: Sender's run id.
        seq: Sequence number within the run.
        t: Sender clock at send, s.
        dt: Sender period, s.
        values: The signals, ``(fields, dof)`` float64, fields in :data:`SIGNALS` order.
        echo: ``(t, held)`` echo of the peer's clock, or None.
    """

    kind: Kind
    run: int
    seq: int
    t: float
    dt: float
    values: np.ndarray
    echo: tuple[float, float] | None = None

    @property
    def signals(self) -> L2F | F2L:
        """The signals as ``L2F`` or ``F2L`` of 1-D arrays (length ``dof``; views of :attr:`values`)."""
        return L2F(*self.values) if self.kind == "l2f" else F2L(*self.values)

    @property
    def dof(self) -> int:
        return int(self.values.shape[1])


class _Body(msgspec.Struct, array_like=True):
    """The packet body's layout; msgspec checks the types in C while decoding."""

    ver: int
    kind: str
    run: int
    seq: int
    t: float
    dt: float
    dof: int
    signals: list[float]
    echo_t: float | None
    echo_held: float | None


_FIELDS = tuple(_Body.__struct_fields__)
_DECODER = msgspec.msgpack.Decoder(_Body)
_ENCODER = msgspec.msgpack.Encoder()
_AT = re.compile(r"at `\$\[(\d+)\]")
_MAX_INT = 2**63 - 1
#: A byte buffer kernel argument.
U8Array = NDArray[np.uint8]
_new_tuple = tuple.__new__


def encode_body(
    kind: Kind,
    run: int,
    seq: int,
    t: float,
    dt: float,
    signals: L2F | F2L | tuple[np.ndarray, ...] | np.ndarray,
    echo: tuple[float, float] | None = None,
) -> bytes:
    """The msgpack body of one packet, untagged (signals: 1-D arrays of length ``dof``,
    or one ``(fields, dof)`` array)."""
    if isinstance(signals, np.ndarray):
        flat, dof = signals.ravel().tolist(), signals.shape[1]
    else:
        flat, dof = np.concatenate(signals).tolist(), len(signals[0])
    echo = (float(echo[0]), float(echo[1])) if echo is not None else None
    return _pack(kind, run, seq, float(t), float(dt), dof, flat, echo)


def _pack(
    kind: Kind, run: int, seq: int, t: float, dt: float, dof: int, flat: list[float], echo: tuple[float, float] | None
) -> bytes:
    """The body's msgpack array, the signals given flat (field after field); ``t``,
    ``dt`` and the echo's two values as Python floats."""
    e0, e1 = echo if echo is not None else (None, None)
    return _ENCODER.encode([VERSION, kind, run, seq, t, dt, dof, flat, e0, e1])


def encode(
    auth: Authenticator,
    kind: Kind,
    run: int,
    seq: int,
    t: float,
    dt: float,
    signals: L2F | F2L | tuple[np.ndarray, ...] | np.ndarray,
    echo: tuple[float, float] | None = None,
) -> bytes:
    """Serialise and tag one packet: ``tag ‖ body``."""
    return auth.seal(kind, encode_body(kind, run, seq, t, dt, signals, echo))


class PacketWriter:
    """Encodes and tags one sender's packets, whose kind, run, period and DoF are fixed:
    the same bytes as :func:`encode`, with what is fixed looked up once.

    A sender that fills one buffer with its message every tick names it as ``source``;
    :meth:`write_source` then writes the body with one compiled call (:func:`write_body`),
    the bytes msgspec writes (:meth:`write`, the reference it is tested against). A
    compiled tick may call :func:`write_body` itself, into :attr:`buffer` with
    :attr:`code` and :attr:`scratch`, and hand the length to :meth:`finish`.

    Args:
        auth: Tags the packets.
        kind: ``l2f`` or ``f2l``.
        run: The sender's run id, in ``[0, 2⁶³)``.
        dt: The sender's period, s.
        dof: Degrees of freedom.
        source: The sender's message buffer, ``(fields, dof)`` float64 C-contiguous
            (read at every :meth:`write_source`), or None.

    Attributes:
        flat: ``source`` flat (a view), or None.
        buffer: Where a body is written, uint8 (room for the longest).
        code: The kind's three name bytes as one integer, as :func:`write_body` takes it.
        scratch: The compiled writer's one-double scratch.
    """

    def __init__(
        self, auth: Authenticator, kind: Kind, run: int, dt: float, dof: int, source: np.ndarray | None = None
    ) -> None:
        self.kind, self.run, self.dt, self.dof = kind, run, float(dt), dof
        self._seal = auth.sealer(kind)
        self.source = source
        self.flat: np.ndarray | None = None
        n = len(SIGNALS[kind]) * dof
        self.buffer = np.zeros(_BODY_HEAD + (1 if n < 16 else 3) + 9 * n + 18, np.uint8)
        self.code = int.from_bytes(kind.encode(), "big")
        self.scratch = np.zeros(1)
        self._out = memoryview(self.buffer)
        if source is not None:
            if source.shape != (len(SIGNALS[kind]), dof) or source.dtype != np.float64 or not source.flags.c_contiguous:
                raise ValueError(f"source: expected a C-contiguous float64 array of shape {(len(SIGNALS[kind]), dof)}")
            if not 0 <= run <= _MAX_INT:
                raise ValueError(f"run: {run} outside [0, {_MAX_INT}]")
            self.flat = source.reshape(-1)  # a view: what the sender writes is read at each write
            args = (self.buffer, self.code, run, 0, 0.0, self.dt, dof, self.flat, False, 0.0, 0.0, self.scratch)
            self._write = bind(write_body, *args)  # every argument's type fixed here

    def write(self, seq: int, t: float, values: np.ndarray, echo: tuple[float, float] | None) -> bytes:
        """``tag ‖ body`` of packet ``seq`` sent at ``t`` (s, a float) with the signals
        ``values`` (``(fields, dof)`` float64, or its flat view ``(fields·dof,)``: one call
        fewer) and the echo of the peer's clock (two floats), or None."""
        flat = values.tolist() if values.ndim == 1 else values.ravel().tolist()
        return self._seal(_pack(self.kind, self.run, seq, t, self.dt, self.dof, flat, echo))

    def write_source(self, seq: int, t: float, echo: tuple[float, float] | None) -> bytes:
        """:meth:`write` of the ``source`` buffer as it is now: the same bytes.

        Raises:
            ValueError: no ``source``, or ``seq`` outside ``[0, 2⁶³)``.
        """
        if self.flat is None or not 0 <= seq <= _MAX_INT:
            raise ValueError("write_source: needs a source buffer and a seq in [0, 2**63)")
        e0, e1 = echo if echo is not None else (0.0, 0.0)
        args = (self.buffer, self.code, self.run, seq, t, self.dt, self.dof, self.flat, echo is not None, e0, e1)
        return self.finish(self._write(*args, self.scratch))

    def finish(self, n: int) -> bytes:
        """``tag ‖ body`` of the body written in the first ``n`` bytes of :attr:`buffer`."""
        return self._seal(self._out[:n].tobytes())


def decode(body: bytes, kind: Kind, dof: int, compiled: bool = True) -> Packet:
    """Validate and decode one packet body (the bytes after the tag) of ``kind`` with
    ``dof`` degrees of freedom.

    A body in the layout this module's encoder writes is read and checked by one compiled
    call (:func:`_scan`); any other body (another valid msgpack encoding of the same
    values, or one that fails a check) takes the full decoder (msgspec, then the checks
    in Python), which accepts the same packets and names what is wrong. ``compiled=False``
    takes the full decoder for every body: the reference the compiled reader is tested
    against.

    Raises:
        MalformedPacket: naming the first field that is wrong.
    """
    if compiled and type(body) is bytes and len(body) <= MAX_PACKET:
        n, code, lo, hi = _SCAN_LAYOUT[kind]
        values = np.empty((n, dof))
        ok, run, seq, t, dt, et, eh = _scan(body, code, dof, lo, hi, values)
        if ok >= 0:  # (the tuple's own constructor: the named tuple's __new__ is a Python call)
            return _new_tuple(Packet, (kind, run, seq, t, dt, values, (et, eh) if ok else None))
    return _decode(body, kind, dof)


class PacketReader:
    """Validates and decodes one receiver's packet bodies, whose kind and DoF are fixed:
    :func:`decode`, with what is fixed looked up once and the compiled reader
    (:func:`_scan`) bound to its argument types (:func:`tbps_teleop.core.compiler.bind`).

    Args:
        kind: ``l2f`` or ``f2l``.
        dof: Degrees of freedom.
    """

    def __init__(self, kind: Kind, dof: int) -> None:
        self.kind, self.dof = kind, dof
        n, self._code, self._lo, self._hi = _SCAN_LAYOUT[kind]
        self._shape = (n, dof)
        self._scan = bind(_scan, b"", self._code, dof, self._lo, self._hi, np.empty(self._shape))

    def read(self, body: bytes) -> Packet:
        """:func:`decode` of ``body`` (the bytes after the tag).

        Raises:
            MalformedPacket: naming the first field that is wrong.
        """
        if type(body) is bytes and len(body) <= MAX_PACKET:  # (the bound reader takes bytes only)
            values = np.empty(self._shape)
            ok, run, seq, t, dt, et, eh = self._scan(body, self._code, self.dof, self._lo, self._hi, values)
            if ok >= 0:
                return _new_tuple(Packet, (self.kind, run, seq, t, dt, values, (et, eh) if ok else None))
        return _decode(body, self.kind, self.dof)


def _decode(body: bytes, kind: Kind, dof: int) -> Packet:
    """The full decoder of :func:`decode`: any msgpack encoding."""
    if not isinstance(body, (bytes, bytearray, memoryview)):
        raise MalformedPacket("payload: not bytes")
    if len(body) > MAX_PACKET:
        raise MalformedPacket(f"payload: {len(body)} bytes > {MAX_PACKET}")
    try:
        b = _DECODER.decode(body)
    except msgspec.ValidationError as e:
        at = _AT.search(str(e))
        name = _FIELDS[int(at.group(1))] if at and int(at.group(1)) < len(_FIELDS) else "payload"
        raise MalformedPacket(f"{name}: {str(e).split(' - at ')[0]}") from None
    except msgspec.DecodeError as e:
        raise MalformedPacket(f"payload: not a packet array ({e})") from None
    sig = b.signals
    lo, hi = _ENERGY_SPAN[kind]
    n = len(SIGNALS[kind])
    et, eh = b.echo_t, b.echo_held
    if (  # every check at once; the first that fails is named by _refuse
        b.ver == VERSION
        and b.kind == kind
        and 0 <= b.run <= _MAX_INT
        and 0 <= b.seq <= _MAX_INT
        and math.isfinite(b.t)
        and 0 < b.dt <= 1.0  # (NaN fails too)
        and b.dof == dof
        and len(sig) == dof * n
        and all(map(math.isfinite, sig))
        and min(sig[lo * dof : hi * dof]) >= 0  # the energies are consecutive rows
        and (et is None) == (eh is None)  # both or neither
        and (et is None or (math.isfinite(et) and math.isfinite(eh)))  # type: ignore[arg-type]
    ):
        return Packet(kind, b.run, b.seq, b.t, b.dt, np.array(sig).reshape(n, dof), None if et is None else (et, eh))
    _refuse(b, kind, dof)


#: What :func:`_scan` is given per kind: the number of fields, the kind's three name bytes
#: as one integer (big-endian) and the energies' rows ``[lo, hi)``.
_SCAN_LAYOUT = {k: (len(names), int.from_bytes(k.encode(), "big"), *_ENERGY_SPAN[k]) for k, names in SIGNALS.items()}
_REFUSED = (-1, 0, 0, 0.0, 0.0, 0.0, 0.0)


@kernel
def _float_at(b: bytes, i: int) -> float:
    """The big-endian IEEE 754 double at ``b[i : i + 8]`` (NaN for any infinity or NaN:
    both are refused). Built from its sign, exponent and significand with ``ldexp``,
    which is exact, subnormals and ``-0.0`` included."""
    u = 0
    for j in range(8):
        u = (u << 8) | b[i + j]
    e = (u >> 52) & 0x7FF
    m = u & 0xFFFFFFFFFFFFF
    if e == 0x7FF:
        return math.nan
    x = math.ldexp(float(m), -1074) if e == 0 else math.ldexp(float(m | 0x10000000000000), e - 1075)
    return -x if u < 0 else x


@kernel
def _uint_at(b: bytes, i: int) -> tuple[int, int]:
    """The msgpack integer at ``b[i]`` and the index after it, if it is a positive fixint
    or a ``uint 8/16/32/64`` below 2⁶³; else ``(-1, i)``."""
    end = len(b)
    if i >= end:
        return -1, i
    c = b[i]
    if c < 0x80:
        return c, i + 1
    w = 1 if c == 0xCC else 2 if c == 0xCD else 4 if c == 0xCE else 8 if c == 0xCF else 0
    if w == 0 or i + 1 + w > end or (w == 8 and b[i + 1] >= 0x80):
        return -1, i
    u = 0
    for j in range(w):
        u = (u << 8) | b[i + 1 + j]
    return u, i + 1 + w


@kernel
def _scan(
    b: bytes, kind: int, dof: int, lo: int, hi: int, values: Array
) -> tuple[int, int, int, float, float, float, float]:
    """Read and check a packet body in the encoder's layout: fixarray of 10, ``ver`` 2 as
    a fixint, ``kind`` as a 3-byte fixstr, ``run`` and ``seq`` as unsigned ints, floats
    as float 64, ``dof`` as a fixint, the signals as one fixarray or array 16, the echo as
    two floats or two nils, nothing after.

    Writes the signals into ``values`` (``(fields, dof)``; rows ``[lo, hi)`` are the
    energies) and returns ``(1 with an echo / 0 without, run, seq, t, dt, echo_t,
    echo_held)``, or ``ok = -1`` when the body is in another layout or fails a check of
    :func:`decode` (finite numbers, ``0 < dt ≤ 1``, energies ≥ 0, the expected kind and
    DoF); ``values`` is then undefined."""
    end = len(b)
    if end < 25 or b[0] != 0x9A or b[1] != VERSION or b[2] != 0xA3 or (b[3] << 16 | b[4] << 8 | b[5]) != kind:
        return _REFUSED
    run, i = _uint_at(b, 6)
    if run < 0:
        return _REFUSED
    seq, i = _uint_at(b, i)
    if seq < 0 or i + 20 > end or b[i] != 0xCB or b[i + 9] != 0xCB or b[i + 18] != dof:
        return _REFUSED
    t, dt = _float_at(b, i + 1), _float_at(b, i + 10)
    if not (math.isfinite(t) and 0 < dt <= 1.0):
        return _REFUSED
    n = values.shape[0] * dof
    i += 19
    if n < 16 and b[i] == 0x90 | n:
        i += 1
    elif n >= 16 and i + 3 <= end and b[i] == 0xDC and b[i + 1] == n >> 8 and b[i + 2] == n & 0xFF:
        i += 3
    else:
        return _REFUSED
    if i + 9 * n > end:
        return _REFUSED
    for k in range(n):
        r = k // dof
        x = _float_at(b, i + 1)
        if b[i] != 0xCB or not math.isfinite(x) or (lo <= r < hi and not x >= 0.0):
            return _REFUSED
        values[r, k - r * dof] = x
        i += 9
    if i + 2 == end and b[i] == 0xC0 and b[i + 1] == 0xC0:
        return 0, run, seq, t, dt, 0.0, 0.0
    if i + 18 == end and b[i] == 0xCB and b[i + 9] == 0xCB:
        et, eh = _float_at(b, i + 1), _float_at(b, i + 10)
        if math.isfinite(et) and math.isfinite(eh):
            return 1, run, seq, t, dt, et, eh
    return _REFUSED


#: Bytes of a body before its signals' array header: fixarray, ``ver``, ``kind`` (4),
#: ``run`` and ``seq`` (9 each at most), ``t`` and ``dt`` (9 each), ``dof``.
_BODY_HEAD = 1 + 1 + 4 + 9 + 9 + 9 + 9 + 1


@kernel
def _put_uint(b: U8Array, i: int, u: int) -> int:
    """Write ``u`` (``0 ≤ u < 2⁶³``) at ``b[i]`` as msgpack writes it, in the fewest bytes
    (a positive fixint, or ``uint 8/16/32/64``); the index after it."""
    if u < 0x80:
        b[i] = u
        return i + 1
    w, c = (1, 0xCC) if u <= 0xFF else (2, 0xCD) if u <= 0xFFFF else (4, 0xCE) if u <= 0xFFFFFFFF else (8, 0xCF)
    b[i] = c
    for j in range(w):
        b[i + w - j] = (u >> (8 * j)) & 0xFF
    return i + 1 + w


@kernel
def _put_float(b: U8Array, i: int, x: float, bits: Array) -> int:
    """Write ``x`` at ``b[i]`` as a msgpack float 64 (its IEEE 754 bytes, big-endian, as
    they are: ``-0.0``, subnormals and NaN payloads included), through the one-double
    scratch ``bits``; the index after it."""
    bits[0] = x
    u = bits.view(np.uint64)[0]
    b[i] = 0xCB
    for j in range(8):
        b[i + 8 - j] = (u >> np.uint64(8 * j)) & np.uint64(0xFF)
    return i + 9


@kernel
def write_body(
    b: U8Array,
    kind: int,
    run: int,
    seq: int,
    t: float,
    dt: float,
    dof: int,
    values: Array,
    echo: bool,
    et: float,
    eh: float,
    bits: Array,
) -> int:
    """Write a packet body into ``b`` in the layout msgpack (msgspec) gives it, the one
    :func:`_scan` reads: ``[2, kind, run, seq, t, dt, dof, [values], et, eh]`` with ``kind``
    the three name bytes as one integer, ``run`` and ``seq`` in ``[0, 2⁶³)``, ``values``
    flat (``fields·dof``, fewer than 2¹⁶) and the echo two floats, or two nils without
    one; the body's length, bytes."""
    b[0], b[1], b[2] = 0x9A, VERSION, 0xA3
    b[3], b[4], b[5] = (kind >> 16) & 0xFF, (kind >> 8) & 0xFF, kind & 0xFF
    i = _put_uint(b, 6, run)
    i = _put_uint(b, i, seq)
    i = _put_float(b, i, t, bits)
    i = _put_float(b, i, dt, bits)
    b[i] = dof
    n = values.shape[0]
    if n < 16:
        b[i + 1] = 0x90 | n
        i += 2
    else:
        b[i + 1], b[i + 2], b[i + 3] = 0xDC, n >> 8, n & 0xFF
        i += 4
    for k in range(n):
        i = _put_float(b, i, values[k], bits)
    if not echo:
        b[i], b[i + 1] = 0xC0, 0xC0
        return i + 2
    i = _put_float(b, i, et, bits)
    return _put_float(b, i, eh, bits)


def _refuse(b: _Body, kind: Kind, dof: int) -> NoReturn:
    """Raise :class:`MalformedPacket` naming the first wrong field of a decoded body."""
    if b.ver != VERSION:
        raise MalformedPacket(f"ver: protocol version {b.ver!r}, expected {VERSION}")
    if b.kind != kind:
        raise MalformedPacket(f"kind: {b.kind!r}, expected {kind!r}")
    if not 0 <= b.run <= _MAX_INT:
        raise MalformedPacket(f"run: {b.run} outside [0, {_MAX_INT}]")
    if not 0 <= b.seq <= _MAX_INT:
        raise MalformedPacket(f"seq: {b.seq} outside [0, {_MAX_INT}]")
    if not math.isfinite(b.t):
        raise MalformedPacket("t: not finite")
    if not 0 < b.dt <= 1.0:  # (NaN fails too)
        raise MalformedPacket(f"dt: {b.dt} outside (0, 1] s")
    if b.dof != dof:
        raise MalformedPacket(f"dof: {b.dof}, expected {dof}")
    names = SIGNALS[kind]
    if len(b.signals) != dof * len(names):
        raise MalformedPacket(f"signals: expected {dof * len(names)} numbers ({', '.join(names)} × {dof})")
    sig = b.signals
    if not all(map(math.isfinite, sig)):
        bad = names[next(i for i, x in enumerate(sig) if not math.isfinite(x)) // dof]
        raise MalformedPacket(f"{bad}: not finite")
    lo, hi = _ENERGY_SPAN[kind]  # the energies are consecutive rows
    if min(sig[lo * dof : hi * dof]) < 0:
        bad = names[lo + next(i for i, x in enumerate(sig[lo * dof : hi * dof]) if x < 0) // dof]
        raise MalformedPacket(f"{bad}: negative energy")
    if b.echo_t is not None or b.echo_held is not None:
        if b.echo_t is None or not math.isfinite(b.echo_t):
            raise MalformedPacket("echo_t: expected a finite number")
        if b.echo_held is None or not math.isfinite(b.echo_held):
            raise MalformedPacket("echo_held: expected a finite number")
    raise MalformedPacket("payload: refused")  # not reached: a check above failed


@dataclass
class LinkStats:
    """Counters of one receiving direction (all cumulative).

    ``auth``: dropped because the tag is wrong (forged, other session or key), before
    decoding. ``foreign``: valid packets of a run other than the one followed, while
    that run is alive. ``overrun``: dropped undecoded by the flood guard.
    """

    received: int = 0
    accepted: int = 0
    stale: int = 0
    duplicate: int = 0
    malformed: int = 0
    auth: int = 0
    foreign: int = 0
    lost: int = 0
    restarts: int = 0
    overrun: int = 0
    last_error: str = ""

    def as_dict(self) -> dict[str, int | str]:
        return dict(self.__dict__)


@dataclass
class Receiver:
    """Keeps the freshest valid packet of one direction; thread-safe.

    ``offer`` runs on the transport's thread (flood guard, tag, decode, compare, store:
    no blocking); ``latest`` runs on the control loop.

    Rule: within the run it follows, the highest sequence number wins (equal: a
    ``duplicate``, lower: ``stale``, a gap adds to ``lost``). A packet of another run is
    ``foreign`` and dropped while the followed run is alive; once the followed run has
    sent nothing accepted for ``timeout`` s, the next valid packet of any other run is
    followed instead (a ``restart``). Run ids are never compared by size, so a forged
    or future run id cannot keep the real peer out beyond ``timeout``, and a peer whose
    clock was ahead is taken back after it restarts with a correct one.

    A flood guard runs before anything else: a token bucket of ``burst`` packets
    refilled at ``max_rate`` packets/s. Packets beyond it are dropped unchecked and
    counted in ``overrun`` (a legitimate peer sends at most a few kHz, duplicates
    included).

    Attributes:
        kind: Direction received.
        dof: Expected degrees of freedom.
        auth: Checks each packet's tag before decoding.
        timeout: Silence of the followed run after which another run is taken, s.
        max_rate: Packets per second checked at most, sustained.
        burst: Packets checked at most in one burst.
    """

    kind: Kind
    dof: int
    auth: Authenticator
    timeout: float = 0.1
    max_rate: float = 5000.0
    burst: float = 200.0
    stats: LinkStats = field(default_factory=LinkStats)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _best: Packet | None = field(default=None, repr=False)
    _arrival: float = field(default=-math.inf, repr=False)
    _latest: tuple[Packet | None, float] = field(default=(None, -math.inf), repr=False)
    _tokens: float = field(default=-1.0, repr=False)
    _refilled: float = field(default=0.0, repr=False)
    _open: Callable[[bytes], bytes | None] = field(init=False, repr=False)
    _read: Callable[[bytes], Packet] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._open = self.auth.opener(self.kind)
        # The compiled reader is loaded (or compiled, once per machine) before the first
        # packet, so that packet does not wait for it on the transport's thread.
        self._read = PacketReader(self.kind, self.dof).read

    def offer(self, data: bytes, now: float) -> bool:
        """Consider one raw packet received at ``now`` (s); True if it became the freshest."""
        tokens = self._tokens
        if tokens < 0:  # the first packet finds a full bucket
            tokens, self._refilled = self.burst, now
        tokens += (now - self._refilled) * self.max_rate
        if tokens > self.burst:
            tokens = self.burst
        self._refilled = now
        if tokens < 1.0:  # (offer runs on one transport thread: no lock needed here)
            self._tokens = tokens
            self.stats.overrun += 1
            return False
        self._tokens = tokens - 1.0
        body = self._open(data) if len(data) <= MAX_PACKET + TAG else None
        if body is None:
            with self._lock:
                self.stats.received += 1
                self.stats.auth += 1
                self.stats.last_error = "auth: bad tag (forged, or another session or key)"
            return False
        try:
            pkt = self._read(body)
        except MalformedPacket as e:
            with self._lock:
                self.stats.received += 1
                self.stats.malformed += 1
                self.stats.last_error = str(e)
            return False
        stats = self.stats
        with self._lock:
            stats.received += 1
            best = self._best
            if best is not None and pkt.run == best.run:
                gap = pkt.seq - best.seq
                if gap == 0:
                    stats.duplicate += 1
                    return False
                if gap < 0:
                    stats.stale += 1
                    return False
                if gap > MAX_SEQ_JUMP:
                    stats.malformed += 1
                    stats.last_error = f"seq: jump of {gap}"
                    return False
                stats.lost += gap - 1
            elif best is not None:
                if now - self._arrival <= self.timeout:  # the followed run is alive
                    stats.foreign += 1
                    return False
                stats.restarts += 1
            self._best, self._arrival = pkt, now
            self._latest = (pkt, now)  # one assignment: read whole by latest(), without the lock
            stats.accepted += 1
            return True

    def latest(self) -> tuple[Packet | None, float]:
        """The freshest packet and its arrival time (s; −inf if none yet)."""
        return self._latest
