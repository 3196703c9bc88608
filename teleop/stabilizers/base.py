"""Energy bookkeeping shared by every stabilizer half.

A stabilizer is two pure halves with no I/O and no clock:

* :class:`LeaderHalf` runs at the leader period ``ΔT_L``. Each tick it takes the
  measured operator velocity ``v0`` and the latest follower message (:class:`F2L`)
  and returns the force to render ``f0`` plus the message to send (:class:`L2F`).
* :class:`FollowerHalf` runs at the follower period ``ΔT_F``. Each tick it takes the
  measured environment force ``f3`` and the latest leader message (:class:`L2F`)
  and returns the velocity to command ``v3`` plus the message to send (:class:`F2L`).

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
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class L2F(NamedTuple):
    """Leader → follower payload (each field shaped ``(..., dof)``).

    Attributes:
        v: Transmitted velocity ``v1 = v0``, m/s.
        e_in: Cumulative ``E1in``, energy the operator pushed into the channel, J.
        e_hand: Cumulative hand margin ``Ê_hand = ΔT_L Σ ξ v0²``, J.
        e_lc: Cumulative energy dissipated by the leader PC ``E_Lc``, J.
        x: Leader (operator hand) position ``x0`` measured at the tick, m: the true
            reference of the follower (tracking error, ``drift_ref = position``).
    """

    v: Array
    e_in: Array
    e_hand: Array
    e_lc: Array
    x: Array


class F2L(NamedTuple):
    """Follower → leader payload (each field shaped ``(..., dof)``).

    Attributes:
        f: Transmitted force ``f2 = f3``, N.
        e_ret: Cumulative ``E_ret = ΔT_F Σ max(−f3·v3, 0)``, energy the follower side
            returned into the channel, J.
    """

    f: Array
    e_ret: Array


def zeros_l2f(shape: tuple[int, ...]) -> L2F:
    """An all-zero leader message: what a follower holds before the first packet."""
    return L2F(*(np.zeros(shape) for _ in L2F._fields))


def zeros_f2l(shape: tuple[int, ...]) -> F2L:
    """An all-zero follower message: what a leader holds before the first packet."""
    return F2L(*(np.zeros(shape) for _ in F2L._fields))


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


class LeaderHalf:
    """Leader half: energies at terminal T1, a passivity observer, a force PC.

    Each tick (``ΔT_L = dt``), with ``p1 = f1·v0`` and ``f1`` the held received force::

        E1in  += ΔT_L·max(p1, 0)        E1out += ΔT_L·max(−p1, 0)
        Ê_hand += ΔT_L·ξ·v0²
        η_L = observe(...)               # uses E_Lc(k−1); subclass-defined
        d   = dissipation(η_L, v0)       # ≥ −η_L where |v0| > ε
        α   = d / (ΔT_L·v0²),  f0 = f1 + α·v0,  E_Lc += d

    so the leader invariant ``η_L + d ≥ 0`` holds after every tick. Subclasses set
    :meth:`observe` (and may override :meth:`dissipation`).
    """

    #: False for stabilizers with no leader PC (``f0 = f1``, margin NaN).
    has_pc: ClassVar[bool] = True

    def __init__(self, dt: float, xi: float, options: Options) -> None:
        if not dt > 0:
            raise ValueError(f"leader period must be > 0 s, got {dt!r}")
        if not xi >= 0:
            raise ValueError(f"xi must be >= 0 Ns/m, got {xi!r}")
        self.dt = float(dt)
        self.xi = float(xi)
        self.options = options

    def init(self, shape: tuple[int, ...]) -> LeaderState:
        """Zero energies for arrays shaped ``shape`` (``(..., dof)``)."""
        return LeaderState(*(np.zeros(shape) for _ in LeaderState._fields))

    def observe(self, s: LeaderState, rx: F2L) -> Array:
        """PO value η_L (J) from this tick's energies and ``E_Lc(k−1) = s.e_lc``."""
        raise NotImplementedError

    def dissipation(self, eta: Array, v0: Array, outflow: Array) -> Array:
        """Energy the PC dissipates this tick, J: exactly ``−η_L`` where negative.

        ``outflow = ΔT_L·max(−p1, 0)`` is this tick's energy out of the channel (J),
        available to laws that dissipate earlier than required (``tdpa-cf``).
        """
        return np.where(np.abs(v0) > self.options.eps_v, np.maximum(-eta, 0.0), 0.0)

    def step(self, s: LeaderState, v0: Array, rx: F2L, x0: Array) -> tuple[LeaderState, LeaderOut]:
        """Advance one leader tick; see the class docstring for the equations.

        Args:
            s: State after the previous tick.
            v0: Operator velocity measured at this tick, m/s.
            rx: The held follower message.
            x0: Operator position measured at this tick, m (only forwarded in the message).
        """
        dt = self.dt
        f1 = rx.f
        p1 = f1 * v0
        p_in = np.maximum(p1, 0.0)
        outflow = p_in - p1  # = max(−p1, 0)
        outflow *= dt
        vv = v0 * v0
        s = LeaderState(
            e1_in=s.e1_in + dt * p_in,
            e1_out=s.e1_out + outflow,
            e_hand=s.e_hand + (dt * self.xi) * vv,
            e_lc=s.e_lc,
        )
        if self.has_pc:
            eta = self.observe(s, rx)
            d = self.dissipation(eta, v0, outflow)
            alpha = np.divide(d, dt * vv, out=np.zeros_like(d), where=d > 0)
            f_lc = alpha * v0
            f0 = f1 + f_lc
            f_max = self.options.f_max
            if f_max < math.inf and (np.abs(f0) > f_max).any():  # device saturation: count what is rendered
                f0 = np.clip(f0, -f_max, f_max)
                d = dt * (f0 - f1) * v0
                f_lc = f0 - f1
            margin = eta + d
            s = s._replace(e_lc=s.e_lc + d)
        else:
            alpha = f_lc = np.zeros_like(v0)
            margin = np.full_like(v0, np.nan)
            f0 = f1
            if self.options.f_max < math.inf:
                f0 = np.clip(f0, -self.options.f_max, self.options.f_max)
        msg = L2F(v=v0, e_in=s.e1_in, e_hand=s.e_hand, e_lc=s.e_lc, x=x0)
        return s, LeaderOut(f0=f0, f_lc=f_lc, alpha=alpha, margin=margin, msg=msg)


class FollowerHalf:
    """Follower half: energies at terminal T2, a passivity observer, a velocity PC.

    Each tick (``ΔT_F = dt``), with ``v2`` the held received velocity and the
    tentative ``p2 = f3·v2``::

        E2out += ΔT_F·max(p2, 0)
        η_F = budget(received) − E2out + E_Fc(k−1)
        d   = dissipation(η_F, f3)             # ≥ −η_F where |f3| > ε
        v_Fc = d / (ΔT_F·f3),  E_Fc += d
        if drift compensation and η_F ≥ 0:      # c: wanted position correction, m
            c = clip(Δx·min(1, ΔT_F/τ), ±v_max·ΔT_F)
            if f3·c > 0:  |c| ≤ η_F/|f3|        # costs energy: paid from the margin
            v_Fc −= c/ΔT_F,  E_Fc −= f3·c      # f3·c ≤ 0 dissipates: free
        v3 = v2 − v_Fc,  x2 += ΔT_F·v2,  x3 += ΔT_F·v3
        E_ret += ΔT_F·max(−f3·v3, 0)

    With ``drift_ref = position`` the desired position is re-anchored to the received
    leader position every tick, ``x2 := x0,rx`` before ``x2 += ΔT_F·v2``, so
    ``Δx = x0,rx − x3`` (the true tracking error at the tick's start).

    so the follower invariant ``budget − E2out + E_Fc ≥ 0`` holds after every tick.
    The correction is computed with ``v_Fc``, never by dividing by ``f3``: in free
    space (``f3 = 0``) it is free. Subclasses set :meth:`budget` and ``drift``.
    """

    #: False for stabilizers with no follower PC (``v3 = v2``, margin NaN).
    has_pc: ClassVar[bool] = True
    #: True for stabilizers that spend their margin on drift compensation.
    drift: ClassVar[bool] = False

    def __init__(self, dt: float, options: Options) -> None:
        if not dt > 0:
            raise ValueError(f"follower period must be > 0 s, got {dt!r}")
        self.dt = float(dt)
        self.options = options

    def init(self, shape: tuple[int, ...]) -> FollowerState:
        """Zero energies and positions for arrays shaped ``shape`` (``(..., dof)``)."""
        return FollowerState(*(np.zeros(shape) for _ in FollowerState._fields))

    def budget(self, rx: L2F) -> Array:
        """Received energy budget of the follower PO, J (subclass-defined)."""
        raise NotImplementedError

    def dissipation(self, eta: Array, f3: Array, outflow: Array) -> Array:
        """Energy the PC dissipates this tick, J: exactly ``−η_F`` where negative.

        ``outflow = ΔT_F·max(p2, 0)`` is this tick's energy out of the channel (J).
        """
        return np.where(np.abs(f3) > self.options.eps_f, np.maximum(-eta, 0.0), 0.0)

    def correction(self, dx: Array) -> Array:
        """Wanted drift correction ``c`` for drift ``dx`` (m), before the energy limit:
        ``clip(Δx·min(1, ΔT_F/τ), ±v_max·ΔT_F)``."""
        gain, cap = self._drift_law
        return np.minimum(np.maximum(dx * gain, -cap), cap)

    @functools.cached_property
    def _drift_law(self) -> tuple[float, float]:
        opts = self.options
        assert isinstance(opts, DriftOptions)
        gain = 1.0 if opts.drift_tau <= self.dt else self.dt / opts.drift_tau
        return gain, opts.drift_v_max * self.dt

    @functools.cached_property
    def position_ref(self) -> bool:
        """True if drift is measured against the received leader position."""
        return self.drift and getattr(self.options, "drift_ref", "velocity") == "position"

    def step(self, s: FollowerState, f3: Array, rx: L2F) -> tuple[FollowerState, FollowerOut]:
        """Advance one follower tick; see the class docstring for the equations."""
        dt = self.dt
        v2 = rx.v
        outflow = f3 * v2
        np.maximum(outflow, 0.0, out=outflow)
        outflow *= dt
        e2_out = s.e2_out + outflow
        e_fc = s.e_fc
        if self.has_pc:
            budget = self.budget(rx)
            eta = budget - e2_out
            eta += e_fc
            d = self.dissipation(eta, f3, outflow)
            v_fc = np.divide(d, dt * f3, out=np.zeros_like(d), where=d > 0)
            e_fc = e_fc + d
            if self.drift:
                c = self.correction((rx.x if self.position_ref else s.x2) - s.x3)
                # |c| ≤ (η_F + d)/|f3| where the correction costs energy (f3·c > 0);
                # (η_F + d) ≥ 0 wherever the PC could act. Applied only where η_F ≥ 0.
                cost = f3 * c
                headroom = np.maximum(eta + d, 0.0)
                keep = eta >= 0
                over = (cost > headroom) & keep
                if over.any():  # shrink the costly correction to what the margin pays
                    c = np.where(over, c * (headroom / np.where(over, cost, 1.0)), c)
                    cost = f3 * c
                if not keep.all():
                    c = np.where(keep, c, 0.0)
                    cost = np.where(keep, cost, 0.0)
                v_fc = v_fc - c / dt
                e_fc = e_fc - cost
            v_max = self.options.v_max
            if v_max < math.inf and (np.abs(v2 - v_fc) > v_max).any():  # robot saturation
                v3_sat = np.clip(v2 - v_fc, -v_max, v_max)
                e_fc = e_fc + dt * f3 * (v2 - v_fc - v3_sat)  # E_Fc counts the velocity removed
                v_fc = v2 - v3_sat
            margin = budget - e2_out
            margin += e_fc
        else:
            v_fc = np.zeros_like(v2)
            margin = np.full_like(v2, np.nan)
            if self.options.v_max < math.inf:
                v_fc = v2 - np.clip(v2, -self.options.v_max, self.options.v_max)
        v3 = v2 - v_fc
        p_ret = f3 * v3
        np.minimum(p_ret, 0.0, out=p_ret)
        s = FollowerState(
            e2_out=e2_out,
            e_fc=e_fc,
            e_ret=s.e_ret - dt * p_ret,
            x2=(rx.x if self.position_ref else s.x2) + dt * v2,
            x3=s.x3 + dt * v3,
        )
        af3 = np.abs(f3)
        beta = np.divide(v_fc, f3, out=np.zeros_like(v_fc), where=af3 > self.options.eps_f)
        msg = F2L(f=f3, e_ret=s.e_ret)
        return s, FollowerOut(v3=v3, v_fc=v_fc, beta=beta, margin=margin, msg=msg)


@dataclass(frozen=True)
class Stabilizer:
    """A registered stabilizer: its two halves and its options type.

    Attributes:
        name: Registry name (``tbps2``, ``tdpa-cf``, ...).
        leader: Leader half class.
        follower: Follower half class.
        options: Options dataclass accepted by both halves.
        summary: One line for ``--help`` and reports.
    """

    name: str
    leader: type[LeaderHalf]
    follower: type[FollowerHalf]
    options: type[Options]
    summary: str

    def make(
        self, leader_dt: float, follower_dt: float, xi: float, options: Options | None = None
    ) -> tuple[LeaderHalf, FollowerHalf]:
        """Instantiate both halves with the given periods (s) and hand EoP ``xi`` (Ns/m)."""
        opts = options if options is not None else self.options()
        if not isinstance(opts, self.options):
            raise TypeError(f"{self.name} takes {self.options.__name__}, got {type(opts).__name__}")
        return self.leader(leader_dt, xi, opts), self.follower(follower_dt, opts)
