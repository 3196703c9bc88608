"""The leader's tick on the wire: gizmo targets and scripted force in, packets out.

:class:`LeaderEndpoint` wraps a one-trial :class:`tbps_teleop.core.node.LeaderNode` (operator
hand + device model and the leader half, the tick the simulator runs too): it decodes
nothing itself (the runtime's receiver does), feeds the node the freshest follower
packet and the exogenous force, and encodes the node's message. The process
(:mod:`tbps_teleop.leader.main`) adds the clock and Zenoh.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import msgpack
import numpy as np

from tbps_teleop.core.compiler import bind
from tbps_teleop.core.config import Config
from tbps_teleop.core.devices import DEVICE_PRESETS
from tbps_teleop.core.node import LEADER_SERIES, LeaderNode
from tbps_teleop.runtime.auth import Authenticator, ReplayGuard, open_request
from tbps_teleop.runtime.device_link import zenoh_device
from tbps_teleop.runtime.link import Keys
from tbps_teleop.runtime.process import RUNTIME_FIELDS, Endpoint, node_fields
from tbps_teleop.runtime.tick import leader_tick
from tbps_teleop.runtime.wire import Packet

#: Recorded fields, (name, one value per DoF): the runtime's, ``rtt``, the node's.
FIELDS = (*RUNTIME_FIELDS, ("rtt", False), *node_fields(LEADER_SERIES))


def _unpack(body: bytes) -> object:
    return msgpack.unpackb(body, raw=False)


#: Ticks of scripted force evaluated at once.
FORCE_BLOCK = 1000


class LeaderEndpoint(Endpoint):
    """Leader side of one teleoperation session on the wire.

    The safe state, gain ramp and budgets are the node's (:class:`tbps_teleop.core.node.LeaderNode`).

    Args:
        cfg: The scenario; uses ``dof``, ``stabilizer``, ``leader`` and ``live``.
        auth: Tags the packets sent and checks the gizmo targets received.
    """

    def __init__(self, cfg: Config, auth: Authenticator) -> None:
        device = zenoh_device("leader", cfg, auth)  # None: the simulated one
        super().__init__(cfg, auth, LeaderNode(cfg, device=device), cfg.leader.period, "l2f", FIELDS, LEADER_SERIES)
        self.device = device
        # The device the dashboard draws (its reach, m, half the workspace; None: no end stops).
        preset = cfg.leader.device.preset
        reach = DEVICE_PRESETS[preset].reach
        self.telemetry_head = {"device": {"preset": preset, "reach": reach if math.isfinite(reach) else None}}
        self.replay = ReplayGuard()
        # Browser gizmo: (target position (3,), m; virtual spring, N/m), or None (scripted).
        self.target: tuple[np.ndarray, float] | None = None
        self.targets_refused = 0
        self._block = np.zeros((0, self.dof))  # scripted force of ticks _block_start.., N
        self._block_start = 0
        self._rtt_col = self.columns["rtt"]
        self.row[self._rtt_col] = math.nan  # the round trip, s: NaN until a fresh echo
        self.x0 = self.row[self.columns["x0"] : self.columns["x0"] + self.dof]  # hand position after the last tick, m
        # The dashboard's gizmo drives the simulated hand; a driver process the real one.
        self.inputs = {Keys(cfg.live.session).target(): self.on_target}
        if self.device is not None:
            self.inputs.update(self.device.inputs)
            self.outputs.update(self.device.outputs)
        # The whole tick in one compiled call with the simulated hand (tbps_teleop.runtime.tick).
        self._wire: Callable[..., int] | None = None
        buffers = self.node.step_buffers()
        if buffers is not None:
            self._fixed = (*buffers, *self.wire_state(), self._rtt_col)
            per_tick = (np.zeros((1, self.dof)), 0, *self.held_args(None), 0.0, 0.0, 0.0, 0.0, 0.0)  # type: ignore[misc]
            self._wire = bind(leader_tick, *self._fixed, *per_tick)
        self.warm_up(compiled=self._wire is not None)

    def on_target(self, data: bytes) -> None:
        """A tagged gizmo message, ``tag ‖ {"x": [x, y, z], "k": N/m, "enabled": bool,
        "ts": s since the epoch}`` (msgpack; :mod:`tbps_teleop.runtime.auth`).

        While enabled the exogenous force is a virtual spring ``f* = k·(x_target − x0)``
        on the first three axes (others zero) instead of the scripted profile. Messages
        with a wrong tag, replayed or malformed are counted in ``targets_refused`` and
        ignored.
        """
        try:
            msg = open_request(self.auth, "target", data, self.replay, loads=_unpack, max_size=1024)
            x = np.asarray(msg["x"], dtype=float)
            k = float(msg["k"])
            enabled = msg["enabled"]
            if x.shape != (3,) or not np.isfinite(x).all() or not 0 <= k <= 5000 or not isinstance(enabled, bool):
                raise ValueError("bad target")
        except Exception:
            self.targets_refused += 1
            return
        self.target = (x, k) if enabled else None

    def force(self, t: float) -> np.ndarray:
        """Exogenous force at nominal time ``t`` (s), shape (1, dof): the scripted profile,
        or the gizmo's virtual spring while it is enabled."""
        f, i = self._force(round(t / self.dt))
        return f[i : i + 1]

    def _force(self, k: int) -> tuple[np.ndarray, int]:
        """The exogenous force of tick ``k``: row ``i`` of ``(n, dof)``, N."""
        target = self.target
        if target is None:  # the scripted profile, FORCE_BLOCK ticks evaluated at a time
            i = k - self._block_start
            if not 0 <= i < len(self._block):
                self._next_block(k)
                i = 0
            return self._block, i
        x, spring = target
        f = np.zeros((1, self.dof))
        n = min(3, self.dof)
        f[0, :n] = spring * (x[:n] - self.x0[:n])
        return f, 0

    def _next_block(self, k: int) -> None:
        """The scripted profile of ticks ``k`` to ``k + FORCE_BLOCK − 1`` (one vectorised
        call instead of one per tick; the same values), float64 C-contiguous as the
        compiled tick takes it."""
        self._block_start = k
        self._block = np.ascontiguousarray(self.cfg.leader.force.at_ticks(k, FORCE_BLOCK, self.dt, self.dof), float)

    def tick(self, k: int, now: float, lateness: float, pkt: Packet | None, arrival: float) -> bytes:
        """Advance one leader tick ``k`` at clock ``now`` (s; ``lateness`` s after its
        deadline) with the freshest packet (``arrival``: its arrival time, s); fills
        :attr:`row` and returns the packet to send. The round trip (``rtt``, s) is
        ``arrival − echo_t − echo_held`` of the held packet while it is fresh, and is kept
        otherwise."""
        f, i = self._force(k)
        wire = self._wire
        if wire is not None:
            held = self.held_args(pkt)
            if held is not None:
                n = wire(*self._fixed, f, i, *held, arrival, now, self.clock(), lateness, k * self.dt)
                if n >= 0:
                    return self.writer.finish(n)
        return self.tick_python(k, now, lateness, pkt, arrival, f, i)

    def tick_python(
        self, k: int, now: float, lateness: float, pkt: Packet | None, arrival: float, f: np.ndarray, i: int
    ) -> bytes:
        """:meth:`tick` in Python, with the force row ``i`` of ``f`` (N): what another
        device runs, and the reference the compiled tick is tested against."""
        fresh, age, msg = self.take(now, pkt, arrival)
        if fresh and pkt.echo is not None:  # type: ignore[union-attr]
            self.cells[self._rtt_col] = arrival - pkt.echo[0] - pkt.echo[1]  # type: ignore[union-attr]
        self.node.step(fresh, f, i, age, msg, pkt.run if msg is not None else 0)  # type: ignore[union-attr]
        data = self.send(pkt, arrival)
        self.stamp(k * self.dt, now, lateness, pkt, arrival)
        return data
