"""``none``: no stabilizer, the bare two-channel coupling.

Equations::

    f0 = f1                (leader renders the received force as is)
    v3 = v2                (follower commands the received velocity as is)

Energies are still accumulated (for telemetry), but no observer or controller acts,
so both margins are reported as NaN (``null`` in JSON). With delay this coupling is
not passive; it is the reference the other stabilizers are measured against.
"""

from __future__ import annotations

from tbps_teleop.core.stabilizers.base import Law, Options

LAW = Law("none", Options, "no stabilizer (reference)", leader_pc=False, follower_pc=False)
