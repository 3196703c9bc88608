"""The follower's tick on the wire: leader packets in, packets out.

:class:`FollowerEndpoint` wraps a one-trial :class:`teleop.node.FollowerNode` (robot +
environment and the follower half, the tick the simulator runs too): it feeds the node
the freshest leader packet and encodes the node's message. The process
(:mod:`follower.main`) adds the clock and Zenoh.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from teleop.auth import Authenticator
from teleop.config import Config, to_dict
from teleop.node import FOLLOWER_SERIES, FollowerNode, is_fresh
from teleop.process import RUNTIME_FIELDS, Held, node_fields, row_of
from teleop.wire import Packet, encode, new_run

#: Recorded fields, (name, one value per DoF): the runtime's, then the node's.
FIELDS = (*RUNTIME_FIELDS, *node_fields(FOLLOWER_SERIES))


class FollowerEndpoint:
    """Follower side of one teleoperation session on the wire.

    The safe state, link-up reset and budgets are the node's (:class:`teleop.node.FollowerNode`).

    Args:
        cfg: The scenario; uses ``dof``, ``stabilizer``, ``follower`` and ``live``.
        auth: Tags the packets sent.
    """

    def __init__(self, cfg: Config, auth: Authenticator) -> None:
        self.auth = auth
        self.cfg = cfg
        self.node = FollowerNode(cfg)
        self.dof = cfg.dof
        self.dt = cfg.follower.period
        self.run = new_run()
        self.clock = time.monotonic  # stamps packets at send (s); replaceable in tests
        self.seq = 0
        self.held = Held()
        # Lets the dashboard draw the environment (wall, spring anchor).
        self.telemetry_head = {"environment": to_dict(cfg.follower.environment)}
        self.inputs: dict[str, Callable[[bytes], None]] = {}

    def tick(self, k: int, now: float, pkt: Packet | None, arrival: float) -> tuple[bytes, dict[str, object]]:
        """Advance one follower tick ``k`` at clock ``now`` (s) with the freshest packet
        (``arrival``: its arrival time, s)."""
        fresh = pkt is not None and bool(is_fresh(now - arrival, self.cfg.live.timeout))
        if pkt is not None and self.held.is_new(pkt):
            self.node.receive(np.stack(pkt.signals)[None], np.array([pkt.run]))
        age = np.array([[now - pkt.t if pkt is not None else math.nan]])
        msg, vals = self.node.tick(np.array([fresh]), fresh, age)
        sent = self.clock()  # stamp and hold time at the send itself, not at the tick start
        echo = (pkt.t, sent - arrival) if pkt is not None else None
        data = encode(self.auth, "f2l", self.run, self.seq, sent, self.dt, tuple(m[0] for m in msg), echo)  # type: ignore[arg-type]
        self.seq += 1
        return data, row_of(vals, t=k * self.dt, wall=now, pkt=pkt, arrival=arrival)
