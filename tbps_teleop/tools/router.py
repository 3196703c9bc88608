"""``teleop router``: a Zenoh router that joins sites which cannot reach each other.

Run it on a host both sites can reach (a public host, when both are behind NAT or
firewalls); start the leader, the follower, the proxy, the dashboard and ``teleop status``
with ``--zenoh-mode client --connect <router endpoint>``, each with the session key. The
router forwards the session's messages between its clients and reads none of them: every
packet stays tagged end to end, and a process that connects beyond loopback still
refuses to start without the key. TLS goes through ``--zenoh-config`` (a JSON5 file with
``transport/link/tls``), as for the other processes.

    teleop router --listen tcp/0.0.0.0:7447
"""

from __future__ import annotations

import argparse

from tbps_teleop.runtime.link import open_session, zenoh_config
from tbps_teleop.runtime.signals import stop_on_signals, wait_until_stopped

#: Where the router listens without ``--listen`` or ``--zenoh-config``.
DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop router``."""
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"listen endpoint (repeatable; default: {DEFAULT_LISTEN} unless --zenoh-config sets its own)",
    )
    p.add_argument("--zenoh-config", metavar="FILE", help="zenoh JSON5 file (TLS, auth) or shipped name")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (0: until Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="print nothing once started")
    p.set_defaults(func=cmd_router)


def cmd_router(args: argparse.Namespace) -> int:
    """Run a router on ``--listen`` until Ctrl-C, SIGTERM or ``--duration``."""
    listen = args.listen if args.listen is not None else ([] if args.zenoh_config else [DEFAULT_LISTEN])
    conf = zenoh_config(listen, (), args.zenoh_config)
    conf.insert_json5("mode", '"router"')
    stop, restore_signals = stop_on_signals()
    session = open_session(conf)
    try:
        if not args.quiet:
            shown = ", ".join(listen) or "the endpoints of --zenoh-config"
            print(f"teleop router: listening on {shown}; clients: --zenoh-mode client --connect ENDPOINT", flush=True)
        wait_until_stopped(stop, args.duration)
    finally:
        session.close()
        restore_signals()
    return 0
