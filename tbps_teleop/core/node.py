"""The two sides' ticks, batched over trials: everything a side does per tick, with no
I/O, no clock and no wire format.

:class:`LeaderNode` (operator hand + haptic device + leader half) and
:class:`FollowerNode` (robot + environment + follower half) are driven by the offline
simulator (:func:`tbps_teleop.core.sim.simulate`, a batch of trials on a simulated channel) and by
the live processes (:mod:`leader`, :mod:`follower`, a batch of one on Zenoh) alike.
Each tick a driver hands a node what its receiver holds:

* :meth:`receive` when a newer peer message is held: its signals, the peer's run id and
  which trials hold one at all. Cumulative energies become effective budgets
  (:func:`leader_receive`, :func:`follower_receive`).
* :meth:`tick` with the freshness of the held message (:func:`is_fresh`: it arrived
  at most ``live.timeout`` s ago) and, for the leader, the exogenous force.

A node owns the safe state, the leader's feedback gain ramp, the follower's link-up
reset, the device limits (through the half's options) and the recorded row, whose
names are :data:`LEADER_SERIES` / :data:`FOLLOWER_SERIES`. Arrays are ``(batch, dof)``;
per-trial scalars in a row are ``(batch, 1)``.

The per-trial work is compiled (:func:`leader_receive`, :func:`leader_tick`,
:func:`follower_receive`, :func:`follower_tick`): the node classes call it for each
trial of their batch, and the simulator's compiled event loop calls the very same
functions for every trial and tick. A node's state is a few float64 matrices,
``(batch, field, dof)`` with the fields named below, plus per-trial integers; a row
is ``(series, dof)`` in series order (a per-trial scalar repeated over the DoF).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from tbps_teleop.core.arm import MujocoArm
from tbps_teleop.core.compiler import Array, IntArray, kernel
from tbps_teleop.core.config import Config
from tbps_teleop.core.devices import DEVICE_PRESETS, FollowerDevice, LeaderDevice, SimulatedHand, SimulatedRobot
from tbps_teleop.core.messages import F2L, L2F
from tbps_teleop.core.models import Environment, end_stop, env_force, env_step, hand_element
from tbps_teleop.core.stabilizers import get
from tbps_teleop.core.stabilizers.base import maximum, minimum
from tbps_teleop.core.stabilizers.kernels import follower_element, follower_margin, leader_element

#: Leader series of a node's row, in recording order.
LEADER_SERIES = (
    "fresh",
    "gain",
    "rx_age",
    "x0",
    "v0",
    "f_star",
    "f1",
    "f0",
    "alpha",
    "e1_in",
    "e1_out",
    "e_hand",
    "e_lc",
    "e_ret_rx",
    "margin",
)
#: Follower series of a node's row, in recording order.
FOLLOWER_SERIES = (
    "fresh",
    "rx_age",
    "v2",
    "v3",
    "x2",
    "x3",
    "x0_rx",
    "tracking_error",
    "xr",
    "f3",
    "beta",
    "v_fc",
    "e2_out",
    "e_fc",
    "e_ret",
    "e_in_rx",
    "e_hand_rx",
    "e_lc_rx",
    "margin",
)
#: Series holding one value per trial (``(batch, 1)``), not one per DoF.
SCALAR_SERIES = frozenset({"fresh", "gain", "rx_age"})

#: Per-DoF leader state fields: the half's energies, the held message (force, effective
#: ``E_ret``) and its budget (offset, last effective value), J / N.
LEADER_STATE = ("e1_in", "e1_out", "e_hand", "e_lc", "rx_f", "rx_e_ret", "off_e_ret", "last_e_ret")
#: Per-DoF follower state fields: the half's energies and positions, the held message
#: (raw velocity and position, effective energies) and the budgets of its three energies.
FOLLOWER_STATE = (
    "e2_out",
    "e_fc",
    "e_ret",
    "x2",
    "x3",
    "rx_v",
    "rx_e_in",
    "rx_e_hand",
    "rx_e_lc",
    "rx_x",
    "off_e_in",
    "off_e_hand",
    "off_e_lc",
    "last_e_in",
    "last_e_hand",
    "last_e_lc",
)
#: Per-trial follower integers: the budget's peer run (−1: none yet), whether a message
#: is held, the held message's run, the run followed at the last tick (−1: stale).
FOLLOWER_INTS = ("run", "have", "held_run", "linked")

(E1IN, E1OUT, EHAND, ELC, RX_F, RX_ERET, OFF_ERET, LAST_ERET) = range(len(LEADER_STATE))
(
    E2OUT,
    EFC,
    ERET,
    X2,
    X3,
    RX_V,
    RX_EIN,
    RX_EHAND,
    RX_ELC,
    RX_X,
    OFF_EIN,
    OFF_EHAND,
    OFF_ELC,
    LAST_EIN,
    LAST_EHAND,
    LAST_ELC,
) = range(len(FOLLOWER_STATE))
I_RUN, I_HAVE, I_HELD, I_LINKED = range(len(FOLLOWER_INTS))
(
    R_FRESH,
    R_GAIN,
    R_RX_AGE_L,
    R_X0,
    R_V0,
    R_FSTAR,
    R_F1,
    R_F0,
    R_ALPHA,
    R_E1IN,
    R_E1OUT,
    R_EHAND,
    R_ELC,
    R_ERET_RX,
    R_MARGIN_L,
) = range(len(LEADER_SERIES))
(
    R_FRESH_F,
    R_RX_AGE_F,
    R_V2,
    R_V3,
    R_X2,
    R_X3,
    R_X0RX,
    R_TRACKING_ERROR,
    R_XR,
    R_F3,
    R_BETA,
    R_VFC,
    R_E2OUT,
    R_EFC,
    R_ERET,
    R_EINRX,
    R_EHANDRX,
    R_ELCRX,
    R_MARGIN_F,
) = range(len(FOLLOWER_SERIES))


def is_fresh(since_arrival: float | np.ndarray, timeout: float) -> bool | np.ndarray:
    """The receive rule's freshness: the held message arrived at most ``timeout`` s ago
    (``since_arrival``: s, ``inf`` when none is held)."""
    return since_arrival <= timeout


#: What a received message's run id says (:func:`_run_event`).
SAME_RUN, FIRST_RUN, NEW_RUN = 0, 1, 2


@kernel
def _run_event(held: int, run: int) -> int:
    """:data:`SAME_RUN`, :data:`FIRST_RUN` (nothing held before, ``held < 0``) or
    :data:`NEW_RUN` (the peer restarted) for a message of peer run ``run``."""
    if run == held:
        return SAME_RUN
    return FIRST_RUN if held < 0 else NEW_RUN


@kernel
def _budget(st: Array, b: int, msgs: Array, slot: int, field: int, rx: int, off: int, last: int, event: int) -> None:
    """One cumulative energy of a held message as an effective budget, per DoF of trial
    ``b``: ``st[b, rx] = max(received + offset, last)``, where the offset restarts at
    ``−received`` on a first run and at ``last`` on a new one (see :func:`leader_receive`)."""
    for d in range(st.shape[2]):
        if event == FIRST_RUN:
            st[b, off, d] = -msgs[b, slot, field, d]
        elif event == NEW_RUN:
            st[b, off, d] = st[b, last, d]
        eff = maximum(msgs[b, slot, field, d] + st[b, off, d], st[b, last, d])
        st[b, last, d] = eff
        st[b, rx, d] = eff


@kernel
def leader_receive(ls: Array, run_of: Array, b: int, msgs: Array, slot: int, run: int) -> None:
    """Hold a newer follower message in trial ``b``: ``msgs[b, slot]`` (``(F2L fields,
    dof)``: raw force, N, and cumulative ``e_ret``, J), from peer run ``run`` (≥ 0).

    The cumulative energy becomes an effective budget: at the first message of a run
    what the peer had already sent is not ours (``effective = received − received_first``);
    after a peer restart what was received stays valid (``effective = last + received``);
    an effective energy never decreases. So a restart of either side lets teleoperation
    resume without resetting the other side's stabilizer, and every invariant keeps
    holding with the effective values.
    """
    event = _run_event(run_of[b], run)
    run_of[b] = run
    _budget(ls, b, msgs, slot, 1, RX_ERET, OFF_ERET, LAST_ERET, event)
    for d in range(ls.shape[2]):
        ls[b, RX_F, d] = msgs[b, slot, 0, d]


@kernel
def leader_tick(
    lp: Array, step_gain: float, ls: Array, gain: Array, b: int, fresh: bool, hand: Array, rows: Array
) -> None:
    """One leader tick of trial ``b``: the gain ramp, then the leader half per DoF.

    Args:
        lp: The half's constants (:func:`tbps_teleop.core.stabilizers.kernels.leader_params`).
        step_gain: Gain change per tick, ``ΔT_L / live.ramp``.
        ls: Leader state ``(batch, LEADER_STATE, dof)``, updated.
        gain: Feedback gain per trial, updated: up by ``step_gain`` to 1 while the held
            message is fresh, down to 0 while not.
        fresh: Whether the held message is fresh.
        hand: ``(batch, 2, dof)``: hand position (m) and velocity (m/s) read at this tick.
        rows: ``(batch, LEADER_SERIES, dof)``; ``rows[b]`` is filled but for ``x0``,
            ``f_star`` and ``rx_age``.

    Every array is indexed, never sliced, so that the loop makes no array objects.
    """
    g = minimum(gain[b] + step_gain, 1.0) if fresh else maximum(gain[b] - step_gain, 0.0)
    gain[b] = g
    for d in range(ls.shape[2]):
        f1 = ls[b, RX_F, d] * g
        v0 = hand[b, 1, d]
        e1_in, e1_out, e_hand, e_lc, f0, _, alpha, margin = leader_element(
            lp, ls[b, E1IN, d], ls[b, E1OUT, d], ls[b, EHAND, d], ls[b, ELC, d], v0, f1, ls[b, RX_ERET, d]
        )
        ls[b, E1IN, d], ls[b, E1OUT, d], ls[b, EHAND, d], ls[b, ELC, d] = e1_in, e1_out, e_hand, e_lc
        rows[b, R_FRESH, d] = 1.0 if fresh else 0.0
        rows[b, R_GAIN, d] = g
        rows[b, R_V0, d] = v0
        rows[b, R_F1, d] = f1
        rows[b, R_F0, d] = f0
        rows[b, R_ALPHA, d] = alpha
        rows[b, R_E1IN, d], rows[b, R_E1OUT, d], rows[b, R_EHAND, d], rows[b, R_ELC, d] = e1_in, e1_out, e_hand, e_lc
        rows[b, R_ERET_RX, d] = ls[b, RX_ERET, d]
        rows[b, R_MARGIN_L, d] = margin


@kernel
def follower_receive(fs: Array, fi: Array, b: int, msgs: Array, slot: int, run: int) -> None:
    """Hold a newer leader message in trial ``b``: ``msgs[b, slot]`` (``(L2F fields,
    dof)``, raw energies), from peer run ``run`` (≥ 0); budgets as in :func:`leader_receive`."""
    event = _run_event(fi[b, I_RUN], run)
    fi[b, I_RUN] = run
    for j in range(3):  # E1in, Ê_hand, E_Lc
        _budget(fs, b, msgs, slot, 1 + j, RX_EIN + j, OFF_EIN + j, LAST_EIN + j, event)
    for d in range(fs.shape[2]):
        fs[b, RX_V, d] = msgs[b, slot, 0, d]
        fs[b, RX_X, d] = msgs[b, slot, 4, d]
    fi[b, I_HAVE] = 1
    if event != SAME_RUN:
        fi[b, I_HELD] = run


@kernel
def follower_tick(fp: Array, fs: Array, fi: Array, b: int, fresh: bool, f3: Array, rows: Array) -> None:
    """One follower tick of trial ``b``: link-up, the follower half per DoF, the safe state.

    Args:
        fp: The half's constants (:func:`tbps_teleop.core.stabilizers.kernels.follower_params`).
        fs: Follower state ``(batch, FOLLOWER_STATE, dof)``, updated.
        fi: Follower integers ``(batch, FOLLOWER_INTS)``, updated.
        fresh: Whether the held message is fresh.
        f3: Environment force measured at this tick, N, ``(batch, dof)``.
        rows: ``(batch, FOLLOWER_SERIES, dof)``; ``rows[b]`` is filled but for ``xr`` and
            ``rx_age``; the velocity to command is ``rows[b, v3]``.
    """
    held = fi[b, I_HELD]
    if fresh and fi[b, I_LINKED] != held:  # link up: the reference starts at the leader's position
        for d in range(fs.shape[2]):
            fs[b, X2, d] = fs[b, RX_X, d]
    fi[b, I_LINKED] = held if fresh else -1
    have = fi[b, I_HAVE] != 0
    for d in range(fs.shape[2]):
        x3_pre = fs[b, X3, d]
        v2 = fs[b, RX_V, d]
        if fresh:
            e2_out, e_fc, e_ret, x2, x3, v3, v_fc, beta, margin = follower_element(
                fp,
                fs[b, E2OUT, d],
                fs[b, EFC, d],
                fs[b, ERET, d],
                fs[b, X2, d],
                x3_pre,
                f3[b, d],
                v2,
                fs[b, RX_EIN, d],
                fs[b, RX_EHAND, d],
                fs[b, RX_ELC, d],
                fs[b, RX_X, d],
            )
            fs[b, E2OUT, d], fs[b, EFC, d], fs[b, ERET, d], fs[b, X2, d], fs[b, X3, d] = e2_out, e_fc, e_ret, x2, x3
        else:  # the safe state: zero velocity, the half not stepped (its energies stay exact)
            v2 = v3 = v_fc = beta = 0.0
            margin = follower_margin(
                fp, fs[b, E2OUT, d], fs[b, EFC, d], fs[b, RX_EIN, d], fs[b, RX_EHAND, d], fs[b, RX_ELC, d]
            )
        x_rx = fs[b, RX_X, d] if have else math.nan
        rows[b, R_FRESH_F, d] = 1.0 if fresh else 0.0
        rows[b, R_V2, d], rows[b, R_V3, d] = v2, v3
        rows[b, R_X2, d], rows[b, R_X3, d] = fs[b, X2, d], fs[b, X3, d]
        rows[b, R_X0RX, d] = x_rx
        rows[b, R_TRACKING_ERROR, d] = x_rx - x3_pre
        rows[b, R_F3, d], rows[b, R_BETA, d], rows[b, R_VFC, d] = f3[b, d], beta, v_fc
        rows[b, R_E2OUT, d], rows[b, R_EFC, d], rows[b, R_ERET, d] = fs[b, E2OUT, d], fs[b, EFC, d], fs[b, ERET, d]
        rows[b, R_EINRX, d], rows[b, R_EHANDRX, d] = fs[b, RX_EIN, d], fs[b, RX_EHAND, d]
        rows[b, R_ELCRX, d] = fs[b, RX_ELC, d]
        rows[b, R_MARGIN_F, d] = margin


@kernel
def _leader_receive_all(ls: Array, run_of: Array, msg: Array, run: Array, have: Array) -> None:
    for b in range(msg.shape[0]):
        if have[b]:
            leader_receive(ls, run_of, b, msg, 0, run[b])


@kernel
def _leader_tick_all(
    lp: Array, step_gain: float, ls: Array, gain: Array, fresh: Array, hand: Array, rows: Array
) -> None:
    for b in range(ls.shape[0]):
        leader_tick(lp, step_gain, ls, gain, b, fresh[b], hand, rows)


@kernel
def _follower_receive_all(fs: Array, fi: Array, msg: Array, run: Array, have: Array) -> None:
    for b in range(msg.shape[0]):
        if have[b]:
            follower_receive(fs, fi, b, msg, 0, run[b])


@kernel
def _follower_tick_all(fp: Array, fs: Array, fi: Array, fresh: Array, f3: Array, rows: Array) -> None:
    for b in range(f3.shape[0]):
        follower_tick(fp, fs, fi, b, fresh[b], f3, rows)


@kernel
def leader_message(ls: Array, hand: Array, b: int, out: Array, s: int) -> None:
    """The :class:`L2F` message of trial ``b``'s tick into ``out[b, s]`` (``out``: ``(batch,
    slots, L2F fields, dof)``): the hand as read at the tick (``hand``: ``(batch, 2, dof)``,
    position m, velocity m/s) and the half's cumulative energies, J."""
    for d in range(ls.shape[2]):
        out[b, s, 0, d], out[b, s, 4, d] = hand[b, 1, d], hand[b, 0, d]
        out[b, s, 1, d], out[b, s, 2, d] = ls[b, E1IN, d], ls[b, EHAND, d]
        out[b, s, 3, d] = ls[b, ELC, d]


@kernel
def copy_row(rows: Array, out: Array, columns: IntArray) -> None:
    """A one-trial row ``rows[0]`` (``(series, dof)``) into a caller's flat ``out``: value
    ``j`` of the row read series after series (``dof`` values each) goes to
    ``out[columns[j]]``, or nowhere where ``columns[j] < 0``."""
    dof = rows.shape[2]
    for j in range(columns.shape[0]):
        c = columns[j]
        if c >= 0:
            s = j // dof
            out[c] = rows[0, s, j - s * dof]


@kernel
def leader_step_hand(
    lp: Array,
    step_gain: float,
    ls: Array,
    run_of: Array,
    gain: Array,
    new: bool,
    msg: Array,
    run: int,
    fresh: bool,
    hand: Array,
    hp: Array,
    f_star: Array,
    i: int,
    rx_age: float,
    dt: float,
    rows: Array,
    sent: Array,
    out: Array,
    columns: IntArray,
) -> None:
    """One leader tick of a one-trial node with the simulated hand, as the simulator's
    event loop makes it: :func:`leader_receive` of a new message, :func:`leader_tick`,
    the message, then the hand's period; the row is also copied out (:func:`copy_row`).

    Args:
        new: Whether ``msg`` is a newer follower message to receive first.
        msg: ``(F2L fields, dof)`` C-contiguous: that message (raw energies), from peer
            run ``run`` (≥ 0); ignored unless ``new``.
        hand: ``(1, 2, dof)``: the hand's position (m) and velocity (m/s), stepped in place.
        hp: The hand's mass, damping, stiffness and reach
            (:attr:`tbps_teleop.core.devices.SimulatedHand.constants`).
        f_star: Exogenous force, N: row ``i`` of ``(n, dof)``.
        rx_age: Time since the held message was sent, s (NaN: none).
        rows: ``(1, LEADER_SERIES, dof)``, filled.
        sent: ``(1, 1, L2F fields, dof)``, filled.
        out, columns: Where the row goes (:func:`copy_row`).
    """
    if new:
        leader_receive(ls, run_of, 0, msg.reshape((1, 1, msg.shape[0], msg.shape[1])), 0, run)
    leader_tick(lp, step_gain, ls, gain, 0, fresh, hand, rows)
    leader_message(ls, hand, 0, sent, 0)
    for d in range(ls.shape[2]):
        x, v = hand_element(hp[0], hp[1], hp[2], hand[0, 0, d], hand[0, 1, d], f_star[i, d], rows[0, R_F0, d], dt)
        x, v = end_stop(x, v, hp[3])
        hand[0, 0, d], hand[0, 1, d] = x, v
        rows[0, R_X0, d] = x
        rows[0, R_FSTAR, d] = f_star[i, d]
        rows[0, R_RX_AGE_L, d] = rx_age
    copy_row(rows, out, columns)


@kernel
def follower_message(fs: Array, f3: Array, b: int, out: Array, s: int) -> None:
    """The :class:`F2L` message of trial ``b``'s tick into ``out[b, s]`` (``out``: ``(batch,
    slots, F2L fields, dof)``): the measured force ``f3[b]`` (N) and the cumulative
    ``E_ret`` (J)."""
    for d in range(fs.shape[2]):
        out[b, s, 0, d], out[b, s, 1, d] = f3[b, d], fs[b, ERET, d]


@kernel
def follower_step_robot(
    fp: Array,
    fs: Array,
    fi: Array,
    new: bool,
    msg: Array,
    run: int,
    fresh: bool,
    env_kind: int,
    yield_tau: float,
    ep: Array,
    robot: Array,
    rx_age: float,
    dt: float,
    f3: Array,
    rows: Array,
    sent: Array,
    out: Array,
    columns: IntArray,
) -> None:
    """One follower tick of a one-trial node with the simulated robot, as the simulator's
    event loop makes it: :func:`follower_receive` of a new message, the measured force,
    :func:`follower_tick`, the message, then the robot's period; the row is also copied
    out (:func:`copy_row`).

    Args:
        new: Whether ``msg`` is a newer leader message to receive first.
        msg: ``(L2F fields, dof)`` C-contiguous: that message (raw energies), from peer
            run ``run`` (≥ 0); ignored unless ``new``.
        ep: ``(4, dof)``: the environment's constants
            (:attr:`tbps_teleop.core.devices.SimulatedRobot.constants`).
        robot: ``(4, dof)``: the robot state (:class:`tbps_teleop.core.models.RobotState` order),
            stepped in place.
        rx_age: Time since the held message was sent, s (NaN: none).
        f3: ``(1, dof)``: the measured force, N, filled.
        rows: ``(1, FOLLOWER_SERIES, dof)``, filled.
        sent: ``(1, 1, F2L fields, dof)``, filled.
        out, columns: Where the row goes (:func:`copy_row`).
    """
    if new:
        follower_receive(fs, fi, 0, msg.reshape((1, 1, msg.shape[0], msg.shape[1])), 0, run)
    for d in range(fs.shape[2]):
        f3[0, d] = env_force(
            env_kind, ep[0, d], ep[1, d], ep[2, d], ep[3, d], robot[0, d], robot[1, d], robot[2, d], robot[3, d], dt
        )
    follower_tick(fp, fs, fi, 0, fresh, f3, rows)
    follower_message(fs, f3, 0, sent, 0)
    for d in range(fs.shape[2]):
        x, v, vp, anchor = env_step(env_kind, yield_tau, robot[0, d], robot[1, d], robot[3, d], rows[0, R_V3, d], dt)
        robot[0, d], robot[1, d], robot[2, d], robot[3, d] = x, v, vp, anchor
        rows[0, R_XR, d] = x
        rows[0, R_RX_AGE_F, d] = rx_age
    copy_row(rows, out, columns)


def _check_row_copy(rows: Array, out: Array, columns: IntArray) -> None:
    """Check ``out`` and ``columns`` for :func:`copy_row` of ``rows``.

    Raises:
        ValueError: ``columns`` is not one int64 index per value of ``rows`` below ``out``'s size.
    """
    if columns.shape != (rows.size,) or columns.dtype != np.int64 or columns.max(initial=-1) >= out.size:
        raise ValueError(f"columns: expected {rows.size} int64 indices below {out.size}")


def _have_all(have: np.ndarray | None, batch: int) -> np.ndarray:
    return np.ones(batch, bool) if have is None else np.asarray(have, bool)


def _batch_array(a: Array, shape: tuple[int, int]) -> Array:
    a = np.asarray(a, dtype=np.float64)
    return np.ascontiguousarray(a if a.shape == shape else np.broadcast_to(a, shape))


class Tick(NamedTuple):
    """What one node tick produces: the message to send and the recorded row."""

    msg: L2F | F2L
    row: dict[str, Array]


def _row_dict(rows: Array, names: tuple[str, ...]) -> dict[str, Array]:
    """Rows ``(batch, series, dof)`` as named ``(batch, dof)`` views (per-trial scalars ``(batch, 1)``)."""
    return {n: rows[:, j, :1] if n in SCALAR_SERIES else rows[:, j] for j, n in enumerate(names)}


def warm_device(device: object) -> None:
    """Run a device's own ``warm_up()`` if it has one (what it loads or compiles before a
    live loop's clock starts)."""
    warm = getattr(device, "warm_up", None)
    if warm is not None:
        warm()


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
        device: The haptic device (:mod:`tbps_teleop.core.devices`); default the simulated hand
            (``leader.operator``).

    Attributes:
        state: ``(batch, LEADER_STATE, dof)`` float64 (:func:`leader_tick`).
        run: Peer run of the held message per trial, −1: none yet.
        gain: Feedback gain per trial.
    """

    def __init__(self, cfg: Config, batch: int = 1, device: LeaderDevice | None = None) -> None:
        self.dof = cfg.dof
        self.dt = cfg.leader.period
        limits = DEVICE_PRESETS[cfg.leader.device.preset]
        opts = cfg.stabilizer.build_options()
        if limits.peak_force < opts.f_max:  # the device saturates first
            opts = dataclasses.replace(opts, f_max=limits.peak_force)
        self.half = get(cfg.stabilizer.name).leader(self.dt, cfg.leader.xi, opts)
        shape = (batch, self.dof)
        self.device: LeaderDevice = (
            device if device is not None else SimulatedHand(cfg.leader.operator, shape, self.dt, limits.reach)
        )
        self.state = np.zeros((batch, len(LEADER_STATE), self.dof))
        self.run = np.full(batch, -1, np.int64)
        self.gain = np.zeros(batch)
        self.step_gain = self.dt / cfg.live.ramp
        self.rows = np.zeros((1, len(LEADER_SERIES), self.dof))
        self.sent = np.zeros((len(L2F._fields), self.dof))
        self._sent = self.sent.reshape(1, 1, *self.sent.shape)  # the same, as a one-slot message ring
        self._hand = np.zeros((1, 2, self.dof))  # the hand as read at a step
        self._sim = isinstance(self.device, SimulatedHand) and batch == 1
        if self._sim:  # the compiled step reads and steps the simulated hand's own state
            self._hand = self.device.buffer.reshape(1, 2, self.dof)
        self._no_msg = np.zeros((len(F2L._fields), self.dof))  # what a step without a message passes
        self.copy_row_to(np.zeros(0), np.full(self.rows.size, -1, np.int64))

    def warm_up(self, step: bool = True) -> None:
        """Load (or compile) the compiled ticks (with ``step``) and the device's now, on no
        trial: a live loop calls this before its clock starts, so that its first tick is
        not late; one whose whole tick is compiled elsewhere passes ``step=False``."""
        if step:
            self._warm_step()
        warm_device(self.device)

    def _warm_step(self) -> None:
        """The compiled ticks of :meth:`warm_up`, on no trial and on copies of the state."""
        msgs = np.zeros((0, len(F2L._fields), self.dof))[:, None]
        _leader_receive_all(self.state[:0], self.run[:0], msgs, np.zeros(0, np.int64), np.zeros(0, bool))
        _leader_tick_all(
            self.half.params,
            self.step_gain,
            self.state[:0],
            self.gain[:0],
            np.zeros(0, bool),
            np.zeros((0, 2, self.dof)),
            np.zeros((0, len(LEADER_SERIES), self.dof)),
        )
        if len(self.state) == 1:  # the one-trial step, on copies of the state
            ls, run, gain, hand, rows, sent = (
                a.copy() for a in (self.state, self.run, self.gain, self._hand, self.rows, self._sent)
            )
            out, f_star = self._out.copy(), np.zeros((1, self.dof))
            if self._sim:
                self._step_hand(ls, run, gain, hand, rows, sent, out, True, self._no_msg, 0, False, f_star, 0, math.nan)
            else:  # what the general path calls
                leader_receive(ls, run, 0, self._no_msg[None, None], 0, 0)
                self._tick_one(ls, gain, hand, rows, sent, False)
                copy_row(rows, out, self._columns)

    def receive(self, msg: np.ndarray, run: np.ndarray, have: np.ndarray | None = None) -> None:
        """Hold newer follower messages: stacked :class:`F2L` fields ``(batch, 2, dof)``,
        raw energies; ``run``: the peer's run id per trial (≥ 0); ``have``: which trials
        hold one (``None``: all)."""
        msgs = np.ascontiguousarray(msg, dtype=np.float64)[:, None]
        _leader_receive_all(self.state, self.run, msgs, np.asarray(run, np.int64), _have_all(have, len(self.state)))

    def receive_one(self, values: np.ndarray, run: int) -> None:
        """Hold a newer follower message in a one-trial node: its :class:`F2L` fields
        ``(2, dof)`` float64 (raw energies), from peer run ``run`` (≥ 0)."""
        leader_receive(self.state, self.run, 0, values[None, None], 0, run)

    def copy_row_to(self, out: Array, columns: IntArray) -> None:
        """From now on every :meth:`step` also copies :attr:`rows` into ``out`` (flat
        float64), value ``j`` of the row (series after series, ``dof`` each) to
        ``out[columns[j]]`` (int64, ``-1``: not copied): a driver's recorded row filled
        by the step's own compiled call."""
        _check_row_copy(self.rows, out, columns)
        self._out, self._columns = out, columns

    def step(self, fresh: bool, f_star: Array, i: int, rx_age: float, msg: Array | None = None, run: int = 0) -> None:
        """Advance one tick of a one-trial node, into :attr:`rows` (``(1, LEADER_SERIES,
        dof)``, the recorded row, also copied as :meth:`copy_row_to` says) and :attr:`sent`
        (``(L2F fields, dof)``, the message).

        The live leader's tick, without allocating: with the simulated hand one compiled
        call (:func:`leader_step_hand`), with another device its ``read`` and ``render``
        around the compiled :func:`leader_tick`.

        Args:
            fresh: Whether the held message is fresh.
            f_star: Exogenous force at this tick, N: row ``i`` of ``(n, dof)``.
            rx_age: Time since the held message was sent, s (NaN: none; recorded only).
            msg: A newer follower message to receive first (:meth:`receive_one`), C-contiguous,
                or None.
            run: Its peer run id (≥ 0).
        """
        if self._sim:
            new = msg is not None
            self._step_hand(
                self.state,
                self.run,
                self.gain,
                self._hand,
                self.rows,
                self._sent,
                self._out,
                new,
                msg if new else self._no_msg,
                run,
                fresh,
                f_star,
                i,
                rx_age,
            )
            return
        if msg is not None:
            self.receive_one(msg, run)
        x, v = self.device.read()
        hand, rows = self._hand, self.rows
        hand[0, 0], hand[0, 1] = x[0], v[0]
        self._tick_one(self.state, self.gain, hand, rows, self._sent, fresh)
        x0 = self.device.render(rows[:, R_F0].copy(), f_star[i : i + 1])
        rows[0, R_X0], rows[0, R_FSTAR], rows[0, R_RX_AGE_L] = x0[0], f_star[i], rx_age
        copy_row(rows, self._out, self._columns)

    def _step_hand(
        self,
        ls: Array,
        run_of: Array,
        gain: Array,
        hand: Array,
        rows: Array,
        sent: Array,
        out: Array,
        new: bool,
        msg: Array,
        run: int,
        fresh: bool,
        f_star: Array,
        i: int,
        rx_age: float,
    ) -> None:
        """The simulated hand's one compiled call (:func:`leader_step_hand`) on these
        buffers (the node's, or warm-up copies)."""
        leader_step_hand(
            self.half.params,
            self.step_gain,
            ls,
            run_of,
            gain,
            new,
            msg,
            run,
            fresh,
            hand,
            self.device.constants,
            f_star,
            i,
            rx_age,
            self.dt,
            rows,
            sent,
            out,
            self._columns,
        )

    def step_buffers(self) -> tuple[object, ...] | None:
        """What a compiled caller of :func:`leader_step_hand` passes from this node, in
        order: the half's parameters, the ramp's step, the state, the held run, the gain,
        the hand, its constants, the period (s), the row, the message, and the row copy's
        ``out`` and ``columns`` (:meth:`copy_row_to`); None unless a one-trial node with
        the simulated hand. The per-tick arguments (the message received, freshness, the
        force, the age) are the caller's."""
        if not self._sim:
            return None
        return (
            self.half.params,
            self.step_gain,
            self.state,
            self.run,
            self.gain,
            self._hand,
            self.device.constants,
            self.dt,
            self.rows,
            self._sent,
            self._out,
            self._columns,
        )

    def _tick_one(self, ls: Array, gain: Array, hand: Array, rows: Array, sent: Array, fresh: bool) -> None:
        """The compiled tick and message of trial 0 on these buffers, around another device's calls."""
        leader_tick(self.half.params, self.step_gain, ls, gain, 0, fresh, hand, rows)
        leader_message(ls, hand, 0, sent, 0)

    def tick(self, fresh: np.ndarray, all_fresh: bool, f_star: Array, rx_age: Array | None = None) -> Tick:
        """Advance one leader tick.

        Args:
            fresh: Per trial, whether the held message is fresh, ``(batch,)`` bool.
            all_fresh: ``fresh.all()`` (kept for drivers; the compiled tick does not need it).
            f_star: Exogenous (operator intent) force at this tick, N, ``(batch, dof)``.
            rx_age: Per trial, time since the held message was sent, s, ``(batch, 1)``
                (recorded only).
        """
        shape = (self.state.shape[0], self.dof)
        x_pre, v0 = (_batch_array(a, shape) for a in self.device.read())
        rows = np.empty((shape[0], len(LEADER_SERIES), self.dof))  # the row's views live on with it
        hand = np.stack([x_pre, v0], axis=1)
        _leader_tick_all(self.half.params, self.step_gain, self.state, self.gain, np.asarray(fresh, bool), hand, rows)
        x0 = self.device.render(rows[:, R_F0].copy(), f_star)
        rows[:, R_X0] = x0
        rows[:, R_FSTAR] = f_star
        row = _row_dict(rows, LEADER_SERIES)
        row["rx_age"] = rx_age
        s = self.state
        msg = L2F(v=v0, e_in=s[:, E1IN].copy(), e_hand=s[:, EHAND].copy(), e_lc=s[:, ELC].copy(), x=x_pre)
        return Tick(msg, row)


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
        device: The robot (:mod:`tbps_teleop.core.devices`); default the MuJoCo arm of
            ``follower.arm`` if ``follower.device.kind`` is ``mujoco`` (one trial), else the
            simulated point robot in ``environments``.

    Attributes:
        state: ``(batch, FOLLOWER_STATE, dof)`` float64 (:func:`follower_tick`).
        ints: ``(batch, FOLLOWER_INTS)`` int64.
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
        if device is None and cfg.follower.device.kind == "mujoco":
            if batch != 1:
                raise ValueError(f"the MuJoCo arm runs one trial at a time, not a batch of {batch}")
            device = MujocoArm(cfg.follower.arm, self.dof, self.dt)
        self.device: FollowerDevice = device if device is not None else SimulatedRobot(env, shape, self.dt)
        self.state = np.zeros((batch, len(FOLLOWER_STATE), self.dof))
        self.ints = np.zeros((batch, len(FOLLOWER_INTS)), np.int64)
        self.ints[:, [I_RUN, I_HELD, I_LINKED]] = -1
        self.rows = np.zeros((1, len(FOLLOWER_SERIES), self.dof))
        self.sent = np.zeros((len(F2L._fields), self.dof))
        self._sent = self.sent.reshape(1, 1, *self.sent.shape)  # the same, as a one-slot message ring
        self._f3 = np.zeros((1, self.dof))  # the force measured at a step, N
        self._sim = isinstance(self.device, SimulatedRobot) and batch == 1
        if self._sim:  # the environment's kind and yield time, as the compiled step takes them
            self._env = (int(self.device.env.code), float(self.device.env.yield_tau))
        self._no_msg = np.zeros((len(L2F._fields), self.dof))  # what a step without a message passes
        self.copy_row_to(np.zeros(0), np.full(self.rows.size, -1, np.int64))

    def warm_up(self, step: bool = True) -> None:
        """Load (or compile) the compiled ticks (with ``step``) and the device's now (see
        :meth:`LeaderNode.warm_up`)."""
        if step:
            self._warm_step()
        warm_device(self.device)

    def _warm_step(self) -> None:
        """The compiled ticks of :meth:`warm_up`, on no trial and on copies of the state."""
        msgs = np.zeros((0, len(L2F._fields), self.dof))[:, None]
        _follower_receive_all(self.state[:0], self.ints[:0], msgs, np.zeros(0, np.int64), np.zeros(0, bool))
        _follower_tick_all(
            self.half.params,
            self.state[:0],
            self.ints[:0],
            np.zeros(0, bool),
            np.zeros((0, self.dof)),
            np.zeros((0, len(FOLLOWER_SERIES), self.dof)),
        )
        if len(self.state) == 1:  # the one-trial step, on copies of the state
            fs, fi, f3, rows, sent = (a.copy() for a in (self.state, self.ints, self._f3, self.rows, self._sent))
            out = self._out.copy()
            if self._sim:
                robot = self.device.buffer.copy()  # type: ignore[attr-defined]
                self._step_robot(fs, fi, f3, rows, sent, out, robot, True, self._no_msg, 0, False, math.nan)
            else:  # what the general path calls
                follower_receive(fs, fi, 0, self._no_msg[None, None], 0, 0)
                self._tick_one(fs, fi, f3, rows, sent, False)
                copy_row(rows, out, self._columns)

    def receive(self, msg: np.ndarray, run: np.ndarray, have: np.ndarray | None = None) -> None:
        """Hold newer leader messages: stacked :class:`L2F` fields ``(batch, 5, dof)``,
        raw energies; ``run`` and ``have`` as for :meth:`LeaderNode.receive`."""
        msgs = np.ascontiguousarray(msg, dtype=np.float64)[:, None]
        _follower_receive_all(self.state, self.ints, msgs, np.asarray(run, np.int64), _have_all(have, len(self.state)))

    def receive_one(self, values: np.ndarray, run: int) -> None:
        """Hold a newer leader message in a one-trial node: its :class:`L2F` fields
        ``(5, dof)`` float64 (raw energies), from peer run ``run`` (≥ 0)."""
        follower_receive(self.state, self.ints, 0, values[None, None], 0, run)

    def copy_row_to(self, out: Array, columns: IntArray) -> None:
        """From now on every :meth:`step` also copies :attr:`rows` into ``out`` (see
        :meth:`LeaderNode.copy_row_to`)."""
        _check_row_copy(self.rows, out, columns)
        self._out, self._columns = out, columns

    def step(self, fresh: bool, rx_age: float, msg: Array | None = None, run: int = 0) -> None:
        """Advance one tick of a one-trial node, into :attr:`rows` (``(1, FOLLOWER_SERIES,
        dof)``, also copied as :meth:`copy_row_to` says) and :attr:`sent` (``(F2L fields,
        dof)``); see :meth:`LeaderNode.step`.

        Args:
            fresh: Whether the held message is fresh.
            rx_age: Time since the held message was sent, s (NaN: none; recorded only).
            msg: A newer leader message to receive first (:meth:`receive_one`), C-contiguous,
                or None.
            run: Its peer run id (≥ 0).
        """
        if self._sim:
            new = msg is not None
            self._step_robot(
                self.state,
                self.ints,
                self._f3,
                self.rows,
                self._sent,
                self._out,
                self.device.buffer,  # type: ignore[attr-defined]
                new,
                msg if new else self._no_msg,
                run,
                fresh,
                rx_age,
            )
            return
        if msg is not None:
            self.receive_one(msg, run)
        x_meas, f3 = self.device.read()
        if getattr(self.device, "measures_position", False):  # a robot with dynamics: the half sees where it is
            self.state[0, X3] = x_meas[0]
        rows = self.rows
        self._f3[0] = f3[0]
        self._tick_one(self.state, self.ints, self._f3, rows, self._sent, fresh)
        rows[0, R_XR] = self.device.command(rows[:, R_V3].copy())[0]
        rows[0, R_RX_AGE_F] = rx_age
        copy_row(rows, self._out, self._columns)

    def _step_robot(
        self,
        fs: Array,
        fi: Array,
        f3: Array,
        rows: Array,
        sent: Array,
        out: Array,
        robot: Array,
        new: bool,
        msg: Array,
        run: int,
        fresh: bool,
        rx_age: float,
    ) -> None:
        """The simulated robot's one compiled call (:func:`follower_step_robot`) on these
        buffers (the node's, or warm-up copies)."""
        code, yield_tau = self._env
        follower_step_robot(
            self.half.params,
            fs,
            fi,
            new,
            msg,
            run,
            fresh,
            code,
            yield_tau,
            self.device.constants,  # type: ignore[attr-defined]
            robot,
            rx_age,
            self.dt,
            f3,
            rows,
            sent,
            out,
            self._columns,
        )

    def step_buffers(self) -> tuple[object, ...] | None:
        """What a compiled caller of :func:`follower_step_robot` passes from this node, in
        order: the half's parameters, the state, the integers, the environment's kind and
        yield time (s), its constants, the robot, the period (s), the measured force, the
        row, the message, and the row copy's ``out`` and ``columns`` (:meth:`copy_row_to`);
        None unless a one-trial node with the simulated robot (see
        :meth:`LeaderNode.step_buffers`)."""
        if not self._sim:
            return None
        code, yield_tau = self._env
        robot = self.device.buffer  # type: ignore[attr-defined]
        constants = self.device.constants  # type: ignore[attr-defined]
        head = (self.half.params, self.state, self.ints, code, yield_tau, constants, robot, self.dt, self._f3)
        return (*head, self.rows, self._sent, self._out, self._columns)

    def _tick_one(self, fs: Array, fi: Array, f3: Array, rows: Array, sent: Array, fresh: bool) -> None:
        """The compiled tick and message of trial 0 on these buffers, around another device's calls."""
        follower_tick(self.half.params, fs, fi, 0, fresh, f3, rows)
        follower_message(fs, f3, 0, sent, 0)

    def tick(self, fresh: np.ndarray, all_fresh: bool, rx_age: Array | None = None) -> Tick:
        """Advance one follower tick.

        Args:
            fresh: Per trial, whether the held message is fresh, ``(batch,)`` bool.
            all_fresh: ``fresh.all()`` (kept for drivers; the compiled tick does not need it).
            rx_age: Per trial, time since the held message was sent, s, ``(batch, 1)``
                (recorded only).
        """
        shape = (self.state.shape[0], self.dof)
        x_meas, f3 = self.device.read()
        if getattr(self.device, "measures_position", False):  # a robot with dynamics: the half sees where it is
            self.state[:, X3] = _batch_array(x_meas, shape)
        f3 = _batch_array(f3, shape)
        rows = np.empty((shape[0], len(FOLLOWER_SERIES), self.dof))
        _follower_tick_all(self.half.params, self.state, self.ints, np.asarray(fresh, bool), f3, rows)
        rows[:, R_XR] = self.device.command(rows[:, R_V3].copy())
        row = _row_dict(rows, FOLLOWER_SERIES)
        row["rx_age"] = rx_age
        return Tick(F2L(f=f3, e_ret=self.state[:, ERET].copy()), row)
