"""The follower with the MuJoCo arm against the point-model follower, as users run them:
``teleop demo`` with a page open in headless Chromium, one after the other in one run.

For each scenario (``--configs``, default ``live,arm-wall``): start ``teleop demo --config
NAME``, open the dashboard in Chromium (Debian's ``/usr/bin/chromium``, 1600 × 1000), let it
settle, measure each process's CPU (% of one core over ``--window`` s, from ``/proc``) and
read the loops' lateness p99 from one ``teleop status --json`` report; then stop it. Prints
one line per scenario and process, and the arm follower's CPU as a ratio of the point one.

    python bench/arm_follower.py [--settle 20] [--window 10] [--configs live,arm-wall]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from demo_health import cpu_seconds, stop_demo, wait_for


def measure(config: str, settle: float, window: float, port: int) -> dict[str, dict[str, float | None]]:
    """CPU share (% of a core) and lateness p99 (ms) per process of one demo with a page open."""
    from playwright.sync_api import sync_playwright

    log = Path(tempfile.mkstemp(prefix="arm-follower-", suffix=".log")[1])
    with log.open("w") as out:
        demo = subprocess.Popen(
            ["teleop", "demo", "--config", config, "--port", str(port)], stdout=out, stderr=out, start_new_session=True
        )
    try:
        m = wait_for(log, r"pids (.+)\n", 60.0)
        if m is None:
            raise RuntimeError(f"teleop demo --config {config} did not start: {log.read_text()[-300:]}")
        pids = {k: int(v) for k, v in re.findall(r"(\S+)=(\d+)", m.group(1))}
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(f"http://127.0.0.1:{port}/", timeout=120_000)
            time.sleep(settle)
            before = {k: cpu_seconds(v) for k, v in pids.items()}
            t0 = time.monotonic()
            time.sleep(window)
            dt = time.monotonic() - t0
            out_rows: dict[str, dict[str, float | None]] = {}
            for k, pid in pids.items():
                a, b = before[k], cpu_seconds(pid)
                out_rows[k] = {"cpu": 100 * (b - a) / dt if a is not None and b is not None else None, "p99_ms": None}
            r = subprocess.run(
                ["teleop", "status", "--json", "--count", "1", "--session", "demo"],
                capture_output=True,
                text=True,
                timeout=60,
            )
            browser.close()
        line = r.stdout.splitlines()[0] if r.stdout else "{}"
        for name, proc in json.loads(line).get("processes", {}).items():
            p99 = proc.get("lateness_p99_s")
            if name in out_rows and isinstance(p99, int | float):
                out_rows[name]["p99_ms"] = 1e3 * p99
        return out_rows
    finally:
        stop_demo(demo, log)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--settle", type=float, default=20.0, help="seconds with the page open before measuring")
    p.add_argument("--window", type=float, default=10.0, help="CPU measurement window, s")
    p.add_argument("--configs", default="live,arm-wall", help="scenarios, comma-separated")
    p.add_argument("--port", type=int, default=8090, help="dashboard port")
    args = p.parse_args()
    results = {c: measure(c, args.settle, args.window, args.port) for c in args.configs.split(",")}
    for c, rows in results.items():
        for k, v in sorted(rows.items()):
            cpu = f"{v['cpu']:5.1f} % of a core" if v["cpu"] is not None else "exited"
            p99 = f"  p99 lateness {v['p99_ms']:.2f} ms" if v["p99_ms"] is not None else ""
            print(f"{c:10s} {k:10s} {cpu}{p99}")
    cfgs = list(results)
    if len(cfgs) == 2:
        a, b = (results[c].get("follower", {}).get("cpu") for c in cfgs)
        if a and b:
            print(f"follower CPU {cfgs[1]} / {cfgs[0]}: {b / a:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
