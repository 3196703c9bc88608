"""The leader's tick: operator hand + device model and the leader half. No I/O.

:class:`LeaderNode` owns the operator model state and the leader half's state. Each
tick it takes the freshest follower packet (or none) and returns the packet to send
and the values to record. The process (:mod:`leader.main`) adds the clock and Zenoh.
"""

from __future__ import annotations

import math
import time

import msgpack
import numpy as np

from teleop.auth import Authenticator, ReplayGuard, open_request
from teleop.config import Config
from teleop.models import operator_init, operator_step
from teleop.stabilizers import F2L, get
from teleop.wire import Baseline, Packet, encode, new_run

#: Recorded fields: (name, width per DoF or 1).
FIELDS: tuple[tuple[str, bool], ...] = (
    ("t", False), ("wall", False), ("lateness", False), ("fresh", False), ("gain", False),
    ("rx_seq", False), ("rtt", False), ("rx_latency", False), ("x0", True), ("v0", True),
    ("f_star", True), ("f1", True),
    ("f0", True), ("alpha", True), ("e1_in", True), ("e1_out", True), ("e_hand", True),
    ("e_lc", True), ("e_ret_rx", True), ("margin", True),
)  # fmt: skip


def _unpack(body: bytes) -> object:
    return msgpack.unpackb(body, raw=False)


#: Ticks of scripted force evaluated at once.
FORCE_BLOCK = 1000


class LeaderNode:
    """Leader side of one teleoperation session.

    Safe state: when no fresh follower packet arrived for ``live.timeout`` s, the
    feedback force is scaled by a gain that ramps to zero over ``live.ramp`` s; it ramps
    back up when packets return. The half sees the scaled force, so its energies are
    those of the force actually rendered.

    Args:
        cfg: The scenario; uses ``dof``, ``stabilizer``, ``leader`` and ``live``.
        auth: Tags the packets sent and checks the gizmo targets received.
    """

    def __init__(self, cfg: Config, auth: Authenticator) -> None:
        self.auth = auth
        self.replay = ReplayGuard()
        self.cfg = cfg
        self.dof = cfg.dof
        self.dt = cfg.leader.period
        stab = get(cfg.stabilizer.name)
        self.half = stab.leader(self.dt, cfg.leader.xi, cfg.stabilizer.build_options())
        shape = (1, self.dof)
        self.state = self.half.init(shape)
        self.op = operator_init(shape)
        self.run = new_run()
        self.clock = time.monotonic  # stamps packets at send (s); replaceable in tests
        self.seq = 0
        self.gain = 0.0
        self.rtt = math.nan
        self.baseline = Baseline("f2l")
        # Browser gizmo: (target position (3,), m; virtual spring, N/m), or None (scripted).
        self.target: tuple[np.ndarray, float] | None = None
        self.targets_refused = 0
        self._block = np.zeros((0, self.dof))  # scripted force of ticks _block_start.., N
        self._block_start = 0

    def on_target(self, data: bytes) -> None:
        """A tagged gizmo message, ``tag ‖ {"x": [x, y, z], "k": N/m, "enabled": bool,
        "ts": s since the epoch}`` (msgpack; :mod:`teleop.auth`).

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
        target = self.target
        if target is None:
            return self._scripted(t)
        x, k = target
        f = np.zeros((1, self.dof))
        n = min(3, self.dof)
        f[0, :n] = k * (x[:n] - self.op.x[0, :n])
        return f

    def _scripted(self, t: float) -> np.ndarray:
        """The scripted profile at tick time ``t`` (s), evaluated :data:`FORCE_BLOCK` ticks
        at a time (one vectorised call instead of one per tick; the same values)."""
        k = round(t / self.dt)
        i = k - self._block_start
        if not 0 <= i < len(self._block):
            self._block_start = k
            ts = (k + np.arange(FORCE_BLOCK)) * self.dt
            self._block = self.cfg.leader.force(ts, self.dof)
            i = 0
        return self._block[i : i + 1]

    def tick(self, k: int, now: float, pkt: Packet | None, arrival: float) -> tuple[bytes, dict[str, object]]:
        """Advance one leader tick ``k`` at clock ``now`` (s) with the freshest packet."""
        live = self.cfg.live
        fresh = pkt is not None and now - arrival <= live.timeout
        step = self.dt / live.ramp
        self.gain = min(1.0, self.gain + step) if fresh else max(0.0, self.gain - step)
        if pkt is not None:
            sig = self.baseline.apply(pkt)
            assert isinstance(sig, F2L)
            rx = F2L(f=sig.f[None] * self.gain, e_ret=sig.e_ret[None])
            if pkt.echo is not None and fresh:
                self.rtt = arrival - pkt.echo[0] - pkt.echo[1]
        else:
            rx = F2L(np.zeros((1, self.dof)), np.zeros((1, self.dof)))
        v0 = self.op.v
        t = k * self.dt
        f_star = self.force(t)
        self.state, out = self.half.step(self.state, v0, rx, self.op.x)
        self.op = operator_step(self.cfg.leader.operator, self.op, f_star, out.f0, self.dt)
        sent = self.clock()  # stamp and hold time at the send itself, not at the tick start
        echo = (pkt.t, sent - arrival) if pkt is not None else None
        data = encode(self.auth, "l2f", self.run, self.seq, sent, self.dt, tuple(m[0] for m in out.msg), echo)  # type: ignore[arg-type]
        self.seq += 1
        row: dict[str, object] = {
            "t": t, "wall": now, "fresh": float(fresh), "gain": self.gain,
            "rx_seq": float(pkt.seq) if pkt is not None else -1.0,
            "rx_latency": arrival - pkt.t if pkt is not None else math.nan, "rtt": self.rtt,
            "x0": self.op.x[0], "v0": v0[0], "f_star": f_star[0], "f1": rx.f[0], "f0": out.f0[0],
            "alpha": out.alpha[0], "e1_in": self.state.e1_in[0], "e1_out": self.state.e1_out[0],
            "e_hand": self.state.e_hand[0], "e_lc": self.state.e_lc[0], "e_ret_rx": rx.e_ret[0],
            "margin": out.margin[0],
        }  # fmt: skip
        return data, row
