"""``tdpa``: classic two-port TDPA for time-varying delay.

Source: J.-H. Ryu, J. Artigas, C. Preusche, "A passive bilateral control scheme for
a teleoperator with time-varying communication delay", Mechatronics 20(7), 2010;
and Ryu, Kwon, Hannaford, "Stable teleoperation with time-domain passivity control",
IEEE T-RA 20(2), 2004.

Leader (force PC), per DoF, each ΔT_L::

    η_L = E_ret(k−K2) − E1out(k) + E_Lc(k−1)
    η_L < 0 and |v0| > ε:  α = −η_L/(ΔT_L v0²),  E_Lc += −η_L,  f0 = f1 + α v0

Follower (velocity PC), each ΔT_F::

    η_F = E1in(k−K1) − E2out(k) + E_Fc(k−1)
    η_F < 0 and |f3| > ε:  β = −η_F/(ΔT_F f3²),  E_Fc += −η_F,  v3 = v2 − β f3

``E_ret(k−K2)`` and ``E1in(k−K1)`` are the cumulative values in the freshest packet
received, whatever the delay ``K1, K2`` (in ticks) was. Readings chosen here:

* The paper prints the leader observer with ``E_Fc^out(k−K2)``; it is read as the
  energy the follower side returns into the channel, ``E_ret = ΔT_F Σ max(−f3 v3, 0)``
  (Ryu 2010's ``E_in`` at the follower port), which keeps the channel passive.
* No drift compensation: the velocity lost to the PC accumulates as drift.
"""

from __future__ import annotations

from tbps_teleop.core.compiler import kernel
from tbps_teleop.core.stabilizers.base import Law, Options


@kernel
def observe(e1_in: float, e1_out: float, e_hand: float, e_lc: float, e_ret_rx: float) -> float:
    """Channel passivity at the leader: ``η_L = E_ret(k−K2) − E1out + E_Lc(k−1)``, J."""
    return e_ret_rx - e1_out + e_lc


@kernel
def budget(e_in: float, e_hand: float, e_lc: float) -> float:
    """``E1in(k−K1)``, J: the energy the operator put into the channel."""
    return e_in


LAW = Law("tdpa", Options, "classic two-port TDPA (Ryu 2010)", observe=observe, budget=budget)
