"""The stabilizer registry: one module per stabilizer, each a law of two pure halves
(:class:`~tbps_teleop.core.stabilizers.base.Law`: its hooks as compiled functions), run by
:mod:`tbps_teleop.core.stabilizers.halves` through :mod:`tbps_teleop.core.stabilizers.kernels`.

>>> from tbps_teleop.core.stabilizers import get
>>> leader, follower = get("tbps2").make(leader_dt=1e-3, follower_dt=1.25e-3, xi=25.0)
"""

from __future__ import annotations

from tbps_teleop.core.messages import F2L, L2F
from tbps_teleop.core.stabilizers import none, tbps2, tdpa, tdpa_cf, tdpa_eng, tdpa_ps, tdpa_rad
from tbps_teleop.core.stabilizers.base import FollowerOut, FollowerState, LeaderOut, LeaderState, Options
from tbps_teleop.core.stabilizers.halves import FollowerHalf, LeaderHalf, Stabilizer

#: One plot colour per stabilizer, shared by the study figures and the dashboard.
COLORS = {
    "tbps2": "#d62728",
    "tdpa": "#7f7f7f",
    "tdpa-cf": "#1f77b4",
    "tdpa-ps": "#2ca02c",
    "tdpa-eng": "#9467bd",
    "tdpa-rad": "#ff7f0e",
    "none": "#8c564b",
}
REGISTRY: dict[str, Stabilizer] = {
    m.LAW.name: Stabilizer(m.LAW) for m in (none, tdpa, tdpa_cf, tdpa_ps, tdpa_eng, tdpa_rad, tbps2)
}

#: Stabilizers whose leader observer is channel passivity (they rely on E_ret).
CHANNEL_FAMILY = ("tdpa", "tdpa-cf", "tdpa-ps", "tdpa-eng")


def get(name: str) -> Stabilizer:
    """The stabilizer called ``name``; ``KeyError`` names the known ones."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown stabilizer {name!r}; known: {', '.join(REGISTRY)}") from None


__all__ = [
    "CHANNEL_FAMILY",
    "F2L",
    "L2F",
    "REGISTRY",
    "FollowerHalf",
    "FollowerOut",
    "FollowerState",
    "LeaderHalf",
    "LeaderOut",
    "LeaderState",
    "Options",
    "Stabilizer",
    "get",
]
