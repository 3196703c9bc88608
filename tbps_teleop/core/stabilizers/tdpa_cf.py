"""``tdpa-cf``: chattering-free TDPA by reference energy following.

Source: J.-H. Ryu, C. Preusche, B. Hannaford, G. Hirzinger, "Time domain passivity
control with reference energy following", IEEE TCST 13(5), 2005.

Observers are those of classic :mod:`tbps_teleop.core.stabilizers.tdpa`. The controllers do
not wait for the observed energy to cross zero (which makes the classic PC switch
on and off, "chatter"); they make it follow a reference energy ``E_ref > 0`` with
time constant ``τ_cf``, and fall back to the exact classic law at zero::

    d_req    = max(−η, 0)                                       (hard passivity bound)
    d_smooth = min(max(E_ref − η, 0)·ΔT/τ_cf, ΔT·g_max·y², E_out)  (follow E_ref, gently)
    d        = max(d_req, d_smooth)        where |y| > ε, else 0

with ``E_out`` this tick's energy out of the channel (``ΔT_L max(−f1 v0, 0)`` at the
leader, ``ΔT_F max(f3 v2, 0)`` at the follower)

with ``y = v0, g_max = α_max`` on the leader (``α = d/(ΔT v0²)``) and
``y = f3, g_max = β_max`` on the follower (``β = d/(ΔT f3²)``). Readings chosen here:

* Ryu 2005 designs the reference from a model of the passive system; here it is a
  constant band ``E_ref`` (J), which keeps the law model-free and the halves pure.
* The smooth part is rate limited by ``α_max``/``β_max`` so it never produces the
  large-gain spikes it is meant to remove, and by ``E_out`` so that it only takes
  back part of what flows out this tick: like the exact law, ``|f_Lc| ≤ |f1|`` and
  ``|v_Fc| ≤ |v2|`` (the follower PC never reverses the commanded motion).
* No drift compensation, as in the paper's description of TDPA-CF.
"""

from __future__ import annotations

from dataclasses import dataclass

from tbps_teleop.core.compiler import kernel
from tbps_teleop.core.stabilizers import tdpa
from tbps_teleop.core.stabilizers.base import Law, Options, maximum, minimum


@dataclass(frozen=True)
class CFOptions(Options):
    """Options of ``tdpa-cf``.

    Attributes:
        e_ref: Reference energy the observed energy is kept above, J.
        tau_cf: Time constant of reference following, s.
        alpha_max: Largest damping the smooth leader law may add, Ns/m.
        beta_max: Largest admittance the smooth follower law may add, m/(N·s).
    """

    e_ref: float = 0.05
    tau_cf: float = 0.05
    alpha_max: float = 20.0
    beta_max: float = 0.01

    def law_params(self, side: str) -> tuple[float, float, float]:
        """``(E_ref, τ_cf, α_max)`` on the leader, ``(E_ref, τ_cf, β_max)`` on the follower."""
        return (self.e_ref, self.tau_cf, self.alpha_max if side == "leader" else self.beta_max)

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("e_ref", "alpha_max", "beta_max"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.tau_cf > 0:
            raise ValueError(f"tau_cf must be > 0 s, got {self.tau_cf!r}")


@kernel
def reference_following(
    eta: float, y: float, outflow: float, dt: float, eps: float, e_ref: float, tau: float, g_max: float
) -> float:
    """Energy to dissipate this tick (J) under reference energy following.

    Args:
        eta: Observed energy, J.
        y: Flow variable the PC acts through (``v0`` in m/s or ``f3`` in N).
        outflow: This tick's energy out of the channel at this port, J.
        dt: Period of this side, s.
        eps: PC acts only where ``|y| > eps``.
        e_ref: Reference energy, J.
        tau: Following time constant, s.
        g_max: Cap on the smooth gain (``α_max`` or ``β_max``).
    """
    required = maximum(-eta, 0.0)
    smooth = minimum(maximum(e_ref - eta, 0.0) * (dt / tau), dt * g_max * y * y)
    smooth = minimum(smooth, outflow)
    return maximum(required, smooth) if abs(y) > eps else 0.0


LAW = Law(
    "tdpa-cf",
    CFOptions,
    "chattering-free TDPA, reference energy following",
    observe=tdpa.observe,
    budget=tdpa.budget,
    dissipation=reference_following,
)
