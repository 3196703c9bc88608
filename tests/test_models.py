"""Device models: operator admittance, force profiles, environments."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tbps_teleop.core.models import (
    Environment,
    EnvironmentParams,
    ForceProfile,
    OperatorParams,
    operator_init,
    operator_step,
    robot_init,
)


def test_operator_settles_at_static_gain() -> None:
    # 0.5 a + 50 v + 10 x = 10 N → x → 1 m.
    p, s = OperatorParams(), operator_init((1, 1))
    for _ in range(60_000):
        s = operator_step(p, s, np.array([[10.0]]), np.zeros((1, 1)), 1e-3)
    assert s.x[0, 0] == pytest.approx(1.0, rel=1e-3)
    assert abs(s.v[0, 0]) < 1e-4


def test_operator_gain_at_half_rad_per_second() -> None:
    # |X/F| at ω = 0.5 rad/s is 1/|k − mω² + jbω|.
    p, s, dt = OperatorParams(), operator_init((1, 1)), 1e-3
    t = np.arange(0, 80, dt)
    xs = np.empty_like(t)
    for i, ti in enumerate(t):
        s = operator_step(p, s, np.array([[np.sin(0.5 * ti)]]), np.zeros((1, 1)), dt)
        xs[i] = s.x[0, 0]
    want = 1 / abs(10 - 0.5 * 0.25 + 1j * 50 * 0.5)
    assert np.abs(xs[t > 40]).max() == pytest.approx(want, rel=0.01)


def test_sines_are_the_paper_force() -> None:
    t = np.linspace(0, 5, 11)
    assert np.allclose(ForceProfile("sines")(t, 1)[:, 0], 100 * (np.sin(0.5 * t) + np.cos(5 * t)))


def test_square_wave_is_aperiodic_seeded_and_holds_within_bounds() -> None:
    f = ForceProfile("square", amplitude=50.0, hold_min=1.0, hold_max=4.0, seed=3)
    t = np.arange(0, 60, 1e-3)
    y = f(t, 2)
    assert set(np.unique(y)) == {-50.0, 50.0}
    assert (y == f(t, 2)).all() and not (y == ForceProfile("square", amplitude=50.0, seed=4)(t, 2)).all()
    switches = t[1:][np.diff(y[:, 0]) != 0]
    holds = np.diff(switches)
    assert holds.min() >= 1.0 - 2e-3 and holds.max() <= 4.0 + 2e-3 and holds.std() > 0.1
    assert not (y[:, 0] == y[:, 1]).all()


def test_impulse_and_axes_sequence() -> None:
    t = np.arange(0, 3, 1e-3)
    y = ForceProfile("impulse", amplitude=100.0, start=1.0, width=0.1)(t, 1)[:, 0]
    assert y.sum() * 1e-3 == pytest.approx(10.0, rel=1e-2)  # 10 N·s
    t = np.arange(0, 50, 1e-2)
    ax = ForceProfile("axes", amplitude=5.0, segment=10.0)(t, 6)
    active = (np.abs(ax) > 0).argmax(axis=1)[np.abs(ax).max(axis=1) > 0]
    seg = (t[np.abs(ax).max(axis=1) > 0] // 10).astype(int)
    assert (active == seg).all()  # one axis per 10 s segment: X, Y, Z, rot X, rot Y
    assert (ax[:, 5] == 0).all()


def test_trace_force_interpolates(tmp_path: Path) -> None:
    p = tmp_path / "f.csv"
    np.savetxt(p, [[0.0, 0.0, 1.0], [1.0, 10.0, 1.0]], delimiter=",")
    y = ForceProfile("trace", path=str(p))(np.array([0.5, 2.0]), 2)
    assert np.allclose(y, [[5.0, 1.0], [10.0, 1.0]])


def test_spring_damper_any_sign_and_mass() -> None:
    env = Environment.stack([EnvironmentParams(damping=-100.0, mass=2.0)])
    s = robot_init((1, 1))._replace(x=np.array([[0.1]]), v=np.array([[1.0]]), v_prev=np.array([[0.9]]))
    assert env.force(s, 1e-3)[0, 0] == pytest.approx(80 * 0.1 - 100 * 1.0 + 2.0 * 100.0)


def test_wall_pushes_never_pulls() -> None:
    env = Environment.stack([EnvironmentParams(kind="wall", stiffness=5000.0, damping=50.0, position=0.5)])
    x = np.linspace(0, 1, 101)[:, None]
    for v in (-2.0, 0.0, 2.0):
        s = robot_init(x.shape)._replace(x=x, v=np.full_like(x, v))
        f = env.force(s, 1e-3)
        assert (f >= 0).all() and (f[x < 0.5] == 0).all()
    s = robot_init((1, 1))._replace(x=np.array([[0.51]]))
    assert env.force(s, 1e-3)[0, 0] == pytest.approx(50.0)


def test_second_operator_resists_then_yields() -> None:
    env = Environment.stack([EnvironmentParams(kind="operator", stiffness=200.0, damping=20.0, yield_tau=1.0)])
    s = robot_init((1, 1))
    forces = []
    for _ in range(5000):
        s = env.step(s, np.ones((1, 1)) if len(forces) < 1000 else np.zeros((1, 1)), 1e-3)
        forces.append(env.force(s, 1e-3)[0, 0])
    assert forces[999] > 50  # pushing at 1 m/s meets resistance
    assert abs(forces[-1]) < 0.1 * forces[999]  # held still, the second operator gives way
