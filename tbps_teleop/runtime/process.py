"""The runtime both live processes share: Zenoh session, real-time loop, signals,
telemetry and recording around a node's pure ``tick``.

Per tick: freshest received packet → ``node.tick`` → publish → record → telemetry.
Nothing in the tick blocks on the network: the subscriber callback only decodes,
validates and stores the freshest packet (:class:`tbps_teleop.runtime.wire.Receiver`).
"""

from __future__ import annotations

import argparse
import gc
import math
import resource
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import msgspec
import numpy as np
import zenoh

from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.compiler import is_carray
from tbps_teleop.core.config import Config, ConfigError
from tbps_teleop.core.node import SCALAR_SERIES, is_fresh
from tbps_teleop.runtime.args import entry_parser, output_file
from tbps_teleop.runtime.auth import Authenticator, add_key_args, session_auth
from tbps_teleop.runtime.device_link import ZenohDevice
from tbps_teleop.runtime.launch import LOOP_STARTED
from tbps_teleop.runtime.link import Keys, add_zenoh_args, endpoints, open_session, session_config
from tbps_teleop.runtime.realtime import Rate, ThreadRaiser, parse_cpus, pin_process, request_realtime
from tbps_teleop.runtime.recording import Recorder
from tbps_teleop.runtime.signals import stop_on_signals
from tbps_teleop.runtime.tick import HAVE, HELD_RUN, HELD_SEQ, SEQ
from tbps_teleop.runtime.timesync import OffsetEstimator
from tbps_teleop.runtime.wire import SIGNALS, Kind, Packet, PacketWriter, Receiver, new_run

#: Recorded fields the runtime adds to a node's row, (name, one value per DoF):
#: nominal tick time ``t`` (s), clock ``wall`` at the tick (s, the machine's monotonic
#: clock), the tick's ``lateness`` (s), the held packet's sequence number ``rx_seq``
#: (−1: none), ``rx_latency`` = arrival − the sender's stamp (s; mixes the two
#: machines' clocks, true latency + ``clock_offset``) and ``clock_offset`` = the peer's
#: clock − this one's, s, estimated from the echo stamps (:mod:`tbps_teleop.runtime.timesync`).
RUNTIME_FIELDS: tuple[tuple[str, bool], ...] = (
    ("t", False),
    ("wall", False),
    ("lateness", False),
    ("rx_seq", False),
    ("rx_latency", False),
    ("clock_offset", False),
)


def node_fields(series: Sequence[str]) -> tuple[tuple[str, bool], ...]:
    """Recorded fields of a node's series (:mod:`tbps_teleop.core.node`), (name, one value per DoF)."""
    return tuple((n, n not in SCALAR_SERIES) for n in series)


def layout(
    fields: Sequence[tuple[str, bool]], dof: int, extra: Sequence[tuple[str, int]] = ()
) -> tuple[tuple[str, int], ...]:
    """A recorded row's layout, ``(name, width)`` (width 0: one scalar column), of
    ``fields`` ((name, one value per DoF)) then the ``extra`` fields."""
    return (*((n, dof if per_dof else 0) for n, per_dof in fields), *extra)


def clock_stamp() -> dict[str, float]:
    """This machine's clocks read together: ``{"epoch_s": time.time(), "monotonic_s":
    time.monotonic()}``; a monotonic time ``w`` is the epoch time ``epoch_s + (w − monotonic_s)``."""
    m0 = time.monotonic()
    e = time.time()
    m1 = time.monotonic()
    return {"epoch_s": e, "monotonic_s": (m0 + m1) / 2}


class Endpoint:
    """The wire around a one-trial node (:mod:`tbps_teleop.core.node`): hands it each new packet once,
    encodes what it sends and keeps the tick's recorded row. The leader's and follower's
    endpoints derive from it.

    ``device`` is the side's device driver link (:class:`tbps_teleop.runtime.device_link.ZenohDevice`)
    or None for the simulated device.

    Args:
        cfg: The scenario (uses ``dof`` and ``live.timeout``).
        auth: Tags the packets sent.
        node: The side's node, a batch of one (``step``, ``rows``, ``sent``, ``copy_row_to``).
        dt: The side's tick period, s.
        kind: What this side sends (``l2f`` or ``f2l``).
        fields: Recorded fields, (name, one value per DoF): :data:`RUNTIME_FIELDS`, the
            side's own, then the node's series in :attr:`node.rows` order.
        series: The node's series names.
        extra: Recorded fields after those, ``(name, width)`` (e.g. the arm's ``arm_q``).

    Attributes:
        fields: The row's layout, ``(name, width)`` (width 0: a scalar): what the
            recording and the telemetry carry.
        columns: Each field's first column in :attr:`row`, in :attr:`fields` order.
        row: The last tick's row, float64 in :attr:`fields` order (overwritten every tick).
        cells: :attr:`row` as a memoryview, for the tick's single stores.
        sent: The node's message (``node.sent``) as a flat view, what each packet carries.
        ints: What the tick keeps between ticks, int64 (:mod:`tbps_teleop.runtime.tick`:
            whether a packet was taken, the last one's run and seq, the next seq sent).
        no_values: The signals a tick without a new packet passes, zeros.

    With the simulated devices a side's tick is one compiled call
    (:mod:`tbps_teleop.runtime.tick`); :meth:`take`, the node's ``step``, :meth:`send`
    and :meth:`stamp` are the same rule in Python, which other devices run and the
    compiled tick is tested against.
    """

    device: ZenohDevice | None = None

    def __init__(
        self,
        cfg: Config,
        auth: Authenticator,
        node: Any,
        dt: float,
        kind: Kind,
        fields: Sequence[tuple[str, bool]],
        series: Sequence[str],
        extra: Sequence[tuple[str, int]] = (),
    ) -> None:
        self.cfg, self.auth, self.node, self.dt, self.kind = cfg, auth, node, dt, kind
        self.dof = cfg.dof
        self.timeout = cfg.live.timeout
        self.run = new_run()
        self.writer = PacketWriter(auth, kind, self.run, dt, self.dof, source=node.sent)
        self.clock = time.monotonic  # stamps packets at send (s); replaceable in tests
        # Whether a packet was taken, the last one's run and seq, the next seq sent (tick.HAVE…SEQ).
        self.ints = np.zeros(4, np.int64)
        received = "f2l" if kind == "l2f" else "l2f"
        self.no_values = np.zeros((len(SIGNALS[received]), self.dof))  # what a tick without a packet passes
        self._checked: np.ndarray | None = None  # the last packet's values checked for the compiled tick
        self.telemetry_head: dict[str, Any] = {}
        self.inputs: dict[str, Callable[[bytes], None]] = {}
        self.outputs: dict[str, Callable[[], bytes | None]] = {}
        self.sync = OffsetEstimator()  # the peer's clock − ours, from the echo stamps
        if [n for n, _ in fields[: len(RUNTIME_FIELDS)]] != [n for n, _ in RUNTIME_FIELDS]:
            raise ValueError("a row starts with the runtime fields")
        self.fields = layout(fields, self.dof, extra)
        self.columns: dict[str, int] = {}  # first column of each field, in field order
        col = 0
        for name, width in self.fields:
            self.columns[name] = col
            col += max(width, 1)
        self.row = np.zeros(col)
        self.cells = memoryview(self.row)  # the row's doubles: an item store at half numpy's cost
        # The node's step copies its (1, series, dof) rows into the row itself: value j of
        # its rows to column columns[j] (a scalar series: its first DoF's value only).
        first = [n for n, _ in self.fields].index(series[0])
        if [n for n, _ in self.fields[first : first + len(series)]] != list(series):
            raise ValueError("the node's series follow each other in the row, in the node's order")
        columns = np.full(len(series) * self.dof, -1, np.int64)
        for j, (name, width) in enumerate(self.fields[first : first + len(series)]):
            for d in range(max(width, 1)):
                columns[j * self.dof + d] = self.columns[name] + d
        node.copy_row_to(self.row, columns)
        self.sent = node.sent.reshape(-1)  # the node's message flat: a view of its C-contiguous buffer

    @property
    def seq(self) -> int:
        """The sequence number of the next packet sent."""
        return int(self.ints[SEQ])

    def warm_up(self, compiled: bool) -> None:
        """Load (or compile) what the tick will run before the loop's clock starts, so that
        its first tick is not late: the device's own warm-up, and the node's compiled step
        unless ``compiled`` (the tick's one compiled call, bound already). The Python tick
        of a side with a compiled one loads the node's step on its first call."""
        self.node.warm_up(step=not compiled)

    def wire_state(self) -> tuple[object, ...]:
        """What the compiled ticks (:mod:`tbps_teleop.runtime.tick`) take from the
        endpoint after the node's buffers, in order: the values of no packet, ``ints``,
        the clock-offset state, the writer's buffer, kind code, run, message and scratch,
        and the freshness timeout (s)."""
        w = self.writer
        return (self.no_values, self.ints, self.sync.state, w.buffer, w.code, self.run, w.flat, w.scratch, self.timeout)

    def held_args(self, pkt: Packet | None) -> tuple[object, ...] | None:
        """The held packet as a compiled tick takes it: ``(have, run, seq, t, values, echo,
        echo_t, echo_held)``; None if its values are not a float64 C array
        (:func:`tbps_teleop.core.compiler.is_carray`), which the Python tick then takes."""
        if pkt is None:
            return False, 0, 0, 0.0, self.no_values, False, 0.0, 0.0
        values, echo = pkt.values, pkt.echo
        if values is not self._checked:
            if not is_carray(values, 2):
                return None
            self._checked = values
        if echo is None:
            return True, pkt.run, pkt.seq, pkt.t, values, False, 0.0, 0.0
        return True, pkt.run, pkt.seq, pkt.t, values, True, echo[0], echo[1]

    def take(self, now: float, pkt: Packet | None, arrival: float) -> tuple[bool, float, np.ndarray | None]:
        """Freshness of the held packet at clock ``now`` (s); its age since it was sent, s
        (NaN: none; the sender's stamp on this clock, as if the two clocks were one); its
        signals if it is new, for the node's step to receive (else None). A packet is
        new when its run or sequence number differs from the last one taken's."""
        if pkt is None:
            return False, math.nan, None
        ints = self.ints
        new = not (ints[HAVE] == 1 and ints[HELD_RUN] == pkt.run and ints[HELD_SEQ] == pkt.seq)
        if new:
            ints[HAVE], ints[HELD_RUN], ints[HELD_SEQ] = 1, pkt.run, pkt.seq
        if new and pkt.echo is not None:
            self.sync.add(pkt.echo[0], pkt.t, pkt.echo[1], arrival)
        return is_fresh(now - arrival, self.timeout), now - pkt.t, pkt.values if new else None

    def stamp(self, t: float, wall: float, lateness: float, pkt: Packet | None, arrival: float) -> None:
        """The runtime fields of :attr:`row` (:data:`RUNTIME_FIELDS`); the node's step
        fills its series."""
        cells = self.cells
        cells[0], cells[1], cells[2] = t, wall, lateness
        if pkt is not None:
            cells[3], cells[4] = pkt.seq, arrival - pkt.t
        else:
            cells[3], cells[4] = -1.0, math.nan
        cells[5] = self.sync.offset

    def send(self, pkt: Packet | None, arrival: float) -> bytes:
        """The tagged packet of the node's message (:attr:`node.sent`), echoing ``pkt``'s
        stamp and how long it was held."""
        sent = self.clock()  # stamp and hold time at the send itself, not at the tick start
        echo = (pkt.t, sent - arrival) if pkt is not None else None
        data = self.writer.write_source(int(self.ints[SEQ]), sent, echo)
        self.ints[SEQ] += 1
        return data


#: How often the loop statistics in the telemetry are recomputed, s.
SUMMARY_EVERY_S = 0.5


class LiveEndpoint(Protocol):
    """What the live loop needs from a leader or follower endpoint (an :class:`Endpoint`).

    Attributes:
        dt: Tick period, s.
        dof: Degrees of freedom.
        run: This process's run id.
        sync: The estimate of the peer's clock (:mod:`tbps_teleop.runtime.timesync`).
        device: The device driver link, or None (simulated device).
        telemetry_head: Extra fields of every telemetry message (e.g. the follower's
            environment, for the dashboard's scene).
        fields: The recorded row's layout, ``(name, width)`` (width 0: a scalar).
        columns: Each field's first column in the row, in ``fields`` order.
        row: The last tick's row in that layout (overwritten by every tick).
        inputs: Further subscriptions, Zenoh key → handler of the payload bytes (e.g.
            the leader's gizmo target, a device driver's state).
        outputs: Further publications, Zenoh key → what to publish after each tick
            (None: nothing; e.g. the command to a device driver).
    """

    dt: float
    dof: int
    run: int
    sync: OffsetEstimator
    device: ZenohDevice | None
    telemetry_head: dict[str, Any]
    fields: tuple[tuple[str, int], ...]
    columns: dict[str, int]
    row: np.ndarray
    inputs: dict[str, Callable[[bytes], None]]
    outputs: dict[str, Callable[[], bytes | None]]

    def tick(self, k: int, now: float, lateness: float, pkt: Packet | None, arrival: float) -> bytes:
        """Advance tick ``k`` at clock ``now`` (s, ``lateness`` s after its deadline) with
        the freshest packet (``arrival``: its arrival, s); fill :attr:`row` and return the
        packet to send."""
        ...


class DelayedReceiver(Receiver):
    """A receiver that releases packets ``delay`` s after arrival (in-process fixed
    delay, for tests and comparisons without the proxy). With ``delay = 0`` it is a
    plain :class:`Receiver`."""

    def __init__(self, kind: Kind, dof: int, auth: Authenticator, timeout: float, delay: float) -> None:
        super().__init__(kind, dof, auth, timeout)
        self.delay = delay
        self._queue: deque[tuple[float, bytes]] = deque()
        self._qlock = threading.Lock()

    def offer(self, data: bytes, now: float) -> bool:
        if self.delay <= 0:
            return super().offer(data, now)
        with self._qlock:
            self._queue.append((now + self.delay, bytes(data)))
        return True

    def intake(self) -> Callable[[bytes, float], bool]:
        """What the transport calls per packet: :meth:`offer`, or with no delay the plain
        receiver's (the same, one Python call fewer per packet)."""
        return self.offer if self.delay > 0 else super().offer

    def release(self, now: float) -> None:
        """Hand over every queued packet that is due at ``now`` (s)."""
        while True:
            with self._qlock:
                if not self._queue or self._queue[0][0] > now:
                    return
                due, data = self._queue.popleft()
            super().offer(data, due)


def add_process_args(p: argparse.ArgumentParser, role: str) -> None:
    """The command-line options of ``teleop leader`` / ``teleop follower``."""
    p.add_argument("--config", metavar="FILE", help="scenario YAML or shipped name, layered on the live defaults")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    p.add_argument("--session", help="session name (live.session)")
    p.add_argument("--stabilizer", help="stabilizer name (stabilizer.name)")
    p.add_argument("--link", choices=("direct", "proxy"), help="live.link")
    add_zenoh_args(p)
    add_key_args(p)
    p.add_argument("--record", metavar="FILE", help="record every tick (load with tbps_teleop.runtime.recording.load)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (0: run until Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="no start/stop lines on stderr")
    add_cpus_arg(p)


def add_cpus_arg(p: argparse.ArgumentParser) -> None:
    """``--cpus LIST``: the cores every thread of a live process runs on."""
    p.add_argument(
        "--cpus",
        metavar="LIST",
        help="run every thread of the process on these cores only, e.g. 1, 2,3 or 0-1 (default: any core)",
    )


def place_process(args: argparse.Namespace) -> None:
    """Pin this process to ``--cpus`` if given (:func:`tbps_teleop.runtime.realtime.pin_process`),
    before Zenoh and the control loop start their threads.

    Raises:
        ConfigError: a ``--cpus`` list that does not parse or names a core not allowed.
    """
    if getattr(args, "cpus", None) is not None:
        pin_process(parse_cpus(args.cpus))


def load_process_config(args: argparse.Namespace) -> Config:
    """Scenario: the live defaults ← ``--config`` ← flag overrides (:func:`tbps_teleop.core.config.load_live`)."""
    sets = []
    for flag, key in (("session", "live.session"), ("stabilizer", "stabilizer.name"), ("link", "live.link")):
        if getattr(args, flag) is not None:
            sets.append(f"{key}={getattr(args, flag)}")
    return cfgmod.load_live(args.config, [*sets, *args.set])


class Telemetry:
    """Decimates rows to ``rate`` Hz and publishes them in batches (msgpack, tagged for
    purpose ``telemetry``: :func:`tbps_teleop.runtime.auth.open_telemetry` reads them).

    Message: ``{"v": 1, "role", "run", "session", "stabilizer", "dt", "dof", "clock",
    "ticks", "samples": {field: [[per-DoF values] or value, ...]}, "loop": {...},
    "link": {...}, "clock_offset_s"}`` (``clock``: :func:`clock_stamp` at start;
    ``clock_offset_s``: the peer's monotonic clock − this one's, s, or None).
    """

    def __init__(self, pub: zenoh.Publisher, role: str, node: LiveEndpoint, cfg: Config, auth: Authenticator) -> None:
        self.pub = pub
        self.auth = auth
        self.role = role
        self.every = max(1, round(1.0 / (cfg.live.telemetry_rate * node.dt)))
        self.head = {
            "v": 1,
            "role": role,
            "run": node.run,
            "session": cfg.live.session,
            "stabilizer": cfg.stabilizer.name,
            "dt": node.dt,
            "dof": node.dof,
            "clock": clock_stamp(),
        }
        self.head.update(node.telemetry_head)
        self.fields, self.columns = node.fields, node.columns
        self.rows = np.zeros((cfg.live.telemetry_batch, len(node.row)))  # the batch's decimated rows
        self.n = 0
        self.published = 0

    def add(self, k: int, row: np.ndarray, extra: Callable[[], dict[str, Any]]) -> None:
        """Keep tick ``k``'s ``row`` (the loop calls this on every ``every``-th tick only,
        ``k % every == 0``); publish a full batch."""
        self.rows[self.n] = row
        self.n += 1
        if self.n == len(self.rows):
            msg = {**self.head, "ticks": k + 1, "samples": self.samples(), **extra()}
            self.pub.put(self.auth.seal("telemetry", _TELEMETRY_ENCODER.encode(msg)))
            self.n = 0
            self.published += 1

    def samples(self) -> dict[str, list[Any]]:
        """The batch's rows by field: a list of per-DoF lists, or of scalars."""
        rows = self.rows
        return {
            name: rows[:, col : col + width].tolist() if width else rows[:, col].tolist()
            for (name, width), col in zip(self.fields, self.columns.values(), strict=True)
        }


def _numpy_scalar(o: object) -> object:
    """A numpy scalar as the Python number msgpack can write."""
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot serialise {type(o).__name__}")


#: The telemetry's msgpack writer (the bytes of ``msgpack.packb``, at a sixth of its cost).
_TELEMETRY_ENCODER = msgspec.msgpack.Encoder(enc_hook=_numpy_scalar)


@dataclass
class Links:
    """What one live process declared on its Zenoh session.

    Attributes:
        out_key: Where its packets go (the proxy's ``tx`` key, or the peer's ``rx`` key
            with ``live.link: direct``).
        pub: The packet publisher.
        outputs: Further publications of the endpoint, with what to publish after a tick.
        telemetry: The decimated telemetry stream.
        token: The liveliness token of the role.
    """

    out_key: str
    pub: zenoh.Publisher
    outputs: list[tuple[zenoh.Publisher, Callable[[], bytes | None]]]
    telemetry: Telemetry
    token: Any


def _realtime_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher for per-tick data: real-time priority, express, dropped under congestion."""
    return session.declare_publisher(
        key, congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.REAL_TIME, express=True
    )


def check_record_path(args: argparse.Namespace) -> None:
    """Check ``--record`` before anything starts, creating its directory when missing.

    Raises:
        ConfigError: naming the flag and the path (a directory, or under a file).
    """
    if args.record:
        output_file("--record", args.record)


def open_recorder(
    role: str,
    endpoint: LiveEndpoint,
    cfg: Config,
    args: argparse.Namespace,
    raiser: ThreadRaiser,
) -> Recorder | None:
    """The recording of every tick (``--record``), or None.

    Raises:
        ConfigError: the file cannot be created.
    """
    if not args.record:
        return None
    meta = {
        "role": role,
        "session": cfg.live.session,
        "run": endpoint.run,
        "clock": clock_stamp(),
        "config": cfgmod.to_dict(cfg),
        "telemetry_head": endpoint.telemetry_head,  # what the dashboard draws from, as live
    }
    try:
        return Recorder(args.record, endpoint.fields, meta, flush_interval=cfg.live.flush_interval, before_write=raiser)
    except OSError as e:
        raise ConfigError(f"--record {args.record}: {e.strerror or e}") from None


def declare_links(
    session: zenoh.Session,
    role: str,
    endpoint: LiveEndpoint,
    cfg: Config,
    auth: Authenticator,
    receiver: DelayedReceiver,
    raiser: ThreadRaiser,
    rx_kind: Kind,
    tx_kind: Kind,
) -> Links:
    """Subscribe to the peer's packets and the endpoint's inputs; declare the packet,
    output and telemetry publishers and the liveliness token.

    The packet callback stamps the arrival and hands the bytes to the receiver, whose
    flood guard drops what exceeds a sane packet rate before decoding
    (:class:`tbps_teleop.runtime.wire.Receiver`).
    """
    keys = Keys(cfg.live.session)
    offer, clock = receiver.intake(), time.monotonic

    def on_packet(sample: zenoh.Sample) -> None:
        raiser()
        offer(sample.payload.to_bytes(), clock())

    session.declare_subscriber(keys.rx(rx_kind), on_packet)
    for key, handler in endpoint.inputs.items():
        session.declare_subscriber(key, lambda s, h=handler: (raiser(), h(s.payload.to_bytes())))
    out_key = keys.rx(tx_kind) if cfg.live.link == "direct" else keys.tx(tx_kind)
    tel_pub = session.declare_publisher(
        keys.telemetry(role), congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.DATA_LOW
    )
    return Links(
        out_key=out_key,
        pub=_realtime_publisher(session, out_key),
        outputs=[(_realtime_publisher(session, key), get) for key, get in endpoint.outputs.items()],
        telemetry=Telemetry(tel_pub, role, endpoint, cfg, auth),
        token=session.liveliness().declare_token(keys.alive(role)),
    )


def schedule(cfg: Config, raiser: ThreadRaiser) -> str:
    """Ask for the loop's real-time scheduling (``live.realtime``) and return what was
    granted, e.g. ``SCHED_FIFO 80`` or ``normal (why)``.

    Raises:
        ConfigError: ``live.realtime: on`` and SCHED_FIFO refused.
    """
    if cfg.live.realtime == "off":
        return "off"
    why = request_realtime(cfg.live.rt_priority)
    if why is not None and cfg.live.realtime == "on":
        raise ConfigError(f"live.realtime: on, but SCHED_FIFO was refused: {why}")
    if why is None:
        raiser.enable(max(1, cfg.live.rt_priority - 1))
        return f"SCHED_FIFO {cfg.live.rt_priority}"
    return f"normal ({why})"


def freeze_heap() -> None:
    """Everything allocated so far (modules, zenoh, numpy) is long-lived: frozen out of
    the collector, a full collection no longer walks it (no multi-ms GC pauses)."""
    gc.collect()
    gc.freeze()


def telemetry_extra(endpoint: LiveEndpoint, rate: Rate, receiver: Receiver) -> Callable[[], dict[str, Any]]:
    """What each telemetry batch adds to the rows: the loop's lateness percentiles
    (recomputed every :data:`SUMMARY_EVERY_S`), the link's counters, the clock offset to
    the peer (s, None until estimated) and the device driver's counters."""
    loop_summary: dict[str, Any] = {"at": -math.inf}

    def extra() -> dict[str, Any]:
        now = time.monotonic()
        if now - loop_summary["at"] >= SUMMARY_EVERY_S:  # percentiles of 4096 ticks: not every batch
            loop_summary.update(at=now, value=rate.stats.summary())
        offset = endpoint.sync.offset
        out = {
            "loop": loop_summary["value"],
            "link": receiver.stats.as_dict(),
            "clock_offset_s": offset if math.isfinite(offset) else None,
        }
        if endpoint.device is not None:
            out["device"] = endpoint.device.counters()
        return out

    return extra


def control_loop(
    endpoint: LiveEndpoint,
    receiver: DelayedReceiver,
    links: Links,
    recorder: Recorder | None,
    rate: Rate,
    stop: threading.Event,
    n_ticks: float,
) -> int:
    """Tick ``endpoint`` on ``rate`` until ``stop`` or ``n_ticks``: release what the
    receiver holds, tick, publish, record, telemeter. Returns the ticks run."""
    extra = telemetry_extra(endpoint, rate, receiver)
    release = receiver.release if receiver.delay > 0 else None
    outputs, telemetry, every = links.outputs, links.telemetry, links.telemetry.every
    put, tick, latest, clock = links.pub.put, endpoint.tick, receiver.latest, time.monotonic
    row = endpoint.row
    k = 0
    while not stop.is_set() and k < n_ticks:
        lateness = rate.wait()
        now = clock()
        if release is not None:
            release(now)
        pkt, arrival = latest()
        put(tick(k, now, lateness, pkt, arrival))
        if outputs:
            for out_pub, get in outputs:
                payload = get()
                if payload is not None:
                    out_pub.put(payload)
        if recorder is not None:
            recorder.append(row)
        if not k % every:
            telemetry.add(k, row, extra)
        rate.done()
        k += 1
    return k


def run_process(
    role: str,
    endpoint: LiveEndpoint,
    cfg: Config,
    auth: Authenticator,
    args: argparse.Namespace,
    rx_kind: Kind,
    tx_kind: Kind,
) -> int:
    """Run ``endpoint`` in real time until SIGINT/SIGTERM or ``--duration``; returns 0.

    Steps: check the recording's path, open the session, open the recording, declare
    the links, announce, ask for real-time scheduling, freeze the heap, run the control
    loop, print the summary; the recording and the session are closed on every path.

    Raises:
        ConfigError: bad endpoint, port in use, unwritable recording (nothing started).
    """
    listen, connect = endpoints(role, args)
    check_record_path(args)
    receiver = DelayedReceiver(rx_kind, endpoint.dof, auth, cfg.live.timeout, cfg.live.rx_delay)
    stop, restore_signals = stop_on_signals()
    raiser = ThreadRaiser()  # the other threads share the GIL with the loop: raised with it
    session = recorder = None
    say = (
        (lambda _msg: None) if args.quiet else (lambda msg: print(f"teleop {role}: {msg}", file=sys.stderr, flush=True))
    )
    try:
        session = open_session(session_config(args, listen, connect))
        recorder = open_recorder(role, endpoint, cfg, args, raiser)
        links = declare_links(session, role, endpoint, cfg, auth, receiver, raiser, rx_kind, tx_kind)
        if not auth.keyed:
            say("no session key: packets are not authenticated (loopback only)")
        say(
            f"session {cfg.live.session!r}, {cfg.stabilizer.name}, {1 / endpoint.dt:.0f} Hz, "
            f"publishing {links.out_key}, listening {listen} connecting {connect}"
        )
        cores = f", cores {args.cpus}" if getattr(args, "cpus", None) is not None else ""
        say(f"{LOOP_STARTED} {schedule(cfg, raiser)}{cores}")
        freeze_heap()
        rate = Rate(endpoint.dt, max_catchup=cfg.live.max_catchup)
        n_ticks = math.inf if args.duration <= 0 else round(args.duration / endpoint.dt)
        cpu0, wall0 = _cpu_seconds(), time.monotonic()
        k = control_loop(endpoint, receiver, links, recorder, rate, stop, n_ticks)
        links.token.undeclare()
        cpu = (_cpu_seconds() - cpu0) / max(time.monotonic() - wall0, 1e-9)
        summary = rate.stats.summary()
        device = f", device {endpoint.device.counters()}" if endpoint.device is not None else ""
        say(
            f"stopped after {k} ticks, p99 lateness {summary['lateness_p99_s'] * 1e3:.3f} ms, cpu={cpu:.1%} of a "
            f"core, skipped {summary['skipped']}, link {receiver.stats.as_dict()}{device}"
        )
    finally:
        if recorder is not None:
            recorder.close()
        if session is not None:
            session.close()
        restore_signals()
    return 0


def role_entry(
    role: str,
    make_endpoint: Callable[[Config, Authenticator], LiveEndpoint],
    rx_kind: Kind,
    tx_kind: Kind,
    doc: str,
) -> tuple[Callable[[argparse.ArgumentParser], None], Callable[..., int]]:
    """``add_args`` and ``main`` of a live process (``teleop leader``, ``teleop follower``).

    ``add_args(p)`` adds the options to ``p`` (the ``teleop`` subcommand's parser);
    ``main(argv)`` is the process's own entry point (``teleop-leader``): it runs the
    process and returns its exit code (2: bad input).
    """

    def cmd(args: argparse.Namespace) -> int:
        place_process(args)
        cfg = load_process_config(args)
        listen, connect = endpoints(role, args)
        auth = session_auth(args, cfg.live.session, [*listen, *connect])
        return run_process(role, make_endpoint(cfg, auth), cfg, auth, args, rx_kind=rx_kind, tx_kind=tx_kind)

    def add_args(p: argparse.ArgumentParser) -> None:
        add_process_args(p, role)
        p.set_defaults(func=cmd)

    def main(argv: Sequence[str] | None = None) -> int:
        p = entry_parser(f"teleop-{role}", doc)
        add_args(p)
        args = p.parse_args(argv)
        try:
            return cmd(args)
        except ConfigError as e:
            print(f"teleop {role}: error: {e}", file=sys.stderr)
            return 2

    return add_args, main


def _cpu_seconds() -> float:
    """User + system CPU time of this process (all threads), s."""
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime
