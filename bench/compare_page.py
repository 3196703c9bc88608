"""The compare demo with a browser page open, as a user runs it on this machine.

Starts ``teleop demo --compare A,B`` (extra demo arguments after ``--``), opens its page
in headless Chromium (Debian's ``/usr/bin/chromium``, 1600 × 1000) as soon as the URL is
printed, and measures:

* ``page_drawn_s``: from the URL line to every plot of the first tab drawn (each chart
  visible on the page with both pairs' series holding data), s;
* over ``--hold`` s with the page open: each process's CPU (% of one core, ``/proc``),
  and per loop the largest lateness p99 of the ``teleop status`` reports taken every
  ``--every`` s (each a p99 over the loop's last 4096 ticks) and the share of ticks later
  than 0.5 ms over the whole hold (the loops' own ``late`` counters).

    python bench/compare_page.py [--compare tbps2,tdpa-cf] [--hold 60] [-- DEMO ARGS]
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
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from demo_health import cpu_seconds, stop_demo, wait_for

#: Every uPlot chart the page holds, with whether it is shown and its series' lengths.
CHARTS = """() => Object.values((window.__viserTestpoints || {}).uplots || {}).map(v => v.chart).map(c => ({
    title: c.root.textContent.slice(0, 40),
    shown: c.root.offsetParent !== null && c.root.getBoundingClientRect().height > 50,
    labels: c.series.slice(1).map(s => s.label),
    lengths: c.data.slice(1).map(d => (d || []).filter(v => v !== null).length),
}))"""


def drawn(charts: list[dict[str, Any]], names: list[str]) -> bool:
    """Every shown chart has data for both stabilizers (and at least one chart is shown)."""
    shown = [c for c in charts if c["shown"]]
    if not shown:
        return False
    for c in shown:
        for name in names:
            got = [n for lab, n in zip(c["labels"], c["lengths"], strict=False) if str(lab).startswith(name)]
            if not got or max(got) < 10:
                return False
    return True


def status(sessions: list[str]) -> dict[str, dict[str, Any]]:
    """One ``teleop status --json`` report per session: ``{session/role: process}``."""
    out: dict[str, dict[str, Any]] = {}
    for s in sessions:
        r = subprocess.run(
            ["teleop", "status", "--json", "--count", "1", "--session", s], capture_output=True, text=True, timeout=60
        )
        line = r.stdout.splitlines()[0] if r.stdout else "{}"
        for role, proc in json.loads(line).get("processes", {}).items():
            out[f"{s}/{role}"] = proc
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--compare", default="tbps2,tdpa-cf", help="the two stabilizers")
    p.add_argument("--hold", type=float, default=60.0, help="seconds with the page open after it is drawn")
    p.add_argument("--every", type=float, default=5.0, help="seconds between status reports")
    p.add_argument("--port", type=int, default=8091, help="dashboard port")
    p.add_argument("--deadline", type=float, default=240.0, help="give up on the page after this many seconds")
    p.add_argument("demo_args", nargs="*", help="further teleop demo arguments (after --)")
    args = p.parse_args()
    from playwright.sync_api import sync_playwright

    names = args.compare.split(",")
    log = Path(tempfile.mkstemp(prefix="compare-page-", suffix=".log")[1])
    cmd = ["teleop", "demo", "--compare", args.compare, "--port", str(args.port), *args.demo_args]
    with log.open("w") as out:
        demo = subprocess.Popen(cmd, stdout=out, stderr=out, start_new_session=True)
    try:
        if wait_for(log, r"dashboard at (\S+)", 120.0) is None:
            print(f"compare_page: teleop demo did not start: {log.read_text()[-300:]}", file=sys.stderr)
            return 1
        t_url = time.monotonic()
        m = wait_for(log, r"pids (.+)\n", 30.0)
        pids = {k: int(v) for k, v in re.findall(r"(\S+)=(\d+)", m.group(1))} if m else {}
        session = re.search(r"session '([^']+)'", log.read_text())
        sessions = [session.group(1), f"{session.group(1)}-b"] if session else ["demo", "demo-b"]
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            while True:  # the URL is printed before the page answers when the machine is busy
                try:
                    page.goto(f"http://127.0.0.1:{args.port}/", timeout=int(args.deadline * 1e3))
                    break
                except Exception:
                    if time.monotonic() - t_url > args.deadline:
                        raise
                    time.sleep(0.25)
            t_drawn = None
            while time.monotonic() - t_url < args.deadline:
                if drawn(page.evaluate(CHARTS), names):
                    t_drawn = time.monotonic() - t_url
                    break
                time.sleep(0.25)
            print(f"page drawn            {t_drawn:.1f} s after the URL" if t_drawn else "page not drawn")
            first = status(sessions)
            before = {k: cpu_seconds(v) for k, v in pids.items()}
            t0 = time.monotonic()
            worst: dict[str, float] = {}
            last = first
            while time.monotonic() - t0 < args.hold:
                time.sleep(min(args.every, max(0.0, args.hold - (time.monotonic() - t0))))
                last = status(sessions)
                for k, proc in last.items():
                    if isinstance(proc.get("lateness_p99_s"), int | float):
                        worst[k] = max(worst.get(k, 0.0), proc["lateness_p99_s"])
            dt = time.monotonic() - t0
            cpu = {k: cpu_seconds(v) for k, v in pids.items()}
            browser.close()
        for k in pids:
            a, b = before[k], cpu[k]
            print(
                f"cpu    {k:12s} "
                + (f"{100 * (b - a) / dt:5.1f} % of a core" if a is not None and b is not None else "exited")
            )
        for k in sorted(worst):
            a, b = first.get(k, {}), last.get(k, {})
            ticks = (b.get("ticks") or 0) - (a.get("ticks") or 0)
            late = (b.get("late") or 0) - (a.get("late") or 0)
            share = f"  late > 0.5 ms {100 * late / ticks:.3f} % of {ticks} ticks" if ticks > 0 else ""
            print(f"loop   {k:18s} worst p99 {1e3 * worst[k]:.2f} ms{share}")
        return 0
    finally:
        stop_demo(demo, log)


if __name__ == "__main__":
    sys.exit(main())
