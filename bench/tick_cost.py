"""What one live tick costs in Python, piece by piece, warm (tight ``timeit`` loops) and
between sleeps (a 1 kHz sleep-paced loop, as the control loop runs).

The demo's scenario, a keyed session, no network: the leader's and the follower's
endpoint tick (node step, packet encoded and tagged, row filled; the leader's also with
a new follower packet to receive, as most live ticks have), the node's compiled
step alone, the packet's decode and the receiver's whole ``offer`` (tag, decode,
compare), the telemetry's batch, the netem proxy's decision on a message. Prints µs per
call warm, then each piece's cost between sleeps: the median over ``--rounds`` of a
1 kHz loop that runs it once per tick, less the same loop running nothing
(``time.thread_time``), beside single operations (a Python call, a compiled call, numpy
item stores, a tag) measured the same way.

    python bench/tick_cost.py [--seconds 2] [--rounds 5]
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import statistics
import sys
import time
import timeit
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from tbps_teleop.core import config
from tbps_teleop.follower.endpoint import FollowerEndpoint
from tbps_teleop.leader.endpoint import LeaderEndpoint
from tbps_teleop.netem import settings as netem_settings
from tbps_teleop.netem.engine import Impairer
from tbps_teleop.runtime.auth import Authenticator
from tbps_teleop.runtime.process import Telemetry, telemetry_extra
from tbps_teleop.runtime.realtime import Rate
from tbps_teleop.runtime.wire import Receiver, decode
from tbps_teleop.tools.demo import DEMO_CHANNEL, netem_sets


class _Sink:
    """A publisher that keeps nothing."""

    def put(self, data: bytes) -> None:
        pass


def per_call(stmt: str, env: dict[str, Any], n: int = 20_000) -> float:
    """Best of 5 rounds, µs per call."""
    return min(timeit.repeat(stmt, globals=env, number=n, repeat=5)) / n * 1e6


def paced(work: Callable[[], object], seconds: float) -> float:
    """µs of this thread's CPU per tick of a 1 kHz sleep-paced loop running ``work``."""
    c0, t0 = time.thread_time(), time.monotonic()
    due = t0
    while time.monotonic() - t0 < seconds:
        due += 1e-3
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        work()
    return (time.thread_time() - c0) / (time.monotonic() - t0) * 1e3  # a share of a core, × 1,000 µs per tick


@numba.njit(cache=False)
def _one(a: int) -> int:
    return a + 1


@numba.njit(cache=False)
def _nine(a: int, b: int, c: int, d: int, x: np.ndarray, y: np.ndarray, z: np.ndarray, u: float, v: float) -> int:
    return a + b + c + d + x.shape[0] + y.shape[0] + z.shape[0]


def _nothing() -> None:
    pass


def _stores(row: np.ndarray) -> None:
    row[0], row[1], row[2], row[3], row[4], row[5] = 1.0, 2.0, 3.0, 4.0, 5.0, 6.0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=2.0, help="length of each paced loop, s")
    p.add_argument("--rounds", type=int, default=5, help="paced loops per piece (the median is printed)")
    args = p.parse_args()
    cfg = config.load_live("demo")
    auth = Authenticator("bench", os.urandom(32))
    lead, fol = LeaderEndpoint(cfg, auth), FollowerEndpoint(cfg, auth)
    to_fol = Receiver("l2f", cfg.dof, auth, cfg.live.timeout, max_rate=1e12, burst=1e12)
    to_lead = Receiver("f2l", cfg.dof, auth, cfg.live.timeout, max_rate=1e12, burst=1e12)
    packets = [lead.tick(k, k * 1e-3, 0.0, None, -math.inf) for k in range(50_000)]
    # The follower's packets as the leader's receiver hands them over: a new one each tick.
    f_pkts = [decode(fol.tick(k, k * 1.25e-3, 0.0, None, -math.inf)[16:], "f2l", cfg.dof) for k in range(50_000)]
    fresh = itertools.cycle(f_pkts)
    f_one = lead.force(0.0)  # (1, dof), N
    tel = Telemetry(_Sink(), "leader", lead, cfg, auth)  # type: ignore[arg-type]
    extra = telemetry_extra(lead, Rate(lead.dt), to_lead)
    env = {**globals(), **locals()}
    env["it"] = iter(packets)
    env["ks"] = itertools.count(len(packets))  # tick numbers after the packets': the scripted force's block goes on
    rows = [
        ("leader endpoint tick (step, encode, tag, row)", "lead.tick(next(ks), 1.0, 0.0, None, -math.inf)"),
        ("leader endpoint tick, a new follower packet held", "lead.tick(next(ks), 1.0, 0.0, next(fresh), 0.999)"),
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
    # Between sleeps: each piece once per tick of a 1 kHz loop, less the empty loop.
    ks = itertools.count(10 * len(packets))
    body = packets[0][16:]
    row, x, y, z = lead.row, np.zeros(2), np.zeros(3), np.zeros((2, 1))
    _one(1), _nine(1, 2, 3, 4, x, y, z, 1.0, 2.0)
    sealer = auth.sealer("l2f")
    sets = netem_sets(DEMO_CHANNEL)  # ["--set", "KEY=VALUE", ...], as the demo starts its proxy
    netem = netem_settings.load(None, sets[1::2])
    proxy_engine = Impairer(netem.l2f.link(), seed=1, rate=netem.l2f.rate, start=time.monotonic())
    pieces: list[tuple[str, Callable[[], object]]] = [
        ("leader endpoint tick", lambda: lead.tick(next(ks), 1.0, 0.0, None, -math.inf)),
        ("leader endpoint tick, a new follower packet held", lambda: lead.tick(next(ks), 1.0, 0.0, next(fresh), 0.999)),
        ("follower endpoint tick", lambda: fol.tick(5, 1.0, 0.0, None, -math.inf)),
        ("leader node step", lambda: lead.node.step(True, f_one, 0, 0.01)),
        ("encode and tag a packet (the writer)", lambda: lead.writer.write(next(ks), 1.0, lead.node.sent, None)),
        ("decode an l2f packet", lambda: decode(body, "l2f", cfg.dof)),
        ("receiver offer of a duplicate (guard, tag, decode, compare)", lambda: to_fol.offer(packets[0], 1.0)),
        ("the proxy's decision on a message (the demo's settings)", lambda: proxy_engine.decide(time.monotonic(), 120)),
        (
            "the leader's tick and the follower's offer of its packet",
            lambda: to_fol.offer(lead.tick(next(ks), time.monotonic(), 0.0, None, -math.inf), time.monotonic()),
        ),
        ("a Python function call", _nothing),
        ("a compiled call, one int", lambda: _one(1)),
        ("a compiled call, nine arguments (three arrays)", lambda: _nine(1, 2, 3, 4, x, y, z, 1.0, 2.0)),
        ("six numpy item stores", lambda: _stores(row)),
        ("a keyed BLAKE2b tag (hashlib)", lambda: sealer(body)),
    ]
    paced(_nothing, 0.5)  # settle
    empty: list[float] = []
    cost: dict[str, list[float]] = {name: [] for name, _ in pieces}
    for _ in range(args.rounds):
        empty.append(paced(lambda: None, args.seconds))
        for name, work in pieces:
            cost[name].append(paced(work, args.seconds))
    base = statistics.median(empty)
    print(f"\nBetween sleeps: µs of CPU per tick over an empty 1 kHz loop ({base:.1f} µs), median of {args.rounds}:\n")
    print("| piece | µs per tick between sleeps | rounds |")
    print("|---|---:|---|")
    for name, _ in pieces:
        c = [v - base for v in cost[name]]
        print(f"| {name} | {statistics.median(c):.1f} | {min(c):.1f}–{max(c):.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
