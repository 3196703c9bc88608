"""Zenoh plumbing shared by the processes: configuration, key expressions, liveliness.

Key expressions live under ``teleop/<session>/`` so two sessions on one network never
mix:

=================================  ============================================
``teleop/S/l2f/tx``                leader publishes (proxy input)
``teleop/S/l2f/rx``                follower subscribes (proxy output; the leader
                                   publishes here directly with ``link: direct``)
``teleop/S/f2l/tx``, ``.../rx``    the same for follower → leader
``teleop/S/telemetry/<role>``      decimated telemetry, msgpack
``teleop/S/alive/<role>``          liveliness tokens
``teleop/S/leader/target``         dashboard gizmo → leader's simulated hand
``teleop/S/device/<role>/state``   device driver → leader / follower
``teleop/S/device/<role>/command`` leader / follower → device driver
=================================  ============================================

The embedded default is peer mode on loopback with multicast scouting off and
explicit endpoints; ``--listen``/``--connect`` or a zenoh JSON5 file (``--zenoh-config``)
configure two machines, TLS included.
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import zenoh

from tbps_teleop.core.config import ConfigError, find

_SESSION = re.compile(r"^[A-Za-z0-9_-]{1,64}$")

#: Default endpoints on one machine: each process listens on its own port and the
#: others connect to it, so leader, follower, proxy and dashboard form a full mesh.
DEFAULT_PORTS = {"leader": 7447, "follower": 7448, "netem": 7449}
#: The first of :data:`DEFAULT_PORTS` (``--zenoh-port`` moves all of them).
BASE_PORT = DEFAULT_PORTS["leader"]
#: The zenoh modes a process may run in: a peer meshes with the others; a client reaches
#: them through a router (`teleop router`) only.
MODES = ("peer", "client")
#: How long a client waits for its router at start before it gives up, s.
CLIENT_WAIT_S = 20.0


@dataclass(frozen=True)
class Keys:
    """Key expressions of one session."""

    session: str

    def __post_init__(self) -> None:
        if not _SESSION.match(self.session):
            raise ConfigError(f"session: {self.session!r} must be 1-64 letters, digits, '-' or '_'")

    def _k(self, *parts: str) -> str:
        return "/".join(("teleop", self.session, *parts))

    def tx(self, direction: str) -> str:
        """Where the sender of ``direction`` (``l2f``/``f2l``) publishes via a proxy."""
        return self._k(direction, "tx")

    def rx(self, direction: str) -> str:
        """Where the receiver of ``direction`` subscribes."""
        return self._k(direction, "rx")

    def telemetry(self, role: str) -> str:
        return self._k("telemetry", role)

    def alive(self, role: str = "*") -> str:
        return self._k("alive", role)

    def device(self, role: str, kind: str) -> str:
        """Device protocol key of ``role`` (``leader``/``follower``): ``state`` (driver →
        process) or ``command`` (process → driver); ``docs/devices.md``."""
        return self._k("device", role, kind)

    def target(self) -> str:
        """Where the dashboard publishes the gizmo target of the leader's hand."""
        return self._k("leader", "target")


def zenoh_config(
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | Path | None = None,
    mode: str | None = None,
) -> zenoh.Config:
    """A zenoh configuration: the JSON5 file if given, else the embedded default
    (peer mode, multicast scouting off), then ``mode`` (:data:`MODES`) and the explicit
    endpoints.

    Raises:
        ConfigError: unreadable file, bad endpoint, or a client asked to listen.
    """
    if mode is not None and mode not in MODES:
        raise ConfigError(f"--zenoh-mode {mode!r}: expected one of {', '.join(MODES)}")
    if mode == "client" and listen:
        raise ConfigError("--listen: a client only connects (--zenoh-mode client: give --connect ROUTER)")
    if config_file is not None:
        p = find(config_file, "--zenoh-config")
        try:
            conf = zenoh.Config.from_file(str(p))
        except Exception as e:  # zenoh reports parse errors as ZError
            raise ConfigError(f"--zenoh-config {p}: {e}") from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        retry = "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}"
        conf.insert_json5("connect/retry", retry)
    if mode is not None:
        conf.insert_json5("mode", json.dumps(mode))
    if mode == "client":  # a router started after its clients is waited for, then named in the error
        conf.insert_json5("connect/timeout_ms", json.dumps(int(CLIENT_WAIT_S * 1000)))
    for name, eps in (("listen", listen), ("connect", connect)):
        for ep in eps:
            if "/" not in ep:
                raise ConfigError(f"--{name} {ep!r}: expected an endpoint like tcp/127.0.0.1:7447")
        if eps:
            conf.insert_json5(f"{name}/endpoints", json.dumps(list(eps)))
    return conf


def session_config(args: argparse.Namespace, listen: Sequence[str], connect: Sequence[str]) -> zenoh.Config:
    """The zenoh configuration the flags of :func:`add_zenoh_args` ask for."""
    return zenoh_config(listen, connect, getattr(args, "zenoh_config", None), getattr(args, "zenoh_mode", None))


def config_endpoints(conf: zenoh.Config) -> list[str]:
    """Every listen and connect endpoint a zenoh configuration uses (zenoh's per-mode
    defaults where the file sets none: a peer then listens on all interfaces)."""
    try:
        mode = json.loads(conf.get_json("mode")) or "peer"
    except Exception:  # no mode set: zenoh's default
        mode = "peer"
    out: list[str] = []
    for key in ("listen/endpoints", "connect/endpoints"):
        try:
            value = json.loads(conf.get_json(key))
        except Exception:  # an absent key
            continue
        if isinstance(value, dict):  # zenoh's per-mode defaults (a peer listens on tcp/[::]:0)
            value = value.get(mode, [])
        out += [str(e) for e in value] if isinstance(value, list) else []
    return out


def add_zenoh_args(p: argparse.ArgumentParser, listen: bool = True) -> None:
    """The Zenoh flags of every process: ``--listen`` (if ``listen``), ``--connect``
    (both repeatable) and ``--zenoh-config``; resolved by :func:`endpoints`."""
    if listen:
        p.add_argument(
            "--listen",
            action="append",
            default=None,
            metavar="ENDPOINT",
            help="zenoh listen endpoint, e.g. tcp/0.0.0.0:7447 (repeatable)",
        )
    p.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="zenoh connect endpoint, e.g. tcp/192.168.1.10:7447 (repeatable; default: the one-machine endpoints)",
    )
    p.add_argument("--zenoh-config", metavar="FILE", help="zenoh JSON5 file (TLS, auth) or shipped name (leader-tls)")
    p.add_argument(
        "--zenoh-mode",
        choices=MODES,
        help="zenoh mode (default: peer, or the --zenoh-config file's): client to reach the others through "
        "a router only (teleop router), as across NAT",
    )
    p.add_argument(
        "--zenoh-port",
        type=int,
        default=BASE_PORT,
        metavar="PORT",
        help="first TCP port of the one-machine endpoints (leader PORT, follower PORT+1, netem PORT+2); "
        "ignored with --listen/--connect/--zenoh-config",
    )


def endpoints(role: str, args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """(listen, connect) of ``role``: the flags of :func:`add_zenoh_args` if any is given,
    else the one-machine defaults (:func:`default_endpoints`)."""
    listen, connect = getattr(args, "listen", None), getattr(args, "connect", None)
    if listen is not None or connect is not None or getattr(args, "zenoh_config", None) is not None:
        return list(listen or []), list(connect or [])
    return default_endpoints(role, base=getattr(args, "zenoh_port", BASE_PORT))


def one_machine_ports(base: int = BASE_PORT) -> dict[str, int]:
    """The one-machine TCP port of each listening role, from ``base`` (:data:`DEFAULT_PORTS` at 7447)."""
    if not 1 <= base <= 65535 - len(DEFAULT_PORTS):
        raise ConfigError(f"--zenoh-port {base}: must be in [1, {65535 - len(DEFAULT_PORTS)}]")
    return {r: p - BASE_PORT + base for r, p in DEFAULT_PORTS.items()}


def default_endpoints(role: str, host: str = "127.0.0.1", base: int = BASE_PORT) -> tuple[list[str], list[str]]:
    """Embedded one-machine endpoints of ``role``: (listen, connect), ports from ``base``."""
    ports = one_machine_ports(base)
    mine = ports.get(role)
    listen = [f"tcp/{host}:{mine}"] if mine is not None else []
    connect = [f"tcp/{host}:{p}" for r, p in ports.items() if r != role and _rank(r) < _rank(role)]
    return listen, connect


def _rank(role: str) -> int:
    order = ["leader", "follower", "netem", "dashboard", "status", "study"]
    return order.index(role) if role in order else len(order)


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """Open a zenoh session; :class:`ConfigError` if an endpoint cannot be used."""
    try:
        return zenoh.open(conf)
    except Exception as e:  # e.g. address in use
        raise ConfigError(f"zenoh: cannot open session: {e}") from None
