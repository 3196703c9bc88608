"""The live processes' one-trial step (:meth:`LeaderNode.step`, :meth:`FollowerNode.step`,
into preallocated rows, receiving the newer peer message it is handed and copying its row
into a driver's) is the nodes' batch tick, to the bit, with the simulated devices (one
compiled call) and with any other device (its ``read`` and ``render`` / ``command``)."""

from __future__ import annotations

import numpy as np
import pytest

from tbps_teleop.core import config
from tbps_teleop.core.devices import SimulatedHand, SimulatedRobot
from tbps_teleop.core.node import FOLLOWER_SERIES, LEADER_SERIES, SCALAR_SERIES, FollowerNode, LeaderNode

#: Columns of a driver's row before the node's series (as the runtime's fields are).
HEAD = 3


class Wrapped:
    """A device that is not one of the simulated classes, driving one inside (the step's
    general path: the device's own calls, as with a driver process or the arm)."""

    def __init__(self, inner: SimulatedHand | SimulatedRobot) -> None:
        self.inner = inner

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.read()

    def render(self, f0: np.ndarray, f_star: np.ndarray) -> np.ndarray:
        return self.inner.render(f0, f_star)  # type: ignore[union-attr]

    def command(self, v3: np.ndarray) -> np.ndarray:
        return self.inner.command(v3)  # type: ignore[union-attr]


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(a, b, equal_nan=True)


def columns(series: tuple[str, ...], dof: int) -> np.ndarray:
    """A driver's columns for a node's rows: after :data:`HEAD`, every DoF of a series,
    the first DoF only of a per-trial scalar."""
    out = np.full(len(series) * dof, -1, np.int64)
    col = HEAD
    for j, name in enumerate(series):
        for d in range(1 if name in SCALAR_SERIES else dof):
            out[j * dof + d] = col
            col += 1
    return out


def flat(rows: np.ndarray, series: tuple[str, ...]) -> np.ndarray:
    """What a driver's row holds of ``rows`` (``(1, series, dof)``), in its column order."""
    return np.concatenate([rows[0, j, :1] if n in SCALAR_SERIES else rows[0, j] for j, n in enumerate(series)])


@pytest.mark.parametrize("stabilizer", ["tbps2", "tdpa-cf", "none"])
@pytest.mark.parametrize("dof", [1, 3])
@pytest.mark.parametrize("wrapped", [False, True], ids=["simulated", "other-device"])
def test_step_is_the_batch_tick(stabilizer: str, dof: int, wrapped: bool) -> None:
    cfg = config.load_live("demo", [f"stabilizer.name={stabilizer}", f"dof={dof}"])
    n = 3000
    rng = np.random.default_rng(3)
    f_star = cfg.leader.force(np.arange(n) * cfg.leader.period, dof)
    ref_l, ref_f = LeaderNode(cfg), FollowerNode(cfg)
    step_l, step_f = LeaderNode(cfg), FollowerNode(cfg)
    if wrapped:
        step_l = LeaderNode(cfg, device=Wrapped(SimulatedHand(cfg.leader.operator, (1, dof), cfg.leader.period, 0.065)))
        ref_l = LeaderNode(cfg, device=Wrapped(SimulatedHand(cfg.leader.operator, (1, dof), cfg.leader.period, 0.065)))
        env = ref_f.device.env  # type: ignore[attr-defined]
        step_f = FollowerNode(cfg, device=Wrapped(SimulatedRobot(env, (1, dof), cfg.follower.period)))
        ref_f = FollowerNode(cfg, device=Wrapped(SimulatedRobot(env, (1, dof), cfg.follower.period)))
    for node in (ref_l, ref_f, step_l, step_f):
        node.warm_up()
    out_l, out_f = np.full(HEAD + step_l.rows.size + 2, -9.0), np.full(HEAD + step_f.rows.size + 2, -9.0)
    step_l.copy_row_to(out_l, columns(LEADER_SERIES, dof))
    step_f.copy_row_to(out_f, columns(FOLLOWER_SERIES, dof))
    acted = 0
    for k in range(n):
        fresh_l, fresh_f = bool(rng.random() < 0.9), bool(rng.random() < 0.9)
        age = float(rng.random() * 0.2) if k % 97 else float("nan")
        run = 7 if k < 2000 else 8  # the follower's run: a restart at tick 2000
        msg_l = msg_f = None
        if k % 5 == 0 and k > 10:  # a follower message reaches the leader, received by its step
            ref_l.receive(step_f.sent[None], np.array([run]))
            msg_l = step_f.sent.copy()
        t = ref_l.tick(np.array([fresh_l]), fresh_l, f_star[k : k + 1], np.full((1, 1), age))
        step_l.step(fresh_l, f_star, k, age, msg_l, run)
        for j, name in enumerate(LEADER_SERIES):
            assert same(np.broadcast_to(t.row[name], (1, dof)), step_l.rows[:, j]), (k, name)
        assert same(np.stack(t.msg, axis=1)[0], step_l.sent), k
        n_l = len(flat(step_l.rows, LEADER_SERIES))
        assert same(out_l[HEAD : HEAD + n_l], flat(step_l.rows, LEADER_SERIES)), k
        if k % 3 == 0 and k > 20:
            ref_f.receive(step_l.sent[None], np.array([11]))
            msg_f = step_l.sent.copy()
        tf = ref_f.tick(np.array([fresh_f]), fresh_f, np.full((1, 1), age))
        step_f.step(fresh_f, age, msg_f, 11)
        for j, name in enumerate(FOLLOWER_SERIES):
            assert same(np.broadcast_to(tf.row[name], (1, dof)), step_f.rows[:, j]), (k, name)
        assert same(np.stack(tf.msg, axis=1)[0], step_f.sent), k
        n_f = len(flat(step_f.rows, FOLLOWER_SERIES))
        assert same(out_f[HEAD : HEAD + n_f], flat(step_f.rows, FOLLOWER_SERIES)), k
        for out, n_node in ((out_l, n_l), (out_f, n_f)):  # nothing outside the node's columns is written
            assert np.all(out[:HEAD] == -9.0) and np.all(out[HEAD + n_node :] == -9.0), k
        acted += bool(np.any(step_l.rows[0, LEADER_SERIES.index("f0")] != 0))
    assert acted > n // 2  # the follower's force reached the operator: the comparison saw real values


def test_a_row_copy_that_does_not_fit_is_refused() -> None:
    node = LeaderNode(config.load_live("demo", ["dof=2"]))
    good = columns(LEADER_SERIES, 2)
    out = np.zeros(HEAD + node.rows.size)
    node.copy_row_to(out, good)
    for bad in (
        good[:-1],  # one index short
        good.astype(np.int32),  # not int64
        np.where(good == good.max(), out.size, good),  # a column beyond the row
    ):
        with pytest.raises(ValueError, match="columns"):
            node.copy_row_to(out, bad)
    node.warm_up()
    node.step(True, np.ones((1, 2)), 0, 0.01)
    row = flat(node.rows, LEADER_SERIES)
    assert same(out[HEAD : HEAD + len(row)], row) and np.any(row != 0)  # the copy in force is kept


def test_the_simulated_devices_step_in_place_and_read_copies() -> None:
    hand = SimulatedHand(config.from_dict({}).leader.operator, (1, 2), 1e-3)
    buf = hand.buffer
    x, v = hand.read()
    hand.render(np.zeros((1, 2)), np.ones((1, 2)))
    assert hand.buffer is buf and np.all(buf[1] > 0)  # stepped in place
    assert np.all(v == 0) and np.all(x == 0)  # what was read before is not changed by the step
