"""A third peer on the mesh attacks a running session: forged packets in both directions,
forged gizmo targets and netem requests, without and with the session key, and a peer
whose clock runs an hour ahead. Real leader, follower and proxy processes on loopback."""

from __future__ import annotations

import json
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh

from tbps_teleop.runtime.auth import Authenticator, load_key, open_telemetry, seal_request, write_key_file
from tbps_teleop.runtime.launch import spawn
from tbps_teleop.runtime.link import Keys, zenoh_config
from tbps_teleop.runtime.wire import encode, new_run

from .live import finish, free_port, json_lines, poll, rows, start, stop

pytestmark = pytest.mark.live

F_FORGED = 400.0  # N: what the attacker wants rendered to the operator's hand
V_FORGED = 5.0  # m/s: what it wants the robot to do


class Telemetry:
    """The latest authentic telemetry message of each role (read-only subscriber)."""

    def __init__(self, z: zenoh.Session, keys: Keys, auth: Authenticator) -> None:
        self.last: dict[str, dict[str, Any]] = {}
        self.auth = auth
        z.declare_subscriber(keys.telemetry("*"), self._on)

    def _on(self, s: zenoh.Sample) -> None:
        msg = open_telemetry(self.auth, s.payload.to_bytes())
        if msg is not None:
            self.last[msg["role"]] = msg

    def link(self, role: str) -> dict[str, Any]:
        return dict(self.last.get(role, {}).get("link") or {})


def flood(seconds: float, send: Callable[[int], None], rate: float = 1000.0) -> int:
    """Call ``send(i)`` at up to ``rate`` Hz for ``seconds``; returns the calls made (fewer
    than ``rate × seconds`` where this machine is slower)."""
    t0 = time.monotonic()
    i = 0
    while time.monotonic() - t0 < seconds:
        send(i)
        i += 1
        time.sleep(max(0.0, t0 + i / rate - time.monotonic()))
    return i


def attack_packets(z: zenoh.Session, keys: Keys, auth: Authenticator, run: int) -> Callable[[int], None]:
    """Well-formed packets of a 'restarted' peer in both directions, tagged with ``auth``."""
    f2l, l2f = z.declare_publisher(keys.rx("f2l")), z.declare_publisher(keys.rx("l2f"))
    one = np.ones(1)

    def send(i: int) -> None:
        t = time.monotonic()
        f2l.put(encode(auth, "f2l", run, i, t, 1e-3, (F_FORGED * one, 0 * one)))
        l2f.put(encode(auth, "l2f", run, i, t, 1e-3, (V_FORGED * one, 1e3 * one, 1e3 * one, 0 * one, one)))

    return send


def test_forged_packets_targets_and_requests_change_nothing(tmp_path: Path) -> None:
    key_file = write_key_file(tmp_path / "inj.key")
    real = Authenticator("inj", load_key(key_file))  # type: ignore[arg-type]
    keys = Keys("inj")
    pl, pf, pn = free_port(), free_port(), free_port()
    lrec, frec = tmp_path / "l.rec", tmp_path / "f.rec"
    # Long enough for a slow machine; stopped (SIGTERM) once the attacks are done.
    common = ["--session", "inj", "--key-file", str(key_file), "--duration", "120"]
    lead = start("leader", *common, "--listen", f"tcp/127.0.0.1:{pl}", "--record", str(lrec))
    fol = start(
        "follower",
        *common,
        "--listen",
        f"tcp/127.0.0.1:{pf}",
        "--connect",
        f"tcp/127.0.0.1:{pl}",
        "--record",
        str(frec),
    )
    net = start("netem", *common, "--listen", f"tcp/127.0.0.1:{pn}", "--connect", f"tcp/127.0.0.1:{pl}")
    pz = free_port()  # the attacker listens too: `teleop status` connects to it, so what it forges reaches status
    conf = zenoh_config([f"tcp/127.0.0.1:{pz}"], [f"tcp/127.0.0.1:{p}" for p in (pl, pf, pn)])
    with zenoh.open(conf) as z:
        tel = Telemetry(z, keys, real)
        poll(
            lambda: (r := rows(lrec)) is not None and len(r["t"]) > 1000 and r["gain"][-500:].min() == 1.0,
            30,
            "teleoperation to run",
        )
        poll(lambda: tel.link("leader") and tel.link("follower"), 10, "telemetry")

        def netem(auth: Authenticator, update: dict[str, Any] | None) -> tuple[bool, str]:
            req = seal_request(auth, "netem", {} if update is None else {"update": update})
            for r in z.get(f"teleop/{keys.session}/netem/config", payload=req, timeout=15.0):
                if r.ok is not None:
                    return True, r.ok.payload.to_bytes().decode()
                return False, r.err.payload.to_bytes().decode()
            return False, "no reply"

        # 1. Without the key: tags made with the public key, as a keyless peer would.
        forger = Authenticator("inj")
        cut = {"l2f": {"loss": {"kind": "bernoulli", "p": 1.0}}, "f2l": {"loss": {"kind": "bernoulli", "p": 1.0}}}
        ok, reply = netem(forger, cut)
        assert not ok and "auth" in reply, reply
        target = z.declare_publisher(keys.target())

        def forge_target(i: int) -> None:
            body = msgpack.packb({"v": 2, "x": [2.0, 0.0, 0.0], "k": 5000.0, "enabled": True, "ts": time.time()})
            target.put(forger.seal("target", body))

        fake_tel = z.declare_publisher(keys.telemetry("leader"), congestion_control=zenoh.CongestionControl.BLOCK)

        def forge_telemetry() -> None:  # a leader that claims another stabilizer and rate
            body = msgpack.packb({"v": 1, "role": "leader", "stabilizer": "none", "dt": 0.5, "samples": {}})
            fake_tel.put(forger.seal("telemetry", body))

        status = spawn(
            [
                "status",
                "--session",
                "inj",
                "--key-file",
                str(key_file),
                "--connect",
                f"tcp/127.0.0.1:{pl}",
                "--connect",
                f"tcp/127.0.0.1:{pz}",
                "--json",
                "--interval",
                "0.5",
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        reports = json_lines(status)
        poll(lambda: reports and "leader" in reports[-1]["processes"], 60, "teleop status reporting")
        t_forged = time.monotonic()
        send = attack_packets(z, keys, forger, new_run())
        n_unkeyed = flood(
            2.0,
            lambda i: (send(i), forge_target(i) if i % 10 == 0 else None, forge_telemetry() if i % 10 == 0 else None),
        )
        t_tel = time.time()
        # A captured genuine request, replayed, is refused too.
        req = seal_request(real, "netem", {})
        replies = [list(z.get(f"teleop/{keys.session}/netem/config", payload=req, timeout=15.0)) for _ in range(2)]
        assert replies[0][0].ok is not None and replies[1][0].err is not None
        assert "replayed" in replies[1][0].err.payload.to_bytes().decode()
        # 2. With the key (an insider), a forged newer run id: foreign while the real peers run.
        t_keyed = time.monotonic()
        send = attack_packets(z, keys, real, new_run() + 3_600_000_000)
        n_keyed = flood(2.0, send)
        t_end = time.monotonic()
        ok, snap = netem(real, None)
        assert ok, snap
        state = json.loads(snap)
        link_l, link_f = tel.link("leader"), tel.link("follower")
        poll(lambda: reports[-1]["t"] > t_tel + 0.1, 30, "a report after the forged telemetry")
    code, err = stop(status)
    assert code == 0, err
    seen = reports[-1]  # `teleop status` with the key: each forged telemetry message dropped, counted
    # (the forged messages share the flood's queue: how many arrive depends on the machine)
    assert seen["telemetry_refused"] >= 10, seen
    assert seen["processes"]["leader"]["stabilizer"] == "tbps2" and seen["processes"]["leader"]["period_s"] == 1e-3
    # Two more seconds of teleoperation after the last attack, recorded.
    poll(lambda: (r := rows(lrec)) is not None and r["wall"][-1] > t_end + 2.0, 30, "teleoperation after the attacks")
    for p in (lead, fol, net):
        code, err = stop(p)
        assert code == 0, err
    L, F = rows(lrec), rows(frec)
    assert L is not None and F is not None
    # Counted: every unkeyed packet failed its tag; keyed forgeries were foreign.
    # Counted among those that arrived (zenoh drops some of a flood when the cores are busy).
    print(f"forged packets sent per direction: {n_unkeyed} unkeyed, {n_keyed} keyed; counted {link_l}, {link_f}")
    assert link_l["auth"] >= 0.5 * n_unkeyed and link_f["auth"] >= 0.5 * n_unkeyed, (n_unkeyed, link_l, link_f)
    assert link_l["foreign"] >= 0.5 * n_keyed and link_f["foreign"] >= 0.5 * n_keyed, (n_keyed, link_l, link_f)
    assert state["refused"] >= 2 and state["settings"]["l2f"]["loss"]["kind"] == "none"
    # Nothing forged reached the hand or the robot, and teleoperation went on untouched.
    span = (L["wall"] >= t_forged) & (L["wall"] <= t_end + 2.0)
    assert np.abs(L["f1"][span]).max() < 0.75 * F_FORGED and np.abs(L["f0"][span]).max() < 0.75 * F_FORGED
    assert np.abs(L["f_star"][span]).max() <= 200.0 + 1e-9  # the scripted hand, not the forged spring
    # Fresh throughout but for at most 0.5 % of the ticks: on 2 shared cores under this
    # 2 kHz flood, one host stall (seen once in CI, not in 3 local runs) can leave a
    # side stale for a few ticks; a forgery that got through would not be a few ticks.
    assert L["fresh"][span].mean() >= 0.995 and L["gain"][span].mean() >= 0.99
    fspan = (F["wall"] >= t_forged) & (F["wall"] <= t_end + 2.0)
    # The follower is sent only what the real leader sent (the scripted hand reaches
    # several m/s, so a bound on |v2| alone would depend on when the flood began).
    assert not np.isin(V_FORGED, F["v2"][fspan]) and np.abs(F["v2"]).max() <= np.abs(L["v0"]).max() + 1e-9
    assert F["fresh"][fspan].mean() >= 0.995
    # No lock-out after the keyed forgery: the real peers are followed to the end.
    after = L["wall"] > t_end
    assert after.sum() > 1000 and L["fresh"][after].mean() >= 0.995
    assert (L["wall"] > t_keyed).any()


def test_a_peer_whose_clock_ran_an_hour_ahead_is_taken_back_after_it_restarts(tmp_path: Path) -> None:
    key_file = write_key_file(tmp_path / "clk.key")
    auth = Authenticator("clk", load_key(key_file))  # type: ignore[arg-type]
    keys = Keys("clk")
    pl = free_port()
    lrec = tmp_path / "l.rec"
    lead = start(
        "leader",
        "--session",
        "clk",
        "--key-file",
        str(key_file),
        "--listen",
        f"tcp/127.0.0.1:{pl}",
        "--record",
        str(lrec),
        "--duration",
        "8",
    )
    gap = 0.2  # s between the last packet of the first run and the first of the restarted one
    with zenoh.open(zenoh_config((), [f"tcp/127.0.0.1:{pl}"])) as z:
        pub = z.declare_publisher(keys.rx("f2l"))
        poll(lambda: rows(lrec) is not None, 30, "the leader to record")
        one = np.ones(1)

        def peer(run: int, force: float) -> Callable[[int], None]:
            return lambda i: pub.put(encode(auth, "f2l", run, i, time.monotonic(), 1e-3, (force * one, 0 * one)))

        ahead = threading.Thread(target=flood, args=(1.5, peer(new_run() + 3_600_000_000, 10.0)))
        ahead.start()
        ahead.join()
        t_stop = time.monotonic()
        time.sleep(gap)
        t_restart = time.monotonic()
        flood(1.5, peer(new_run(), 20.0))
    code, err = finish(lead, 60)
    assert code == 0, err
    L = rows(lrec)
    assert L is not None
    first = (L["wall"] < t_stop) & (L["gain"] == 1.0)
    assert first.any() and np.allclose(L["f1"][first], 10.0)  # the clock-ahead run was followed
    rendered = L["f1"][:, 0] / np.maximum(L["gain"], 1e-9)
    resumed = (L["wall"] > t_restart) & (L["fresh"] == 1.0) & np.isclose(rendered, 20.0)
    assert resumed.any(), "the restarted peer was never taken back"
    timeout = 0.1
    delay = L["wall"][np.argmax(resumed)] - t_stop
    assert delay <= timeout + gap + 0.1, f"resumed {delay:.3f} s after the first run stopped"
    assert np.allclose(L["f1"][(L["wall"] > t_restart + 0.3) & (L["wall"] < t_restart + 1.4)], 20.0)


def test_a_forged_liveliness_token_does_not_make_a_dead_role_look_alive(tmp_path: Path) -> None:
    """Only a leader runs; a peer without the key declares the follower's and the proxy's
    liveliness tokens and publishes telemetry in their names with a wrong tag. ``teleop
    status`` shows them as unverified tokens, never alive, and the leader as alive."""
    key_file = write_key_file(tmp_path / "live.key")
    port = free_port()
    common = ["--session", "ghost", "--key-file", str(key_file)]
    lead = start("leader", *common, "--listen", f"tcp/127.0.0.1:{port}", "--duration", "60")
    keys = Keys("ghost")
    try:
        with zenoh.open(zenoh_config((), [f"tcp/127.0.0.1:{port}"])) as z:
            tokens = [z.liveliness().declare_token(keys.alive(role)) for role in ("follower", "netem")]
            fake = z.declare_publisher(keys.telemetry("follower"))
            forger = Authenticator("ghost")  # the public key: a tag the session's key refuses
            body = msgpack.packb({"v": 1, "role": "follower", "stabilizer": "tbps2", "dt": 0.001, "samples": {}})
            status = spawn(
                ["status", *common, "--connect", f"tcp/127.0.0.1:{port}", "--json", "--interval", "0.5"],
                stdout=subprocess.PIPE,
                text=True,
            )
            reports = json_lines(status)
            try:

                def settled() -> dict[str, Any] | None:
                    fake.put(forger.seal("telemetry", body))
                    r = reports[-1] if reports else None
                    procs = (r or {}).get("processes", {})
                    ok = procs.get("leader", {}).get("alive") and {"follower", "netem"} <= set(procs)
                    return r if ok and r["telemetry_refused"] > 0 else None

                rep = poll(settled, 60, "a report with the leader and both forged tokens")
            finally:
                status.terminate()
                status.communicate(timeout=20)
            for t in tokens:
                t.undeclare()
    finally:
        stop(lead)
    procs = rep["processes"]
    assert procs["leader"]["alive"] and procs["leader"]["presence"] == "up"
    for role in ("follower", "netem"):
        assert not procs[role]["alive"] and procs[role]["presence"] == "unverified", (role, procs[role])
    assert rep["unverified_tokens"] == ["follower", "netem"]
