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
model, :mod:`teleop.models`) and :class:`SimulatedRobot` (robot + environment) are the
defaults; ``leader.device`` / ``follower.device`` in the configuration choose a driver
process instead (the Zenoh device protocol, ``docs/devices.md``).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from teleop.models import Environment, OperatorParams, operator_init, operator_step, robot_init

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


class SimulatedHand:
    """The operator's hand on a haptic device (:func:`teleop.models.operator_step`):
    mass–damper–spring driven by the exogenous force f* and the rendered force f0,
    semi-implicit Euler with period ``dt``."""

    def __init__(self, params: OperatorParams, shape: tuple[int, int], dt: float) -> None:
        self.params, self.dt = params, dt
        self.state = operator_init(shape)

    @property
    def x(self) -> Array:
        """Hand position now, m."""
        return self.state.x

    def read(self) -> tuple[Array, Array]:
        return self.state.x, self.state.v

    def render(self, f0: Array, f_star: Array) -> Array:
        self.state = operator_step(self.params, self.state, f_star, f0, self.dt)
        return self.state.x


class SimulatedRobot:
    """The follower robot (a velocity-controlled point, :func:`teleop.models.robot_init`)
    in one environment per trial."""

    def __init__(self, env: Environment, shape: tuple[int, int], dt: float) -> None:
        self.env, self.dt = env, dt
        self.state = robot_init(shape)

    def read(self) -> tuple[Array, Array]:
        return self.state.x, self.env.force(self.state, self.dt)

    def command(self, v3: Array) -> Array:
        self.state = self.env.step(self.state, v3, self.dt)
        return self.state.x
