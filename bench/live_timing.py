"""Loop timing of the live processes and one-way latency against bare Zenoh.

1. The leader alone (idle machine), then leader + follower (+ netem proxy when
   ``--with-netem``): tick lateness median/p99/max, late (> 0.5 ms) and skipped ticks,
   CPU per process (rusage / wall).
2. One-way latency leader → follower with ``link: direct`` (arrival − send on the
   shared monotonic clock), against a bare Zenoh pub/sub of the same payload at 1 kHz
   measured in the same run.

3. ``--scenario demo``: ``teleop demo`` as users run it (leader, follower, proxy with
   the 100 + 20 sin(t) ms network, dashboard), with ``--browser`` one headless
   Chromium page open on the dashboard: per-process CPU (``/proc``, whole run), loop
   lateness p50/p99/max from the decimated telemetry samples (100 Hz of each loop),
   skipped ticks, the proxy's release residual, and (``--scenario rtt``: leader,
   follower and proxy at a constant 100 ms each way) the round trip against 200 ms.
   ``--tree DIR`` runs another checkout (for before/after in one session); ``--pin`` runs
   ``teleop demo --pin``.

    python bench/live_timing.py [--seconds 20]
    python bench/live_timing.py --scenario demo [--browser] [--seconds 600] [--tree DIR] [--pin]
    python bench/live_timing.py --scenario rtt [--seconds 60] [--tree DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tbps_teleop.runtime.auth import Authenticator, load_key, open_telemetry
from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.link import DEFAULT_PORTS, zenoh_config
from tbps_teleop.runtime.recording import load

ROOT = Path(__file__).resolve().parents[1]

BARE = r"""
import sys, time, threading, json, zenoh, numpy as np
from tbps_teleop.runtime.link import zenoh_config
from tbps_teleop.runtime.wire import encode
from tbps_teleop.core.messages import L2F
role, port, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
if role == "sub":
    conf = zenoh_config([f"tcp/127.0.0.1:{port}"], [])
    lat = []
    done = threading.Event()
    def cb(s):
        lat.append(time.monotonic() - float(s.payload.to_bytes()[-24:].decode()))
        if len(lat) >= n: done.set()
    with zenoh.open(conf) as z:
        z.declare_subscriber("bench/bare", cb)
        print("ready", flush=True)
        done.wait(n / 1000 + 30)
    print(json.dumps(lat))
else:
    conf = zenoh_config([], [f"tcp/127.0.0.1:{port}"])
    with zenoh.open(conf) as z:
        pub = z.declare_publisher("bench/bare", congestion_control=zenoh.CongestionControl.DROP,
                                  priority=zenoh.Priority.REAL_TIME, express=True)
        time.sleep(1.0)
        body = encode("l2f", 1, 0, 0.0, 1e-3, L2F(*(np.zeros(1) for _ in range(4))))
        t0 = time.monotonic()
        for k in range(n + 200):
            while time.monotonic() < t0 + k * 1e-3:
                time.sleep(max(0.0, t0 + k * 1e-3 - time.monotonic()))
            pub.put(body + f"{time.monotonic():24.9f}".encode())
"""


def run(role: str, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*command(), role, *args], cwd=ROOT, text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


def wait_usage(p: subprocess.Popen[str], started: float) -> float:
    """Wait for ``p``; the CPU fraction of one core its control loop reported."""
    _, err = p.communicate()
    for line in err.splitlines():
        if "cpu=" in line:
            return float(line.split("cpu=")[1].split("%")[0]) / 100
    raise RuntimeError(f"no cpu line in: {err}")


def timing(rec: Path, warmup: int = 1000) -> dict[str, float]:
    r = load(rec)
    lat = r["lateness"][warmup:]
    return {
        "ticks": len(r["t"]),
        "p50_ms": float(np.median(lat) * 1e3),
        "p99_ms": float(np.percentile(lat, 99) * 1e3),
        "max_ms": float(lat.max() * 1e3),
        "late": int((lat > 5e-4).sum()),
    }


def _cpu(pid: int) -> float | None:
    """User + system CPU seconds of a process (all threads), from /proc."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def demo(args: argparse.Namespace) -> None:
    """``teleop demo`` (or leader + follower + proxy for ``rtt``) measured from outside."""
    import re
    import signal
    import threading

    import msgpack
    import zenoh

    tree = Path(args.tree).resolve() if args.tree else ROOT
    port = 18080
    session = f"bench{os.getpid()}"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs: dict[str, subprocess.Popen[str]] = {}
    if args.scenario == "demo":
        d = subprocess.Popen(
            [
                *command(),
                "demo",
                "--session",
                session,
                "--port",
                str(port),
                "--duration",
                str(args.seconds + 30),
                *(["--pin"] if args.pin else []),
            ],
            cwd=tree,
            env=env,
            text=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        assert d.stdout is not None
        line = ""
        for line in d.stdout:
            if "pids" in line:
                break
        pids = {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", line.split("pids", 1)[1])}
    else:
        net = ["--set", "l2f.delay.base=0.1", "--set", "f2l.delay.base=0.1"]
        s = ["--session", session, "--quiet", "--duration", str(args.seconds + 30)]
        for role, extra in (("leader", ["--link", "proxy"]), ("follower", ["--link", "proxy"]), ("netem", net)):
            procs[role] = subprocess.Popen(
                [*command(), role, *s, *extra],
                cwd=tree,
                env=env,
                text=True,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
            )
        pids = {r: p.pid for r, p in procs.items()}
    lateness: dict[str, list[float]] = {"leader": [], "follower": []}
    rtt: list[float] = []
    last: dict[str, dict] = {}
    lock = threading.Lock()
    recording = threading.Event()

    key = load_key(session=session)  # the demo's per-run key, stored while it runs (keyless: the others)
    auth = Authenticator(session) if key is None else Authenticator(session, key)

    def on_tel(sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        msg = open_telemetry(auth, data)
        if msg is None:  # a --tree from before telemetry was tagged
            try:
                msg = msgpack.unpackb(data, raw=False)
            except Exception:
                return
        role = msg.get("role")
        with lock:
            last[role] = msg
            if not recording.is_set() or role not in lateness:
                return
            lateness[role] += [float(x) for x in msg["samples"]["lateness"]]
            if role == "leader":
                rtt.extend(float(x) for x in msg["samples"]["rtt"] if x == x)

    conf = zenoh_config((), [f"tcp/127.0.0.1:{p}" for p in DEFAULT_PORTS.values()])
    browser = pw = None
    try:
        with zenoh.open(conf) as z:
            z.declare_subscriber(f"teleop/{session}/telemetry/*", on_tel)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not {"leader", "follower"} <= set(last):
                time.sleep(0.2)
            if args.browser:
                from playwright.sync_api import sync_playwright

                pw = sync_playwright().start()
                browser = pw.chromium.launch(
                    executable_path="/usr/bin/chromium",
                    args=[
                        "--no-sandbox",
                        "--disable-gpu",
                        "--disable-background-networking",
                        "--disable-component-update",
                        "--disable-sync",
                        "--no-first-run",
                    ],
                )
                page = browser.new_page(viewport={"width": 1600, "height": 1000})
                page.goto(f"http://127.0.0.1:{port}/", timeout=120_000)
                page.get_by_text("Margins").first.wait_for(timeout=120_000)  # the first tab's first plot
            time.sleep(10.0)  # settle: start-up transients are not the steady state measured
            loop0 = {r: dict(last[r]["loop"]) for r in ("leader", "follower")}
            cpu0 = {r: _cpu(p) for r, p in pids.items()}
            t0 = time.monotonic()
            recording.set()
            time.sleep(args.seconds)
            recording.clear()
            wall = time.monotonic() - t0
            cpu1 = {r: _cpu(p) for r, p in pids.items()}
            with lock:
                loop1 = {r: dict(last[r]["loop"]) for r in ("leader", "follower")}
                netem = (last.get("netem") or {}).get("netem", {})
    finally:
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
        if args.scenario == "demo":
            os.killpg(d.pid, signal.SIGINT)
            d.wait(30)
        for p in procs.values():
            p.send_signal(signal.SIGINT)
            p.wait(30)
    label = f"{args.scenario}{' + browser' if args.browser else ''}, {tree.name}"
    print(f"\n# {label}: {args.seconds:g} s measured after 10 s settling, {os.cpu_count()} CPUs\n")
    print("| process | CPU of a core | lateness p50 ms | p99 ms | max ms (of samples) | skipped |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in pids:
        c = f"{100 * (cpu1[r] - cpu0[r]) / wall:.1f} %" if cpu0.get(r) is not None and cpu1.get(r) is not None else "–"
        if lateness.get(r):
            x = np.array(lateness[r]) * 1e3
            sk = loop1[r]["skipped"] - loop0[r]["skipped"]
            print(f"| {r} | {c} | {np.median(x):.3f} | {np.percentile(x, 99):.3f} | {x.max():.2f} | {sk} |")
        else:
            print(f"| {r} | {c} | | | | |")
    stats = netem.get("stats", {})
    res = [stats[d].get("residual_p99_s") for d in ("l2f", "f2l") if d in stats]
    if res and all(v is not None for v in res):
        print(
            f"\nproxy release residual p99 (last 2000 per direction): "
            f"l2f {res[0] * 1e3:.3f} ms, f2l {res[1] * 1e3:.3f} ms"
        )
    if args.scenario == "rtt" and rtt:
        x = np.array(rtt) * 1e3
        print(
            f"round trip at 100 ms each way: median {np.median(x):.2f} ms, p99 {np.percentile(x, 99):.2f} ms, "
            f"max {x.max():.2f} ms ({len(x)} samples)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--scenario", choices=("processes", "demo", "rtt"), default="processes")
    ap.add_argument("--browser", action="store_true", help="demo: one headless Chromium page on the dashboard")
    ap.add_argument("--tree", help="run the processes of another checkout (before/after)")
    ap.add_argument("--pin", action="store_true", help="demo: teleop demo --pin (each process's threads on one core)")
    args = ap.parse_args()
    if args.scenario != "processes":
        demo(args)
        return
    s = str(args.seconds)
    tmp = Path(tempfile.mkdtemp())
    print(f"# {os.cpu_count()} CPUs, Python {sys.version.split()[0]}, {args.seconds:g} s per run\n")
    print("| scenario | process | ticks | lateness p50 ms | p99 ms | max ms | late > 0.5 ms | CPU of a core |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")

    t0 = time.monotonic()
    lead = run(
        "leader",
        "--listen",
        "tcp/127.0.0.1:17700",
        "--duration",
        s,
        "--record",
        str(tmp / "idle.rec"),
        "--session",
        "bench-idle",
    )
    cpu = wait_usage(lead, t0)
    t = timing(tmp / "idle.rec")
    print(
        f"| leader alone | leader | {t['ticks']} | {t['p50_ms']:.3f} | {t['p99_ms']:.3f} | {t['max_ms']:.2f} "
        f"| {t['late']} | {cpu:.0%} |"
    )

    t0 = time.monotonic()
    fol = run(
        "follower",
        "--listen",
        "tcp/127.0.0.1:17701",
        "--duration",
        s,
        "--record",
        str(tmp / "f.rec"),
        "--session",
        "bench-pair",
    )
    lead = run(
        "leader",
        "--connect",
        "tcp/127.0.0.1:17701",
        "--duration",
        s,
        "--record",
        str(tmp / "l.rec"),
        "--session",
        "bench-pair",
    )
    cpu_l, cpu_f = wait_usage(lead, t0), wait_usage(fol, t0)
    for name, rec, cpu in (("leader", "l.rec", cpu_l), ("follower", "f.rec", cpu_f)):
        t = timing(tmp / rec)
        print(
            f"| leader + follower | {name} | {t['ticks']} | {t['p50_ms']:.3f} | {t['p99_ms']:.3f} | "
            f"{t['max_ms']:.2f} | {t['late']} | {cpu:.0%} |"
        )

    f = load(tmp / "f.rec")
    live = f["rx_latency"][1000:]
    live = live[np.isfinite(live)]
    # rx_latency repeats while a packet is held; keep one value per received packet.
    seq = f["rx_seq"][1000:][np.isfinite(f["rx_latency"][1000:])]
    live = live[np.concatenate([[True], np.diff(seq) != 0])]

    n = int(args.seconds * 1000)
    sub = subprocess.Popen(
        [sys.executable, "-c", BARE, "sub", "17702", str(n)], cwd=ROOT, text=True, stdout=subprocess.PIPE
    )
    assert sub.stdout is not None
    sub.stdout.readline()
    pub = subprocess.Popen([sys.executable, "-c", BARE, "pub", "17702", str(n)], cwd=ROOT)
    out, _ = sub.communicate()
    pub.kill()
    import json

    bare = np.array(json.loads(out.strip().splitlines()[-1]))[200:]
    print("\n| one-way latency, 1 kHz, loopback | packets | p50 ms | p99 ms |")
    print("|---|---:|---:|---:|")
    for name, x in (("leader → follower (link: direct)", live), ("bare zenoh pub/sub, same payload", bare)):
        print(f"| {name} | {len(x)} | {np.median(x) * 1e3:.3f} | {np.percentile(x, 99) * 1e3:.3f} |")


if __name__ == "__main__":
    main()
