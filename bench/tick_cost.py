"""What one live tick costs in Python, piece by piece, warm (tight ``timeit`` loops) and
between sleeps (a 1 kHz sleep-paced loop, as the control loop runs).

The demo's scenario, a keyed session, no network: the leader's and the follower's
endpoint tick (node step, packet encoded and tagged, row filled), the node's compiled
step alone, the packet's decode and the receiver's whole ``offer`` (tag, decode,
compare), the telemetry's batch. Prints µs per call and the paced loop's share of a
core (``time.thread_time``).

    python bench/tick_cost.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import sys
import time
import timeit
from typing import Any

from tbps_teleop.core import config
from tbps_teleop.follower.endpoint import FollowerEndpoint
from tbps_teleop.leader.endpoint import LeaderEndpoint
from tbps_teleop.runtime.auth import Authenticator
from tbps_teleop.runtime.process import Telemetry, telemetry_extra
from tbps_teleop.runtime.realtime import Rate
from tbps_teleop.runtime.wire import Receiver, decode  # noqa: F401  (timed by name below)


class _Sink:
    """A publisher that keeps nothing."""

    def put(self, data: bytes) -> None:
        pass


def per_call(stmt: str, env: dict[str, Any], n: int = 20_000) -> float:
    """Best of 5 rounds, µs per call."""
    return min(timeit.repeat(stmt, globals=env, number=n, repeat=5)) / n * 1e6


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=5.0, help="length of the paced loop, s")
    args = p.parse_args()
    cfg = config.load_live("demo")
    auth = Authenticator("bench", os.urandom(32))
    lead, fol = LeaderEndpoint(cfg, auth), FollowerEndpoint(cfg, auth)
    to_fol = Receiver("l2f", cfg.dof, auth, cfg.live.timeout, max_rate=1e12, burst=1e12)
    to_lead = Receiver("f2l", cfg.dof, auth, cfg.live.timeout, max_rate=1e12, burst=1e12)
    packets = [lead.tick(k, k * 1e-3, 0.0, None, -math.inf) for k in range(50_000)]
    f_one = lead.force(0.0)  # (1, dof), N
    tel = Telemetry(_Sink(), "leader", lead, cfg, auth)  # type: ignore[arg-type]
    extra = telemetry_extra(lead, Rate(lead.dt), to_lead)
    env = {**globals(), **locals()}
    env["it"] = iter(packets)
    env["ks"] = itertools.count(len(packets))  # tick numbers after the packets': the scripted force's block goes on
    rows = [
        ("leader endpoint tick (step, encode, tag, row)", "lead.tick(next(ks), 1.0, 0.0, None, -math.inf)"),
        ("follower endpoint tick", "fol.tick(5, 1.0, 0.0, None, -math.inf)"),
        ("leader node step (one compiled call)", "lead.node.step(True, f_one, 0, 0.01)"),
        ("follower node step", "fol.node.step(True, 0.01)"),
        ("decode an l2f packet", "decode(packets[0][16:], 'l2f', cfg.dof)"),
        ("receiver offer (guard, tag, decode, compare)", "to_fol.offer(next(it), 1.0)"),
        ("telemetry, per decimated row (a batch every 5)", "tel.add(0, lead.row, extra)"),
    ]
    print("| piece | µs per call (warm) |")
    print("|---|---:|")
    for name, stmt in rows:
        n = 2_000 if "offer" in stmt else 20_000
        print(f"| {name} | {per_call(stmt, env, n):.2f} |")
    # Between sleeps: the leader's tick and the follower's receipt of its packet at 1 kHz.
    c0, t0 = time.thread_time(), time.monotonic()
    due, k = t0, 0
    while time.monotonic() - t0 < args.seconds:
        due += 1e-3
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        to_fol.offer(lead.tick(100_000 + k, time.monotonic(), 0.0, None, -math.inf), time.monotonic())
        k += 1
    share = 100 * (time.thread_time() - c0) / (time.monotonic() - t0)
    print(f"\npaced at 1 kHz (leader tick + the follower's offer of its packet): {share:.1f} % of a core")
    return 0


if __name__ == "__main__":
    sys.exit(main())
