"""The two messages the halves exchange, ``L2F`` (leader → follower) and ``F2L``
(follower → leader): the only state that crosses the network.

Every energy in them is cumulative and non-decreasing, so a late, lost, duplicated or
reordered packet can only make the receiver more conservative.
:mod:`tbps_teleop.runtime.wire` encodes them; the stabilizer halves
(:mod:`tbps_teleop.core.stabilizers`) produce and consume them.
"""

from __future__ import annotations

from typing import NamedTuple

from tbps_teleop.core.compiler import Array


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
