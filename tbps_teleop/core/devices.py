"""The devices at each end, as the nodes see them every tick; the simulated ones.

Leader (:class:`LeaderDevice`): the haptic device the operator holds. Each tick the
node reads the handle's position x0 (m) and velocity v0 (m/s), runs the leader half,
and renders the force f0 (N, positive along +x; the force the device applies to the
hand). Follower (:class:`FollowerDevice`): the robot in its environment. Each tick
the node reads the robot's position (m) and the measured environment force f3 (N, the
force the environment applies to the robot), runs the follower half, and commands the
velocity v3 (m/s).

All arrays are ``(batch, dof)``; the simulator runs batches of trials through the same
nodes as the live processes run one. :class:`SimulatedHand` (operator hand + device
model, :mod:`tbps_teleop.core.models`) and :class:`SimulatedRobot` (robot + environment) are the
defaults; ``leader.device`` / ``follower.device`` in the configuration choose a driver
process instead (the Zenoh device protocol, ``docs/devices.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from tbps_teleop.core.models import (
    Environment,
    OperatorParams,
    OperatorState,
    RobotState,
    env_force_batch,
    env_step_batch,
    hand_batch,
)

Array = np.ndarray


class LeaderDevice(Protocol):
    """A haptic device: position and velocity in, force out, every tick."""

    def read(self) -> tuple[Array, Array]:
        """The handle's position (m) and velocity (m/s) at this tick, ``(batch, dof)`` each."""
        ...

    def render(self, f0: Array, f_star: Array) -> Array:
        """Render ``f0`` (N) for the coming tick; ``f_star`` is the exogenous operator
        force of a scripted run (N; a real device ignores it). Returns the handle's
        position after the tick as far as known (m; a real device: the last read)."""
        ...


class FollowerDevice(Protocol):
    """A robot in its environment: velocity in, position and force out, every tick."""

    def read(self) -> tuple[Array, Array]:
        """The robot's position (m) and the measured environment force f3 (N) at this
        tick, ``(batch, dof)`` each."""
        ...

    def command(self, v3: Array) -> Array:
        """Command velocity ``v3`` (m/s) for the coming tick; returns the robot's position
        after it as far as known (m)."""
        ...


@dataclass(frozen=True)
class HapticDevice:
    """What a leader device can do, as its datasheet gives it.

    Attributes:
        peak_force: Largest force it renders, N (the rendered ``f0`` saturates there:
            ``stabilizer.options.f_max`` becomes the smaller of the two).
        continuous_force: Force it sustains indefinitely, N (reported, not enforced).
        reach: Half the workspace along each axis, m: the handle stops at ``±reach``
            from the workspace centre (mechanical end stops).
        max_velocity: Fastest handle motion it tracks, m/s (reported, not enforced).
    """

    peak_force: float
    continuous_force: float
    reach: float
    max_velocity: float


#: Leader device presets (``leader.device.preset``): ``point``, the paper's ideal device
#: (no limits); ``touch``, a 3D Systems Touch (3.3 N peak, 0.88 N continuous, a
#: 160 × 120 × 70 mm workspace: ±35 mm along its narrowest axis, taken on every axis);
#: ``sigma7``, a Force Dimension sigma.7 (20 N, a ∅190 × 130 mm workspace: ±65 mm).
DEVICE_PRESETS: dict[str, HapticDevice] = {
    "point": HapticDevice(math.inf, math.inf, math.inf, math.inf),
    "touch": HapticDevice(3.3, 0.88, 0.035, 1.0),
    "sigma7": HapticDevice(20.0, 20.0, 0.065, 2.0),
}


class SimulatedHand:
    """The operator's hand on a haptic device (:func:`tbps_teleop.core.models.hand_element`):
    mass–damper–spring driven by the exogenous force f* and the rendered force f0,
    semi-implicit Euler with period ``dt``, stopped at the device's end stops ``±reach``
    (m; :func:`tbps_teleop.core.models.end_stop`).

    Attributes:
        buffer: ``(2, batch·dof)``: position (m), velocity (m/s) now, updated in place by
            :meth:`render` (a compiled tick may step it directly).
        constants: ``(4,)``: mass (kg), damping (N·s/m), stiffness (N/m), reach (m).
    """

    def __init__(self, params: OperatorParams, shape: tuple[int, int], dt: float, reach: float = math.inf) -> None:
        self.params, self.dt, self.shape, self.reach = params, float(dt), shape, float(reach)
        self.buffer = np.zeros((2, shape[0] * shape[1]))
        self.constants = np.array([params.mass, params.damping, params.stiffness, self.reach])

    def warm_up(self) -> None:
        """Load (or compile) the hand's kernel now, on no element (before a live loop starts)."""
        e, p = np.zeros(0), self.params
        hand_batch(p.mass, p.damping, p.stiffness, e, e, e, e, self.dt, self.reach, np.zeros((2, 0)))

    @property
    def state(self) -> OperatorState:
        """Hand position (m) and velocity (m/s) now (copies)."""
        x, v = self.read()
        return OperatorState(x, v)

    @property
    def x(self) -> Array:
        """Hand position now, m (a copy)."""
        return self.buffer[0].reshape(self.shape).copy()

    def read(self) -> tuple[Array, Array]:
        return self.buffer[0].reshape(self.shape).copy(), self.buffer[1].reshape(self.shape).copy()

    def render(self, f0: Array, f_star: Array) -> Array:
        p, s = self.params, self.buffer  # stepped in place: each element is read before it is written
        hand_batch(
            p.mass,
            p.damping,
            p.stiffness,
            s[0],
            s[1],
            _flat(f_star, self.shape),
            _flat(f0, self.shape),
            self.dt,
            self.reach,
            s,
        )
        return s[0].reshape(self.shape).copy()


class SimulatedRobot:
    """The follower robot (a velocity-controlled point, :func:`tbps_teleop.core.models.env_step`)
    in one environment per trial (:func:`tbps_teleop.core.models.env_force`).

    Attributes:
        buffer: ``(4, batch·dof)``: the robot state now (:class:`tbps_teleop.core.models.RobotState`
            order: m, m/s, m/s, m), updated in place by :meth:`command` (a compiled tick may
            step it directly).
        constants: ``(4, batch·dof)``: the environment's stiffness (N/m), damping (N·s/m),
            mass (kg) and position (m) per element.
    """

    def __init__(self, env: Environment, shape: tuple[int, int], dt: float) -> None:
        self.env, self.dt, self.shape = env, float(dt), shape
        self.constants = np.ascontiguousarray(env.params(shape).reshape(4, -1))
        self.buffer = np.zeros((4, shape[0] * shape[1]))

    def warm_up(self) -> None:
        """Load (or compile) the robot's kernels now, on no element (before a live loop starts)."""
        e = np.zeros((4, 0))
        env_force_batch(self.env.code, e, e, self.dt, np.zeros(0))
        env_step_batch(self.env.code, self.env.yield_tau, e, np.zeros(0), self.dt, np.zeros((4, 0)))

    @property
    def state(self) -> RobotState:
        """Robot position, velocity, previous velocity and environment anchor now (copies)."""
        return RobotState(*(a.reshape(self.shape).copy() for a in self.buffer))

    def read(self) -> tuple[Array, Array]:
        f3 = np.empty(self.buffer.shape[1])
        env_force_batch(self.env.code, self.constants, self.buffer, self.dt, f3)
        return self.buffer[0].reshape(self.shape).copy(), f3.reshape(self.shape)

    def command(self, v3: Array) -> Array:
        s = self.buffer  # stepped in place: each element is read before it is written
        env_step_batch(self.env.code, self.env.yield_tau, s, _flat(v3, self.shape), self.dt, s)
        return s[0].reshape(self.shape).copy()


def _flat(a: Array, shape: tuple[int, int]) -> Array:
    """``a`` as a contiguous flat float64 array of ``shape``'s size (broadcast if needed)."""
    a = np.asarray(a, dtype=np.float64)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    return np.ascontiguousarray(a).reshape(-1)
