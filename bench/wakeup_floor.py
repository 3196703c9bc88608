"""How punctually this machine wakes a 1 kHz loop that does no work: the floor under
every lateness figure of the live processes.

One thread paced by the live loops' own deadline scheduler (:class:`tbps_teleop.runtime.realtime.Rate`,
1 ms), with ``SCHED_FIFO`` at the loops' priority (50) where the OS grants it, and no
work per tick: its lateness p50 / p99 / p99.9 / max, the ticks later than 1 ms and 5 ms,
and the ticks the scheduler skipped (more than 20 periods behind). Run it on an idle
machine; anything a real loop shows above this comes from the loop, not from the OS.

    python bench/wakeup_floor.py [--seconds 60] [--priority 50]

Prints a Markdown row for ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import threading

import numpy as np

from tbps_teleop.runtime.realtime import Rate, request_realtime


def measure(seconds: float, priority: int) -> tuple[np.ndarray, int, str]:
    """Lateness of every tick (s), skipped ticks, and the scheduling the thread ran with."""
    out: dict[str, object] = {}

    def loop() -> None:
        why = request_realtime(priority) if priority else "not asked"
        rate = Rate(0.001)
        n = round(seconds / 0.001)
        late = np.empty(n)
        for k in range(n):
            late[k] = rate.wait()
            rate.done()
        out.update(late=late, skipped=rate.stats.skipped, sched=f"SCHED_FIFO {priority}" if why is None else why)

    th = threading.Thread(target=loop, name="wakeup-floor")
    th.start()
    th.join()
    return out["late"], int(out["skipped"]), str(out["sched"])  # type: ignore[arg-type]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority (0: normal scheduling)")
    args = ap.parse_args()
    late, skipped, sched = measure(args.seconds, args.priority)
    ms = late * 1e3
    p50, p99, p999 = np.percentile(ms, [50, 99, 99.9])
    print(f"# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, {sched}")
    print("| run | ticks | lateness p50 ms | p99 ms | p99.9 ms | max ms | > 1 ms | > 5 ms | skipped |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    print(
        f"| 1 kHz, no work, {args.seconds:g} s | {len(ms)} | {p50:.3f} | {p99:.3f} | {p999:.3f} | {ms.max():.2f} | "
        f"{int((ms > 1).sum())} | {int((ms > 5).sum())} | {skipped} |"
    )


if __name__ == "__main__":
    main()
