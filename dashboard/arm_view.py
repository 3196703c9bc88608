"""The MuJoCo arm in the dashboard's 3D view, drawn from the model's own geometry.

The follower's telemetry head carries its arm and scene (``arm``: the
:class:`tbps_teleop.core.arm.ArmParams` as a mapping) and every sample its joint and
plate positions ``arm_q`` (rad, m; the model's ``qpos``). :class:`ArmView` loads the same
model, places one viser primitive per geom (capsules as a cylinder and two spheres,
cylinders, spheres, boxes; the floor plane is the grid) and, each frame, poses them by
the model's forward kinematics at the newest ``arm_q``: the page shows what the
follower's physics did, not an approximation of it. Drawn too: the leader's handle as
the follower received it (``x0,rx`` from the tip's home, the frame the operator moves
the tool in) and the measured contact force ``f3`` as an arrow from the tip
(:data:`ARROW_M_PER_N` m per N, pointing the way the tool pushes).

Frame: the arm's world frame (m, z up, the wall along +x) placed at ``origin``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from tbps_teleop.core.arm import ArmParams, load_model
from tbps_teleop.core.config import build

#: Length of the force arrow per newton of ``f3``, m/N.
ARROW_M_PER_N = 0.01
#: MuJoCo geom type codes (``mjtGeom``) drawn here.
PLANE, SPHERE, CAPSULE, CYLINDER, BOX = 0, 2, 3, 5, 6
BLUE, RED = (31, 119, 180), (214, 39, 40)


def _rgb(rgba: np.ndarray) -> tuple[int, int, int]:
    r, g, b = (round(255 * float(c)) for c in rgba[:3])
    return r, g, b


class ArmView:
    """The arm's geoms as viser nodes under ``/arm``, posed from ``arm_q`` samples.

    Args:
        server: The viser server.
        arm: The follower's ``arm`` telemetry head (``ArmParams`` fields).
        origin: Where the arm's world origin sits in the scene, m.
        root: The scene path its nodes live under.
        label: Text shown above the arm (e.g. its stabilizer), or None.

    Raises:
        ConfigError: the mapping is not a valid ``follower.arm``.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        arm: dict[str, Any],
        origin: np.ndarray,
        root: str = "/arm",
        label: str | None = None,
    ) -> None:
        import mujoco

        self._mj = mujoco
        self.params: ArmParams = build(ArmParams, arm, "follower.arm")
        self.model = load_model(self.params)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        self.origin = np.asarray(origin, float)
        self._tip = self.model.site("tip").id
        self.home = self.data.site_xpos[self._tip].copy()
        sc = server.scene
        self.nodes: list[tuple[int, Any, np.ndarray]] = []  # (geom, node, offset along the geom's z)
        m = self.model
        for g in range(m.ngeom):
            kind, size, color = int(m.geom_type[g]), m.geom_size[g], _rgb(m.geom_rgba[g])
            name = f"{root}/geom{g}"
            if kind == SPHERE:
                self.nodes.append((g, sc.add_icosphere(name, radius=float(size[0]), color=color), np.zeros(3)))
            elif kind == BOX:
                self.nodes.append((g, sc.add_box(name, color=color, dimensions=tuple(2 * size[:3])), np.zeros(3)))
            elif kind in (CAPSULE, CYLINDER):
                r, half = float(size[0]), float(size[1])
                self.nodes.append((g, sc.add_cylinder(name, radius=r, height=2 * half, color=color), np.zeros(3)))
                if kind == CAPSULE:
                    for end in (-1.0, 1.0):
                        cap = sc.add_icosphere(f"{name}_cap{int(end)}", radius=r, color=color)
                        self.nodes.append((g, cap, np.array([0.0, 0.0, end * half])))
        self.handle = sc.add_icosphere(f"{root}/leader_handle", radius=0.012, color=BLUE, opacity=0.6)
        self.force = sc.add_line_segments(f"{root}/force", np.zeros((1, 2, 3)), colors=RED, thickness=0.008)
        self.label = None
        if label is not None:
            self.label = sc.add_label(f"{root}/label", label, position=tuple(self.origin + np.array([0.2, 0.0, 0.9])))
        self.draw(None, None, None)

    def set_visible(self, on: bool) -> None:
        """Show or hide every node of the arm."""
        for _, node, _ in self.nodes:
            node.visible = on
        self.handle.visible = on
        self.force.visible = on
        if self.label is not None:
            self.label.visible = on

    def draw(self, qpos: np.ndarray | None, x0_rx: np.ndarray | None, f3: np.ndarray | None) -> None:
        """Pose the geoms at joint and plate positions ``qpos`` (None: the home pose),
        the handle at ``x0_rx`` (m from the tip's home) and the force arrow for ``f3`` (N)."""
        mj, m, d = self._mj, self.model, self.data
        if qpos is not None and np.isfinite(qpos).all():
            n = min(len(qpos), m.nq)
            d.qpos[:n] = qpos[:n]
            mj.mj_kinematics(m, d)
        quat = np.empty(4)
        for g, node, offset in self.nodes:
            rot = d.geom_xmat[g].reshape(3, 3)
            node.position = tuple(self.origin + d.geom_xpos[g] + rot @ offset)
            mj.mju_mat2Quat(quat, d.geom_xmat[g])
            node.wxyz = tuple(quat)
        if x0_rx is not None and np.isfinite(x0_rx).all():
            self.handle.position = tuple(self.origin + self.home + _xyz(x0_rx))
        tip = self.origin + d.site_xpos[self._tip]
        push = _xyz(f3) * ARROW_M_PER_N if f3 is not None and np.isfinite(f3).all() else np.zeros(3)
        self.force.points = np.array([[tip, tip + push]], dtype=np.float32)


def _xyz(x: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    n = min(3, len(x))
    out[:n] = np.asarray(x, float)[:n]
    return out


def arm_of(meta: dict[str, Any]) -> dict[str, Any] | None:
    """The ``arm`` mapping of a follower's telemetry head, or None (the point robot)."""
    arm = meta.get("arm")
    return arm if isinstance(arm, dict) else None
