"""Hostile input on every key the leader and follower subscribe to, from a real Zenoh
peer on loopback, while they run: nothing crashes, nothing malformed reaches a
controller, the counters say what was dropped, and a flood does not stall the loop."""

from __future__ import annotations

import ast
import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from tbps_teleop.runtime.auth import MAX_TELEMETRY, TAG, Authenticator, open_telemetry
from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.link import zenoh_config
from tbps_teleop.runtime.recording import load

from .conftest import ROOT
from .live import free_port, poll, rows


def spawn(role: str, *args: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [*command(), role, *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def link_stats(stderr: str) -> dict[str, object]:
    m = re.search(r"link (\{.*\})", stderr)
    assert m, stderr
    return ast.literal_eval(m.group(1))


def skipped(stderr: str) -> int:
    m = re.search(r"skipped (\d+)", stderr)
    assert m, stderr
    return int(m.group(1))


def hostile_payloads(real: bytes, direction: str) -> list[bytes]:
    """Malformed or hostile variants of a captured real packet, plus junk.

    The session runs keyless, so its tags use the public key and this peer can tag
    what it likes: the variants with a right tag exercise the decoder (``malformed``),
    the others the tag check (``auth``).
    """
    auth = Authenticator("hostile")
    obj = msgpack.unpackb(real[TAG:], raw=False)
    rng = np.random.default_rng(3)
    out = [rng.bytes(n) for n in (0, 1, 7, 64, 1000)]  # random bytes: wrong tags
    out += [real[: len(real) // 2], real[:-1]]  # truncated: wrong tags
    for body in (msgpack.packb([1, 2, 3]), msgpack.packb("hello"), real[TAG:-3]):  # not the array, truncated
        out.append(auth.seal(direction, body))
    for index, value in [
        (0, 1),
        (0, "2"),
        (3, "x"),
        (3, -5),
        (2, 1.5),
        (4, "now"),
        (5, float("nan")),
        (1, "zzz"),
        (8, [1]),
        (8, "x"),
    ]:  # wrong types, wrong version
        bad = list(obj)
        bad[index] = value
        out.append(auth.seal(direction, msgpack.packb(bad)))
    for value in (
        [1.0, 2.0, 3.0],
        [float("nan")] * len(obj[7]),
        [float("inf")] * len(obj[7]),
        ["a"],
        5.0,
        [-1.0] * len(obj[7]),
        [0.0] * 1_000_000,
    ):
        bad = list(obj)  # wrong DoF, NaN, ±inf, wrong type, negative energy, huge array
        bad[7] = value
        out.append(auth.seal(direction, msgpack.packb(bad)))
    far = list(obj)
    far[3] = obj[3] + 10**9  # far-future sequence number of the live run
    out.append(auth.seal(direction, msgpack.packb(far)))
    future_run = list(obj)
    future_run[2] = obj[2] + 10**15  # a run id from the far future: foreign while the real one runs
    out.append(auth.seal(direction, msgpack.packb(future_run)))
    return out


@pytest.mark.live
def test_hostile_input_and_a_flood_are_dropped_counted_and_harmless(tmp_path: Path) -> None:
    pl, pf = free_port(), free_port()
    s = ["--session", "hostile"]
    lrec, frec = tmp_path / "l.rec", tmp_path / "f.rec"
    t_spawn = time.monotonic()
    fol = spawn(
        "follower", *s, "--listen", f"tcp/127.0.0.1:{pf}", "--connect", f"tcp/127.0.0.1:{pl}", "--record", str(frec)
    )
    lead = spawn("leader", *s, "--listen", f"tcp/127.0.0.1:{pl}", "--record", str(lrec))
    sess = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{pl}", f"tcp/127.0.0.1:{pf}"]))
    captured: dict[str, bytes] = {}
    subs = [
        sess.declare_subscriber(
            f"teleop/hostile/{d}/rx", lambda smp, d=d: captured.__setitem__(d, smp.payload.to_bytes())
        )
        for d in ("l2f", "f2l")
    ]
    try:
        poll(lambda: len(captured) == 2 and rows(lrec) is not None, 30, "both sides publishing")
        pubs = {d: sess.declare_publisher(f"teleop/hostile/{d}/rx") for d in ("l2f", "f2l")}
        # Each hostile packet is delivered (blocking on a full queue, where the flood drops).
        exact = {
            d: sess.declare_publisher(f"teleop/hostile/{d}/rx", congestion_control=zenoh.CongestionControl.BLOCK)
            for d in ("l2f", "f2l")
        }
        target = sess.declare_publisher("teleop/hostile/leader/target")
        sent = 0
        for d in ("l2f", "f2l"):
            for i, payload in enumerate(hostile_payloads(captured[d], d)):
                exact[d].put(payload)
                sent += 1
                if i % 4 == 3:
                    time.sleep(0.002)  # pacing (below RX_RING per tick), not synchronisation
            pubs[d].put(captured[d])  # a replay of a real packet: stale or duplicate
        for junk in (
            b"",
            b"\x00\xff",
            msgpack.packb({"x": [1, 2], "k": 10, "enabled": True}),
            msgpack.packb({"x": [float("nan")] * 3, "k": 10, "enabled": True}),
            msgpack.packb({"x": [0, 0, 0], "k": 1e9, "enabled": True}),
        ):
            target.put(junk)
        # Flood: replays of the latest real packets on both inputs at 50× the 1 kHz rate
        # (50,000 packets/s per key, paced in 10 ms slots), for 2 s.
        t_flood = time.monotonic()
        n_flood = 0
        stop = threading.Event()

        def flood(d: str) -> None:
            nonlocal n_flood
            slot = time.monotonic()
            while not stop.is_set():
                for _ in range(500):
                    pubs[d].put(captured[d])
                n_flood += 500
                slot += 0.01
                time.sleep(max(0.0, slot - time.monotonic()))

        threads = [threading.Thread(target=flood, args=(d,)) for d in ("l2f", "f2l")]
        for th in threads:
            th.start()
        time.sleep(2.0)  # the flood's length, not a synchronisation
        stop.set()
        for th in threads:
            th.join()
        t_end = time.monotonic()
        flood_rate = n_flood / (t_end - t_flood)
        poll(lambda: (r := rows(lrec)) is not None and r["wall"][-1] > t_end + 1.0, 20, "a second after the flood")
    finally:
        for sub in subs:
            sub.undeclare()
        sess.close()
        for p in (lead, fol):
            p.send_signal(signal.SIGTERM)
    outs = [p.communicate(timeout=30) for p in (lead, fol)]
    t_stopped = time.monotonic()
    assert lead.returncode == 0 and fol.returncode == 0, outs
    stats = {"leader": link_stats(outs[0][1]), "follower": link_stats(outs[1][1])}
    for role, st in stats.items():
        assert st["malformed"] >= 18, (role, st)  # the malformed variants, counted (test_wire checks each)
        assert st["auth"] >= 8 and st["foreign"] >= 1, (role, st)  # wrong tags; the future run
        assert st["stale"] + st["duplicate"] >= 1000, (role, st)  # flood packets decoded and dropped
        # The flood guard bounds what is checked (5,000 packets/s and a burst of 200) and drops
        # the rest undecoded, however fast this machine let the flood run.
        assert st["received"] <= 5000 * (t_stopped - t_spawn) + 200, (role, st)
        if flood_rate / 2 > 2 * 5000:
            assert st["overrun"] >= 1000, (role, st, flood_rate)
    # The loop keeps running through the flood: it may drop a few ticks when the flooding
    # peer shares these 2 cores (see docs/reliability.md), never a large share.
    n_skipped = (skipped(outs[0][1]), skipped(outs[1][1]))
    assert max(n_skipped) < 500, n_skipped
    L, F = load(lrec), load(frec)
    for rec, fields in ((L, ("f1", "f0", "margin", "x0")), (F, ("v2", "v3", "margin", "x3"))):
        for f in fields:
            assert np.isfinite(rec[f]).all(), f  # nothing malformed reached a controller
        assert np.nanmin(rec["margin"]) >= -1e-9
        k = np.round(rec["t"] / np.median(np.diff(rec["t"]))).astype(int)
        assert np.all(np.diff(k) == 1)  # every tick recorded
    assert np.abs(F["v2"]).max() < 10.0  # the wrong-DoF and huge packets never set a velocity
    during = (L["wall"] >= t_flood) & (L["wall"] <= t_end)
    p99 = float(np.percentile(L["lateness"][during], 99))
    before = (L["wall"] < t_flood) & (L["wall"] > L["wall"][0] + 0.5)
    p99_before = float(np.percentile(L["lateness"][before], 99))
    late = L["lateness"][during]
    print(
        f"flood {flood_rate:,.0f} msg/s, skipped ticks {n_skipped}, leader lateness p99 {p99 * 1e3:.2f} ms during it "
        f"({p99_before * 1e3:.2f} ms before), max {late.max() * 1e3:.1f} ms, >2 ms: {(late > 0.002).sum()}, "
        f"stats {stats}"
    )
    # No stall: with the flooding peer on the same 2 cores the loop runs up to its catch-up
    # window late (live.max_catchup = 20 ticks, ~20 ms) and keeps going; measured numbers
    # are in docs/reliability.md.
    assert p99 < 0.05, p99


def test_telemetry_is_read_only_with_the_sessions_tag() -> None:
    key = bytes(range(32))
    real = Authenticator("s", key)
    body = msgpack.packb({"role": "leader", "samples": {"t": [0.0]}})
    assert open_telemetry(real, real.seal("telemetry", body)) == {"role": "leader", "samples": {"t": [0.0]}}
    refused = [
        Authenticator("s").seal("telemetry", body),  # keyless forger
        Authenticator("other", key).seal("telemetry", body),  # another session
        real.seal("netem", body),  # another purpose
        real.seal("telemetry", body)[:-1],  # truncated
        real.seal("telemetry", b"\xc1"),  # not msgpack
        real.seal("telemetry", msgpack.packb([1, 2])),  # not a mapping
        real.seal("telemetry", msgpack.packb({"samples": {}})),  # no role
        real.seal("telemetry", msgpack.packb({"role": "x", "pad": bytes(MAX_TELEMETRY)})),  # too large
        b"",
    ]
    assert [open_telemetry(real, data) for data in refused] == [None] * len(refused)


def test_a_stored_session_key_is_used_when_none_is_given(tmp_path: Path) -> None:
    from tbps_teleop.runtime.auth import (
        ENV_KEY,
        ENV_KEY_DIR,
        generate_key,
        load_key,
        session_key_path,
        store_session_key,
    )

    env = {ENV_KEY_DIR: str(tmp_path / "keys")}
    assert load_key(environ=env, session="lab") is None
    key = generate_key()
    path = store_session_key("lab", key, env)
    assert path == session_key_path("lab", env) == tmp_path / "keys" / "lab.key"
    assert path.stat().st_mode & 0o777 == 0o600 and path.parent.stat().st_mode & 0o777 == 0o700
    assert load_key(environ=env, session="lab") == key
    assert load_key(environ=env, session="other") is None and load_key(environ=env) is None
    other = generate_key()
    assert load_key(environ={**env, ENV_KEY: other.hex()}, session="lab") == other  # explicit keys come first
    store_session_key("lab", other, env)  # replaced atomically
    assert load_key(environ=env, session="lab") == other
    assert load_key(environ=env, session="../lab") is None  # never a path outside the directory
