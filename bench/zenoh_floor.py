"""What zenoh-python alone costs a leader/follower pair at 1 kHz: the CPU floor under
the live processes' own work.

Two processes on loopback, as the live pair's traffic, doing nothing else:

* ``pub``: publishes a 120-byte payload every 1 ms (sleep-paced) and subscribes to the
  replies, as the leader does;
* ``echo``: subscribes and publishes one reply per message, as the follower does.

* with ``--relay``, a third process between them as the netem proxy is: it subscribes
  to both directions and republishes every message (``.../tx`` → ``.../rx``), with no
  delay.
* with ``--relay-delay S``, the relay holds every message ``S`` s before republishing it,
  as the proxy does with a constant delay: a heap under a lock, and a release thread that
  sleeps until the earliest due time (a timed acquire of a lock the callbacks release when
  a message due sooner arrives). Every message then wakes that thread once, as in the
  proxy; no loss, jitter or statistics.
* with ``--clocked``, the follower-like side is ``clocked`` instead of ``echo``: it
  publishes on its own sleep-paced clock every ``--follower-period`` (default 1.25 ms,
  the live follower's ΔT_F) and subscribes to the publisher, as the follower does; the
  publisher then receives its messages at that rate.

Each prints its CPU (user + system, % of a core) over the window; the driver runs them
and prints a Markdown row. The variants: ``default`` (peer, TCP), ``express``
(publishers skip batching), ``noqos`` (``transport/unicast/qos/enabled: false``),
``udp``, and ``direct`` (express, with the subscriber callbacks run on zenoh's receiving
thread, ``zenoh.handlers.Callback(f, indirect=False)``, instead of handed to a Python
thread of their own), ``poll`` (express; the publisher's and the clocked side's
subscribers queue their samples in a channel that their loop empties each tick with
``try_recv``: no Python callback thread), and ``tick`` (express; the publisher and the
clocked side send what one compiled call writes, tagged by the product's sealer, and check
and read what they receive: what a live side would still run in Python if its whole tick
were compiled, ``bench/compiled_tick.py``).

With ``--footprint``, each role first builds what the live process of its role holds in
memory (the leader's and the follower's endpoint of the demo's configuration, with their
compiled kernels loaded; the proxy's modules), and then runs the same loop: what the
product's size alone (its modules, its kernels, its address space) costs the floor's
traffic, with none of its per-tick work.

    python bench/zenoh_floor.py [--seconds 10] [--variant default] [--relay] [--footprint]
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import itertools
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

PAYLOAD = bytes(120)
ENDPOINT = "127.0.0.1:7996"


def _config(role: str, variant: str, listener: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    ep = f"{'udp' if variant == 'udp' else 'tcp'}/{ENDPOINT}"
    conf.insert_json5("listen/endpoints" if role == listener else "connect/endpoints", json.dumps([ep]))
    if variant == "noqos":
        conf.insert_json5("transport/unicast/qos/enabled", "false")
    return conf


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def _footprint(role: str) -> object:
    """What the live process of ``role`` holds before its loop starts (kept alive by the
    caller): the endpoint of the demo's configuration, or (the relay) the proxy's modules."""
    if role == "relay":
        import tbps_teleop.netem.main as netem

        return netem
    from tbps_teleop.core import config
    from tbps_teleop.follower.endpoint import FollowerEndpoint
    from tbps_teleop.leader.endpoint import LeaderEndpoint
    from tbps_teleop.runtime.auth import Authenticator

    cls = LeaderEndpoint if role == "pub" else FollowerEndpoint
    return cls(config.load_live("demo", []), Authenticator("floor", bytes(32)))


def role_main(
    role: str,
    variant: str,
    seconds: float,
    relay: bool,
    follower_period: float = 1.25e-3,
    footprint: bool = False,
    relay_delay: float = 0.0,
) -> None:
    """Run one side for ``seconds`` and print ``role cpu_percent messages`` (with
    ``footprint``, after building what the live process of its role holds; the relay
    holds each message ``relay_delay`` s)."""
    held = _footprint(role) if footprint else None  # noqa: F841 (alive for the run)
    express = variant in ("express", "direct", "poll", "tick")
    tx, rx = ("/tx", "/rx") if relay else ("", "")

    def handler(f: Callable[[zenoh.Sample], None]) -> Any:
        return zenoh.handlers.Callback(f, indirect=False) if variant == "direct" else f

    got = [0]
    with zenoh.open(_config(role, variant, "relay" if relay else "echo")) as session:
        if role == "relay":
            pubs = {d: session.declare_publisher(f"floor/{d}/rx", express=express) for d in ("l2f", "f2l")}

            def put(d: str, data: bytes) -> None:
                with contextlib.suppress(zenoh.ZError):  # a message in flight as the session closes
                    pubs[d].put(data)

            hold = _delayer(relay_delay, put) if relay_delay > 0 else None

            def forward(d: str) -> Callable[[zenoh.Sample], None]:
                def cb(sample: zenoh.Sample) -> None:
                    got[0] += 1
                    if hold is None:
                        put(d, sample.payload.to_bytes())
                    else:
                        hold(d, sample.payload.to_bytes())

                return cb

            subs = [session.declare_subscriber(f"floor/{d}/tx", handler(forward(d))) for d in ("l2f", "f2l")]
            time.sleep(2.0)  # the others connect and start
            c0, t0 = _cpu(), time.monotonic()
            time.sleep(seconds)
            print(f"relay {100 * (_cpu() - c0) / (time.monotonic() - t0):.1f} {got[0]}", flush=True)
            for sub in subs:
                sub.undeclare()
        elif role == "clocked":
            pub = session.declare_publisher(f"floor/f2l{tx}", express=express)
            check = _checker(variant, "l2f")

            def take(sample: zenoh.Sample) -> None:
                check(sample.payload.to_bytes())
                got[0] += 1

            sub = _subscribe(session, f"floor/l2f{rx}", handler(take), variant == "poll")
            time.sleep(1.5)  # the publisher connects and starts
            make = _maker(variant, "f2l")
            print(f"clocked {_paced(pub, follower_period, seconds, _poller(sub, got), make)} {got[0]}", flush=True)
        elif role == "echo":
            pub = session.declare_publisher(f"floor/f2l{tx}", express=express)

            def reply(sample: zenoh.Sample) -> None:
                sample.payload.to_bytes()
                got[0] += 1
                pub.put(PAYLOAD)

            sub = session.declare_subscriber(f"floor/l2f{rx}", handler(reply))
            time.sleep(1.5)  # the publisher connects and starts
            c0, t0 = _cpu(), time.monotonic()
            time.sleep(seconds)
            print(f"echo {100 * (_cpu() - c0) / (time.monotonic() - t0):.1f} {got[0]}", flush=True)
            sub.undeclare()  # no reply after the session closes
        else:
            pub = session.declare_publisher(f"floor/l2f{tx}", express=express)
            check = _checker(variant, "f2l")

            def count(sample: zenoh.Sample) -> None:
                check(sample.payload.to_bytes())
                got[0] += 1

            sub = _subscribe(session, f"floor/f2l{rx}", handler(count), variant == "poll")
            time.sleep(1.0)
            print(f"pub {_paced(pub, 1e-3, seconds, _poller(sub, got), _maker(variant, 'l2f'))} {got[0]}", flush=True)
            time.sleep(1.0)  # the other side finishes its window


def _delayer(delay: float, put: Callable[[str, bytes], None]) -> Callable[[str, bytes], None]:
    """What holds a message ``delay`` s and then ``put``s it: a heap of due times (monotonic
    clock, s) and a daemon release thread; returns the callbacks' function."""
    heap: list[tuple[float, int, str, bytes]] = []
    lock, wake, count = threading.Lock(), threading.Lock(), itertools.count()
    wake.acquire()

    def hold(d: str, data: bytes) -> None:
        due = time.monotonic() + delay
        with lock:
            sooner = not heap or due < heap[0][0]
            heapq.heappush(heap, (due, next(count), d, data))
        if sooner:
            with contextlib.suppress(RuntimeError):  # already woken
                wake.release()

    def release() -> None:
        while True:
            with lock:
                wait = heap[0][0] - time.monotonic() if heap else None
            if wait is None:
                wake.acquire()
            elif wait > 0:
                wake.acquire(timeout=wait)
            with lock:
                now, batch = time.monotonic(), []
                while heap and heap[0][0] <= now:
                    batch.append(heapq.heappop(heap))
            for _, _, d, data in batch:
                put(d, data)

    threading.Thread(target=release, name="floor-release", daemon=True).start()
    return hold


def _maker(variant: str, purpose: str) -> Callable[[float], bytes] | None:
    """Variant ``tick``: what a sender's tick at clock ``now`` (s) puts; else None (:data:`PAYLOAD`)."""
    if variant != "tick":
        return None
    from compiled_tick import sender

    return sender(purpose)


def _checker(variant: str, purpose: str) -> Callable[[bytes], object]:
    """What a receiver does with a packet's bytes: nothing, or (``tick``) check and read them."""
    if variant != "tick":
        return lambda data: None
    from compiled_tick import receiver

    return receiver(purpose)


def _subscribe(session: zenoh.Session, key: str, callback: Any, poll: bool) -> Any:
    """A subscriber with ``callback``, or (``poll``) one whose samples wait in a channel
    for the loop to take."""
    return session.declare_subscriber(key, zenoh.handlers.FifoChannel(1024) if poll else callback)


def _poller(sub: Any, got: list[int]) -> Callable[[], None] | None:
    """What the loop runs every tick to take a polled subscriber's samples (None: a callback's)."""
    if not hasattr(sub, "try_recv") or sub.handler is None:
        return None

    def poll() -> None:
        while (sample := sub.try_recv()) is not None:
            sample.payload.to_bytes()
            got[0] += 1

    return poll


def _paced(
    pub: zenoh.Publisher,
    period: float,
    seconds: float,
    poll: Callable[[], None] | None = None,
    make: Callable[[float], bytes] | None = None,
) -> str:
    """Publish :data:`PAYLOAD` (or what ``make`` returns for the tick's clock) every
    ``period`` s (sleep-paced) for ``seconds``, first taking what ``poll`` finds; returns
    the CPU share over it, % of a core."""
    c0 = _cpu()
    t0 = due = time.monotonic()
    while time.monotonic() - t0 < seconds:
        due += period
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        if poll is not None:
            poll()
        pub.put(PAYLOAD if make is None else make(time.monotonic()))
    return f"{100 * (_cpu() - c0) / (time.monotonic() - t0):.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument(
        "--variant", choices=("default", "express", "noqos", "udp", "direct", "poll", "tick"), default="express"
    )
    ap.add_argument("--relay", action="store_true", help="a proxy-like relay process between the two")
    ap.add_argument("--clocked", action="store_true", help="the follower-like side on its own clock, not an echo")
    ap.add_argument("--follower-period", type=float, default=1.25e-3, help="the clocked side's period, s")
    ap.add_argument("--relay-delay", type=float, default=0.0, help="the relay holds each message this long, s")
    ap.add_argument("--footprint", action="store_true", help="each role first builds its live process's endpoint")
    ap.add_argument("--role", choices=("pub", "echo", "clocked", "relay"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role:
        role_main(
            args.role, args.variant, args.seconds, args.relay, args.follower_period, args.footprint, args.relay_delay
        )
        return
    cmd = [
        sys.executable,
        __file__,
        "--seconds",
        str(args.seconds),
        "--variant",
        args.variant,
        *(["--relay"] if args.relay else []),
        *(["--footprint"] if args.footprint else []),
        "--relay-delay",
        str(args.relay_delay),
        "--follower-period",
        str(args.follower_period),
        "--role",
    ]
    relay = subprocess.Popen([*cmd, "relay"], stdout=subprocess.PIPE, text=True) if args.relay else None
    time.sleep(0.7 if relay is not None else 0.0)
    echo = subprocess.Popen([*cmd, "clocked" if args.clocked else "echo"], stdout=subprocess.PIPE, text=True)
    time.sleep(0.7)
    pub = subprocess.run([*cmd, "pub"], stdout=subprocess.PIPE, text=True, check=True)
    out_echo, _ = echo.communicate(timeout=args.seconds + 30)
    _, cpu_pub, replies = pub.stdout.split()
    _, cpu_echo, msgs = out_echo.split()
    cpu_relay = "—"
    if relay is not None:
        out_relay, _ = relay.communicate(timeout=args.seconds + 30)
        _, cpu_relay, forwarded = out_relay.split()
        cpu_relay = f"{cpu_relay} ({forwarded} forwarded)"
    print(
        f"| variant | publisher + subscriber (leader-like), % of a core | {'clocked' if args.clocked else 'echo'} "
        "(follower-like) | relay (proxy-like) | messages |"
    )
    print("|---|---:|---:|---:|---:|")
    print(
        f"| {args.variant}{' via a relay' if relay else ''} | {cpu_pub} | {cpu_echo} | {cpu_relay} | "
        f"{msgs} received, {replies} back |"
    )


if __name__ == "__main__":
    main()
