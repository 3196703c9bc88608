"""``tdpa-eng``: TDPA with position synchronisation by energy injection.

Source: the paper's [tdpa-eng] baseline; the mechanism follows the energy
reflection/injection idea of M. Panzirsch, J.-H. Ryu, M. Ferre, "Reducing the
conservatism of the time domain passivity approach through consideration of energy
reflection in delayed coupled network systems", Mechatronics 58, 2019: energy that
the leader PC dissipated is sent to the follower and may be injected there.

Leader: classic channel-passivity observer and PC (:mod:`tbps_teleop.core.stabilizers.tdpa`)::

    η_L = E_ret(k−K2) − E1out(k) + E_Lc(k−1)

Follower: the budget also holds the leader PC's dissipated energy, and the positive
margin is spent on drift compensation::

    η_F = E1in(k−K1) + E_Lc(k−K1) − E2out(k) + E_Fc(k−1)
    η_F ≥ 0:  c = clip(Δx·min(1, ΔT_F/τ), ±v_max·ΔT_F),  f3·c ≤ η_F,  E_Fc −= f3·c

Readings chosen here: ``E_Lc`` travels in the leader packet as a cumulative,
non-decreasing energy, exactly like ``E1in``; the drift law is the same as TBPS²'s
so that the comparison isolates the budget.
"""

from __future__ import annotations

from tbps_teleop.core.compiler import kernel
from tbps_teleop.core.stabilizers import tdpa
from tbps_teleop.core.stabilizers.base import DriftOptions, Law


@kernel
def budget(e_in: float, e_hand: float, e_lc: float) -> float:
    """``E1in(k−K1) + E_Lc(k−K1)``, J: the leader PC's dissipated energy is injected too."""
    return e_in + e_lc


LAW = Law(
    "tdpa-eng",
    DriftOptions,
    "TDPA + drift compensation by energy injection",
    observe=tdpa.observe,
    budget=budget,
    drift=True,
)
