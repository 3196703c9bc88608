"""The follower's tick: robot + environment and the follower half. No I/O.

:class:`FollowerNode` owns the robot/environment state and the follower half's state.
The process (:mod:`follower.main`) adds the clock and Zenoh.
"""

from __future__ import annotations

import math
import time

import numpy as np

from teleop.auth import Authenticator
from teleop.config import Config
from teleop.models import Environment, robot_init
from teleop.stabilizers import L2F, get
from teleop.wire import Baseline, Packet, encode, new_run

FIELDS: tuple[tuple[str, bool], ...] = (
    ("t", False), ("wall", False), ("lateness", False), ("fresh", False), ("rx_seq", False),
    ("rx_latency", False),
    ("v2", True), ("v3", True), ("x2", True), ("x3", True), ("x0_rx", True), ("tracking_error", True),
    ("xr", True), ("f3", True),
    ("beta", True), ("v_fc", True), ("e2_out", True), ("e_fc", True), ("e_ret", True),
    ("e_in_rx", True), ("e_hand_rx", True), ("e_lc_rx", True), ("margin", True),
)  # fmt: skip


class FollowerNode:
    """Follower side of one teleoperation session.

    Safe state: when no fresh leader packet arrived for ``live.timeout`` s the robot is
    commanded zero velocity and the half is not stepped (at zero velocity no energy
    crosses the port, so its energies and positions stay exact); it resumes by itself.

    Link-up: when a fresh packet arrives after none, after the safe state or from a new
    leader run, the desired position restarts at the leader's position, ``x2 := x0,rx``;
    drift-compensating stabilizers then move the robot there, paid from the margin.

    Recorded ``tracking_error`` is ``x0,rx − x3`` at the tick's start (``x0,rx``: the
    leader position in the packet in use; NaN before the first packet).

    Args:
        cfg: The scenario; uses ``dof``, ``stabilizer``, ``follower`` and ``live``.
        auth: Tags the packets sent.
    """

    def __init__(self, cfg: Config, auth: Authenticator) -> None:
        self.auth = auth
        self.cfg = cfg
        self.dof = cfg.dof
        self.dt = cfg.follower.period
        stab = get(cfg.stabilizer.name)
        self.half = stab.follower(self.dt, cfg.stabilizer.build_options())
        shape = (1, self.dof)
        self.state = self.half.init(shape)
        self.env = Environment.stack([cfg.follower.environment])
        self.robot = robot_init(shape)
        self.run = new_run()
        self.clock = time.monotonic  # stamps packets at send (s); replaceable in tests
        self.seq = 0
        self.baseline = Baseline("l2f")
        self._rx = L2F(*(np.zeros(shape) for _ in L2F._fields))
        self._nan = np.full(self.dof, np.nan)  # recorded positions before the first packet
        self._linked_run: int | None = None  # run of the last fresh packet; None in the safe state

    def tick(self, k: int, now: float, pkt: Packet | None, arrival: float) -> tuple[bytes, dict[str, object]]:
        """Advance one follower tick ``k`` at clock ``now`` (s) with the freshest packet."""
        fresh = pkt is not None and now - arrival <= self.cfg.live.timeout
        if pkt is not None:
            sig = self.baseline.apply(pkt)
            self._rx = L2F(*(a[None] for a in sig))
        if fresh and self._linked_run != pkt.run:  # type: ignore[union-attr]
            self.state = self.state._replace(x2=self._rx.x.copy())  # link up: start at the leader
        self._linked_run = pkt.run if fresh else None  # type: ignore[union-attr]
        x3_pre = self.state.x3
        f3 = self.env.force(self.robot, self.dt)
        zeros = np.zeros((1, self.dof))
        if fresh:
            self.state, out = self.half.step(self.state, f3, self._rx)
            v3, beta, v_fc, margin = out.v3, out.beta, out.v_fc, out.margin
        else:
            v3, beta, v_fc = zeros, zeros, zeros
            margin = np.full((1, self.dof), np.nan) if not self.half.has_pc else self._margin()
        self.robot = self.env.step(self.robot, v3, self.dt)
        s = self.state
        sent = self.clock()  # stamp and hold time at the send itself, not at the tick start
        echo = (pkt.t, sent - arrival) if pkt is not None else None
        data = encode(self.auth, "f2l", self.run, self.seq, sent, self.dt, (f3[0], s.e_ret[0]), echo)
        self.seq += 1
        nan = self._nan
        row: dict[str, object] = {
            "t": k * self.dt, "wall": now, "fresh": float(fresh),
            "rx_seq": float(pkt.seq) if pkt is not None else -1.0,
            "rx_latency": arrival - pkt.t if pkt is not None else math.nan,
            "v2": self._rx.v[0] if fresh else zeros[0], "v3": v3[0], "x2": s.x2[0], "x3": s.x3[0],
            "x0_rx": self._rx.x[0] if pkt is not None else nan,
            "tracking_error": (self._rx.x - x3_pre)[0] if pkt is not None else nan,
            "xr": self.robot.x[0], "f3": f3[0], "beta": beta[0], "v_fc": v_fc[0], "e2_out": s.e2_out[0],
            "e_fc": s.e_fc[0], "e_ret": s.e_ret[0], "e_in_rx": self._rx.e_in[0],
            "e_hand_rx": self._rx.e_hand[0], "e_lc_rx": self._rx.e_lc[0], "margin": margin[0],
        }  # fmt: skip
        return data, row

    def _margin(self) -> np.ndarray:
        """The follower invariant with the held budget (for the safe state)."""
        return self.half.budget(self._rx) - self.state.e2_out + self.state.e_fc
