"""Dashboard benchmarks: sample-to-browser latency, update rate, CPU, memory, and the
dashboard's effect on the leader's loop.

Latency: the leader records (monotonic time, x0) every tick; the page records
(Date.now(), newest leader x0 drawn in the Position plot, an exact telemetry sample)
whenever the plot's data changes. Both clocks are read on this machine, so each drawn
value maps to the tick that produced it (the tick whose x0 is bit-equal).

    python bench/dashboard_bench.py [--seconds 20] [--soak-minutes 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.recording import load

ROOT = Path(__file__).resolve().parents[1]
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
HOOK = """() => {
  const c = Object.values(window.__viserTestpoints.uplots).map(v => v.chart)
      .find(c => c.root.textContent.startsWith('Position'));
  window.__bench = [];
  let last = null;
  setInterval(() => {
    const d = c.data[1];  // leader x0
    if (d !== last && d.length) { last = d; window.__bench.push([Date.now(), d[d.length - 1]]); }
  }, 2);
}"""


def teleop(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*command(), *args, "--quiet"], cwd=ROOT, text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


def cpu_seconds(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS"):
            return int(line.split()[1]) / 1024
    return float("nan")


def p99_lateness(rec: Path) -> float:
    return float(np.percentile(load(rec)["lateness"][1000:], 99) * 1e3)


def main() -> None:
    from playwright.sync_api import sync_playwright

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--soak-minutes", type=float, default=3.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    s = str(args.seconds + 10)

    # Leader loop without a dashboard.
    f0 = teleop(
        "follower",
        "--session",
        "b0",
        "--duration",
        s,
        "--listen",
        "tcp/127.0.0.1:18001",
        "--connect",
        "tcp/127.0.0.1:18000",
    )
    l0 = teleop(
        "leader", "--session", "b0", "--duration", s, "--listen", "tcp/127.0.0.1:18000", "--record", str(tmp / "l0.rec")
    )
    l0.communicate()
    f0.communicate()

    f1 = teleop(
        "follower",
        "--session",
        "b1",
        "--duration",
        s,
        "--listen",
        "tcp/127.0.0.1:18011",
        "--connect",
        "tcp/127.0.0.1:18010",
    )
    l1 = teleop(
        "leader", "--session", "b1", "--duration", s, "--listen", "tcp/127.0.0.1:18010", "--record", str(tmp / "l1.rec")
    )
    dash = teleop(
        "dashboard",
        "--session",
        "b1",
        "--port",
        "18080",
        "--connect",
        "tcp/127.0.0.1:18010",
        "--connect",
        "tcp/127.0.0.1:18011",
    )
    offset = time.time() - time.monotonic()
    time.sleep(4.0)  # start-up (imports, session, server)
    c_idle, t_idle = cpu_seconds(dash.pid), time.monotonic()
    time.sleep(5.0)  # telemetry flowing, no page open
    cpu_idle = (cpu_seconds(dash.pid) - c_idle) / (time.monotonic() - t_idle)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        page = b.new_page(viewport={"width": 1600, "height": 1000})
        for _ in range(100):
            try:
                page.goto("http://127.0.0.1:18080/")
                break
            except Exception:
                time.sleep(0.2)
        page.wait_for_function(
            "() => window.__viserTestpoints && window.__viserTestpoints.uplots && "
            "Object.keys(window.__viserTestpoints.uplots).length >= 3",
            timeout=30_000,
        )
        page.get_by_role("tab", name="Motion", exact=True).first.click(force=True)
        time.sleep(3.0)
        page.evaluate(HOOK)
        c0, t0 = cpu_seconds(dash.pid), time.monotonic()
        time.sleep(args.seconds - 5)
        cpu = (cpu_seconds(dash.pid) - c0) / (time.monotonic() - t0)
        drawn = np.array(page.evaluate("() => window.__bench"))
        page.get_by_role("tab", name="Status").click(force=True)
        time.sleep(2.0)
        status = page.evaluate("() => document.body.innerText")
        b.close()
    l1.communicate()
    f1.communicate()
    dash.terminate()
    dash.communicate()
    rec = load(tmp / "l1.rec")
    x0 = rec["x0"][:, 0]
    t_epoch = rec["wall"] + offset
    tick = {v: i for i, v in enumerate(x0.tolist())}  # the last tick of each value (a sine: none repeats)
    hits = [(t_ms / 1e3, tick[v]) for t_ms, v in drawn.tolist() if v in tick]
    lat = np.array([t - t_epoch[i] for t, i in hits])
    span = max((drawn[-1, 0] - drawn[0, 0]) / 1e3, 1e-9)
    pushed = status.split("Dashboard update rate:")[1].split("Hz")[0].strip(" *") if "update rate" in status else "?"
    print(f"# {os.cpu_count()} CPUs; leader + follower + dashboard + headless Chromium on this machine\n")
    print("| metric | value |")
    print("|---|---:|")
    print(f"| sample → drawn latency p50 | {np.median(lat) * 1e3:.0f} ms |")
    print(f"| sample → drawn latency p95 | {np.percentile(lat, 95) * 1e3:.0f} ms |")
    print(f"| plot updates pushed by the server (its status tab) | {pushed} Hz |")
    print(f"| plot updates seen by the page's 2 ms poll | {len(drawn) / span:.1f} Hz |")
    print(f"| dashboard CPU, no page / one page | {cpu_idle:.1%} / {cpu:.0%} of a core |")
    print(
        f"| leader p99 lateness without / with dashboard | {p99_lateness(tmp / 'l0.rec'):.2f} / "
        f"{p99_lateness(tmp / 'l1.rec'):.2f} ms |"
    )

    # Memory over a soak: telemetry at the full rate for soak-minutes, RSS every 10 s.
    mins = args.soak_minutes
    d = str(mins * 60 + 20)
    f2 = teleop(
        "follower",
        "--session",
        "b2",
        "--duration",
        d,
        "--listen",
        "tcp/127.0.0.1:18021",
        "--connect",
        "tcp/127.0.0.1:18020",
    )
    l2 = teleop("leader", "--session", "b2", "--duration", d, "--listen", "tcp/127.0.0.1:18020")
    dash = teleop(
        "dashboard",
        "--session",
        "b2",
        "--port",
        "18081",
        "--connect",
        "tcp/127.0.0.1:18020",
        "--connect",
        "tcp/127.0.0.1:18021",
    )
    time.sleep(10)
    rss = []
    end = time.monotonic() + mins * 60
    while time.monotonic() < end:
        rss.append(rss_mib(dash.pid))
        time.sleep(10)
    dash.terminate()
    dash.communicate()
    l2.terminate()
    f2.terminate()
    print(
        f"\nDashboard RSS over {mins:g} min of telemetry (every 10 s, MiB): first {rss[0]:.1f}, "
        f"max {max(rss):.1f}, last {rss[-1]:.1f}; growth after the first minute "
        f"{rss[-1] - rss[min(6, len(rss) - 1)]:+.1f} MiB"
    )


if __name__ == "__main__":
    main()
