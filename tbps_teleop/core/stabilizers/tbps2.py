"""``tbps2``: Two-port Biomechanics-aware Passivity-based Synchronizer and Stabilizer.

Source: X. Zhou, P. Paik, S. F. Atashzar, "Encoding Biomechanical Energy Margin into
Passivity-based Synchronization for Networked Telerobotic Systems" (TBPS², eqs. 28–29
and Sec. III-B), read as in ``docs/algorithms.md``.

Hand margin (eq. 28), with ``ξ`` the lower bound of the operator's excess of
passivity (Ns/m)::

    Ê_hand(k) = ΔT_L Σ ξ·v0²

Leader (force PC), operator-port passivity with the hand margin (eq. 29)::

    η_L = E1in(k) − E1out(k) + E_Lc(k−1) + Ê_hand(k)
    η_L < 0 and |v0| > ε:  α = −η_L/(ΔT_L v0²),  E_Lc += −η_L,  f0 = f1 + α v0

which is exactly ``ΔT_L Σ f0·v0 + Ê_hand ≥ 0``: whatever the network or the
environment (assistive ``B_e < 0`` included), the system seen by the operator returns
at most the energy the hand can absorb.

Follower (velocity PC and drift compensation)::

    η_F = E1in(k−K1) + Ê_hand(k−K1) − E2out(k) + E_Fc(k−1)
    η_F < 0 and |f3| > ε:  β = −η_F/(ΔT_F f3²),  E_Fc += −η_F
    η_F ≥ 0:  c = clip(Δx·min(1, ΔT_F/τ), ±v_max·ΔT_F)
              f3·c > 0 → |c| ≤ η_F/|f3|   (Δx_max),   f3·c ≤ 0 → free
              v3 = v2 + c/ΔT_F,  E_Fc −= f3·c

Readings chosen here (see ``docs/algorithms.md``):

* The printed "A = B" form and signs of the "out" terms are replaced by the split
  in/out energies above (every energy ≥ 0, cumulative, non-decreasing on the wire).
* The printed drift branch ``β = min(|Δx|,|Δx_max|)/(Sgn(Δx) f3 ΔT_F)`` has its sign
  off by −1 (it would grow ``|Δx|``); the correction here reduces ``|Δx|`` and is
  computed through ``v_Fc`` so that ``f3 = 0`` (free space) costs nothing.
* ``τ`` defaults to 10 ms with ``v_max = 2 m/s`` instead of the one-step law, so the
  correction velocity stays bounded after a long PC activation.
"""

from __future__ import annotations

from tbps_teleop.core.compiler import kernel
from tbps_teleop.core.stabilizers.base import DriftOptions, Law


@kernel
def observe(e1_in: float, e1_out: float, e_hand: float, e_lc: float, e_ret_rx: float) -> float:
    """``η_L = E1in − E1out + E_Lc(k−1) + Ê_hand``, J (the operator port plus the hand margin)."""
    return e1_in - e1_out + e_lc + e_hand


@kernel
def budget(e_in: float, e_hand: float, e_lc: float) -> float:
    """``E1in(k−K1) + Ê_hand(k−K1)``, J: what the operator put in plus what the hand absorbs."""
    return e_in + e_hand


LAW = Law(
    "tbps2",
    DriftOptions,
    "TBPS²: hand-margin leader, drift-compensating follower",
    observe=observe,
    budget=budget,
    drift=True,
)
