"""How soon a live side is ready, and what one tick costs it (one process, one core).

Imports the nodes, builds a leader and a follower (default configuration, simulated
devices), loads their compiled ticks (``warm_up``, as the live runtime does before its
clock starts) and ticks each once; then times 2,000 tick + receive pairs per side.

    python bench/node_startup.py
"""

from __future__ import annotations

import importlib
import time


def main() -> None:
    t0 = time.perf_counter()
    np = importlib.import_module("numpy")
    config = importlib.import_module("tbps_teleop.core.config")
    node = importlib.import_module("tbps_teleop.core.node")
    cfg = config.from_dict({})
    lead, fol = node.LeaderNode(cfg), node.FollowerNode(cfg)
    for side in (lead, fol):
        getattr(side, "warm_up", lambda: None)()  # absent before the compiled nodes

    def leader_tick() -> None:
        msg, _ = lead.tick(np.array([True]), True, np.zeros((1, 1)))
        fol.receive(np.stack([a[0] for a in msg])[None], np.array([0]))

    def follower_tick() -> None:
        msg, _ = fol.tick(np.array([True]), True)
        lead.receive(np.stack([a[0] for a in msg])[None], np.array([0]))

    leader_tick()
    follower_tick()
    ready = time.perf_counter() - t0
    n = 2000
    t1 = time.perf_counter()
    for _ in range(n):
        leader_tick()
    t2 = time.perf_counter()
    for _ in range(n):
        follower_tick()
    t3 = time.perf_counter()
    us_l, us_f = (t2 - t1) / n * 1e6, (t3 - t2) / n * 1e6
    print(f"ready {ready:.3f} s; tick + receive: leader {us_l:.1f} µs, follower {us_f:.1f} µs")


if __name__ == "__main__":
    main()
