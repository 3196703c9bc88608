"""``teleop demo``: leader, follower, netem proxy and dashboard on this machine.

Starts the four processes with the default scenario (``configs/demo.yaml`` on
``configs/live.yaml``: TBPS², leader 1 kHz / follower 800 Hz, a sigma.7-class device moved
a few centimetres, through the proxy with the Sec. V delay 100 + 20·sin(t) ms each way),
prints the dashboard URL, and on Ctrl-C (or SIGTERM, or ``--duration``)
stops all of them cleanly. Children also get SIGTERM if the demo itself dies
(``PR_SET_PDEATHSIG``), so nothing is left behind.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from tbps_teleop.core.config import ConfigError, find, load_live, read_yaml
from tbps_teleop.core.stabilizers import REGISTRY
from tbps_teleop.runtime.args import output_dir
from tbps_teleop.runtime.auth import ENV_KEY, ENV_KEY_FILE, generate_key, load_key, store_session_key
from tbps_teleop.runtime.launch import spawn, terminate
from tbps_teleop.runtime.link import BASE_PORT, one_machine_ports
from tbps_teleop.runtime.signals import stop_on_signals

#: Port offset of the second pair's endpoints in ``--compare`` (7457–7459).
COMPARE_PORT_OFFSET = 10
#: Cores below which ``--compare`` slows both pairs' loops by :data:`SMALL_MACHINE_SLOWDOWN`.
SMALL_MACHINE_CORES = 4
#: Period factor of the two pairs on a small machine (1000 / 800 Hz become 250 / 200 Hz).
SMALL_MACHINE_SLOWDOWN = 4
#: The proxy's channel for a scenario that sets none: the paper's hardware-experiment
#: delay, 100 + 20·sin(t) ms each way.
DEMO_CHANNEL: dict[str, Any] = {w: {"delay": {"kind": "sine", "base": 0.1, "amplitude": 0.02}} for w in ("l2f", "f2l")}


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--session", default="demo", help="session name")
    p.add_argument("--stabilizer", default="tbps2", help="stabilizer of both halves")
    p.add_argument(
        "--compare",
        metavar="A,B",
        help="two stabilizers side by side: two leader/follower pairs, the same operator script, two "
        "proxies with the same settings and seed, one dashboard overlaying both",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        default="demo",
        help="scenario YAML or shipped name for leader and follower (its channel, if any, sets the proxy)",
    )
    p.add_argument(
        "--full-rate",
        action="store_true",
        help=f"with --compare on fewer than {SMALL_MACHINE_CORES} cores, keep the scenario's loop rates "
        f"(by default both pairs run {SMALL_MACHINE_SLOWDOWN}x slower there, so that the page gets the CPU)",
    )
    p.add_argument(
        "--pin",
        action="store_true",
        help="each process's threads on one core: the leader on one of the last two cores, the follower and "
        "its proxy on the other (--compare: the second pair on the two cores before those, or the other way "
        "round on two cores); the dashboard on any",
    )
    p.add_argument("--netem", metavar="FILE", help="netem settings YAML (default: 100 + 20 sin(t) ms each way)")
    p.add_argument("--port", type=int, default=8080, help="dashboard HTTP port")
    p.add_argument(
        "--zenoh-port",
        type=int,
        default=BASE_PORT,
        metavar="PORT",
        help="first Zenoh TCP port: leader PORT, follower PORT+1, netem PORT+2 (--compare: the second "
        f"pair at PORT+{COMPARE_PORT_OFFSET}…)",
    )
    p.add_argument("--host", default="127.0.0.1", help="dashboard bind address")
    p.add_argument(
        "--token-file",
        metavar="FILE",
        help="dashboard control token file (needed with a public --host; or $TELEOP_TOKEN)",
    )
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (0: until Ctrl-C)")
    p.add_argument("--key-file", metavar="FILE", help="session key file (default: a new key for this run)")
    p.add_argument(
        "--record", metavar="DIR", help="record every tick of both sides to DIR/leader.rec, DIR/follower.rec"
    )
    p.set_defaults(func=cmd_demo)


def _wait_for_page(
    host: str, port: int, proc: subprocess.Popen[bytes], stop: threading.Event, timeout: float = 30.0
) -> bool:
    """Wait until the dashboard accepts connections (so the printed URL opens at once);
    False if it did not within ``timeout`` s, exited, or the demo is stopping."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None and not stop.is_set():
        try:
            with socket.create_connection((host if host not in ("0.0.0.0", "::") else "127.0.0.1", port), 0.5):
                return True
        except OSError:
            stop.wait(0.1)
    return False


def netem_sets(channel: dict[str, Any]) -> list[str]:
    """A scenario's ``channel`` (its delay, jitter, loss…) as the proxy's settings,
    ``--set KEY=VALUE`` each."""
    out: list[str] = []

    def walk(prefix: str, tree: Any) -> None:
        if isinstance(tree, dict):
            for k, v in tree.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            out.extend(["--set", f"{prefix}={json.dumps(tree)}"])

    walk("", channel)
    return out


def delay_text(channel: dict[str, Any]) -> str:
    """The scenario's delay each way in words, e.g. ``delay 100 + 20 sin(t) ms each way``
    or ``delay 200 ms ± 5 ms each way`` (jitter's scale after ``±``), and ``the scenario's
    channel`` for what it does not spell out."""

    def one(d: Any) -> str | None:
        if not isinstance(d, dict) or d.get("kind") not in ("constant", "sine"):
            return None
        jitter = d.get("jitter") or {}
        if not isinstance(jitter, dict) or (jitter and set(jitter) - {"dist", "scale", "corr"}):
            return None
        spread = f" ± {1e3 * float(jitter.get('scale', 0.0)):g} ms" if jitter else ""
        base = 1e3 * float(d.get("base", 0.0))
        if d["kind"] == "constant":
            return f"{base:g} ms{spread}"
        amp, freq = 1e3 * float(d.get("amplitude", 0.0)), d.get("frequency")
        return f"{base:g} + {amp:g} sin(t) ms{spread}" if freq is None else None

    ways = [one((channel.get(w) or {}).get("delay")) for w in ("l2f", "f2l")]
    if ways[0] is not None and ways[0] == ways[1]:
        return f"delay {ways[0]} each way through the proxy"
    return "the scenario's channel through the proxy"


def compare_rates(leader_period: float, follower_period: float, cores: int, full_rate: bool) -> tuple[list[str], str]:
    """The ``--set`` arguments that slow both compare pairs on a machine of fewer than
    :data:`SMALL_MACHINE_CORES` cores (unless ``full_rate``), and the line that says so.

    Measured on two cores with a page open (``bench/compare_page.py``, ``docs/benchmarks.md``):
    six real-time loops at 1000 / 800 Hz take about 1.7 cores, the page needs 54–72 s to
    draw and the leaders' p99 lateness is 3–6 ms; at 250 / 200 Hz they take about 0.8 cores, the
    page draws in 5–11 s and every loop's p99 is at most 0.3 ms. Periods in s.
    """
    if full_rate or cores >= SMALL_MACHINE_CORES:
        return [], ""
    lp, fp = SMALL_MACHINE_SLOWDOWN * leader_period, SMALL_MACHINE_SLOWDOWN * follower_period
    line = (
        f"teleop demo: {cores} cores: both pairs run at {1 / lp:g} / {1 / fp:g} Hz instead of "
        f"{1 / leader_period:g} / {1 / follower_period:g} Hz (measured on 2 cores: six real-time loops at "
        f"full rate take ~1.7 cores and leave the page a minute to draw; --full-rate keeps them)"
    )
    return ["--set", f"leader.period={lp!r}", "--set", f"follower.period={fp!r}"], line


def pin_plan(pairs: int, cores: set[int]) -> list[tuple[str, str]]:
    """``--pin``: per pair, the core of its leader and the core of its follower and proxy,
    as ``--cpus`` lists.

    Each pair gets two cores of its own, from the last of ``cores`` down (the first is
    where interrupts and housekeeping usually land). With fewer than two per pair, the
    second pair mirrors the first on the same two cores, so each gets one pair's leader
    and the other pair's follower and proxy.

    Measured on a 2 vCPU VM (``bench/affinity.py``, ``docs/benchmarks.md``): in paired runs
    the live processes took 2–33 % less CPU pinned in all pairs but one (7 % more, in a
    slower phase of the machine), their loops' lateness in the same range as unpinned at
    the same hour.

    Raises:
        ConfigError: fewer than two cores to run on.
    """
    if len(cores) < 2:
        raise ConfigError(f"--pin: needs two cores, this process may run on {len(cores)}")
    mine = [str(c) for c in sorted(cores, reverse=True)]
    if len(mine) >= 2 * pairs:
        return [(mine[2 * i + 1], mine[2 * i]) for i in range(pairs)]
    a, b = mine[1], mine[0]
    return [(a, b), (b, a)][:pairs]


def _session_env(args: argparse.Namespace, sessions: list[str]) -> tuple[dict[str, str], list[tuple[Path, bytes]]]:
    """The children's environment with the session key, and the key files stored for them.

    One session key per run (unless the user gave one): every packet, gizmo target and
    netem request of the demo is authenticated, with nothing to set up. The key is also
    stored as the sessions' key in the user's key directory while the demo runs, so
    ``teleop status`` / ``teleop netem`` from another terminal reach it.
    """
    env = dict(os.environ)
    stored: list[tuple[Path, bytes]] = []
    if args.key_file is not None:
        env[ENV_KEY_FILE] = args.key_file
        env.pop(ENV_KEY, None)
    elif load_key() is None:
        key = load_key(session=args.session)  # the user's own stored key of this session, kept as is
        if key is None:
            key = generate_key()
            try:
                stored = [(store_session_key(n, key), key) for n in sessions]
            except (OSError, ConfigError) as e:
                print(f"teleop demo: session key not stored ({e}): `teleop status` will not read it", file=sys.stderr)
        env[ENV_KEY] = key.hex()
    return env, stored


def _stabilizers(args: argparse.Namespace) -> list[str]:
    """The stabilizer of each pair: ``--stabilizer``, or the two of ``--compare``."""
    if args.compare is None:
        return [args.stabilizer]
    stabs = [x.strip() for x in args.compare.split(",")]
    if len(stabs) != 2 or any(x not in REGISTRY for x in stabs) or stabs[0] == stabs[1]:
        raise ConfigError(f"--compare {args.compare}: give two different stabilizers of {sorted(REGISTRY)}")
    if args.record is not None:
        raise ConfigError("--record: not with --compare (record each pair with teleop study)")
    return stabs


def _supervise(
    specs: list[tuple[str, list[str]]],
    env: dict[str, str],
    stored: list[tuple[Path, bytes]],
    args: argparse.Namespace,
    banner: list[str],
) -> int:
    """Start every process of ``specs`` (name, ``teleop`` arguments) with ``env``, print
    ``banner`` and the URL once the page answers, and run until Ctrl-C, SIGTERM,
    ``--duration`` or a process's exit; stop them all and remove the ``stored`` session
    keys. Returns 0, or 1 if every process that exited failed."""
    stop, restore_signals = stop_on_signals()
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        for name, a in specs:
            procs[name] = spawn(a, env=env, die_with_parent=True)
        url = f"http://{args.host}:{args.port}/"
        for line in banner:
            print(line)
        answered = _wait_for_page(args.host, args.port, procs["dashboard"], stop)
        note = "" if answered else " (not answering yet)"
        print(f"teleop demo: dashboard at {url}{note}  (Ctrl-C stops everything)", flush=True)
        print(f"teleop demo: pids {' '.join(f'{n}={p.pid}' for n, p in procs.items())}", flush=True)
        end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
        while not stop.wait(0.2) and time.monotonic() < end:
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                for n in dead:
                    err = procs[n].stderr.read().decode(errors="replace") if procs[n].stderr else ""
                    print(f"teleop demo: {n} exited with {procs[n].returncode}: {err.strip()}", file=sys.stderr)
                return 1 if all(procs[n].returncode not in (0, None) for n in dead) else 0
        return 0
    finally:
        terminate(procs.values())
        for path, key in stored:  # ours, unless another demo of the same session replaced it
            with contextlib.suppress(OSError, ConfigError):
                if load_key(path) == key:
                    path.unlink()
        restore_signals()
        print("teleop demo: stopped", flush=True)


def cmd_demo(args: argparse.Namespace) -> int:
    args.config = str(find(args.config, "--config"))
    if args.netem is not None:
        args.netem = str(find(args.netem, "--netem"))
    rec: dict[str, list[str]] = {"leader": [], "follower": []}
    if args.record is not None:
        output_dir("--record", args.record)
        rec = {r: ["--record", str(Path(args.record) / f"{r}.rec")] for r in rec}
    stabs = _stabilizers(args)
    # The scenario as each pair runs it, validated before anything starts.
    scenario, *_ = [load_live(args.config, [f"stabilizer.name={stab}"]) for stab in stabs]
    # live.realtime: off in the scenario applies to the proxies too.
    rt = ["--realtime", "off"] if scenario.live.realtime == "off" else []
    channel = read_yaml(args.config).get("channel")
    channel = channel if isinstance(channel, dict) and channel else DEMO_CHANNEL
    net = [*(["--config", args.netem] if args.netem else netem_sets(channel)), *rt]
    delay = "the proxy settings of --netem" if args.netem else delay_text(channel)
    slow: list[str] = []
    slow_line = ""
    if len(stabs) == 2:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        slow, slow_line = compare_rates(scenario.leader.period, scenario.follower.period, cores, args.full_rate)
    bases = [args.zenoh_port, args.zenoh_port + COMPARE_PORT_OFFSET][: len(stabs)]
    for base in bases:
        one_machine_ports(base)  # checked before anything starts
    sessions = [args.session, f"{args.session}-b"][: len(stabs)]  # one per pair
    plan = pin_plan(len(stabs), os.sched_getaffinity(0)) if args.pin else None
    specs = []
    for i, stab in enumerate(stabs):  # pair 0 on the one-machine endpoints, pair 1 on the next ports
        s_i, zp = ["--session", sessions[i]], ["--zenoh-port", str(bases[i])]
        side = [*s_i, "--config", args.config, *slow, "--stabilizer", stab, "--link", "proxy", "--quiet", *zp]
        lead, fol = (["--cpus", plan[i][0]], ["--cpus", plan[i][1]]) if plan is not None else ([], [])
        tag = "" if i == 0 else "-b"
        specs += [
            (f"leader{tag}", ["leader", *side, *rec["leader"], *lead]),
            (f"follower{tag}", ["follower", *side, *rec["follower"], *fol]),
            (f"netem{tag}", ["netem", *s_i, *net, "--seed", "0", *zp, "--quiet", *fol]),
        ]
    dash = ["--session", args.session, "--port", str(args.port), "--host", args.host]
    dash += ["--token-file", args.token_file] if args.token_file else []
    if len(stabs) == 2:
        every = [f"tcp/127.0.0.1:{p}" for b in bases for p in one_machine_ports(b).values()]
        dash += [a for e in every for a in ("--connect", e)]
        dash += ["--compare", sessions[1], "--names", ",".join(stabs)]
    else:
        dash += ["--zenoh-port", str(bases[0])]
    specs.append(("dashboard", ["dashboard", *dash]))
    env, stored = _session_env(args, sessions)
    banner = [
        f"teleop demo: session {args.session!r}, {' vs '.join(stabs)}, {delay}",
        *([slow_line] if slow_line else []),
    ]
    return _supervise(specs, env, stored, args, banner)
