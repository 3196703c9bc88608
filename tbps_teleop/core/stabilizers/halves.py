"""The two halves of a stabilizer as batched objects, and the registered stabilizer.

:class:`LeaderHalf` and :class:`FollowerHalf` hold a half's constants and advance
arrays of any shape ``(..., dof)`` by one tick with the compiled per-element ticks of
:mod:`tbps_teleop.core.stabilizers.kernels` (equations there). States and messages are the
named tuples of :mod:`tbps_teleop.core.stabilizers.base`.

>>> from tbps_teleop.core.stabilizers import get
>>> leader, follower = get("tbps2").make(leader_dt=1e-3, follower_dt=1.25e-3, xi=25.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tbps_teleop.core.compiler import Array
from tbps_teleop.core.messages import F2L, L2F
from tbps_teleop.core.stabilizers.base import FollowerOut, FollowerState, Law, LeaderOut, LeaderState, Options
from tbps_teleop.core.stabilizers.kernels import (
    follower_batch,
    follower_margin,
    follower_params,
    leader_batch,
    leader_params,
)


def _flat(*arrays: Array) -> tuple[tuple[int, ...], list[Array]]:
    """Broadcast ``arrays`` to one shape and flatten them (contiguous float64)."""
    b = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))
    return b[0].shape, [np.ascontiguousarray(a).reshape(-1) for a in b]


class LeaderHalf:
    """Leader half: energies at terminal T1, a passivity observer, a force PC.

    Args:
        law: The stabilizer.
        dt: Leader period ``ΔT_L``, s.
        xi: Hand excess of passivity ``ξ``, Ns/m.
        options: The stabilizer's options.
    """

    def __init__(self, law: Law, dt: float, xi: float, options: Options) -> None:
        self.law = law
        self.params = leader_params(law, float(dt), float(xi), options)
        self.dt, self.xi, self.options = float(dt), float(xi), options
        self.has_pc = law.leader_pc

    def init(self, shape: tuple[int, ...]) -> LeaderState:
        """Zero energies for arrays shaped ``shape`` (``(..., dof)``)."""
        return LeaderState(*(np.zeros(shape) for _ in LeaderState._fields))

    def step(self, s: LeaderState, v0: Array, rx: F2L, x0: Array) -> tuple[LeaderState, LeaderOut]:
        """Advance one leader tick.

        Args:
            s: State after the previous tick.
            v0: Operator velocity measured at this tick, m/s.
            rx: The held follower message.
            x0: Operator position measured at this tick, m (only forwarded in the message).
        """
        shape, flat = _flat(s.e1_in, s.e1_out, s.e_hand, s.e_lc, v0, rx.f, rx.e_ret)
        out = np.empty((8, flat[0].size))
        leader_batch(self.params, *flat, out)
        e1_in, e1_out, e_hand, e_lc, f0, f_lc, alpha, margin = (r.reshape(shape) for r in out)
        s = LeaderState(e1_in=e1_in, e1_out=e1_out, e_hand=e_hand, e_lc=e_lc)
        msg = L2F(v=np.broadcast_to(v0, shape), e_in=e1_in, e_hand=e_hand, e_lc=e_lc, x=np.broadcast_to(x0, shape))
        return s, LeaderOut(f0=f0, f_lc=f_lc, alpha=alpha, margin=margin, msg=msg)


class FollowerHalf:
    """Follower half: energies at terminal T2, a passivity observer, a velocity PC.

    Args:
        law: The stabilizer.
        dt: Follower period ``ΔT_F``, s.
        options: The stabilizer's options.
    """

    def __init__(self, law: Law, dt: float, options: Options) -> None:
        self.law = law
        self.params = follower_params(law, float(dt), options)
        self.dt, self.options = float(dt), options
        self.has_pc = law.follower_pc
        self.drift = law.drift

    def init(self, shape: tuple[int, ...]) -> FollowerState:
        """Zero energies and positions for arrays shaped ``shape`` (``(..., dof)``)."""
        return FollowerState(*(np.zeros(shape) for _ in FollowerState._fields))

    def step(self, s: FollowerState, f3: Array, rx: L2F) -> tuple[FollowerState, FollowerOut]:
        """Advance one follower tick (``f3``: environment force measured now, N)."""
        shape, flat = _flat(s.e2_out, s.e_fc, s.e_ret, s.x2, s.x3, f3, rx.v, rx.e_in, rx.e_hand, rx.e_lc, rx.x)
        out = np.empty((9, flat[0].size))
        follower_batch(self.params, *flat, out)
        e2_out, e_fc, e_ret, x2, x3, v3, v_fc, beta, margin = (r.reshape(shape) for r in out)
        s = FollowerState(e2_out=e2_out, e_fc=e_fc, e_ret=e_ret, x2=x2, x3=x3)
        msg = F2L(f=np.broadcast_to(f3, shape), e_ret=e_ret)
        return s, FollowerOut(v3=v3, v_fc=v_fc, beta=beta, margin=margin, msg=msg)

    def margin(self, s: FollowerState, rx: L2F) -> Array:
        """The follower invariant ``budget − E2out + E_Fc`` (J) without ticking; NaN
        without a PC."""
        shape, flat = _flat(s.e2_out, s.e_fc, rx.e_in, rx.e_hand, rx.e_lc)
        return np.array([follower_margin(self.params, *v) for v in zip(*flat, strict=True)]).reshape(shape)


@dataclass(frozen=True)
class Stabilizer:
    """A registered stabilizer: its law and the halves it makes.

    Attributes:
        law: The stabilizer's name, options, hooks and flags.
    """

    law: Law

    def __post_init__(self) -> None:
        self.law.check()

    @property
    def name(self) -> str:
        """Registry name (``tbps2``, ``tdpa-cf``, ...)."""
        return self.law.name

    @property
    def options(self) -> type[Options]:
        """Options dataclass accepted by both halves."""
        return self.law.options

    @property
    def summary(self) -> str:
        """One line for ``--help`` and reports."""
        return self.law.summary

    def leader(self, dt: float, xi: float, options: Options) -> LeaderHalf:
        """The leader half with period ``dt`` (s) and hand EoP ``xi`` (Ns/m)."""
        return LeaderHalf(self.law, dt, xi, self._check(options))

    def follower(self, dt: float, options: Options) -> FollowerHalf:
        """The follower half with period ``dt`` (s)."""
        return FollowerHalf(self.law, dt, self._check(options))

    def make(
        self, leader_dt: float, follower_dt: float, xi: float, options: Options | None = None
    ) -> tuple[LeaderHalf, FollowerHalf]:
        """Both halves with the given periods (s) and hand EoP ``xi`` (Ns/m)."""
        opts = options if options is not None else self.options()
        return self.leader(leader_dt, xi, opts), self.follower(follower_dt, opts)

    def _check(self, options: Options) -> Options:
        if not isinstance(options, self.options):
            raise TypeError(f"{self.name} takes {self.options.__name__}, got {type(options).__name__}")
        return options
