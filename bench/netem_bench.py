"""netem proxy benchmarks.

1. Applied-delay accuracy at 2 × 1 kHz (the real leader and follower through the proxy,
   constant 50 ms each way): residual = release − arrival − scheduled delay, median and
   p99 (the proxy's own statistics over the last 2000 messages per direction).
2. Overhead of the proxy with no impairment against a direct link, same run: one-way
   latency leader → follower (arrival − send on the shared monotonic clock).
3. Sustained throughput: a blaster publishes N messages/s into both directions' tx keys;
   the receivers count what arrives, the queue depth must stay flat.

    python bench/netem_bench.py [--seconds 15] [--rate 10000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.recording import load

ROOT = Path(__file__).resolve().parents[1]

BLAST = r"""
import sys, time, json, threading, zenoh
from tbps_teleop.runtime.link import zenoh_config
session, port_net, rate, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
conf = zenoh_config(["tcp/127.0.0.1:17950"], [f"tcp/127.0.0.1:{port_net}"])
counts = {"l2f": 0, "f2l": 0}
lat = []
def cb(d):
    def f(s):
        counts[d] += 1
        b = s.payload.to_bytes()
        if counts[d] % 50 == 0:
            lat.append(time.monotonic() - float(b[:20]))
    return f
with zenoh.open(conf) as z:
    for d in counts:
        z.declare_subscriber(f"teleop/{session}/{d}/rx", cb(d))
    pubs = {d: z.declare_publisher(f"teleop/{session}/{d}/tx", express=True) for d in counts}
    time.sleep(2.0)
    t0 = time.monotonic(); k = 0; pad = b"x" * 80
    while time.monotonic() - t0 < seconds:
        k += 1
        wait = t0 + k / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        msg = f"{time.monotonic():20.9f}".encode() + pad
        for p in pubs.values():
            p.put(msg)
    sent = k
    time.sleep(1.0)
    print(json.dumps({"sent_per_dir": sent, "received": counts, "wall": time.monotonic() - t0 - 1.0,
                      "lat_p50": sorted(lat)[len(lat) // 2] if lat else None,
                      "lat_p99": sorted(lat)[int(len(lat) * 0.99)] if lat else None}))
"""


def teleop(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(command(*args), cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def netem_get(session: str, ep: str) -> dict:
    r = subprocess.run(
        [*command(), "netem", "get", "--session", session, "--connect", ep],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    return json.loads(r.stdout)


def one_way(frec: Path) -> tuple[float, float]:
    f = load(frec)
    ok = np.isfinite(f["rx_latency"])
    seq, lat = f["rx_seq"][ok][1000:], f["rx_latency"][ok][1000:]
    lat = lat[np.concatenate([[True], np.diff(seq) != 0])]
    return float(np.median(lat) * 1e3), float(np.percentile(lat, 99) * 1e3)


def pair(tmp: Path, name: str, seconds: float, proxy: list[str] | None) -> tuple[Path, dict | None]:
    s = ["--session", name, "--duration", str(seconds), "--quiet"]
    link = ["--link", "proxy"] if proxy is not None else []
    net = None
    if proxy is not None:
        net = teleop(
            "netem",
            "--session",
            name,
            "--listen",
            "tcp/127.0.0.1:17902",
            "--connect",
            "tcp/127.0.0.1:17900",
            "--connect",
            "tcp/127.0.0.1:17901",
            "--quiet",
            *proxy,
        )
    fol = teleop(
        "follower",
        *s,
        *link,
        "--listen",
        "tcp/127.0.0.1:17901",
        "--connect",
        "tcp/127.0.0.1:17900",
        "--record",
        str(tmp / f"{name}.rec"),
    )
    lead = teleop("leader", *s, *link, "--listen", "tcp/127.0.0.1:17900")
    lead.communicate()
    fol.communicate()
    stats = None
    if net is not None:
        stats = netem_get(name, "tcp/127.0.0.1:17902")
        net.terminate()
        net.communicate()
    return tmp / f"{name}.rec", stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--rate", type=float, default=10_000.0, help="messages/s per direction for the blast")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())

    _, stats = pair(tmp, "acc", args.seconds, ["--set", "l2f.delay.base=0.05", "--set", "f2l.delay.base=0.05"])
    assert stats is not None
    print("| applied delay 50 ms, 2 × 1 kHz | messages | residual p50 ms | residual p99 ms |")
    print("|---|---:|---:|---:|")
    for d in ("l2f", "f2l"):
        s = stats["stats"][d]
        print(f"| {d} | {s['sent']} | {s['residual_p50_s'] * 1e3:.3f} | {s['residual_p99_s'] * 1e3:.3f} |")

    direct, _ = pair(tmp, "direct", args.seconds, None)
    proxied, _ = pair(tmp, "proxied", args.seconds, [])
    print("\n| one-way leader → follower, no impairment | p50 ms | p99 ms |")
    print("|---|---:|---:|")
    for name, rec in (("direct link", direct), ("through the proxy", proxied)):
        p50, p99 = one_way(rec)
        print(f"| {name} | {p50:.3f} | {p99:.3f} |")

    net = teleop(
        "netem", "--session", "blast", "--listen", "tcp/127.0.0.1:17951", "--connect", "tcp/127.0.0.1:17950", "--quiet"
    )
    time.sleep(1.0)
    b = subprocess.run(
        [sys.executable, "-c", BLAST, "blast", "17951", str(args.rate), str(args.seconds)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    res = json.loads(b.stdout.strip().splitlines()[-1])
    st = netem_get("blast", "tcp/127.0.0.1:17951")
    net.terminate()
    net.communicate()
    total_in = res["sent_per_dir"] * 2
    total_out = sum(res["received"].values())
    print(
        "\n| throughput, both directions | offered msg/s | delivered msg/s | delivered | queue at end | "
        "latency p50 ms | p99 ms |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    print(
        f"| 100-byte messages | {total_in / args.seconds:,.0f} | {total_out / args.seconds:,.0f} | "
        f"{total_out / total_in:.1%} | {st['stats']['l2f']['queue'] + st['stats']['f2l']['queue']} | "
        f"{res['lat_p50'] * 1e3:.2f} | {res['lat_p99'] * 1e3:.2f} |"
    )


if __name__ == "__main__":
    main()
