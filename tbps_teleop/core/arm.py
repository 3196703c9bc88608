"""A robot arm in contact, simulated in MuJoCo: a follower device with dynamics.

:class:`MujocoArm` is a :class:`tbps_teleop.core.devices.FollowerDevice` (velocity in;
position and measured force out, every follower tick) built on the shipped model
``assets/arm.xml``: six revolute joints with limits, link masses and inertias, gravity,
torque-limited motors, a wrist force/torque sensor and a tool with a spherical tip, in
front of a spring-mounted wall (+x) above a compliant block (−z).

The stabilizer's port stays the paper's v–f port: the commanded velocity ``v3`` in, the
measured force ``f3`` out. Between the two sits the arm's own low-level controller, run
at the physics timestep ``h`` (several steps per follower tick):

* a Cartesian reference follows the commanded twist ``w`` with bounded acceleration, as a
  robot's trajectory generator does: ``ẇ_d = clip((w − w_d)/h, ±a_max)``; it integrates
  ``p_d += v_d·h``, ``R_d ← exp(ω_d·h)·R_d`` (``v``: the first three teleoperated axes, m/s;
  ``ω``: axes 4–6, rad/s; the other axes are commanded zero, so the reference holds them);
* damped least-squares differential IK on a kinematic copy of the arm (joint reference
  ``q_d``): ``q̇_d = Jᵀ(JJᵀ + λ²I)⁻¹(ẋ_cmd + K_x·e(q_d))``, ``q_d += q̇_d·h``, clipped to the
  joint limits (``e``: the 6-D pose error of ``q_d``'s forward kinematics to the reference);
* joint impedance with gravity and Coriolis compensation:
  ``τ = K_q(q_d − q) + D_q(q̇_d − q̇) + c(q, q̇)``, clipped to each motor's torque limit.

So the measured tip velocity differs from ``v3`` as on a real robot: it lags, and it stops
at the wall while the reference presses on into it.

Conventions (every axis in world coordinates, SI):

* position ``x3``: the tool tip's displacement from its home position (m; axes 1–3) and
  the tool's rotation vector from its home orientation (rad; axes 4–6);
* force ``f3``: the force (N) and torque about the tip (N·m) that the tool applies to its
  environment, from the wrist sensor less the tool's own weight. Positive along an axis
  when the tool pushes that way: pressing on the wall at +x gives ``f3 > 0``, as for the
  point model's wall (:class:`tbps_teleop.core.models.EnvironmentParams`).

The wall and the block are rigid plates on spring–damper slide joints: their stiffness
(N/m) and damping (Ns/m) are the joints', and the tip–plate contact is stiff (a constraint
time constant of four timesteps), so the plate's spring is what the tool feels.
Determinism: the same model, initial state and commands give the same trajectory on the
same build (:func:`tbps_teleop.core.sim.replay` reproduces a live run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

from tbps_teleop.core.compiler import Array, kernel

#: The teleoperated axes, in order: leader DoF ``i`` drives axis ``AXES[i]``.
AXES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class SurfaceParams:
    """A spring-mounted plate the tool can touch.

    Attributes:
        position: Where the plate's face is, m from the tip's home position along the
            plate's axis (the wall: +x; the block: −z, so 0.05 is 5 cm below the tip).
        stiffness: Spring of the plate's mount, N/m.
        damping: Damper of the plate's mount, Ns/m.
    """

    position: float = 0.03
    stiffness: float = 5000.0
    damping: float = 20.0


@dataclass(frozen=True)
class ArmParams:
    """The MuJoCo arm and its scene (``follower.arm``; used when ``follower.device.kind``
    is ``mujoco``).

    Attributes:
        model: The MJCF file (a path; empty: the shipped ``assets/arm.xml``). It must
            name the bodies, sites and joints the shipped one does.
        timestep: Physics timestep ``h``, s; the follower period must be a whole number
            of them.
        wall: The wall in front of the tool (+x).
        block: The compliant block below the tool (−z).
        accel_limit: ``a_max``, the reference's acceleration limit, m/s² (and rad/s²):
            a step in the commanded velocity is followed as a ramp (a Franka arm allows
            13 m/s² at its flange).
        task_gain: ``K_x`` of the differential IK, 1/s.
        ik_damping: ``λ`` of the damped least squares (m, rad).
        joint_stiffness: ``K_q`` per joint, N·m/rad.
        joint_damping: ``D_q`` per joint, N·m·s/rad.
    """

    model: str = ""
    timestep: float = 0.0005
    wall: SurfaceParams = SurfaceParams(position=0.03, stiffness=5000.0, damping=20.0)
    block: SurfaceParams = SurfaceParams(position=0.08, stiffness=300.0, damping=5.0)
    accel_limit: float = 10.0
    task_gain: float = 40.0
    ik_damping: float = 0.02
    joint_stiffness: tuple[float, ...] = (600.0, 600.0, 400.0, 60.0, 60.0, 30.0)
    joint_damping: tuple[float, ...] = (30.0, 30.0, 18.0, 1.5, 1.5, 0.6)


def model_path(params: ArmParams) -> Path:
    """The MJCF file ``params`` names (the shipped model when ``model`` is empty)."""
    if params.model:
        return Path(params.model)
    return Path(str(resources.files("tbps_teleop.core").joinpath("assets/arm.xml")))


@cache
def _xml(path: str) -> str:
    return Path(path).read_text()


def load_model(params: ArmParams):  # -> mujoco.MjModel
    """The arm's model with the scene of ``params`` applied (wall and block placed, their
    mounts' stiffness and damping set, the timestep set).

    Raises:
        ValueError: the file lacks a body, site or joint this module drives.
    """
    import mujoco

    path = model_path(params)
    m = mujoco.MjModel.from_xml_string(_xml(str(path)))
    m.opt.timestep = params.timestep
    try:
        ids = [m.joint(n).id for n in ("yaw", "shoulder", "elbow", "wrist_pitch", "wrist_yaw", "wrist_roll")]
        tip, wall, block = m.site("tip").id, m.body("wall").id, m.body("block").id
        wall_j, block_j = m.joint("wall").id, m.joint("block").id
        tip_r = float(m.geom_size[m.geom("tip").id, 0])
        wall_half = float(m.geom_size[m.geom("wall").id, 0])
        block_half = float(m.geom_size[m.geom("block").id, 2])
    except KeyError as e:
        raise ValueError(f"{path}: the arm model has no {e}") from None
    if ids != list(range(6)):
        raise ValueError(f"{path}: the six arm joints must be the model's first six")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    home = d.site_xpos[tip].copy()
    # The plates' faces at the configured distances from the tip's surface at home.
    wall_face = m.geom_pos[m.geom("wall").id, 0] - wall_half  # in the plate's frame
    block_face = m.geom_pos[m.geom("block").id, 2] + block_half
    m.body_pos[wall] = [home[0] + tip_r + params.wall.position - wall_face, 0, home[2]]
    m.body_pos[block] = [home[0], home[1], home[2] - tip_r - params.block.position - block_face]
    for j, s in ((wall_j, params.wall), (block_j, params.block)):
        m.jnt_stiffness[j] = s.stiffness
        m.dof_damping[m.jnt_dofadr[j]] = s.damping
    return m


class MujocoArm:
    """The follower's robot: a MuJoCo arm under its low-level controller, in contact with
    its scene (equations and conventions in the module docstring).

    One trial: arrays are ``(1, dof)``. Each :meth:`command` runs ``period / timestep``
    physics steps.

    Args:
        params: The arm and scene.
        dof: Teleoperated axes, 1–6 (:data:`AXES`).
        period: Follower period ``ΔT_F``, s.
    """

    #: The follower half's ``x3`` is this robot's measured position at each tick (not the
    #: integral of the commanded velocity, which a robot in contact does not follow).
    measures_position = True

    def __init__(self, params: ArmParams, dof: int, period: float) -> None:
        import mujoco

        self._mj = mujoco
        self.params, self.dof, self.dt = params, int(dof), float(period)
        steps = self.dt / params.timestep
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ValueError(
                f"follower.period {self.dt} s is not a whole number of follower.arm.timestep {params.timestep} s"
            )
        self.steps = round(steps)
        if len(params.joint_stiffness) != 6 or len(params.joint_damping) != 6:
            raise ValueError("follower.arm.joint_stiffness and joint_damping need one value per joint (6)")
        self.model = load_model(params)
        self.data = mujoco.MjData(self.model)
        self._ref = mujoco.MjData(self.model)  # kinematic copy at the joint reference q_d
        self._tip = self.model.site("tip").id
        self._ft = self.model.site("ft").id
        self._sensor = np.array([self.model.sensor(n).adr[0] for n in ("ft_force", "ft_torque")], float)
        self._ft_body = int(self.model.site_bodyid[self._ft])
        self._weight = 9.81 * float(self.model.body_subtreemass[self._ft_body])  # N, bodies beyond the sensor
        self._kq = np.asarray(params.joint_stiffness, float)
        self._dq = np.asarray(params.joint_damping, float)
        self._lim = self.model.actuator_ctrlrange.copy()
        self._range = self.model.jnt_range[:6].copy()
        self._jac = np.zeros((6, self.model.nv))
        self._work = np.zeros((6, 8))
        self._full = np.zeros((2, 6))  # displacement, wrench (module docstring)
        mujoco.mj_forward(self.model, self.data)
        self.data.ctrl[:] = self.data.qfrc_bias[:6]  # at rest under gravity compensation
        mujoco.mj_forward(self.model, self.data)
        self.home_p = self.data.site_xpos[self._tip].copy()
        self.home_r = self.data.site_xmat[self._tip].copy()
        self._p_d = self.home_p.copy()
        self._r_d = self.home_r.copy()
        self._q_d = self.data.qpos[:6].copy()
        self._qd_d = np.zeros(6)
        self._twist = np.zeros(6)
        self._w_d = np.zeros(6)  # the reference's twist
        self._x = np.zeros((1, self.dof))
        self._f = np.zeros((1, self.dof))
        self._measure()

    def warm_up(self) -> None:
        """Load (or compile) the controller's kernels now, on scratch buffers: a live loop
        calls this before its clock starts, so that its first tick is not late."""
        z6, nv = np.zeros(6), self.model.nv
        lim = np.array([[-1.0, 1.0]] * 6)
        _control(
            np.eye(6, nv),
            z6,
            z6.copy(),
            1.0,
            1e-3,
            1.0,
            1e-4,
            np.zeros(3),
            np.eye(3).reshape(-1),
            np.zeros(3),
            np.eye(3).reshape(-1),
            z6.copy(),
            z6.copy(),
            lim,
            z6,
            z6,
            np.zeros(nv),
            np.zeros(nv),
            np.zeros(nv),
            lim,
            np.zeros((6, 8)),
            np.zeros(6),
        )

    # -- the device protocol ------------------------------------------------------------

    def read(self) -> tuple[Array, Array]:
        """Tip displacement ``x3`` (m, rad) and measured force ``f3`` (N, N·m), ``(1, dof)``."""
        return self._x, self._f

    def command(self, v3: Array) -> Array:
        """Command the tip twist ``v3`` (m/s, rad/s) for one follower period: run the
        controller and the physics for it; returns ``x3`` after it."""
        self._twist[: self.dof] = np.asarray(v3, float).reshape(-1)[: self.dof]
        for _ in range(self.steps):
            self._step()
        self._measure()
        return self._x

    # -- what the dashboard and the recordings show -------------------------------------

    @property
    def qpos(self) -> Array:
        """The model's whole ``qpos`` now: the six joint angles (rad), then the wall's and
        the block's plate displacements (m); what the dashboard draws the arm from."""
        return self.data.qpos.copy()

    @property
    def tip_velocity(self) -> Array:
        """Measured tip twist along the teleoperated axes, m/s and rad/s, ``(dof,)``."""
        v = np.zeros(6)
        self._mj.mj_objectVelocity(self.model, self.data, self._mj.mjtObj.mjOBJ_SITE, self._tip, v, 0)
        return np.concatenate([v[3:], v[:3]])[: self.dof]  # world frame: (rot, lin) → (lin, rot)

    def geom_poses(self) -> Array:
        """World pose of every geom, ``(ngeom, 7)``: position (m) and unit quaternion (w, x, y, z)."""
        out = np.empty((self.model.ngeom, 7))
        out[:, :3] = self.data.geom_xpos
        for i in range(self.model.ngeom):
            self._mj.mju_mat2Quat(out[i, 3:], self.data.geom_xmat[i])
        return out

    # -- the controller -----------------------------------------------------------------

    def _step(self) -> None:
        mj, m, d, r = self._mj, self.model, self.data, self._ref
        r.qpos[:6] = self._q_d
        mj.mj_kinematics(m, r)
        mj.mj_comPos(m, r)
        mj.mj_jacSite(m, r, self._jac[:3], self._jac[3:], self._tip)
        _control(
            self._jac,
            self._twist,
            self._w_d,
            self.params.accel_limit,
            self.params.timestep,
            self.params.task_gain,
            self.params.ik_damping**2,
            self._p_d,
            self._r_d,
            r.site_xpos[self._tip],
            r.site_xmat[self._tip],
            self._q_d,
            self._qd_d,
            self._range,
            self._kq,
            self._dq,
            d.qpos,
            d.qvel,
            d.qfrc_bias,
            self._lim,
            self._work,
            d.ctrl,
        )
        mj.mj_step(m, d)

    def _measure(self) -> None:
        """Tip displacement and the force the tool applies to its surroundings, after the
        last step (the sensor's reading is of the last step's forward pass)."""
        d = self.data
        self._mj.mj_forward(self.model, d)
        _measure(
            d.sensordata,
            self._sensor,
            d.site_xpos[self._ft],
            d.site_xmat[self._ft],
            d.site_xpos[self._tip],
            d.site_xmat[self._tip],
            d.subtree_com[self._ft_body],
            self._weight,
            self.home_p,
            self.home_r,
            self._full,
        )
        self._x = self._full[None, 0, : self.dof].copy()
        self._f = self._full[None, 1, : self.dof].copy()


@kernel
def _rot_error(a: Array, b: Array, out: Array) -> None:
    """Rotation vector (rad, world frame) of ``a · bᵀ`` (row-major 3×3 flat ``(9,)`` each):
    the rotation that takes orientation ``b`` to ``a``; written into ``out[:3]``."""
    e00 = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    e11 = a[3] * b[3] + a[4] * b[4] + a[5] * b[5]
    e22 = a[6] * b[6] + a[7] * b[7] + a[8] * b[8]
    e21 = a[6] * b[3] + a[7] * b[4] + a[8] * b[5]
    e12 = a[3] * b[6] + a[4] * b[7] + a[5] * b[8]
    e02 = a[0] * b[6] + a[1] * b[7] + a[2] * b[8]
    e20 = a[6] * b[0] + a[7] * b[1] + a[8] * b[2]
    e10 = a[3] * b[0] + a[4] * b[1] + a[5] * b[2]
    e01 = a[0] * b[3] + a[1] * b[4] + a[2] * b[5]
    c = min(max((e00 + e11 + e22 - 1.0) / 2.0, -1.0), 1.0)
    ang = math.acos(c)
    s = math.sin(ang)
    k = 0.5 if s < 1e-9 else ang / (2.0 * s)
    out[0], out[1], out[2] = k * (e21 - e12), k * (e02 - e20), k * (e10 - e01)


@kernel
def _control(
    jac: Array,
    w_cmd: Array,
    w: Array,
    a_max: float,
    h: float,
    gain: float,
    lam2: float,
    p_d: Array,
    r_d: Array,
    p_ref: Array,
    r_ref: Array,
    q_d: Array,
    qd_d: Array,
    rng: Array,
    kq: Array,
    dq: Array,
    q: Array,
    qvel: Array,
    bias: Array,
    lim: Array,
    work: Array,
    ctrl: Array,
) -> None:
    """One physics step of the low-level controller (module docstring): bring the
    reference's twist ``w`` towards the commanded ``w_cmd`` by at most ``a_max·h``, advance
    the Cartesian reference by it over ``h`` s, one damped least-squares IK step
    of the joint reference ``q_d`` (its kinematics: ``jac`` 6×nv at ``p_ref``, ``r_ref``),
    then the joint-impedance torques into ``ctrl``. ``work`` is a ``(6, 8)`` buffer."""
    dv = a_max * h
    for i in range(6):
        w[i] += min(max(w_cmd[i] - w[i], -dv), dv)
    for i in range(3):
        p_d[i] += w[i] * h
    wx, wy, wz = w[3] * h, w[4] * h, w[5] * h
    ang = math.sqrt(wx * wx + wy * wy + wz * wz)
    if ang > 0.0:  # r_d <- exp([w h]x) r_d (Rodrigues)
        kx, ky, kz = wx / ang, wy / ang, wz / ang
        s, c1 = math.sin(ang), 1.0 - math.cos(ang)
        m00, m01, m02 = 1.0 - c1 * (ky * ky + kz * kz), -s * kz + c1 * kx * ky, s * ky + c1 * kx * kz
        m10, m11, m12 = s * kz + c1 * kx * ky, 1.0 - c1 * (kx * kx + kz * kz), -s * kx + c1 * ky * kz
        m20, m21, m22 = -s * ky + c1 * kx * kz, s * kx + c1 * ky * kz, 1.0 - c1 * (kx * kx + ky * ky)
        for j in range(3):
            a0, a1, a2 = r_d[j], r_d[3 + j], r_d[6 + j]
            r_d[j] = m00 * a0 + m01 * a1 + m02 * a2
            r_d[3 + j] = m10 * a0 + m11 * a1 + m12 * a2
            r_d[6 + j] = m20 * a0 + m21 * a1 + m22 * a2
    # rhs = w + K_x e  (work[:, 6])
    for i in range(3):
        work[i, 6] = w[i] + gain * (p_d[i] - p_ref[i])
    _rot_error(r_d, r_ref, work[3:6, 7])
    for i in range(3):
        work[3 + i, 6] = w[3 + i] + gain * work[3 + i, 7]
    # A = J Jᵀ + λ² I (work[:, :6]), Cholesky in place, solve A y = rhs (y in work[:, 7])
    for i in range(6):
        for j in range(i + 1):
            acc = 0.0
            for k in range(6):
                acc += jac[i, k] * jac[j, k]
            work[i, j] = acc + (lam2 if i == j else 0.0)
    for j in range(6):
        acc = work[j, j]
        for k in range(j):
            acc -= work[j, k] * work[j, k]
        work[j, j] = math.sqrt(acc)
        for i in range(j + 1, 6):
            acc = work[i, j]
            for k in range(j):
                acc -= work[i, k] * work[j, k]
            work[i, j] = acc / work[j, j]
    for i in range(6):
        acc = work[i, 6]
        for k in range(i):
            acc -= work[i, k] * work[k, 7]
        work[i, 7] = acc / work[i, i]
    for i in range(5, -1, -1):
        acc = work[i, 7]
        for k in range(i + 1, 6):
            acc -= work[k, i] * work[k, 7]
        work[i, 7] = acc / work[i, i]
    for j in range(6):
        qdot = 0.0
        for i in range(6):
            qdot += jac[i, j] * work[i, 7]
        q_new = min(max(q_d[j] + qdot * h, rng[j, 0]), rng[j, 1])
        qd_d[j] = (q_new - q_d[j]) / h
        q_d[j] = q_new
        tau = kq[j] * (q_d[j] - q[j]) + dq[j] * (qd_d[j] - qvel[j]) + bias[j]
        ctrl[j] = min(max(tau, lim[j, 0]), lim[j, 1])


@kernel
def _measure(
    sensordata: Array,
    adr: Array,
    ft_p: Array,
    ft_r: Array,
    tip_p: Array,
    tip_r: Array,
    com: Array,
    weight: float,
    home_p: Array,
    home_r: Array,
    out: Array,
) -> None:
    """Into ``out`` ``(2, 6)``: the tip's displacement from home (m, rad) and the wrench
    the tool applies to its surroundings about the tip (N, N·m), world frame, from the
    wrist sensor's reading (force and torque on the distal bodies from the proximal
    ones, sensor frame ``ft_r``) less the weight ``weight`` (N) of the distal bodies,
    whose centre of mass is ``com``."""
    a, b = int(adr[0]), int(adr[1])
    for i in range(3):
        r0, r1, r2 = ft_r[3 * i], ft_r[3 * i + 1], ft_r[3 * i + 2]
        out[1, i] = r0 * sensordata[a] + r1 * sensordata[a + 1] + r2 * sensordata[a + 2]
        out[1, 3 + i] = r0 * sensordata[b] + r1 * sensordata[b + 1] + r2 * sensordata[b + 2]
    fx, fy, fz = out[1, 0], out[1, 1], out[1, 2]
    # torque about the tip: the sensor's moved from the sensor site (t − l × f, l = tip − site),
    # less the weight's moment about the tip ((com − tip) × (0, 0, −weight)).
    lx, ly, lz = tip_p[0] - ft_p[0], tip_p[1] - ft_p[1], tip_p[2] - ft_p[2]
    cx, cy = com[0] - tip_p[0], com[1] - tip_p[1]
    out[1, 3] += -(ly * fz - lz * fy) - cy * weight
    out[1, 4] += -(lz * fx - lx * fz) + cx * weight
    out[1, 5] -= lx * fy - ly * fx
    out[1, 2] -= weight
    for i in range(3):
        out[0, i] = tip_p[i] - home_p[i]
    _rot_error(tip_r, home_r, out[0, 3:6])
