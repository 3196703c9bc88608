"""Devices in their own processes: driver processes speak the Zenoh device protocol to a
live leader and follower (``docs/devices.md``)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import msgpack
import numpy as np
import pytest

from tbps_teleop.core.config import load_live
from tbps_teleop.runtime.auth import Authenticator
from tbps_teleop.runtime.device_link import ZenohDevice, decode, encode
from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.link import Keys
from tbps_teleop.runtime.recording import load

from .conftest import ROOT
from .live import finish, free_port, start
from .test_live import check_live_invariants


def test_device_messages_are_checked_before_use() -> None:
    auth = Authenticator("d", bytes(range(32)))
    dev = ZenohDevice("leader", Keys("d"), auth, 2, timeout=0.05)
    good = encode(auth, "leader", "state", {"run": 1, "seq": 5, "x": [0.1, 0.2], "v": [1.0, 2.0]})
    dev.on_state(good)
    x, v = dev.read()
    assert x.tolist() == [[0.1, 0.2]] and v.tolist() == [[1.0, 2.0]] and dev.received == 1
    body = msgpack.packb({"run": 2, "seq": 9, "x": [9, 9], "v": [9, 9]})
    forged = Authenticator("d", bytes(32)).seal("device/leader/state", body)
    for bad in (
        good,  # a replay: not newer than the last of its run
        forged,  # another key
        encode(auth, "follower", "state", {"run": 1, "seq": 6, "x": [0, 0], "f": [0, 0]}),  # another purpose
        encode(auth, "leader", "state", {"run": 1, "seq": 7, "x": [0.0], "v": [0.0]}),  # wrong size
        encode(auth, "leader", "state", {"run": 1, "seq": 8, "x": [float("nan"), 0], "v": [0, 0]}),
        b"\x00" * 10_000,
    ):
        dev.on_state(bad)
    assert dev.refused == 6 and dev.read()[0].tolist() == [[0.1, 0.2]]
    dev.clock = lambda: 1e12  # long after the last state: the handle counts as lost
    assert dev.read()[1].tolist() == [[0.0, 0.0]] and dev.stale == 1
    assert dev.render(np.array([[3.0, 4.0]]), np.zeros((1, 2))).tolist() == [[0.1, 0.2]]
    cmd = decode(auth, "leader", "command", dev.take_command() or b"", 2)
    assert cmd is not None and cmd["f"].tolist() == [[3.0, 4.0]] and dev.take_command() is None


@pytest.mark.live
def test_driver_processes_drive_the_leader_and_the_robot_at_their_rates(tmp_path: Path) -> None:
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    common = ["--session", "dev", "--duration", "4"]
    lrec, frec, lhand, frobot = (tmp_path / n for n in ("leader.rec", "follower.rec", "hand.rec", "robot.rec"))
    lead = start("leader", "--listen", ep, "--record", str(lrec), "--set", "leader.device.kind=zenoh", *common)
    fol = start("follower", "--connect", ep, "--record", str(frec), "--set", "follower.device.kind=zenoh", *common)
    drivers = [
        subprocess.Popen(
            [*command(), "device", role, "--connect", ep, "--record", str(rec), "--session", "dev", "--duration", "5"],
            cwd=ROOT,
            stderr=subprocess.PIPE,
            text=True,
        )
        for role, rec in (("leader", lhand), ("follower", frobot))
    ]
    errs = {}
    for name, p in (("leader", lead), ("follower", fol), ("hand", drivers[0]), ("robot", drivers[1])):
        code, errs[name] = finish(p, 60)
        assert code == 0, errs[name]
    L, F, H, R = (load(p) for p in (lrec, frec, lhand, frobot))
    # The hand is the driver's: every position the leader used is one the driver published,
    # and the forces the driver received are the ones the leader rendered.
    # Counted from the driver's first state (the processes start in either order, and on a
    # loaded machine the driver's first state may come a second or more into the run).
    moved = np.abs(L["x0"][:, 0]) > 0
    driven = len(moved) - int(np.argmax(moved))
    seen = L["x0"][:, 0][moved]
    published = set(H["x"][:, 0].tolist())
    assert driven > 0.25 * len(moved) and seen.size > 0.9 * driven and np.isin(seen, list(published)).mean() > 0.99
    assert np.ptp(L["x0"][:, 0]) > 0.01  # the scripted operator moved it
    rendered = set(L["f0"][:, 0].tolist())
    got = H["cmd"][:, 0][H["cmd"][:, 0] != 0]
    assert got.size > 0.8 * len(H["cmd"]) and np.isin(got, list(rendered)).mean() > 0.99
    # The driver runs at 1 kHz: its 5000 ticks span its 5 s (a starved machine makes it run
    # late ticks back to back, so single intervals say nothing; a dropped tick lengthens the span).
    assert len(H["wall"]) == 5000 and H["wall"][-1] - H["wall"][0] == pytest.approx(5.0, rel=0.05)
    # Two free-running 1 kHz clocks beat: a tick sometimes finds no newer state and reuses
    # the last one (about a third of the ticks on idle cores, more when they are loaded and
    # states arrive in bursts), but it never goes back to an older one.
    order: dict[float, int] = {}
    for i, x in enumerate(H["x"][:, 0].tolist()):
        order.setdefault(x, i)
    assert len(set(seen.tolist())) > 0.1 * driven
    assert np.all(np.diff([order[x] for x in seen.tolist()]) >= 0)
    # The robot is the other driver's: the follower's commanded velocities reach it, its
    # measured force comes back, and the session keeps its invariants.
    assert np.isin(R["cmd"][:, 0][R["cmd"][:, 0] != 0], F["v3"][:, 0]).mean() > 0.99
    assert np.isin(F["f3"][:, 0][F["f3"][:, 0] != 0], R["f"][:, 0]).mean() > 0.99
    # Its position is measured: each tick the follower half starts from a position the robot
    # published (the recorded x3 is that plus the tick's own v3·ΔT_F).
    moved = F["x3"][:, 0] != 0
    began = (F["x3"][:, 0] - F["v3"][:, 0] * load_live().follower.period)[moved]
    pub = np.sort(R["x"][:, 0])
    near = pub[np.clip(np.searchsorted(pub, began), 1, len(pub) - 1) - np.array([[1], [0]])]
    assert moved.mean() > 0.5 and (np.abs(near - began).min(axis=0) < 1e-12).mean() > 0.99
    assert F["fresh"].mean() > 0.8
    check_live_invariants(L, F)
