"""``teleop leader``: the leader process.

Simulated operator hand + haptic device and the leader half of the chosen stabilizer,
on its own clock ΔT_L, publishing over Zenoh::

    teleop leader                                   # one machine, embedded defaults
    teleop leader --listen tcp/0.0.0.0:7447         # two machines: the follower connects here
"""

from __future__ import annotations

import sys

from tbps_teleop.leader.endpoint import LeaderEndpoint
from tbps_teleop.runtime.process import role_entry

add_args, main = role_entry("leader", LeaderEndpoint, rx_kind="f2l", tx_kind="l2f", doc=__doc__)

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
