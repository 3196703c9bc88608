"""Each live process and its zenoh-python floor with every thread pinned to one core,
against the same processes free to run on any core, in paired windows of one run.

The floor's three processes (``bench/zenoh_floor.py --relay``, the clocked follower-like
side) run first, then ``teleop demo`` (default scenario, no page). Within each run the
windows alternate, ``--pairs`` times, between no pinning and a plan that puts all the
threads of each process on one core (``sched_setaffinity`` on every thread in
``/proc/PID/task``; threads created later inherit it): the leader and the publisher on
``--leader-cpu``, the follower, the follower-like side, the proxy and the relay on
``--follower-cpu``. Each pair alternates which of the two comes first. Prints, per
process, the medians of its windows (% of a core, user + system, all threads) and the
ratio of each live process to its floor in the same placement.

    python bench/affinity.py [--pairs 4] [--seconds 8] [--leader-cpu 0] [--follower-cpu 1]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from cpu_vs_floor import FLOOR_OF, measure, running_demo, running_floor  # noqa: E402

from tbps_teleop.runtime.realtime import pin_process  # noqa: E402

#: Seconds after a placement changes before its window opens.
SETTLE_PLACEMENT = 1.5


def place(pids: dict[str, int], plan: dict[str, set[int]] | None) -> None:
    """Pin every thread of each process in ``pids`` to its cores in ``plan`` (None: all
    of this machine's cores)."""
    every = os.sched_getaffinity(0)
    for name, pid in pids.items():
        pin_process(plan[name] if plan is not None and name in plan else every, pid)


def paired(
    pids: dict[str, int], plan: dict[str, set[int]], pairs: int, window: float
) -> dict[str, list[dict[str, dict[str, float]]]]:
    """``pairs`` windows free and ``pairs`` pinned, alternating which comes first."""
    out: dict[str, list[dict[str, dict[str, float]]]] = {"free": [], "pinned": []}
    for i in range(pairs):
        for label in ("free", "pinned") if i % 2 == 0 else ("pinned", "free"):
            place(pids, plan if label == "pinned" else None)
            time.sleep(SETTLE_PLACEMENT)
            out[label].append(measure(pids, window))
    return out


def floor(plan: dict[str, set[int]], pairs: int, window: float) -> dict[str, list[dict[str, dict[str, float]]]]:
    """The floor's processes, named as the live roles they stand for."""
    with running_floor(pairs * 2 * (window + SETTLE_PLACEMENT) + 8) as pids:
        return paired(pids, plan, pairs, window)


def demo(
    plan: dict[str, set[int]], pairs: int, window: float, settle: float
) -> dict[str, list[dict[str, dict[str, float]]]]:
    """``teleop demo``'s leader, follower and proxy."""
    with running_demo() as pids:
        time.sleep(settle)
        return paired({k: v for k, v in pids.items() if k in FLOOR_OF}, plan, pairs, window)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pairs", type=int, default=4, help="pairs of windows (free, pinned) per run")
    p.add_argument("--seconds", type=float, default=8.0, help="measurement window, s")
    p.add_argument("--settle", type=float, default=15.0, help="seconds of demo before the first window")
    p.add_argument("--leader-cpu", type=int, default=0, help="the core of the leader and the publisher")
    p.add_argument("--follower-cpu", type=int, default=1, help="the core of the follower, the proxy and their floors")
    args = p.parse_args()
    lead, fol = {args.leader_cpu}, {args.follower_cpu}
    plan = {"leader": lead, "pub": lead, "follower": fol, "netem": fol, "relay": fol}
    floors = floor(plan, args.pairs, args.seconds)
    lives = demo(plan, args.pairs, args.seconds, args.settle)

    def med(runs: list[dict[str, dict[str, float]]], name: str) -> float:
        return statistics.median(r[name]["total"] for r in runs)

    print(f"Medians of {args.pairs} windows of {args.seconds:g} s each, % of a core (all threads).\n")
    print("| process | free | its floor | ratio | pinned | its floor | ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for role, ref in FLOOR_OF.items():
        cells = []
        for label in ("free", "pinned"):
            live, base = med(lives[label], role), med(floors[label], ref)
            cells += [f"{live:.1f}", f"{base:.1f}", f"{live / base:.2f}"]
        print(f"| {role} | {' | '.join(cells)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
