"""The live processes' one-trial step (:meth:`LeaderNode.step`, :meth:`FollowerNode.step`,
into preallocated rows) is the nodes' batch tick, to the bit, with the simulated devices
(one compiled call) and with any other device (its ``read`` and ``render`` / ``command``)."""

from __future__ import annotations

import numpy as np
import pytest

from tbps_teleop.core import config
from tbps_teleop.core.devices import SimulatedHand, SimulatedRobot
from tbps_teleop.core.node import FOLLOWER_SERIES, LEADER_SERIES, FollowerNode, LeaderNode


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
    acted = 0
    for k in range(n):
        fresh_l, fresh_f = bool(rng.random() < 0.9), bool(rng.random() < 0.9)
        age = float(rng.random() * 0.2) if k % 97 else float("nan")
        if k % 5 == 0 and k > 10:  # a follower message reaches the leader; a restart now and then
            run = 7 if k < 2000 else 8
            ref_l.receive(step_f.sent[None], np.array([run]))
            step_l.receive_one(step_f.sent.copy(), run)
        t = ref_l.tick(np.array([fresh_l]), fresh_l, f_star[k : k + 1], np.full((1, 1), age))
        step_l.step(fresh_l, f_star, k, age)
        for j, name in enumerate(LEADER_SERIES):
            assert same(np.broadcast_to(t.row[name], (1, dof)), step_l.rows[:, j]), (k, name)
        assert same(np.stack(t.msg, axis=1)[0], step_l.sent), k
        if k % 3 == 0 and k > 20:
            ref_f.receive(step_l.sent[None], np.array([11]))
            step_f.receive_one(step_l.sent.copy(), 11)
        tf = ref_f.tick(np.array([fresh_f]), fresh_f, np.full((1, 1), age))
        step_f.step(fresh_f, age)
        for j, name in enumerate(FOLLOWER_SERIES):
            assert same(np.broadcast_to(tf.row[name], (1, dof)), step_f.rows[:, j]), (k, name)
        assert same(np.stack(tf.msg, axis=1)[0], step_f.sent), k
        acted += bool(np.any(step_l.rows[0, LEADER_SERIES.index("f0")] != 0))
    assert acted > n // 2  # the follower's force reached the operator: the comparison saw real values


def test_the_simulated_devices_step_in_place_and_read_copies() -> None:
    hand = SimulatedHand(config.from_dict({}).leader.operator, (1, 2), 1e-3)
    buf = hand.buffer
    x, v = hand.read()
    hand.render(np.zeros((1, 2)), np.ones((1, 2)))
    assert hand.buffer is buf and np.all(buf[1] > 0)  # stepped in place
    assert np.all(v == 0) and np.all(x == 0)  # what was read before is not changed by the step
