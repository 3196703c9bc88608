"""The live figures of ``teleop demo`` as a user runs it: each process's CPU and the
loops' lateness.

Starts ``teleop demo`` (extra arguments after ``--`` are passed to it), waits until it
prints its process ids, lets it settle, then measures each process's CPU (user +
system from ``/proc/PID/stat``, % of one core over ``--window`` seconds) and reads one
``teleop status --json`` report for the loops' lateness p99 and the round trip. Stops
everything it started (SIGINT to the demo's process group, then SIGKILL).

    python bench/demo_health.py [--settle 20] [--window 10] [-- --compare tbps2,tdpa-cf]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of ``pid`` so far, s (None once it has exited)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def wait_for(log: Path, pattern: str, timeout: float) -> re.Match[str] | None:
    """Poll ``log`` for ``pattern`` until ``timeout`` s have passed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.search(pattern, log.read_text())
        if m:
            return m
        time.sleep(0.2)
    return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--settle", type=float, default=20.0, help="seconds before measuring")
    p.add_argument("--window", type=float, default=10.0, help="CPU measurement window, s")
    p.add_argument("demo_args", nargs="*", help="arguments passed to teleop demo (after --)")
    args = p.parse_args()
    log = Path(tempfile.mkstemp(prefix="demo-health-", suffix=".log")[1])
    with log.open("w") as out:
        demo = subprocess.Popen(["teleop", "demo", *args.demo_args], stdout=out, stderr=out, start_new_session=True)
    try:
        m = wait_for(log, r"pids (.+)\n", 60.0)
        if m is None:
            print(f"demo_health: teleop demo did not start: {log.read_text()[-300:]}", file=sys.stderr)
            return 1
        pids = {k: int(v) for k, v in re.findall(r"(\S+)=(\d+)", m.group(1))}
        session = re.search(r"session '([^']+)'", log.read_text())
        time.sleep(args.settle)
        before = {k: cpu_seconds(v) for k, v in pids.items()}
        t0 = time.monotonic()
        time.sleep(args.window)
        dt = time.monotonic() - t0
        for k, pid in pids.items():
            a, b = before[k], cpu_seconds(pid)
            share = f"{100 * (b - a) / dt:5.1f} % of a core" if a is not None and b is not None else "exited"
            print(f"cpu    {k:12s} {share}")
        status = ["teleop", "status", "--json", "--count", "1"]
        if session:
            status += ["--session", session.group(1)]
        r = subprocess.run(status, capture_output=True, text=True, timeout=30)
        line = r.stdout.splitlines()[0] if r.stdout else ""
        for name, proc in sorted(json.loads(line).get("processes", {}).items()) if line else ():
            p99, rtt = proc.get("lateness_p99_s"), proc.get("rtt_s")
            extra = f"  p99 lateness {p99 * 1e3:.2f} ms" if isinstance(p99, int | float) else ""
            extra += f"  rtt {rtt * 1e3:.1f} ms" if isinstance(rtt, int | float) else ""
            print(f"status {name:12s}{extra}")
        if not line:
            print("status: no answer", file=sys.stderr)
        return 0
    finally:
        stop_demo(demo, log)


def stop_demo(demo: subprocess.Popen[bytes], log: Path, timeout: float = 15.0) -> None:
    """Stop a demo started in its own session: SIGINT to its process group, SIGKILL after
    ``timeout`` s; remove its log."""
    os.killpg(demo.pid, signal.SIGINT)
    try:
        demo.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(demo.pid, signal.SIGKILL)
        demo.wait()
    log.unlink(missing_ok=True)


if __name__ == "__main__":
    sys.exit(main())
