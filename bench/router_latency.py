"""Round trip through ``teleop router`` against the direct mesh, side by side on loopback.

Runs the leader, the follower and the netem proxy (no added delay) twice, one after the
other: as peers on their one-machine endpoints (direct), and as clients of a router
(``--zenoh-mode client --connect`` the router only). Prints the leader's measured round
trip (median, 5th and 95th percentiles) over each run after its first 2 s.

    python bench/router_latency.py [--duration 10]
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from tbps_teleop.runtime.launch import command, free_port
from tbps_teleop.runtime.recording import load


def run(mode: str, duration: float, tmp: Path) -> np.ndarray:
    """One session (``direct`` or ``router``); the leader's round trips, s."""
    rec = tmp / f"{mode}.rec"
    s = ["--session", f"bench-{mode}", "--quiet"]
    procs: list[subprocess.Popen[bytes]] = []
    if mode == "router":
        ep = f"tcp/127.0.0.1:{free_port()}"
        procs.append(subprocess.Popen([*command("router", "--listen", ep, "--quiet")]))
        net = ["--zenoh-mode", "client", "--connect", ep]
        lead, fol = net, net
    else:
        base = free_port()
        net = ["--zenoh-port", str(base)]
        lead, fol = net, net
    procs.append(subprocess.Popen([*command("netem", *s, *net)]))
    side = [*s, "--link", "proxy", "--duration", str(duration)]
    leader = subprocess.Popen([*command("leader", *side, *lead, "--record", str(rec))])
    follower = subprocess.Popen([*command("follower", *side, *fol)])
    for p in (leader, follower):
        p.wait(timeout=duration + 60)
    for p in procs:
        p.terminate()
        p.wait(timeout=30)
    r = load(rec)
    late = r["wall"] > r["wall"][0] + 2.0
    return r["rtt"][late][np.isfinite(r["rtt"][late])]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=10.0, help="each run, s")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        for mode in ("direct", "router"):
            rtt = run(mode, args.duration, Path(d)) * 1e3
            p5, p50, p95 = np.percentile(rtt, [5, 50, 95])
            print(f"{mode:7s} round trip: median {p50:.2f} ms, p5 {p5:.2f} ms, p95 {p95:.2f} ms ({len(rtt)} ticks)")


if __name__ == "__main__":
    main()
