"""``teleop status``: who is alive in a session and how it is doing, read live.

Subscribes to the session's liveliness tokens and telemetry and prints, about once a
second, one line per process (or with ``--json`` one JSON object per line): alive,
stabilizer, period, ticks, loop lateness, link counters, measured round trip, current
drift and margins. Without ``--session`` it lists the sessions it sees on the mesh and
the processes alive in each; every report names the endpoints it connected to.
"""

from __future__ import annotations

import argparse
import json
import math
import threading
import time
from typing import Any

from tbps_teleop.runtime.auth import Authenticator, add_key_args, open_telemetry, session_auth
from tbps_teleop.runtime.link import Keys, add_zenoh_args, endpoints, open_session, session_config
from tbps_teleop.runtime.presence import Presence
from tbps_teleop.runtime.signals import stop_on_signals


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--session", help="session name (none: list the sessions seen and their processes)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    add_zenoh_args(p, listen=False)
    add_key_args(p)
    p.add_argument("--interval", type=float, default=1.0, metavar="S", help="seconds between reports")
    p.add_argument("--count", type=int, default=0, metavar="N", help="stop after N reports (0: until Ctrl-C)")
    p.set_defaults(func=cmd_status)


def _last(samples: dict[str, list[Any]], name: str) -> Any:
    vals = samples.get(name)
    return vals[-1] if vals else None


def _num(x: Any) -> float | None:
    """A scalar from a telemetry value: per-DoF lists give their minimum (margins)."""
    if isinstance(x, list):
        finite = [float(v) for v in x if isinstance(v, (int, float)) and math.isfinite(v)]
        return min(finite) if finite else None
    if not isinstance(x, (int, float)) or not math.isfinite(x):
        return None
    return float(x)


#: How a presence state reads in the one-line report.
STATE_WORDS = {"up": "up", "down": "DOWN", "unverified": "UNVERIFIED token", "silent": "no token"}


class Collector:
    """Latest telemetry and liveliness per role (thread-safe); telemetry whose tag fails
    for ``auth`` is dropped and counted (``telemetry_refused``). A role is alive on its
    token and its tagged telemetry (:mod:`tbps_teleop.runtime.presence`)."""

    def __init__(self, auth: Authenticator) -> None:
        self.auth = auth
        self.refused = 0
        self.lock = threading.Lock()
        self.presence = Presence()
        self.tel: dict[str, dict[str, Any]] = {}
        self.when: dict[str, float] = {}

    def on_alive(self, sample: Any) -> None:
        self.presence.token(str(sample.key_expr).rsplit("/", 1)[-1], str(sample.kind).endswith("PUT"))

    def on_telemetry(self, sample: Any) -> None:
        msg = open_telemetry(self.auth, sample.payload.to_bytes())
        if msg is None:  # forged, another session's or key's, or malformed
            with self.lock:
                self.refused += 1
            return
        role = msg["role"]
        self.presence.evidence(role)
        with self.lock:
            self.tel[role] = msg
            self.when[role] = time.monotonic()

    def report(self) -> dict[str, Any]:
        """One status object for the whole session."""
        with self.lock:
            unverified = self.presence.unverified()
            out: dict[str, Any] = {
                "t": time.time(),
                "telemetry_refused": self.refused,
                "unverified_tokens": unverified,
                "processes": {},
            }
            for role in sorted(set(self.presence.roles()) | set(self.tel)):
                msg = self.tel.get(role, {})
                samples = msg.get("samples", {})
                loop = msg.get("loop", {})
                entry: dict[str, Any] = {
                    "alive": self.presence.alive(role),
                    "presence": self.presence.state(role),
                    "stabilizer": msg.get("stabilizer"),
                    "period_s": msg.get("dt"),
                    "ticks": msg.get("ticks"),
                    "telemetry_age_s": (round(time.monotonic() - self.when[role], 3) if role in self.when else None),
                    "lateness_p50_s": loop.get("lateness_p50_s"),
                    "lateness_p99_s": loop.get("lateness_p99_s"),
                    "late": loop.get("late"),
                    "overruns": loop.get("overruns"),
                    "skipped": loop.get("skipped"),
                    "link": msg.get("link"),
                    "fresh": _num(_last(samples, "fresh")),
                    "margin_j": _num(_last(samples, "margin")),
                }
                entry.update(ROLE_FIELDS.get(role, _no_fields)(samples, msg))
                out["processes"][role] = entry
            return out


def _leader_fields(samples: Any, msg: dict[str, Any]) -> dict[str, Any]:
    """The leader's own report fields: round trip (s) and force ramp gain."""
    return {"rtt_s": _num(_last(samples, "rtt")), "force_gain": _num(_last(samples, "gain"))}


def _follower_fields(samples: Any, msg: dict[str, Any]) -> dict[str, Any]:
    """The follower's own report fields: drift ``x2 − x3`` and true tracking error, m per axis."""
    x2, x3 = _last(samples, "x2"), _last(samples, "x3")
    err = _last(samples, "tracking_error")
    return {
        "drift_m": [a - b for a, b in zip(x2, x3, strict=True)] if x2 and x3 else None,
        "tracking_error_m": [_num(e) for e in err] if err else None,
    }


def _netem_fields(samples: Any, msg: dict[str, Any]) -> dict[str, Any]:
    """The proxy's own report field: its settings and statistics."""
    return {"netem": msg.get("netem")}


def _no_fields(samples: Any, msg: dict[str, Any]) -> dict[str, Any]:
    return {}


#: What each role's report adds to the common fields, from its newest telemetry.
ROLE_FIELDS = {"leader": _leader_fields, "follower": _follower_fields, "netem": _netem_fields}


def _line(rep: dict[str, Any]) -> str:
    parts = []
    for role, e in rep["processes"].items():
        state = e.get("presence", "up" if e["alive"] else "down")
        s = f"{role}: {STATE_WORDS.get(state, state)}"
        if e.get("stabilizer"):
            s += f" {e['stabilizer']} {1 / e['period_s']:.0f} Hz ticks={e['ticks']}"
            p99 = e.get("lateness_p99_s")
            if p99 is not None:
                s += f" p99={p99 * 1e3:.2f}ms"
            link = e.get("link") or {}
            s += f" rx={link.get('accepted', 0)} lost={link.get('lost', 0)} bad={link.get('malformed', 0)}"
            if e.get("rtt_s") is not None:
                s += f" rtt={e['rtt_s'] * 1e3:.2f}ms"
            if e.get("drift_m"):
                s += f" drift={max(abs(d) for d in e['drift_m']) * 1e3:.2f}mm"
            errs = [abs(x) for x in e.get("tracking_error_m") or [] if x is not None]
            if errs:
                s += f" error={max(errs) * 1e3:.2f}mm"
            if link.get("auth"):
                s += f" auth-fail={link['auth']}"
            if e.get("margin_j") is not None:
                s += f" margin={e['margin_j']:.3g}J"
        parts.append(s)
    line = " | ".join(parts) if parts else "no process seen yet"
    if rep.get("unverified_tokens"):
        line += f" | tokens without tagged telemetry (forged?): {', '.join(rep['unverified_tokens'])}"
    refused = rep.get("telemetry_refused")
    return f"{line} | telemetry refused (bad tag): {refused}" if refused else line


class Sessions:
    """Which roles are alive in which session, from every session's liveliness tokens
    (``teleop/*/alive/*``; thread-safe)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.alive: dict[str, dict[str, bool]] = {}

    def on_alive(self, sample: Any) -> None:
        parts = str(sample.key_expr).split("/")
        if len(parts) != 4 or parts[0] != "teleop" or parts[2] != "alive":
            return
        with self.lock:
            self.alive.setdefault(parts[1], {})[parts[3]] = str(sample.kind).endswith("PUT")

    def report(self) -> dict[str, Any]:
        """``{"t", "sessions": {name: [roles with a token]}}`` (tokens only: ``--session S``
        checks each role's tagged telemetry)."""
        with self.lock:
            seen = {s: sorted(r for r, up in roles.items() if up) for s, roles in sorted(self.alive.items())}
        return {"t": time.time(), "sessions": {s: roles for s, roles in seen.items() if roles}}


def _sessions_line(rep: dict[str, Any]) -> str:
    if not rep["sessions"]:
        return f"no session seen yet (tried {', '.join(rep['endpoints']) or 'nothing'})"
    listed = "; ".join(f"{s}: {', '.join(roles)}" for s, roles in rep["sessions"].items())
    return f"sessions: {listed} (teleop status --session NAME for one)"


def cmd_status(args: argparse.Namespace) -> int:
    """Print the session's status (or, without ``--session``, the sessions seen) every
    ``--interval`` s."""
    _, connect = endpoints("status", args)  # an observer: connects, never listens
    conf = session_config(args, (), connect)
    shown = connect or ["(from --zenoh-config)"]
    auth = session_auth(args, args.session, connect) if args.session is not None else None  # checks telemetry tags
    stop, restore_signals = stop_on_signals()
    session = open_session(conf)
    try:
        col: Collector | Sessions
        if args.session is None:
            col = Sessions()
            session.liveliness().declare_subscriber("teleop/*/alive/*", col.on_alive, history=True)
        else:
            keys = Keys(args.session)
            assert auth is not None
            col = Collector(auth)
            session.liveliness().declare_subscriber(keys.alive("*"), col.on_alive, history=True)
            session.declare_subscriber(keys.telemetry("*"), col.on_telemetry)
        n = 0
        while not stop.wait(args.interval):
            rep = col.report()
            rep["endpoints"] = shown
            if args.session is not None:
                rep["session"] = args.session
                line = _line(rep) if rep["processes"] else f"{_line(rep)} (tried {', '.join(shown)})"
            else:
                line = _sessions_line(rep)
            print(json.dumps(rep) if args.json else line, flush=True)
            n += 1
            if args.count and n >= args.count:
                break
    finally:
        session.close()
        restore_signals()
    return 0
