"""``tdpa-rad``: single-sided TDPA with energy storage (force modification only).

Source: the paper's [tdpa-rad] baseline (group 2: only the leader force is
modified). The whole stabilisation effort sits on the leader, which keeps its own
port passive, storing what the operator put in and releasing at most that::

    η_L = E1in(k) − E1out(k) + E_Lc(k−1)
    η_L < 0 and |v0| > ε:  α = −η_L/(ΔT_L v0²),  E_Lc += −η_L

    follower: v3 = v2 (no PC, no drift by construction; margin NaN)

The leader condition is ``ΔT_L Σ f0·v0 ≥ 0``: passivity of the operator port, with
no reliance on the environment. Readings chosen here: the "energy storage" is the
running sum ``E1in − E1out`` itself (no separate tank cap).
"""

from __future__ import annotations

from tbps_teleop.core.compiler import kernel
from tbps_teleop.core.stabilizers.base import Law, Options


@kernel
def observe(e1_in: float, e1_out: float, e_hand: float, e_lc: float, e_ret_rx: float) -> float:
    """Operator-port passivity: ``η_L = E1in − E1out + E_Lc(k−1)``, J."""
    return e1_in - e1_out + e_lc


LAW = Law(
    "tdpa-rad",
    Options,
    "single-sided TDPA, energy storage at the leader",
    observe=observe,
    follower_pc=False,
)
