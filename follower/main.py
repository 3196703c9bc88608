"""``teleop follower``: the follower process.

Simulated velocity-controlled robot + environment and the follower half of the chosen
stabilizer (velocity PC, drift compensation), on its own clock ΔT_F, over Zenoh::

    teleop follower                                        # one machine, embedded defaults
    teleop follower --connect tcp/192.168.1.10:7447        # two machines: connect to the leader
"""

from __future__ import annotations

import sys

from tbps_teleop.follower.endpoint import FollowerEndpoint
from tbps_teleop.runtime.process import role_entry

add_args, main = role_entry("follower", FollowerEndpoint, rx_kind="l2f", tx_kind="f2l", doc=__doc__)

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
