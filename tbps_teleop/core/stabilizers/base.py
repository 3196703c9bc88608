"""Energy bookkeeping shared by every stabilizer: the states and options of
the two halves and a stabilizer's law (:class:`Law`). The messages are
:mod:`tbps_teleop.core.messages`, the compiled-kernel decorator
:mod:`tbps_teleop.core.compiler`.

A stabilizer is two pure halves with no I/O and no clock
(:mod:`tbps_teleop.core.stabilizers.halves` runs them, :mod:`tbps_teleop.core.stabilizers.kernels` holds
their compiled ticks):

* the leader half runs at the leader period ``ΔT_L``. Each tick it takes the measured
  operator velocity ``v0`` and the latest follower message (:class:`F2L`) and returns
  the force to render ``f0`` plus the message to send (:class:`L2F`).
* the follower half runs at the follower period ``ΔT_F``. Each tick it takes the
  measured environment force ``f3`` and the latest leader message (:class:`L2F`) and
  returns the velocity to command ``v3`` plus the message to send (:class:`F2L`).

Every array has the degrees of freedom on its last axis and any number of leading
(batch) axes, so one call can advance many trials at once. All quantities are per
degree of freedom (element-wise), in SI units.

Sign conventions (paper Fig. 2 terminals):

* ``p1 = f1·v1 > 0``: the operator pushes energy into the channel (leader side).
* ``p2 = f3·v2 > 0``: energy leaves the channel towards the robot (follower side).
* ``f0 = f1 + α·v0`` with ``α ≥ 0``: the leader PC only adds damping.
* ``v3 = v2 − v_Fc``: the follower PC only removes velocity, except for drift
  compensation (``v_Fc = −c/ΔT_F``), whose energy is paid from the follower margin.
* ``Δx = x2 − x3 > 0``: the follower lags the desired position.

Every energy sent across the network is cumulative and non-decreasing, so a late,
lost, duplicated or reordered packet can only make the receiver more conservative.

A stabilizer module writes its three hooks as :data:`kernel` functions of scalars
(the observer, the budget, the dissipation law) and declares them in a :class:`Law`.
They are compiled once (numba, cached on disk) and called per element by the one
tick of each half, which the live nodes call once per tick and the simulator inside
its compiled event loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numba

from tbps_teleop.core.compiler import Array, kernel
from tbps_teleop.core.messages import F2L, L2F


class LeaderState(NamedTuple):
    """Cumulative energies owned by the leader half, J, shaped ``(..., dof)``."""

    e1_in: Array
    e1_out: Array
    e_hand: Array
    e_lc: Array


class LeaderOut(NamedTuple):
    """What one leader tick produces.

    Attributes:
        f0: Force to render to the operator, N.
        f_lc: Force added by the PC, ``α·v0``, N.
        alpha: PC damping ``α ≥ 0``, Ns/m.
        margin: The stabilizer's leader invariant after this tick, J (NaN if none).
        msg: The message to publish to the follower.
    """

    f0: Array
    f_lc: Array
    alpha: Array
    margin: Array
    msg: L2F


class FollowerState(NamedTuple):
    """State owned by the follower half, shaped ``(..., dof)``.

    Attributes:
        e2_out: ``ΔT_F Σ max(f3·v2, 0)``, J.
        e_fc: Net energy absorbed by the follower PC, ``ΔT_F Σ f3·v_Fc``, J.
        e_ret: ``ΔT_F Σ max(−f3·v3, 0)``, J.
        x2: Desired follower position ``ΔT_F Σ v2``, m.
        x3: Actual follower position ``ΔT_F Σ v3``, m.
    """

    e2_out: Array
    e_fc: Array
    e_ret: Array
    x2: Array
    x3: Array


class FollowerOut(NamedTuple):
    """What one follower tick produces.

    Attributes:
        v3: Velocity to command to the robot, m/s.
        v_fc: Velocity removed by the PC (negative when drift compensation adds), m/s.
        beta: ``v_Fc / f3`` where ``|f3| > ε``, else 0, m/(N·s).
        margin: The stabilizer's follower invariant after this tick, J (NaN if none).
        msg: The message to publish to the leader.
    """

    v3: Array
    v_fc: Array
    beta: Array
    margin: Array
    msg: F2L


@dataclass(frozen=True)
class Options:
    """Options every stabilizer accepts.

    Attributes:
        eps_v: Leader PC acts only where ``|v0| > eps_v`` (m/s); below it the
            (rounding-sized) deficit is carried to the next tick.
        eps_f: Follower PC acts only where ``|f3| > eps_f`` (N); likewise carried.
        f_max: Device force limit, N: the rendered ``f0`` is clipped to ``±f_max``
            per axis (``inf``: none).
        v_max: Robot velocity limit, m/s: the commanded ``v3`` is clipped to ``±v_max``
            per axis (``inf``: none).

    A limit is a saturation of the device, accounted as such: the PC energies count what
    was actually rendered or commanded (``E_Lc += ΔT_L·(f0_sat − f1)·v0``,
    ``E_Fc += ΔT_F·f3·(v2 − v3_sat)``), so the reported margin is the true port's and a
    saturation that keeps the PC from dissipating shows as a negative margin, which the
    PC then works off on the following ticks.
    """

    eps_v: float = 1e-9
    eps_f: float = 1e-9
    f_max: float = math.inf
    v_max: float = math.inf

    def law_params(self, side: str) -> tuple[float, float, float]:
        """Extra parameters of the dissipation law on ``side`` (``leader`` or
        ``follower``), passed to it as ``(p0, p1, p2)``; none by default."""
        return (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("eps_v", "eps_f"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("f_max", "v_max"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class DriftOptions(Options):
    """Options of stabilizers that compensate position drift.

    Attributes:
        drift_tau: Drift time constant ``τ``, s. Each tick corrects
            ``c = Δx·min(1, ΔT_F/τ)``; ``τ ≤ ΔT_F`` is the paper's one-step law.
        drift_v_max: Cap on the correction velocity ``|c|/ΔT_F``, m/s.
        drift_ref: What the follower is pulled to. ``velocity`` (the paper): the
            integral of the received velocities, ``Δx = x2 − x3``. ``position``
            (Artigas et al. 2010): the leader position the packet in use carries,
            ``Δx = x0,rx − x3``, so velocity integrated on a delay-warped clock, loss
            and start-up offsets are corrected too. Both are energy-limited alike.
    """

    drift_tau: float = 0.01
    drift_v_max: float = 2.0
    drift_ref: str = "velocity"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.drift_ref not in ("velocity", "position"):
            raise ValueError(f"drift_ref must be velocity or position, got {self.drift_ref!r}")
        if not self.drift_tau >= 0:
            raise ValueError(f"drift_tau must be >= 0 s, got {self.drift_tau!r}")
        if not self.drift_v_max > 0:
            raise ValueError(f"drift_v_max must be > 0 m/s, got {self.drift_v_max!r}")


@kernel
def maximum(a: float, b: float) -> float:
    """``numpy.maximum`` of two scalars: NaN if either is NaN."""
    return a if (a >= b or a != a) else b


@kernel
def minimum(a: float, b: float) -> float:
    """``numpy.minimum`` of two scalars: NaN if either is NaN."""
    return a if (a <= b or a != a) else b


@kernel
def exact_dissipation(
    eta: float, y: float, outflow: float, dt: float, eps: float, p0: float, p1: float, p2: float
) -> float:
    """Energy the PC dissipates this tick, J: exactly the deficit ``max(−η, 0)`` where
    the flow it acts through is not rounding-sized, ``|y| > eps``; else 0 (the deficit
    is carried to the next tick).

    Args:
        eta: Observed energy after this tick's flows, J.
        y: Flow the PC acts through: ``v0`` (m/s) on the leader, ``f3`` (N) on the follower.
        outflow: This tick's energy out of the channel at this port, J (unused here).
        dt: Period of this side, s.
        eps: Threshold on ``|y|``.
        p0, p1, p2: Law parameters (:meth:`Options.law_params`; unused here).
    """
    return maximum(-eta, 0.0) if abs(y) > eps else 0.0


@kernel
def no_observer(e1_in: float, e1_out: float, e_hand: float, e_lc: float, e_ret_rx: float) -> float:
    """The observer of a half without a PC: NaN (never called)."""
    return math.nan


@kernel
def no_budget(e_in: float, e_hand: float, e_lc: float) -> float:
    """The budget of a half without a PC: NaN (never called)."""
    return math.nan


@dataclass(frozen=True)
class Law:
    """A stabilizer: its name, options and the three hooks its halves call.

    Attributes:
        name: Registry name (``tbps2``, ``tdpa-cf``, ...).
        options: Options dataclass accepted by both halves.
        summary: One line for ``--help`` and reports.
        observe: Leader passivity observer ``η_L(E1in, E1out, Ê_hand, E_Lc(k−1),
            E_ret(k−K2))``, J, of this tick's energies (a :data:`kernel` of scalars).
        budget: Follower energy budget ``(E1in, Ê_hand, E_Lc)(k−K1) ↦ J`` from the
            received cumulative energies.
        dissipation: ``(η, y, outflow, ΔT, ε, p0, p1, p2) ↦ d``, J, the energy the PC
            dissipates this tick, ``d ≥ −η`` where ``|y| > ε``; the same law on both
            sides (:func:`exact_dissipation` by default).
        leader_pc: False for stabilizers with no leader PC (``f0 = f1``, margin NaN).
        follower_pc: False for stabilizers with no follower PC (``v3 = v2``, margin NaN).
        drift: True for stabilizers that spend their follower margin on drift
            compensation.
    """

    name: str
    options: type[Options]
    summary: str
    observe: Callable[..., float] = no_observer
    budget: Callable[..., float] = no_budget
    dissipation: Callable[..., float] = exact_dissipation
    leader_pc: bool = True
    follower_pc: bool = True
    drift: bool = False

    def check(self) -> None:
        """Raise ``TypeError`` if a hook is not compiled, ``ValueError`` if a half with a PC
        has no observer or budget."""
        for name in ("observe", "budget", "dissipation"):
            if not isinstance(getattr(self, name), numba.core.registry.CPUDispatcher):
                raise TypeError(f"{self.name}: {name} must be a tbps_teleop.core.stabilizers.base.kernel function")
        if self.leader_pc and self.observe is no_observer:
            raise ValueError(f"{self.name}: a leader PC needs an observer")
        if self.follower_pc and self.budget is no_budget:
            raise ValueError(f"{self.name}: a follower PC needs a budget")
