"""The dashboard's 3D view: the leader's handle and the follower's end effector, side by
side, with what the follower was sent and a trail; with the MuJoCo arm as the follower,
the arm itself (:mod:`tbps_teleop.dashboard.arm_view`) in place of the point robot.

Frame: x to the right, y away from the viewer, z up, m. The leader's handle is drawn
at :data:`LEADER_ORIGIN` plus its position ``x0``; the follower's end effector at
:data:`FOLLOWER_ORIGIN` plus ``xr``, with the desired position ``x2`` and the leader
position as received ``x0,rx`` as fainter spheres. A sphere turns red while its side's
passivity controller acts. Positions are drawn ×:func:`magnification` of the leader's
device (×10 for a desktop device's centimetres, ×1 for the paper's ideal one), and the
labels say so.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from tbps_teleop.core.config import ConfigError
from tbps_teleop.dashboard.arm_view import ArmView, arm_of
from tbps_teleop.dashboard.plots import COMPARE, Frame

LEADER_ORIGIN = np.array([0.0, 1.0, 0.0])
FOLLOWER_ORIGIN = np.array([0.0, -1.0, 0.0])
#: Segments of the follower's trail.
TRAIL = 60
BLUE, GREEN, RED = (31, 119, 180), (44, 160, 44), (214, 39, 40)
#: Camera position and target for the arm, from the follower's origin, m.
ARM_EYE, ARM_LOOK_AT = np.array([0.5, -0.85, 0.57]), np.array([0.32, 0.0, 0.38])
#: Where the compared pair's arm stands, from the first's (m), and the camera for both.
COMPARE_ARM = np.array([-1.0, 0.0, 0.0])
BOTH_EYE, BOTH_LOOK_AT = np.array([-0.1, -1.75, 0.85]), np.array([-0.15, 0.0, 0.35])
#: The follower roles that may carry an arm: the session's, and the compared pair's.
ARM_ROLES = ("follower", "follower" + COMPARE)


#: Magnification of the drawn positions when the leader's workspace is at most this wide
#: (half-width, m): a desktop haptic device's few centimetres, drawn over the metre-sized scene.
SMALL_REACH, SMALL_GAIN = 0.1, 10.0


def magnification(leader_meta: dict[str, Any]) -> float:
    """How much the point robot's positions are magnified on screen, from the leader's
    telemetry head (``device.reach``, m, half the workspace; absent or None: no end stops)."""
    reach = (leader_meta.get("device") or {}).get("reach")
    return SMALL_GAIN if isinstance(reach, (int, float)) and 0 < reach <= SMALL_REACH else 1.0


def xyz(x: np.ndarray) -> np.ndarray:
    """The first three axes of ``x``, zero-padded to three."""
    out = np.zeros(3)
    n = min(3, len(x))
    out[:n] = x[:n]
    return out


class Scene:
    """The 3D view's nodes and what each frame moves.

    Args:
        server: The viser server.
        on_gizmo: Called with the event when the leader's gizmo is dragged.
    """

    def __init__(self, server: viser.ViserServer, on_gizmo: Callable[[Any], None]) -> None:
        self.server = server
        self.arms: dict[str, ArmView] = {}  # follower role → its arm, once its telemetry says it has one
        sc = server.scene
        server.initial_camera.position = (0.0, -5.0, 4.0)
        server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.on = True
        self.gain = 1.0  # magnification of the drawn positions (:func:`magnification`)
        sc.add_grid("/grid", width=12, height=6, cell_size=0.5)
        self.leader_label = sc.add_label(
            "/leader_label", "leader", position=tuple(LEADER_ORIGIN + np.array([0, 0.4, 0]))
        )
        self.follower_label = sc.add_label(
            "/follower_label", "follower", position=tuple(FOLLOWER_ORIGIN + np.array([0, -0.4, 0]))
        )
        self.anchor = sc.add_box(
            "/env_anchor", color=(120, 120, 120), dimensions=(0.1, 0.1, 0.3), position=tuple(FOLLOWER_ORIGIN)
        )
        self.wall = sc.add_box(
            "/env_wall", color=(90, 90, 90), dimensions=(0.02, 0.8, 0.8), position=tuple(FOLLOWER_ORIGIN), visible=False
        )
        self.handle = sc.add_icosphere("/leader_handle", radius=0.12, color=BLUE, position=tuple(LEADER_ORIGIN))
        self.effector = sc.add_icosphere(
            "/follower_effector", radius=0.12, color=GREEN, position=tuple(FOLLOWER_ORIGIN)
        )
        self.desired = sc.add_icosphere(
            "/follower_desired", radius=0.08, color=(200, 200, 200), opacity=0.5, position=tuple(FOLLOWER_ORIGIN)
        )
        self.trail = sc.add_line_segments("/follower_trail", np.zeros((TRAIL, 2, 3)), colors=GREEN, thickness=0.01)
        self.received = sc.add_icosphere(
            "/leader_as_received", radius=0.08, color=BLUE, opacity=0.4, position=tuple(FOLLOWER_ORIGIN)
        )
        self.gizmo = sc.add_transform_controls(
            "/gizmo", scale=0.5, position=tuple(LEADER_ORIGIN), disable_rotations=True
        )
        self.gizmo.on_update(on_gizmo)
        self.moving = [self.handle, self.effector, self.desired, self.received, self.trail, self.gizmo]
        # Not drawn with the arm: the point robot, and the leader's handle in its own frame
        # (the arm view draws it in the arm's).
        self.point_robot = [self.effector, self.desired, self.received, self.trail, self.anchor, self.handle]
        self.point_robot += [self.leader_label, self.gizmo]

    def target(self) -> np.ndarray:
        """The gizmo's position in the leader's frame, m (undoing the drawing's magnification)."""
        return (np.asarray(self.gizmo.position, dtype=float) - LEADER_ORIGIN) / self.gain

    def magnify(self, gain: float) -> None:
        """Draw the point robot's positions ×``gain`` from now on, and say so in the labels."""
        self.gain = gain
        note = "" if gain == 1.0 else f" (positions ×{gain:g})"
        self.leader_label.text = "leader" + note
        self.follower_label.text = "follower" + note

    def show(self, on: bool) -> None:
        """Show or hide the moving parts (hidden, they cost the browser no rendering)."""
        self.on = on
        for node in self.moving:
            node.visible = on and not (self.arms and node in self.point_robot)
        for view in self.arms.values():
            view.set_visible(on)

    @property
    def arm(self) -> ArmView | None:
        """The session's follower arm, or None (the point robot)."""
        return self.arms.get(ARM_ROLES[0])

    def camera(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Camera position and target that frame the arms drawn, m."""
        eye, at = (BOTH_EYE, BOTH_LOOK_AT) if len(self.arms) > 1 else (ARM_EYE, ARM_LOOK_AT)
        return tuple(FOLLOWER_ORIGIN + eye), tuple(FOLLOWER_ORIGIN + at)

    def on_connect(self, client: viser.ClientHandle) -> None:
        """A page opened: aim its camera at the arms if any are drawn."""
        if self.arms:
            client.camera.position, client.camera.look_at = self.camera()

    def show_arm(self, role: str, meta: dict[str, Any]) -> None:
        """Draw ``role``'s arm (:class:`tbps_teleop.dashboard.arm_view.ArmView`) in place of the
        point robot and bring the camera to the arms, on every page and for pages to come."""
        arm = arm_of(meta)
        assert arm is not None
        origin = FOLLOWER_ORIGIN + (COMPARE_ARM if role != ARM_ROLES[0] else 0.0)
        label = str(meta.get("stabilizer", ""))
        try:
            self.arms[role] = ArmView(self.server, arm, origin, "/arm" + role.removeprefix("follower"), label)
        except (ConfigError, ValueError) as e:  # a follower of another version: keep the point view
            print(f"teleop dashboard: cannot draw the {role} arm: {e}")
            return
        for node in self.point_robot:
            node.visible = False
        self.wall.visible = False
        eye, at = self.camera()
        self.server.initial_camera.position, self.server.initial_camera.look_at = eye, at
        for client in self.server.get_clients().values():
            client.camera.position, client.camera.look_at = eye, at
        self.arms[role].set_visible(self.on)

    def draw(self, frame: Frame, metas: dict[str, Any]) -> None:
        """Move the nodes to the newest samples of ``frame``; show the wall the follower's
        telemetry head ``metas[role]`` describes (``environment.kind: wall``), or its arm
        (``arm``; the compared pair's too)."""
        _, lf = frame.role("leader")
        _, ff = frame.role("follower")
        for role in ARM_ROLES:
            meta = metas.get(role) or {}
            if arm_of(meta) is not None and role not in self.arms:
                self.show_arm(role, meta)
        gain = magnification(metas.get("leader") or {})
        if gain != self.gain:
            self.magnify(gain)
        if self.arms:
            for role, view in self.arms.items():
                _, f = frame.role(role)
                if "arm_q" in f and len(f["arm_q"]):
                    last = {k: f[k][-1] if k in f and len(f[k]) else None for k in ("arm_q", "x0_rx", "f3")}
                    view.draw(last["arm_q"], last["x0_rx"], last["f3"])
            return
        if "x0" in lf and len(lf["x0"]):
            self.handle.position = tuple(LEADER_ORIGIN + gain * xyz(lf["x0"][-1]))
            active = len(lf.get("alpha", [])) and np.any(lf["alpha"][-1] > 0)
            self.handle.color = RED if active else BLUE
        if "xr" in ff and len(ff["xr"]):
            pts = np.array([FOLLOWER_ORIGIN + gain * xyz(x) for x in ff["xr"][-TRAIL - 1 :]])
            self.effector.position = tuple(pts[-1])
            self.desired.position = tuple(FOLLOWER_ORIGIN + gain * xyz(ff["x2"][-1]))
            if "x0_rx" in ff and np.isfinite(ff["x0_rx"][-1]).all():  # the leader as the follower sees it
                self.received.position = tuple(FOLLOWER_ORIGIN + gain * xyz(ff["x0_rx"][-1]))
            active = len(ff.get("v_fc", [])) and np.any(ff["v_fc"][-1] != 0)
            self.effector.color = RED if active else GREEN
            if len(pts) >= 2:
                seg = np.stack([pts[:-1], pts[1:]], axis=1)
                pad = np.repeat(seg[:1], TRAIL - len(seg), axis=0) if len(seg) < TRAIL else seg[:0]
                self.trail.points = np.concatenate([pad, seg[-TRAIL:]]).astype(np.float32)
        env = (metas.get("follower") or {}).get("environment")
        if isinstance(env, dict) and env.get("kind") == "wall" and not self.wall.visible:
            self.wall.position = tuple(FOLLOWER_ORIGIN + gain * np.array([float(env.get("position", 0.0)), 0.0, 0.0]))
            self.wall.visible = True
