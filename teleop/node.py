"""The two sides' ticks, batched over trials: everything a side does per tick, with no
I/O, no clock and no wire format.

:class:`LeaderNode` (operator hand + haptic device + leader half) and
:class:`FollowerNode` (robot + environment + follower half) are driven by the offline
simulator (:func:`teleop.sim.simulate`, a batch of trials on a simulated channel) and by
the live processes (:mod:`leader`, :mod:`follower`, a batch of one on Zenoh) alike.
Each tick a driver hands a node what its receiver holds:

* :meth:`receive` when a newer peer message is held: its signals, the peer's run id and
  which trials hold one at all. Cumulative energies become effective budgets
  (:class:`Budgets`).
* :meth:`tick` with the freshness of the held message (:func:`is_fresh`: it arrived
  at most ``live.timeout`` s ago) and, for the leader, the exogenous force.

A node owns the safe state, the leader's feedback gain ramp, the follower's link-up
reset, the device limits (through the half's options) and the recorded row, whose
names are :data:`LEADER_SERIES` / :data:`FOLLOWER_SERIES`. Arrays are ``(batch, dof)``;
per-trial scalars in a row are ``(batch, 1)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from teleop.config import Config
from teleop.devices import FollowerDevice, LeaderDevice, SimulatedHand, SimulatedRobot
from teleop.models import Environment
from teleop.stabilizers import F2L, L2F, get
from teleop.stabilizers.base import Array, zeros_f2l, zeros_l2f

#: Leader series of a node's row, in recording order.
LEADER_SERIES = (
    "fresh", "gain", "rx_age", "x0", "v0", "f_star", "f1", "f0", "alpha", "e1_in", "e1_out", "e_hand",
    "e_lc", "e_ret_rx", "margin",
)  # fmt: skip
#: Follower series of a node's row, in recording order.
FOLLOWER_SERIES = (
    "fresh", "rx_age", "v2", "v3", "x2", "x3", "x0_rx", "tracking_error", "xr", "f3", "beta", "v_fc",
    "e2_out", "e_fc", "e_ret", "e_in_rx", "e_hand_rx", "e_lc_rx", "margin",
)  # fmt: skip
#: Series holding one value per trial (``(batch, 1)``), not one per DoF.
SCALAR_SERIES = frozenset({"fresh", "gain", "rx_age"})

#: Energy fields of each message: cumulative, non-decreasing, turned into budgets.
ENERGY_FIELDS = {L2F: ("e_in", "e_hand", "e_lc"), F2L: ("e_ret",)}


def is_fresh(since_arrival: float | np.ndarray, timeout: float) -> bool | np.ndarray:
    """The receive rule's freshness: the held message arrived at most ``timeout`` s ago
    (``since_arrival``: s, ``inf`` when none is held)."""
    return since_arrival <= timeout


class Budgets:
    """The peer's cumulative energies as effective budgets, per trial.

    * First message of a trial: what the peer had already sent (to someone else, or
      before this side started) is not ours, ``effective = received − received_first``.
    * The peer restarted (new run id, energies back near zero): what was received before
      stays valid, ``effective = last_effective + received``.
    * Effective energies never decrease.

    So a restart of either side lets teleoperation resume without resetting the other
    side's stabilizer, and every invariant keeps holding with the effective values.

    Messages are stacked arrays ``(batch, fields, dof)`` in the field order of ``kind``;
    its energy fields (:data:`ENERGY_FIELDS`) are contiguous, ``fields[lo:hi]``.
    """

    def __init__(self, kind: type[L2F] | type[F2L], shape: tuple[int, int]) -> None:
        idx = [kind._fields.index(n) for n in ENERGY_FIELDS[kind]]
        self.lo, self.hi = idx[0], idx[-1] + 1
        assert idx == list(range(self.lo, self.hi)), "energy fields must be contiguous"
        batch, dof = shape
        self.run = np.full(batch, -1, np.int64)  # −1: nothing received yet
        self.offset = np.zeros((batch, self.hi - self.lo, dof))
        self.last = np.zeros_like(self.offset)
        self._zero_offset = True
        self._settled: np.ndarray | None = None  # a run array already applied to every trial

    def apply(self, msg: np.ndarray, run: np.ndarray, have: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """The effective energies of the held messages, ``(batch, hi − lo, dof)``, and
        whether any trial's peer run changed.

        Args:
            msg: The held messages, ``(batch, fields, dof)``, raw cumulative energies.
            run: Run id of each held message, ``(batch,)`` int64 (≥ 0).
            have: Which trials hold a message at all (``None``: all).
        """
        raw = msg[:, self.lo : self.hi]
        new_run = False
        if not (have is None and run is self._settled):
            changed = run != self.run
            if have is not None:
                changed &= have
            new_run = bool(changed.any())
            if new_run:
                first = changed & (self.run < 0)
                restart = changed & ~first
                self.offset[first] = -raw[first]
                self.offset[restart] = self.last[restart]
                self.run = np.where(changed, run, self.run)
                self._zero_offset = not self.offset.any()
            self._settled = run if have is None else None
        eff = np.maximum(raw, self.last) if self._zero_offset else np.add(raw, self.offset)
        if not self._zero_offset:
            np.maximum(eff, self.last, out=eff)
        if have is not None:
            eff = np.where(have[:, None, None], eff, raw)
            self.last = np.where(have[:, None, None], eff, self.last)
        else:
            self.last = eff
        return eff, new_run


class Tick(NamedTuple):
    """What one node tick produces: the message to send and the recorded row."""

    msg: L2F | F2L
    row: dict[str, Array]


class LeaderNode:
    """Leader side of a batch of trials: operator hand + device model and the leader half.

    Safe state: while the held follower message is not fresh, the feedback force is
    scaled by a gain that ramps to zero over ``live.ramp`` s; it ramps back up (from
    zero at start-up) while messages are fresh. The half sees the scaled force, so its
    energies are those of the force actually rendered.

    Args:
        cfg: The trials' common configuration; uses ``dof``, ``stabilizer``, ``leader``
            (but for its force) and ``live``.
        batch: Number of trials.
        device: The haptic device (:mod:`teleop.devices`); default the simulated hand
            (``leader.operator``).
    """

    def __init__(self, cfg: Config, batch: int = 1, device: LeaderDevice | None = None) -> None:
        self.dof = cfg.dof
        self.dt = cfg.leader.period
        self.half = get(cfg.stabilizer.name).leader(self.dt, cfg.leader.xi, cfg.stabilizer.build_options())
        shape = (batch, self.dof)
        self.state = self.half.init(shape)
        self.device: LeaderDevice = device if device is not None else SimulatedHand(cfg.leader.operator, shape, self.dt)
        self.budgets = Budgets(F2L, shape)
        self.gain = np.zeros((batch, 1))
        self.step_gain = self.dt / cfg.live.ramp
        self._gain_one = False  # every trial's gain is 1 (the fast path)
        self.rx = zeros_f2l(shape)

    def receive(self, msg: np.ndarray, run: np.ndarray, have: np.ndarray | None = None) -> None:
        """Hold newer follower messages: stacked :class:`F2L` fields ``(batch, 2, dof)``,
        raw energies; ``run`` and ``have`` as for :meth:`Budgets.apply`."""
        eff, _ = self.budgets.apply(msg, run, have)
        self.rx = F2L(f=msg[:, 0], e_ret=eff[:, 0])

    def tick(self, fresh: np.ndarray, all_fresh: bool, f_star: Array, rx_age: Array | None = None) -> Tick:
        """Advance one leader tick.

        Args:
            fresh: Per trial, whether the held message is fresh, ``(batch,)`` bool.
            all_fresh: ``fresh.all()``, known to the driver (skips the gain ramp).
            f_star: Exogenous (operator intent) force at this tick, N, ``(batch, dof)``.
            rx_age: Per trial, time since the held message was sent, s, ``(batch, 1)``
                (recorded only).
        """
        if not (all_fresh and self._gain_one):
            up = np.minimum(self.gain + self.step_gain, 1.0)
            down = np.maximum(self.gain - self.step_gain, 0.0)
            self.gain = np.where(fresh[:, None], up, down)
            self._gain_one = bool((self.gain >= 1.0).all())
            rx = self.rx._replace(f=self.rx.f * self.gain)
        else:
            rx = self.rx
        x_pre, v0 = self.device.read()
        self.state, out = self.half.step(self.state, v0, rx, x_pre)
        x0 = self.device.render(out.f0, f_star)
        s = self.state
        row = {"fresh": fresh[:, None], "gain": self.gain, "rx_age": rx_age, "x0": x0, "v0": v0,
               "f_star": f_star, "f1": rx.f, "f0": out.f0, "alpha": out.alpha, "e1_in": s.e1_in,
               "e1_out": s.e1_out, "e_hand": s.e_hand, "e_lc": s.e_lc, "e_ret_rx": rx.e_ret,
               "margin": out.margin}  # fmt: skip
        return Tick(out.msg, row)


class FollowerNode:
    """Follower side of a batch of trials: robot + environment and the follower half.

    Safe state: while the held leader message is not fresh the robot is commanded zero
    velocity and the half is not stepped (at zero velocity no energy crosses the port,
    so its energies and positions stay exact); it resumes by itself.

    Link-up: at a fresh tick after a stale one (start-up included) or with a message of
    a new leader run, the desired position restarts at the leader's position,
    ``x2 := x0,rx``; drift-compensating stabilizers then move the robot there, paid from
    the margin.

    Recorded ``tracking_error`` is ``x0,rx − x3`` at the tick's start (``x0,rx``: the
    leader position in the held message; NaN before the first message).

    Args:
        cfg: The trials' common configuration; uses ``dof``, ``stabilizer``,
            ``follower.period`` and ``live``.
        environments: One environment per trial (default: ``cfg``'s, one trial).
        device: The robot (:mod:`teleop.devices`); default the simulated robot in
            ``environments``.
    """

    def __init__(
        self, cfg: Config, environments: Environment | None = None, device: FollowerDevice | None = None
    ) -> None:
        self.dof = cfg.dof
        self.dt = cfg.follower.period
        self.half = get(cfg.stabilizer.name).follower(self.dt, cfg.stabilizer.build_options())
        env = environments if environments is not None else Environment.stack([cfg.follower.environment])
        batch = int(np.shape(env.stiffness)[0])
        shape = (batch, self.dof)
        self.state = self.half.init(shape)
        self.device: FollowerDevice = device if device is not None else SimulatedRobot(env, shape, self.dt)
        self.budgets = Budgets(L2F, shape)
        self.rx = zeros_l2f(shape)
        self.have = np.zeros(batch, bool)
        self._have_all = False
        self._run = np.full(batch, -1, np.int64)  # run id of the held message
        self._linked = np.full(batch, -1, np.int64)  # run followed at the last tick; −1: stale
        self._all_linked = False  # every trial linked to the held run (the fast path)
        self._zeros = np.zeros(shape)
        self._nan = np.full(shape, np.nan)

    def receive(self, msg: np.ndarray, run: np.ndarray, have: np.ndarray | None = None) -> None:
        """Hold newer leader messages: stacked :class:`L2F` fields ``(batch, 5, dof)``,
        raw energies; ``run`` and ``have`` as for :meth:`Budgets.apply`."""
        eff, new_run = self.budgets.apply(msg, run, have)
        self.rx = L2F(v=msg[:, 0], e_in=eff[:, 0], e_hand=eff[:, 1], e_lc=eff[:, 2], x=msg[:, 4])
        if not self._have_all:
            self.have = self.have | (True if have is None else have)
            self._have_all = bool(self.have.all())
        if new_run:
            self._run = np.where(self.have, run, self._run)
            self._all_linked = False

    def tick(self, fresh: np.ndarray, all_fresh: bool, rx_age: Array | None = None) -> Tick:
        """Advance one follower tick.

        Args:
            fresh: Per trial, whether the held message is fresh, ``(batch,)`` bool.
            all_fresh: ``fresh.all()``, known to the driver (skips the safe-state path).
            rx_age: Per trial, time since the held message was sent, s, ``(batch, 1)``
                (recorded only).
        """
        rx = self.rx
        if not (all_fresh and self._all_linked):
            up = fresh & (self._linked != self._run)
            if up.any():  # link up: the reference starts at the leader's position
                self.state = self.state._replace(x2=np.where(up[:, None], rx.x, self.state.x2))
            self._linked = np.where(fresh, self._run, -1)
            self._all_linked = bool(all_fresh)
        pre = self.state
        _, f3 = self.device.read()
        state, out = self.half.step(pre, f3, rx)
        v3, beta, v_fc, margin, msg, v2 = out.v3, out.beta, out.v_fc, out.margin, out.msg, rx.v
        if not all_fresh:  # the safe state: zero velocity, the half not stepped
            hold = ~fresh[:, None]
            state = type(state)(*(np.where(hold, a, b) for a, b in zip(pre, state, strict=True)))
            z = self._zeros
            v3, beta, v_fc, v2 = (np.where(hold, z, a) for a in (v3, beta, v_fc, v2))
            idle = self.half.budget(rx) - state.e2_out + state.e_fc if self.half.has_pc else self._nan
            margin = np.where(hold, idle, margin)
            msg = F2L(f=f3, e_ret=state.e_ret)
        self.state = state
        xr = self.device.command(v3)
        err = rx.x - pre.x3
        if not self._have_all:
            err = np.where(self.have[:, None], err, np.nan)
        x0_rx = rx.x if self._have_all else np.where(self.have[:, None], rx.x, np.nan)
        row = {"fresh": fresh[:, None], "rx_age": rx_age, "v2": v2, "v3": v3, "x2": state.x2, "x3": state.x3,
               "x0_rx": x0_rx, "tracking_error": err, "xr": xr, "f3": f3, "beta": beta,
               "v_fc": v_fc, "e2_out": state.e2_out, "e_fc": state.e_fc, "e_ret": state.e_ret,
               "e_in_rx": rx.e_in, "e_hand_rx": rx.e_hand, "e_lc_rx": rx.e_lc, "margin": margin}  # fmt: skip
        return Tick(msg, row)
