"""``teleop netem``: the impairment proxy between leader and follower.

    teleop netem --session S [--config netem.yaml] [--set l2f.delay.base=0.1] [--scenario timeline.yaml]
    teleop netem set --session S --l2f-delay 0.15 --loss 0.05 --blackout 0.5
    teleop netem get --session S

Run the leader and follower with ``--link proxy`` so they publish to the proxy.
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from tbps_teleop.core.config import ConfigError
from tbps_teleop.netem import scenario as scen
from tbps_teleop.netem import settings as st
from tbps_teleop.netem.proxy import Proxy, open_log
from tbps_teleop.runtime.args import entry_parser
from tbps_teleop.runtime.auth import add_key_args, seal_request, session_auth
from tbps_teleop.runtime.link import Keys, add_zenoh_args, endpoints, open_session, session_config
from tbps_teleop.runtime.process import add_cpus_arg, place_process
from tbps_teleop.runtime.signals import stop_on_signals


def _zenoh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--session", default="default", help="session name")
    add_zenoh_args(p)
    add_key_args(p)


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop netem`` (and its ``set`` / ``get``) on ``p``."""
    _zenoh_args(p)
    p.add_argument("--config", metavar="FILE", help="netem settings YAML (see netem/settings.py)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a setting")
    p.add_argument("--seed", type=int, help="seed of every random decision")
    p.add_argument("--scenario", metavar="FILE", help="timeline YAML of setting changes and blackouts")
    p.add_argument("--log", metavar="FILE", help="decision log, one JSON line per message")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (0: until Ctrl-C)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--realtime",
        choices=("auto", "off"),
        default="auto",
        help="ask for SCHED_FIFO (priority 40) for the release thread, as live.realtime does",
    )
    add_cpus_arg(p)
    p.set_defaults(func=cmd_run)
    sub = p.add_subparsers(dest="netem_command")
    s = sub.add_parser("set", help="change the running proxy's settings")
    _zenoh_args(s)
    for d in ("l2f", "f2l", ""):
        pre = f"{d}-" if d else ""
        which = {"l2f": "leader → follower", "f2l": "follower → leader", "": "both directions"}[d]
        s.add_argument(f"--{pre}delay", type=float, metavar="S", help=f"constant delay, {which}")
        s.add_argument(f"--{pre}jitter", type=float, metavar="S", help=f"normal jitter σ, {which}")
        s.add_argument(f"--{pre}loss", type=float, metavar="P", help=f"random loss probability, {which}")
    s.add_argument("--blackout", type=float, metavar="S", help="drop everything for S s, both directions")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any setting, e.g. l2f.rate=1e5")
    s.add_argument("--json", action="store_true", help="print the reply as JSON")
    s.set_defaults(func=cmd_set)
    g = sub.add_parser("get", help="print the running proxy's settings and statistics")
    _zenoh_args(g)
    g.set_defaults(func=cmd_get)


def cmd_run(args: argparse.Namespace) -> int:
    place_process(args)
    sets = list(args.set) + ([f"seed={args.seed}"] if args.seed is not None else [])
    settings = st.load(args.config, sets)
    steps = scen.load(args.scenario, settings) if args.scenario else []
    keys = Keys(args.session)
    listen, connect = endpoints("netem", args)
    conf = session_config(args, listen, connect)
    auth = session_auth(args, keys.session, [*listen, *connect])
    log = open_log(args.log)
    stop, restore_signals = stop_on_signals()
    session = None
    proxy = None
    try:
        session = open_session(conf)
        proxy = Proxy(session, keys, settings, log=log, auth=auth, rt_priority=40 if args.realtime == "auto" else 0)
        gc.collect()
        gc.freeze()  # start-up objects are long-lived: no full-collection pauses in the release thread
        if not args.quiet:
            print(
                f"teleop netem: session {args.session!r}, listening {listen} connecting {connect}",
                file=sys.stderr,
                flush=True,
            )
        runner = threading.Thread(
            target=scen.run, args=(steps, proxy.apply, proxy.start, proxy.clock, stop), daemon=True
        )
        runner.start()
        end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
        while not stop.wait(0.1):
            proxy.publish_telemetry()
            if time.monotonic() >= end:
                break
        if not args.quiet:
            rt = "SCHED_FIFO 40" if proxy.rt_priority and proxy.rt_refused is None else f"normal ({proxy.rt_refused})"
            rt += f", cores {args.cpus}" if args.cpus is not None else ""
            print(
                f"teleop netem: release thread scheduling {rt}; stopped, {json.dumps(proxy.snapshot()['stats'])}",
                file=sys.stderr,
                flush=True,
            )
    finally:
        stop.set()
        if proxy is not None:
            proxy.close()
        if log is not None:
            log.close()
        if session is not None:
            session.close()
        restore_signals()
    return 0


def _update_from_args(args: argparse.Namespace) -> dict[str, Any]:
    upd: dict[str, Any] = {}

    def put(d: str, path: tuple[str, ...], value: Any) -> None:
        node = upd.setdefault(d, {})
        for k in path[:-1]:
            node = node.setdefault(k, {})
        node[path[-1]] = value

    for d in ("l2f", "f2l"):
        for prefix in (f"{d}_", ""):
            delay, jitter, loss = (getattr(args, f"{prefix}{n}") for n in ("delay", "jitter", "loss"))
            if delay is not None:
                put(d, ("delay", "kind"), "constant")
                put(d, ("delay", "base"), delay)
            if jitter is not None:
                put(d, ("delay", "jitter", "dist"), "normal")
                put(d, ("delay", "jitter", "scale"), jitter)
            if loss is not None:
                put(d, ("loss", "kind"), "bernoulli")
                put(d, ("loss", "p"), loss)
    from tbps_teleop.core import config as cfgmod

    for item in args.set:
        key, value = cfgmod.parse_set(item)
        parts = key.split(".")
        put(parts[0], tuple(parts[1:]), value) if len(parts) > 1 else upd.__setitem__(key, value)
    if args.blackout is not None:
        upd["blackout"] = {"duration": args.blackout, "direction": "both"}
    return upd


def query(args: argparse.Namespace, update: dict[str, Any] | None) -> dict[str, Any]:
    """Send one signed request (an update, or None to read) to the session's proxy;
    return its JSON reply."""
    _, connect = endpoints("status", args)  # an observer: connects, never listens
    conf = session_config(args, (), connect)
    keys = Keys(args.session)
    auth = session_auth(args, keys.session, connect)
    payload = seal_request(auth, "netem", {} if update is None else {"update": update})
    with open_session(conf) as z:
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            for reply in z.get(f"teleop/{keys.session}/netem/config", payload=payload, timeout=2.0):
                if reply.ok is not None:
                    return json.loads(reply.ok.payload.to_bytes())
                raise ConfigError(json.loads(reply.err.payload.to_bytes())["error"])
            time.sleep(0.2)  # the session may still be connecting
    raise ConfigError(f"no netem proxy answered in session {args.session!r}")


def cmd_set(args: argparse.Namespace) -> int:
    upd = _update_from_args(args)
    if not upd:
        raise ConfigError("netem set: nothing to change (see --help)")
    rep = query(args, upd)
    print(json.dumps(rep) if args.json else json.dumps(rep["settings"], indent=1))
    return 0


def cmd_get(args: argparse.Namespace) -> int:
    print(json.dumps(query(args, None)))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = entry_parser("teleop-netem", __doc__ or "")
    add_args(p)
    args = p.parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as e:
        print(f"teleop netem: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
