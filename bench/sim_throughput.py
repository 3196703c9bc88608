"""Throughput of the batched offline simulator, in trial-steps per second.

A trial-step is one trial advanced by one leader tick (the paper's grid runs both
sides at 1 kHz). Compares batch sizes of one call of :func:`tbps_teleop.core.sim.simulate`
recording only what the metrics need.

    python bench/sim_throughput.py [--duration 10] [--batches 1 16 64 256]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from tbps_teleop.core import config
from tbps_teleop.core.sim import METRIC_RECORD as RECORD
from tbps_teleop.core.sim import simulate


def run(stabilizer: str, batch: int, duration: float) -> float:
    delays = np.linspace(0.0, 0.3, batch)
    cfgs = [
        config.from_dict(
            {
                "duration": duration,
                "stabilizer": {"name": stabilizer},
                "follower": {"environment": {"damping": float(30 + i % 16 * 4)}},
                "channel": {"l2f": {"delay": {"base": float(d)}}, "f2l": {"delay": {"base": float(d)}}},
            }
        )
        for i, d in enumerate(delays)
    ]
    t0 = time.perf_counter()
    simulate(cfgs, record=RECORD, dtype=np.float32).metrics()
    wall = time.perf_counter() - t0
    steps = batch * round(duration / cfgs[0].leader.period)
    return steps / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per trial")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256])
    ap.add_argument("--stabilizer", default="tbps2")
    args = ap.parse_args()
    cpu = platform.processor() or platform.machine()
    print(f"# {cpu}, Python {platform.python_version()}, numpy {np.__version__}")
    print("| batch | trial-steps/s |")
    print("|---:|---:|")
    for b in args.batches:
        print(f"| {b} | {run(args.stabilizer, b, args.duration):,.0f} |")


if __name__ == "__main__":
    main()
