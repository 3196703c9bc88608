"""``tdpa-ps``: TDPA with position synchronisation from the energy pocket, smoothed.

Sources: J. Artigas, J.-H. Ryu, C. Preusche, G. Hirzinger, "Network representation
and passivity of delayed teleoperation systems" / "Position drift compensation in
time domain passivity based teleoperation", IROS 2010 (the energy pocket); R. Coelho
et al., "Smoother position-drift compensation for time domain passivity approach
based teleoperation", IROS 2018 (a fraction per tick, rate limited).

Observers and PCs are those of classic :mod:`tbps_teleop.core.stabilizers.tdpa`
(budget ``E1in(k−K1)``). When ``η_F ≥ 0`` the follower spends that positive margin,
the energy "trapped" in the channel, on drift::

    c = clip(Δx·min(1, ΔT_F/τ_ps), ±v_max·ΔT_F)
    f3·c > 0  →  |c| ≤ η_F/|f3|              (the paper's Δx_max)
    v3 = v2 + c/ΔT_F,  E_Fc −= f3·c

Readings chosen here: the paper prints ``β = min(|Δx|, |Δx_max|)/(Sgn(Δx) f3 ΔT_F)``,
whose sign makes ``|Δx|`` grow; the correction is applied so that it reduces ``|Δx|``
and is computed through ``v_Fc`` (free in free space). The smoothing defaults
(``τ_ps = 0.05 s``, ``v_max = 0.5 m/s``) follow Coelho's intent of a gradual, rate
limited correction; they are options.
"""

from __future__ import annotations

from dataclasses import dataclass

from tbps_teleop.core.stabilizers import tdpa
from tbps_teleop.core.stabilizers.base import DriftOptions, Law


@dataclass(frozen=True)
class PSOptions(DriftOptions):
    """Drift options with Coelho-style smoothing defaults (see module docstring)."""

    drift_tau: float = 0.05
    drift_v_max: float = 0.5


LAW = Law(
    "tdpa-ps",
    PSOptions,
    "TDPA + smoothed energy-pocket drift compensation",
    observe=tdpa.observe,
    budget=tdpa.budget,
    drift=True,
)
