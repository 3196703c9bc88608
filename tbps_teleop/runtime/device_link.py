"""The Zenoh device protocol: a device driver in its own process (any language) at either end.

A driver publishes the device's state on ``teleop/<S>/device/<role>/state`` and
receives the process's command on ``teleop/<S>/device/<role>/command``, each message a
msgpack map behind the session's 16-byte tag (:class:`tbps_teleop.runtime.auth.Authenticator`,
purpose ``device/<role>/state`` or ``device/<role>/command``; the all-zero key on
loopback without one). Units SI, arrays one value per DoF (``docs/devices.md``):

==========  =========  ======================================================
role        direction  map
==========  =========  ======================================================
leader      state      ``run`` (int), ``seq`` (int, increasing), ``x`` (m), ``v`` (m/s)
leader      command    ``seq`` (the leader's tick), ``f`` (N, force to render)
follower    state      ``run``, ``seq``, ``x`` (m), ``f`` (N, measured environment force)
follower    command    ``seq`` (the follower's tick), ``v`` (m/s, velocity to command)
==========  =========  ======================================================

The process reads the newest state at each tick and publishes one command per tick.
A state older than ``<role>.device.timeout`` counts as lost (``stale`` ticks): the
leader then reads zero velocity (no energy enters the leader port), the follower holds
the last state; a driver must hold its device still when commands stop (its own
watchdog). States with a wrong tag, malformed, or not newer than the last of the same
driver run are dropped and counted (``refused``).

:func:`run_driver` is a driver written against this protocol (``teleop device``): the
simulated hand or robot of :mod:`tbps_teleop.core.devices` in its own process, on its own clock.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from tbps_teleop.runtime.auth import Authenticator
from tbps_teleop.runtime.link import Keys


@dataclass(frozen=True)
class DeviceRole:
    """What one side's device exchanges with its process (``docs/devices.md``).

    Attributes:
        state: The state's fields: the position ``x`` (m), then the leader's handle
            velocity ``v`` (m/s) or the follower's measured force ``f`` (N).
        command: The command's field: the leader's force ``f`` (N) or the follower's
            velocity ``v`` (m/s).
        lost_zeroes_state: A lost device's second state field reads as zero (the
            leader's velocity: a lost handle moves no energy into the port); else the
            last state is held.
        measures_position: The published position is measured, and the half is given
            it each tick (the follower's robot).
    """

    state: tuple[str, str]
    command: str
    lost_zeroes_state: bool
    measures_position: bool


#: The two sides' device exchanges.
DEVICE_ROLES = {
    "leader": DeviceRole(("x", "v"), "f", lost_zeroes_state=True, measures_position=False),
    "follower": DeviceRole(("x", "f"), "v", lost_zeroes_state=False, measures_position=True),
}
#: Largest accepted device message, bytes.
MAX_SIZE = 512


def purpose(role: str, kind: str) -> str:
    """The tag purpose of a device message: ``device/<role>/<kind>``."""
    return f"device/{role}/{kind}"


def encode(auth: Authenticator, role: str, kind: str, fields: dict[str, Any]) -> bytes:
    """A tagged device message (``kind``: ``state`` or ``command``)."""
    return auth.seal(purpose(role, kind), msgpack.packb(fields))


def decode(auth: Authenticator, role: str, kind: str, data: bytes, dof: int) -> dict[str, Any] | None:
    """The fields of a tagged device message, arrays as ``(1, dof)``; None if the tag is
    wrong, the message malformed, or a value not finite."""
    body = auth.open(purpose(role, kind), data) if len(data) <= MAX_SIZE else None
    if body is None:
        return None
    try:
        msg = msgpack.unpackb(body, raw=False)
        spec = DEVICE_ROLES[role]
        names = spec.state if kind == "state" else (spec.command,)
        out: dict[str, Any] = {"seq": int(msg["seq"])}
        if kind == "state":
            out["run"] = int(msg["run"])
        for n in names:
            a = np.asarray(msg[n], dtype=float).reshape(1, -1)
            if a.shape != (1, dof) or not np.isfinite(a).all():
                return None
            out[n] = a
        return out
    except Exception:  # malformed: dropped and counted by the caller
        return None


class ZenohDevice:
    """A device behind a driver process, for one live process (a batch of one).

    ``read`` returns the newest state (see the module text for a lost device); the
    leader's ``render`` / the follower's ``command`` queue the command, published by the
    runtime after the tick through :attr:`outputs`.

    Args:
        role: ``leader`` or ``follower``.
        keys: The session's key expressions.
        auth: Tags and checks device messages.
        dof: Degrees of freedom.
        timeout: Seconds without a state before the device counts as lost.

    Attributes:
        measures_position: True for the follower: the robot's published position is
            measured, so the follower half is given it each tick (as for the arm), and
            drift compensation pulls the real robot, not the integral of ``v3``.
    """

    def __init__(self, role: str, keys: Keys, auth: Authenticator, dof: int, timeout: float) -> None:
        self.role, self.auth, self.dof, self.timeout = role, auth, dof, timeout
        self.spec = DEVICE_ROLES[role]
        self.measures_position = self.spec.measures_position
        self.clock: Callable[[], float] = time.monotonic
        self._lock = threading.Lock()
        self._state = {n: np.zeros((1, dof)) for n in self.spec.state}
        self._at = -math.inf
        self._last: tuple[int, int] | None = None  # (run, seq) of the newest state
        self._pending: bytes | None = None
        self._x = np.zeros((1, dof))  # position of the last read, m
        self.seq = 0
        self.received = 0
        self.refused = 0
        self.stale = 0  # ticks read with a lost device
        self.inputs = {keys.device(role, "state"): self.on_state}
        self.outputs = {keys.device(role, "command"): self.take_command}

    def on_state(self, data: bytes) -> None:
        """A state message from the driver (Zenoh callback thread)."""
        msg = decode(self.auth, self.role, "state", data, self.dof)
        key = (msg["run"], msg["seq"]) if msg is not None else None
        with self._lock:
            if key is None or (self._last is not None and key[0] == self._last[0] and key[1] <= self._last[1]):
                self.refused += 1
                return
            self._last = key
            self._state = {n: msg[n] for n in self.spec.state}  # type: ignore[index]
            self._at = self.clock()
            self.received += 1

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.spec.state
        with self._lock:
            x, other, at = self._state[a], self._state[b], self._at
        if self.clock() - at > self.timeout:
            self.stale += 1
            if self.spec.lost_zeroes_state:
                other = np.zeros_like(other)
        self._x = x
        return x, other

    def _queue(self, value: np.ndarray) -> np.ndarray:
        self._pending = encode(self.auth, self.role, "command", {"seq": self.seq, self.spec.command: value[0].tolist()})
        self.seq += 1
        return self._x

    def render(self, f0: np.ndarray, f_star: np.ndarray) -> np.ndarray:
        """Leader: queue ``f0`` (N) for the driver (``f_star`` is not used)."""
        return self._queue(f0)

    def command(self, v3: np.ndarray) -> np.ndarray:
        """Follower: queue ``v3`` (m/s) for the driver."""
        return self._queue(v3)

    def take_command(self) -> bytes | None:
        """The command of the last tick, once (the runtime publishes it)."""
        data, self._pending = self._pending, None
        return data

    def counters(self) -> dict[str, int]:
        """``received``, ``refused`` states and ``stale`` ticks so far."""
        return {"received": self.received, "refused": self.refused, "stale": self.stale}


def zenoh_device(role: str, cfg: Any, auth: Authenticator) -> ZenohDevice | None:
    """The :class:`ZenohDevice` of ``role`` if ``<role>.device.kind`` is ``zenoh``, else
    None (the node's simulated device)."""
    dev = getattr(cfg, role).device
    if dev.kind != "zenoh":
        return None
    return ZenohDevice(role, Keys(cfg.live.session), auth, cfg.dof, dev.timeout)


def run_driver(
    role: str,
    session: Any,
    keys: Keys,
    auth: Authenticator,
    device: Any,
    period: float,
    stop: threading.Event,
    force: Callable[[float], np.ndarray] | None = None,
    duration: float = 0.0,
    on_tick: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, int]:
    """Drive ``device`` (:class:`tbps_teleop.core.devices.SimulatedHand` or
    :class:`~tbps_teleop.core.devices.SimulatedRobot`) as a driver process would: every ``period``
    s, apply the newest command, step the device, publish its state. ``force(t)``
    gives the hand's exogenous force (N): with it the device is a hand and is rendered
    the command, without it a robot and is commanded; ``on_tick`` receives each tick's
    ``{"wall", "x", other state field, "cmd"}`` (e.g. to record it). Returns the counters
    ``ticks``, ``commands`` (accepted), ``refused``.
    """
    from tbps_teleop.runtime.realtime import Rate

    dof = int(device.read()[0].shape[1])
    spec = DEVICE_ROLES[role]
    cmd_name, other_name = spec.command, spec.state[1]
    latest: dict[str, Any] = {"cmd": np.zeros((1, dof)), "seq": -1}
    counts = {"ticks": 0, "commands": 0, "refused": 0}
    lock = threading.Lock()

    def on_command(sample: Any) -> None:
        msg = decode(auth, role, "command", sample.payload.to_bytes(), dof)
        with lock:
            if msg is None:
                counts["refused"] += 1
                return
            latest.update(cmd=msg[cmd_name], seq=msg["seq"])
            counts["commands"] += 1

    session.declare_subscriber(keys.device(role, "command"), on_command)
    pub = session.declare_publisher(keys.device(role, "state"))
    run = time.time_ns() // 1000
    rate = Rate(period)
    n = math.inf if duration <= 0 else round(duration / period)
    k = 0
    while not stop.is_set() and k < n:
        rate.wait()
        with lock:
            cmd = latest["cmd"]
        if force is not None:  # the leader's hand: the operator's force and the rendered one
            device.render(cmd, force(k * period))
        else:
            device.command(cmd)
        x, other = device.read()
        pub.put(encode(auth, role, "state", {"run": run, "seq": k, "x": x[0].tolist(), other_name: other[0].tolist()}))
        if on_tick is not None:
            on_tick({"wall": time.monotonic(), "x": x[0], other_name: other[0], "cmd": cmd[0]})
        rate.done()
        k += 1
        counts["ticks"] = k
    return counts
