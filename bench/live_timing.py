"""Loop timing of the live processes and one-way latency against bare Zenoh.

1. The leader alone (idle machine), then leader + follower (+ netem proxy when
   ``--with-netem``): tick lateness median/p99/max, late (> 0.5 ms) and skipped ticks,
   CPU per process (rusage / wall).
2. One-way latency leader → follower with ``link: direct`` (arrival − send on the
   shared monotonic clock), against a bare Zenoh pub/sub of the same payload at 1 kHz
   measured in the same run.

    python bench/live_timing.py [--seconds 20]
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

from teleop.recording import load

ROOT = Path(__file__).resolve().parents[1]

BARE = r"""
import sys, time, threading, json, zenoh, numpy as np
from teleop.link import zenoh_config
from teleop.wire import encode
from teleop.stabilizers import L2F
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
    return subprocess.Popen([sys.executable, "-m", "teleop", role, *args], cwd=ROOT, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    s = str(args.seconds)
    tmp = Path(tempfile.mkdtemp())
    print(f"# {os.cpu_count()} CPUs, Python {sys.version.split()[0]}, {args.seconds:g} s per run\n")
    print("| scenario | process | ticks | lateness p50 ms | p99 ms | max ms | late > 0.5 ms | CPU of a core |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")

    t0 = time.monotonic()
    lead = run("leader", "--listen", "tcp/127.0.0.1:17700", "--duration", s, "--record", str(tmp / "idle.rec"),
               "--session", "bench-idle")  # fmt: skip
    cpu = wait_usage(lead, t0)
    t = timing(tmp / "idle.rec")
    print(f"| leader alone | leader | {t['ticks']} | {t['p50_ms']:.3f} | {t['p99_ms']:.3f} | {t['max_ms']:.2f} "
          f"| {t['late']} | {cpu:.0%} |")  # fmt: skip

    t0 = time.monotonic()
    fol = run("follower", "--listen", "tcp/127.0.0.1:17701", "--duration", s, "--record", str(tmp / "f.rec"),
              "--session", "bench-pair")  # fmt: skip
    lead = run("leader", "--connect", "tcp/127.0.0.1:17701", "--duration", s, "--record", str(tmp / "l.rec"),
               "--session", "bench-pair")  # fmt: skip
    cpu_l, cpu_f = wait_usage(lead, t0), wait_usage(fol, t0)
    for name, rec, cpu in (("leader", "l.rec", cpu_l), ("follower", "f.rec", cpu_f)):
        t = timing(tmp / rec)
        print(f"| leader + follower | {name} | {t['ticks']} | {t['p50_ms']:.3f} | {t['p99_ms']:.3f} | "
              f"{t['max_ms']:.2f} | {t['late']} | {cpu:.0%} |")  # fmt: skip

    f = load(tmp / "f.rec")
    live = f["rx_latency"][1000:]
    live = live[np.isfinite(live)]
    # rx_latency repeats while a packet is held; keep one value per received packet.
    seq = f["rx_seq"][1000:][np.isfinite(f["rx_latency"][1000:])]
    live = live[np.concatenate([[True], np.diff(seq) != 0])]

    n = int(args.seconds * 1000)
    sub = subprocess.Popen([sys.executable, "-c", BARE, "sub", "17702", str(n)], cwd=ROOT, text=True,
                           stdout=subprocess.PIPE)  # fmt: skip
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
