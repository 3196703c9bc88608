"""The follower's tick on the wire: leader packets in, packets out.

:class:`FollowerEndpoint` wraps a one-trial :class:`tbps_teleop.core.node.FollowerNode` (robot +
environment and the follower half, the tick the simulator runs too): it feeds the node
the freshest leader packet and encodes the node's message. The process
(:mod:`tbps_teleop.follower.main`) adds the clock and Zenoh.
"""

from __future__ import annotations

import numpy as np

from tbps_teleop.core.arm import MujocoArm
from tbps_teleop.core.config import Config, to_dict
from tbps_teleop.core.node import FOLLOWER_SERIES, FollowerNode
from tbps_teleop.runtime.auth import Authenticator
from tbps_teleop.runtime.device_link import zenoh_device
from tbps_teleop.runtime.process import RUNTIME_FIELDS, Endpoint, node_fields, row_of
from tbps_teleop.runtime.wire import Packet

#: Recorded fields, (name, one value per DoF): the runtime's, then the node's (with the
#: MuJoCo arm, its joint and plate positions ``arm_q`` follow: the endpoint's ``extra_fields``).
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
        super().__init__(cfg, auth, FollowerNode(cfg, device=device), cfg.follower.period, "f2l")
        self.device = device
        if self.device is not None:
            self.inputs.update(self.device.inputs)
            self.outputs.update(self.device.outputs)
        # Lets the dashboard draw the environment (wall, spring anchor) or the arm and its scene.
        self.telemetry_head = {"environment": to_dict(cfg.follower.environment)}
        self.arm = self.node.device if isinstance(self.node.device, MujocoArm) else None
        if self.arm is not None:
            self.telemetry_head["arm"] = to_dict(cfg.follower.arm)
            self.extra_fields = (("arm_q", self.arm.model.nq),)

    def tick(self, k: int, now: float, pkt: Packet | None, arrival: float) -> tuple[bytes, dict[str, object]]:
        """Advance one follower tick ``k`` at clock ``now`` (s) with the freshest packet
        (``arrival``: its arrival time, s)."""
        fresh, age = self.take(now, pkt, arrival)
        msg, vals = self.node.tick(np.array([fresh]), fresh, age)
        data = self.send(msg, pkt, arrival)
        row = row_of(vals, t=k * self.dt, wall=now, pkt=pkt, arrival=arrival, offset=self.sync.offset)
        if self.arm is not None:
            row["arm_q"] = self.arm.qpos
        return data, row
