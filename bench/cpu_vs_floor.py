"""Each live process's CPU against what zenoh-python alone costs for the same traffic,
in one run: ``bench/zenoh_floor.py --relay`` (a leader-like publisher, a follower-like
echo and a proxy-like relay doing nothing but the traffic), then ``teleop demo`` through
``bench/demo_health.py``; prints each process's share of a core and its ratio to the
floor of its role (leader / publisher, follower / echo, netem / relay).

    python bench/cpu_vs_floor.py [--seconds 10] [--settle 15] [-- DEMO ARGS]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: The floor process each live role is measured against.
FLOOR_OF = {"leader": "pub", "follower": "echo", "netem": "relay"}


def floor(seconds: float) -> dict[str, float]:
    """The floor processes' CPU, % of a core: ``pub``, ``echo``, ``relay``."""
    out = subprocess.run(
        [sys.executable, str(HERE / "zenoh_floor.py"), "--relay", "--seconds", str(seconds)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    row = out.strip().splitlines()[-1].split("|")
    return {"pub": float(row[2]), "echo": float(row[3]), "relay": float(row[4].split()[0])}


def demo(settle: float, window: float, extra: list[str]) -> dict[str, float]:
    """The demo's processes' CPU, % of a core, by name."""
    out = subprocess.run(
        [sys.executable, str(HERE / "demo_health.py"), "--settle", str(settle), "--window", str(window), "--", *extra],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return {m[0]: float(m[1]) for m in re.findall(r"cpu\s+(\S+)\s+([\d.]+) % of a core", out)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=10.0, help="floor and CPU window, s")
    p.add_argument("--settle", type=float, default=15.0, help="seconds of demo before measuring")
    p.add_argument("demo_args", nargs="*", help="teleop demo arguments (after --)")
    args = p.parse_args()
    base = floor(args.seconds)
    live = demo(args.settle, args.seconds, args.demo_args)
    print("| process | CPU, % of a core | zenoh-python floor | ratio |")
    print("|---|---:|---:|---:|")
    for role, ref in FLOOR_OF.items():
        if role in live:
            print(f"| {role} | {live[role]:.1f} | {base[ref]:.1f} ({ref}) | {live[role] / base[ref]:.2f} |")
    if "dashboard" in live:
        print(f"| dashboard | {live['dashboard']:.1f} | — | — |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
