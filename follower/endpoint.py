"""The follower's tick on the wire: leader packets in, packets out.

:class:`FollowerEndpoint` wraps a one-trial :class:`tbps_teleop.core.node.FollowerNode` (robot +
environment and the follower half, the tick the simulator runs too): it feeds the node
the freshest leader packet and encodes the node's message. The process
(:mod:`tbps_teleop.follower.main`) adds the clock and Zenoh.
"""

from __future__ import annotations

from collections.abc import Callable

from tbps_teleop.core.arm import MujocoArm
from tbps_teleop.core.compiler import bind
from tbps_teleop.core.config import Config, to_dict
from tbps_teleop.core.node import FOLLOWER_SERIES, FollowerNode
from tbps_teleop.runtime.auth import Authenticator
from tbps_teleop.runtime.device_link import zenoh_device
from tbps_teleop.runtime.process import RUNTIME_FIELDS, Endpoint, node_fields
from tbps_teleop.runtime.tick import follower_tick
from tbps_teleop.runtime.wire import Packet

#: Recorded fields, (name, one value per DoF): the runtime's, then the node's (with the
#: MuJoCo arm, its joint and plate positions ``arm_q`` follow).
FIELDS = (*RUNTIME_FIELDS, *node_fields(FOLLOWER_SERIES))


class FollowerEndpoint(Endpoint):
    """Follower side of one teleoperation session on the wire.

    The safe state, link-up reset and budgets are the node's (:class:`tbps_teleop.core.node.FollowerNode`).

    Args:
        cfg: The scenario; uses ``dof``, ``stabilizer``, ``follower`` and ``live``.
        auth: Tags the packets sent.
    """

    def __init__(self, cfg: Config, auth: Authenticator) -> None:
        device = zenoh_device("follower", cfg, auth)  # None: the simulated one
        node = FollowerNode(cfg, device=device)
        self.arm = node.device if isinstance(node.device, MujocoArm) else None
        extra = (("arm_q", self.arm.model.nq),) if self.arm is not None else ()
        super().__init__(cfg, auth, node, cfg.follower.period, "f2l", FIELDS, FOLLOWER_SERIES, extra)
        self.device = device
        if self.device is not None:
            self.inputs.update(self.device.inputs)
            self.outputs.update(self.device.outputs)
        # Lets the dashboard draw the environment (wall, spring anchor) or the arm and its scene.
        self.telemetry_head = {"environment": to_dict(cfg.follower.environment)}
        if self.arm is not None:
            self.telemetry_head["arm"] = to_dict(cfg.follower.arm)
            self._arm_q = self.row[self.columns["arm_q"] : self.columns["arm_q"] + self.arm.model.nq]
        # The whole tick in one compiled call with the simulated robot (tbps_teleop.runtime.tick).
        self._wire: Callable[..., int] | None = None
        buffers = node.step_buffers()
        if buffers is not None:
            self._fixed = (*buffers, *self.wire_state())
            self._wire = bind(follower_tick, *self._fixed, *self.held_args(None), 0.0, 0.0, 0.0, 0.0, 0.0)  # type: ignore[misc]
        self.warm_up(compiled=self._wire is not None)

    def tick(self, k: int, now: float, lateness: float, pkt: Packet | None, arrival: float) -> bytes:
        """Advance one follower tick ``k`` at clock ``now`` (s; ``lateness`` s after its
        deadline) with the freshest packet (``arrival``: its arrival time, s); fills
        :attr:`row` and returns the packet to send."""
        wire = self._wire
        if wire is not None:
            held = self.held_args(pkt)
            if held is not None:
                n = wire(*self._fixed, *held, arrival, now, self.clock(), lateness, k * self.dt)
                if n >= 0:
                    return self.writer.finish(n)
        return self.tick_python(k, now, lateness, pkt, arrival)

    def tick_python(self, k: int, now: float, lateness: float, pkt: Packet | None, arrival: float) -> bytes:
        """:meth:`tick` in Python: what another device runs, and the reference the compiled
        tick is tested against."""
        fresh, age, msg = self.take(now, pkt, arrival)
        self.node.step(fresh, age, msg, pkt.run if msg is not None else 0)  # type: ignore[union-attr]
        data = self.send(pkt, arrival)
        self.stamp(k * self.dt, now, lateness, pkt, arrival)
        if self.arm is not None:
            self._arm_q[:] = self.arm.qpos
        return data
