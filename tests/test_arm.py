"""The MuJoCo arm follower: its controller, its force sensor's sign and size, its scene,
its configuration errors, and the invariants with it in the loop under random networks."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tbps_teleop.core import config
from tbps_teleop.core.arm import ArmParams, MujocoArm, SurfaceParams
from tbps_teleop.core.metrics import device_limits
from tbps_teleop.core.sim import simulate

from .test_invariants import check_invariants, link

FAR = SurfaceParams(position=0.5)  # a plate out of reach


def run(arm: MujocoArm, v: list[float], seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Command ``v`` for ``seconds``; the positions and forces of every tick."""
    xs, fs = [], []
    for _ in range(round(seconds / arm.dt)):
        arm.command(np.array([v]))
        x, f = arm.read()
        xs.append(x[0].copy())
        fs.append(f[0].copy())
    return np.array(xs), np.array(fs)


def test_the_arm_holds_its_home_pose_under_gravity() -> None:
    arm = MujocoArm(ArmParams(wall=FAR, block=FAR), 3, 0.001)
    x, f = run(arm, [0.0, 0.0, 0.0], 0.5)
    assert np.abs(x).max() < 1e-4  # m
    assert np.abs(f).max() < 0.05  # N: the sensor reads no contact, its tool's weight removed


def test_a_known_push_reads_as_the_force_the_tool_applies() -> None:
    """The world pushes the tool with 10 N along −x (and 4 N along +z): the tool pushes
    back on the world with +10 N along x (and −4 N along z), as the sign convention says."""
    arm = MujocoArm(ArmParams(wall=FAR, block=FAR), 3, 0.001)
    tool = arm.model.body("tool").id
    arm.data.xfrc_applied[tool, :3] = [-10.0, 0.0, 4.0]
    _, f = run(arm, [0.0, 0.0, 0.0], 1.0)
    assert np.allclose(f[-100:].mean(axis=0), [10.0, 0.0, -4.0], atol=0.1)


def test_the_arm_moves_lags_and_stops_at_the_wall() -> None:
    """Free motion follows the commanded velocity after a lag; at the wall (2 cm ahead)
    the tip stops while the reference presses on, and the measured force grows."""
    arm = MujocoArm(ArmParams(wall=SurfaceParams(position=0.02, stiffness=5000.0, damping=20.0), block=FAR), 1, 0.001)
    run(arm, [0.05], 0.001)
    assert arm.tip_velocity[0] < 0.5 * 0.05  # m/s: a velocity step is not followed at once
    x, f = run(arm, [0.05], 0.3)  # 1.5 cm in 0.3 s: free
    assert abs(x[-1, 0] - 0.05 * 0.301) < 1e-3  # m: then it tracks
    assert np.abs(f).max() < 2.0  # N: only the tool's inertia while accelerating
    x2, f2 = run(arm, [0.05], 0.3)  # pressing on: the reference goes 1 cm past the wall
    assert x2[-1, 0] - x2[-100, 0] < 0.8 * 0.05 * 0.1  # m: the tip slows against the wall
    depth = x2[-1, 0] - 0.02
    assert 0.0 < depth < 0.01
    assert f2[-1, 0] == pytest.approx(5000.0 * depth, rel=0.2)  # N: the wall's spring, as configured
    assert f2[-1, 0] > f2[-100, 0] > 0.0  # and it grows as the reference goes on into it


def test_a_withdrawn_tool_loses_contact() -> None:
    arm = MujocoArm(ArmParams(wall=SurfaceParams(position=0.01), block=FAR), 1, 0.001)
    run(arm, [0.05], 0.4)
    _, f = run(arm, [-0.05], 0.6)
    assert f[0, 0] > 1.0 and abs(f[-1, 0]) < 0.5


@pytest.mark.parametrize(
    ("sets", "key"),
    [
        (["follower.period=0.00125", "follower.arm.timestep=0.0005"], "follower.arm.timestep"),
        (["leader.device.kind=mujoco"], "leader.device.kind"),
        (["follower.arm.wall.stiffness=-1"], "follower.arm.wall.stiffness"),
        (["follower.arm.model=/nonexistent/arm.xml"], "follower.arm.model"),
        (["follower.arm.joint_stiffness=[1, 2]"], "follower.arm.joint_stiffness"),
    ],
)
def test_a_bad_arm_setting_names_its_key(sets: list[str], key: str) -> None:
    with pytest.raises(config.ConfigError, match=key.replace(".", r"\.")):
        config.load_live("arm-wall", sets)


def test_the_arm_run_is_deterministic_and_touches_the_wall() -> None:
    """Two runs of the shipped scenario give the same series to the bit (what lets a
    replay reproduce a live run), and the arm presses on the wall with TBPS²."""
    cfg = config.load_live("arm-wall", ["duration=2.5"])
    a, b = simulate([cfg]), simulate([cfg])
    for name in ("f3", "x3", "v3"):
        assert np.array_equal(a.follower[name], b.follower[name])
    f3, x3 = a.follower["f3"][:, 0, 0], a.follower["x3"][:, 0, 0]
    assert x3.max() > cfg.follower.arm.wall.position  # at the wall …
    assert (f3 > 0.5).mean() > 0.1  # … and pressing on it for a while
    check_invariants("tbps2", a)


def test_the_arm_follows_the_leader_in_rotation() -> None:
    """Six teleoperated axes (the shipped ``arm-6dof``, its turns only, in free space at
    50 ms each way): the operator turns the handle about x, y and z in turn with 4 N·m
    sines; the tool's orientation follows each rotation to within a tenth of its swing,
    without translating."""
    cfg = config.load_live(
        "arm-6dof",
        [
            "duration=2.4",
            "channel.l2f.delay.base=0.05",
            "channel.f2l.delay.base=0.05",
            "follower.arm.wall.position=0.5",
            "follower.arm.block.position=0.6",
            "leader.force={kind: axes, amplitude: 4.0, segment: 0.8, frequency: 1.25, order: [3, 4, 5]}",
        ],
    )
    r = simulate([cfg])
    x0, x3 = r.leader["x0"][:, 0, 3:], r.follower["x3"][:, 0, 3:]  # rad: rotation vectors
    lag = round(0.05 / cfg.leader.period)  # leader and follower ticks are 1 ms each here
    swing = np.abs(x0).max(axis=0)
    assert (swing > 0.02).all()  # rad: each axis turned
    assert (np.abs(x3[lag:] - x0[:-lag]).max(axis=0) < 0.1 * swing).all()
    assert np.abs(r.follower["x3"][-200:, 0, :3]).max() < 1e-3  # m: no translation on the way
    check_invariants("tbps2", r)


arm_trial = st.fixed_dictionaries({"seed": st.integers(0, 2**31 - 1), "l2f": link, "f2l": link})


@pytest.mark.parametrize("name", ["tbps2", "tdpa"])
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(t=arm_trial)
def test_invariants_hold_with_the_arm_in_contact(name: str, t: dict[str, Any]) -> None:
    """Margins ≥ 0 and the energy invariants at every tick with the arm pressing on the
    wall, under random delay, jitter, loss, duplication and reordering."""
    cfg = config.load_live(
        "arm-wall",
        [
            f"stabilizer.name={name}",
            "duration=1.5",
            f"seed={t['seed']}",
            "follower.arm.wall.position=0.005",
            "leader.force={kind: presses, amplitude: 4.0, start: 0.05, width: 0.8, segment: 1.0}",
        ],
    )
    tree = config.to_dict(cfg)
    tree["channel"] = {"l2f": t["l2f"], "f2l": t["f2l"]}
    check_invariants(name, simulate([config.from_dict(tree)]))


def test_a_touch_device_saturates_and_stops_at_its_workspace() -> None:
    """With the Touch preset the rendered force never exceeds its 3.3 N peak (it does
    with the ideal device) and the handle stops at ±35 mm (the operator pushes it to 5 cm)."""
    runs = {
        p: simulate([config.load_live("arm-wall", ["duration=3", f"leader.device.preset={p}"])])
        for p in ("point", "touch")
    }
    free, touch = runs["point"].leader, runs["touch"].leader
    assert np.abs(free["f0"]).max() > 3.3 and free["x0"].max() > 0.04
    assert np.abs(touch["f0"]).max() <= 3.3 + 1e-12
    assert touch["x0"].max() == pytest.approx(0.035) and np.abs(touch["x0"]).max() <= 0.035
    # Its 0.88 N continuous rating is not a clamp: the 4 N presses ask more, and the run says so.
    rated = device_limits(touch["f0"], touch["v0"], 0.001, continuous_force=0.88, max_velocity=1.0)
    assert rated["time_above_continuous_force_s"] > 0.1 and rated["rms_f0_n"] > 0.5


def test_a_follower_preset_is_refused() -> None:
    with pytest.raises(config.ConfigError, match=r"follower\.device\.preset"):
        config.load_live("arm-wall", ["follower.device.preset=touch"])
