"""User-space instructions per call of each piece of a live tick, counted by the CPU
(``perf stat -e instructions:u``), so that a change can be judged on a busy or slow VM.

Each piece runs in a fresh process twice, ``--calls`` and three times as many calls; the
difference of the two counts divided by the extra calls is the piece's own count (the
interpreter's start, the imports and the set-up cancel out). Instructions are what a piece
asks of the CPU; what they cost in time depends on the caches it finds cold, which between
sleeps on a shared machine is 5–10 times their warm time (``bench/tick_cost.py``). The
live processes' own counts, thread by thread against zenoh-python's floor, come from
``bench/cpu_vs_floor.py --instructions``.

The last two pieces are empty kernels of the house's decorator, called with the leader
step's arguments and with the fewer arguments its buffers would take packed into one
array per dtype: what the step's dispatch costs, and what packing them would save.

The demo's scenario, a keyed session, no network. With ``--before DIR`` the same pieces
are also counted on the package installed in ``DIR`` (``pip install --no-deps --target
DIR <checkout>``), side by side. Needs Linux ``perf`` with hardware counters (Debian:
``apt install linux-perf``; ``perf stat -e instructions true`` tells whether a VM has them).

    python bench/tick_instructions.py [--calls 50000] [--before DIR]
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import random
import shutil
import subprocess
import sys
from collections.abc import Callable

import numpy as np

from tbps_teleop.core.compiler import Array, IntArray, kernel

#: The pieces, in print order: (name, what one call does).
PIECES = {
    "leader_tick": "leader endpoint tick, a new follower packet held",
    "follower_tick": "follower endpoint tick, no packet held",
    "leader_step": "leader node step with the message (one compiled call)",
    "writer": "encode and tag a packet (the writer)",
    "stamp": "the runtime's fields of the row",
    "offer": "receiver offer of a new packet (guard, tag, decode, compare)",
    "open": "check a packet's tag",
    "decode": "decode an f2l packet",
    "telemetry": "telemetry, per tick (a decimated row every 10th, a batch every 50th)",
    "loop_summary": "loop statistics, per tick (a summary every 500th)",
    "rate": "the loop's wait and done, the sleep left out",
    "nothing": "an empty loop turn",
    "call_step": "an empty kernel called with the leader step's 19 arguments (12 arrays)",
    "call_packed": "the same with its buffers packed per dtype (6 arrays, 5 scalars)",
}


@kernel
def _call_step(
    lp: Array,
    step_gain: float,
    ls: Array,
    run_of: IntArray,
    gain: Array,
    new: bool,
    msg: Array,
    run: int,
    fresh: bool,
    hand: Array,
    hp: Array,
    f_star: Array,
    i: int,
    rx_age: float,
    dt: float,
    rows: Array,
    sent: Array,
    out: Array,
    columns: IntArray,
) -> None:
    """Nothing, with the leader step's arguments: what its compiled call costs before its
    first instruction (numba types and adapts every argument on every call)."""


@kernel
def _call_packed(
    floats: Array,
    ints: IntArray,
    hand: Array,
    msg: Array,
    f_star: Array,
    out: Array,
    new: bool,
    run: int,
    fresh: bool,
    i: int,
    rx_age: float,
) -> None:
    """Nothing, with the arguments the step would take if the node's own buffers were
    packed into one array per dtype."""


def _piece(name: str, calls: int, pool: int) -> None:
    """Set up the demo's endpoints (with ``pool`` follower packets, at least ``calls``)
    and run ``calls`` calls of piece ``name``."""
    from tbps_teleop.core import config
    from tbps_teleop.follower.endpoint import FollowerEndpoint
    from tbps_teleop.leader.endpoint import LeaderEndpoint
    from tbps_teleop.runtime.auth import Authenticator
    from tbps_teleop.runtime.process import Telemetry, telemetry_extra
    from tbps_teleop.runtime.realtime import Rate
    from tbps_teleop.runtime.wire import TAG, Receiver, decode

    class Sink:
        def put(self, data: bytes) -> None:
            pass

    cfg = config.load_live("demo")
    auth = Authenticator("bench", bytes(range(32)))
    lead, fol = LeaderEndpoint(cfg, auth), FollowerEndpoint(cfg, auth)
    f_raw = [fol.tick(k, k * 1.25e-3, 0.0, None, -math.inf) for k in range(pool)]
    f_pkts = [decode(p[TAG:], "f2l", cfg.dof) for p in f_raw]
    to_lead = Receiver("f2l", cfg.dof, auth, cfg.live.timeout, max_rate=1e12, burst=1e12)
    rate = Rate(lead.dt, sleep=lambda _s: None)
    rate.stats.ticks = 10_000  # the rings full, of a loop's typical values
    rng = random.Random(0)
    for i in range(len(rate.stats.lateness)):
        rate.stats.lateness[i], rate.stats.work[i] = rng.expovariate(2e4), rng.expovariate(1e5)
    tel = Telemetry(Sink(), "leader", lead, cfg, auth)  # type: ignore[arg-type]
    extra = telemetry_extra(lead, rate, to_lead)
    ks = itertools.count(10 * pool)
    pkts = iter(f_pkts)
    raws = iter(f_raw)
    f_one, opener, body = lead.force(0.0), auth.opener("f2l"), f_raw[0][TAG:]
    message = getattr(lead, "sent", lead.node.sent)  # what the endpoint hands its writer (flat since f4adbc2)
    writer = lead.writer
    if hasattr(writer, "write_source"):  # the compiled writer of the node's own buffer
        write = writer.write_source
    else:  # a tree before it: the reference writer, as its endpoint called it
        write = lambda seq, t, echo: writer.write(seq, t, message, echo)  # noqa: E731
    run: dict[str, Callable[[], object]] = {
        "leader_tick": lambda: lead.tick(next(ks), 1.0, 0.0, next(pkts), 0.999),
        "follower_tick": lambda: fol.tick(next(ks), 1.0, 0.0, None, -math.inf),
        "leader_step": lambda: lead.node.step(True, f_one, 0, 0.01, (p := next(pkts)).values, p.run),
        "writer": lambda: write(next(ks), 1.0, (0.5, 1e-3)),
        "stamp": lambda: lead.stamp(1.0, 1.0, 0.0, f_pkts[0], 0.99),
        "offer": lambda: to_lead.offer(next(raws), 1.0),
        "open": lambda: opener(f_raw[0]),
        "decode": lambda: decode(body, "f2l", cfg.dof),
        "rate": lambda: (rate.wait(), rate.done()),
        "nothing": lambda: None,
    }
    if name.startswith("call_"):  # the leader step's buffers by shape (the step itself: leader_step)
        z, i64, dof = np.zeros, np.int64, cfg.dof
        msg, hand, f_star, out = z((2, dof)), z((1, 2, dof)), z((1000, dof)), z(100)
        if name == "call_step":
            state = (z(10), 1e-3, z((1, 8, dof)), z(1, i64), z(1), True, msg, 0, True, hand, z(4), f_star, 0, 0.01)
            step_args = (*state, 1e-3, z((1, 15, dof)), z((1, 1, 5, dof)), out, z(15 * dof, i64))
            run[name] = lambda: _call_step(*step_args)
        else:
            packed_args = (z(200), z(50, i64), hand, msg, f_star, out, True, 0, True, 0, 0.01)
            run[name] = lambda: _call_packed(*packed_args)
    if name == "telemetry":
        for k in range(calls):
            if not k % tel.every:
                tel.add(k, lead.row, extra)
    elif name == "loop_summary":
        for _ in range(calls // 500):
            rate.stats.summary()
    else:
        f = run[name]
        for _ in range(calls):
            f()


def count(name: str, calls: int, tree: str | None) -> float:
    """Instructions per call of piece ``name`` (``tree``: where the package is installed,
    None: this interpreter's)."""
    env = dict(os.environ, PYTHONHASHSEED="0")  # the same dictionaries in both runs
    if tree is not None:
        env["PYTHONPATH"] = tree
    # An uncounted run first: a kernel compiled on first use (a tree in a new directory, a
    # kernel of this file) is then loaded from numba's cache by both counted runs.
    warm = ["--piece", name, "1", str(3 * calls)]
    subprocess.run([sys.executable, __file__, *warm], capture_output=True, env=env, check=True)
    totals = []
    for n in (calls, 3 * calls):  # the same set-up (a pool for the longer run) in both
        piece = ["--piece", name, str(n), str(3 * calls)]
        out = subprocess.run(
            ["perf", "stat", "-x,", "-e", "instructions:u", sys.executable, __file__, *piece],
            capture_output=True,
            text=True,
            env=env,
            check=True,
        ).stderr
        totals.append(next(int(c[0]) for c in (line.split(",") for line in out.splitlines()) if c[0].isdigit()))
    return (totals[1] - totals[0]) / (2 * calls)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--calls", type=int, default=50_000, help="calls of the shorter run")
    p.add_argument("--before", metavar="DIR", help="also count the package installed in DIR")
    p.add_argument("--piece", nargs=3, metavar=("NAME", "CALLS", "POOL"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.piece:
        _piece(args.piece[0], int(args.piece[1]), int(args.piece[2]))
        return 0
    if shutil.which("perf") is None:
        p.error("needs Linux perf (Debian: apt install linux-perf)")
    trees = [("before", args.before)] if args.before else []
    trees.append(("this tree", None))
    print("| piece | " + " | ".join(f"instructions per call, {label}" for label, _ in trees) + " |")
    print("|---|" + "---:|" * len(trees))
    for name, what in PIECES.items():
        cells = " | ".join(f"{count(name, args.calls, tree):,.0f}" for _, tree in trees)
        print(f"| {what} | {cells} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
