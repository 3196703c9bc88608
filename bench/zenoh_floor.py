"""What zenoh-python alone costs a leader/follower pair at 1 kHz: the CPU floor under
the live processes' own work.

Two processes on loopback, as the live pair's traffic, doing nothing else:

* ``pub``: publishes a 120-byte payload every 1 ms (sleep-paced) and subscribes to the
  replies, as the leader does;
* ``echo``: subscribes and publishes one reply per message, as the follower does.

Each prints its CPU (user + system, % of a core) over the window; the driver runs both
and prints a Markdown row. The variants: ``default`` (peer, TCP), ``express``
(publishers skip batching), ``noqos`` (``transport/unicast/qos/enabled: false``),
``udp``, and ``direct`` (express, with the subscriber callbacks run on zenoh's receiving
thread, ``zenoh.handlers.Callback(f, indirect=False)``, instead of handed to a Python
thread of their own).

    python bench/zenoh_floor.py [--seconds 10] [--variant default]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import zenoh

PAYLOAD = bytes(120)
ENDPOINT = "127.0.0.1:7996"


def _config(role: str, variant: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    ep = f"{'udp' if variant == 'udp' else 'tcp'}/{ENDPOINT}"
    conf.insert_json5("listen/endpoints" if role == "echo" else "connect/endpoints", json.dumps([ep]))
    if variant == "noqos":
        conf.insert_json5("transport/unicast/qos/enabled", "false")
    return conf


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def role_main(role: str, variant: str, seconds: float) -> None:
    """Run one side for ``seconds`` and print ``role cpu_percent messages``."""
    express = variant in ("express", "direct")

    def handler(f: Callable[[zenoh.Sample], None]) -> Any:
        return zenoh.handlers.Callback(f, indirect=False) if variant == "direct" else f

    got = [0]
    with zenoh.open(_config(role, variant)) as session:
        if role == "echo":
            pub = session.declare_publisher("floor/f2l", express=express)

            def reply(sample: zenoh.Sample) -> None:
                sample.payload.to_bytes()
                got[0] += 1
                pub.put(PAYLOAD)

            sub = session.declare_subscriber("floor/l2f", handler(reply))
            time.sleep(1.5)  # the publisher connects and starts
            c0, t0 = _cpu(), time.monotonic()
            time.sleep(seconds)
            print(f"echo {100 * (_cpu() - c0) / (time.monotonic() - t0):.1f} {got[0]}", flush=True)
            sub.undeclare()  # no reply after the session closes
        else:
            pub = session.declare_publisher("floor/l2f", express=express)

            def count(sample: zenoh.Sample) -> None:
                sample.payload.to_bytes()
                got[0] += 1

            session.declare_subscriber("floor/f2l", handler(count))
            time.sleep(1.0)
            c0 = _cpu()
            t0 = due = time.monotonic()
            while time.monotonic() - t0 < seconds:
                due += 1e-3
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                pub.put(PAYLOAD)
            print(f"pub {100 * (_cpu() - c0) / (time.monotonic() - t0):.1f} {got[0]}", flush=True)
            time.sleep(1.0)  # the echo side finishes its window


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--variant", choices=("default", "express", "noqos", "udp", "direct"), default="express")
    ap.add_argument("--role", choices=("pub", "echo"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role:
        role_main(args.role, args.variant, args.seconds)
        return
    cmd = [sys.executable, __file__, "--seconds", str(args.seconds), "--variant", args.variant, "--role"]
    echo = subprocess.Popen([*cmd, "echo"], stdout=subprocess.PIPE, text=True)
    time.sleep(0.7)
    pub = subprocess.run([*cmd, "pub"], stdout=subprocess.PIPE, text=True, check=True)
    out_echo, _ = echo.communicate(timeout=args.seconds + 30)
    _, cpu_pub, replies = pub.stdout.split()
    _, cpu_echo, msgs = out_echo.split()
    print("| variant | publisher + subscriber (leader-like), % of a core | echo (follower-like) | messages |")
    print("|---|---:|---:|---:|")
    print(f"| {args.variant} | {cpu_pub} | {cpu_echo} | {msgs} received, {replies} replies |")


if __name__ == "__main__":
    main()
