"""The "two machines" setup: leader and follower in two network namespaces joined by a
veth pair, connected by endpoints only."""

from __future__ import annotations

import os
import shutil
import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tbps_teleop.runtime.auth import write_key_file

from .live import finish, rows, start
from .test_live import check_live_invariants

pytestmark = [
    pytest.mark.live,
    pytest.mark.skipif(
        os.geteuid() != 0 or shutil.which("ip") is None, reason="needs root and iproute2 (.ci/run installs it)"
    ),
]


def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, text=True)


@pytest.fixture
def netns_pair() -> Iterator[tuple[str, str, str]]:
    tag = uuid.uuid4().hex[:6]
    a, b = f"tbA{tag}", f"tbB{tag}"
    va, vb = f"va{tag}", f"vb{tag}"
    sh("ip", "netns", "add", a)
    sh("ip", "netns", "add", b)
    try:
        sh("ip", "link", "add", va, "type", "veth", "peer", "name", vb)
        sh("ip", "link", "set", va, "netns", a)
        sh("ip", "link", "set", vb, "netns", b)
        sh("ip", "-n", a, "addr", "add", "10.77.0.1/24", "dev", va)
        sh("ip", "-n", b, "addr", "add", "10.77.0.2/24", "dev", vb)
        for ns, dev in ((a, va), (b, vb)):
            sh("ip", "-n", ns, "link", "set", dev, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        yield a, b, "10.77.0.1"
    finally:
        subprocess.run(["ip", "netns", "del", a], capture_output=True)
        subprocess.run(["ip", "netns", "del", b], capture_output=True)


def test_leader_and_follower_in_two_namespaces(netns_pair: tuple[str, str, str], tmp_path: Path) -> None:
    ns_a, ns_b, leader_ip = netns_pair
    lrec, frec = tmp_path / "l.rec", tmp_path / "f.rec"
    key = write_key_file(tmp_path / "two.key")
    # Beyond loopback a process refuses to run without a session key.
    code, err = finish(
        start("leader", "--listen", f"tcp/{leader_ip}:7447", "--session", "two", prefix=("ip", "netns", "exec", ns_a)),
        60,
    )
    assert code == 2 and "teleop keygen" in err, err
    common = ["--session", "two", "--duration", "3", "--key-file", str(key)]
    lead = start(
        "leader",
        "--listen",
        f"tcp/{leader_ip}:7447",
        "--record",
        str(lrec),
        *common,
        prefix=("ip", "netns", "exec", ns_a),
    )
    fol = start(
        "follower",
        "--connect",
        f"tcp/{leader_ip}:7447",
        "--record",
        str(frec),
        *common,
        prefix=("ip", "netns", "exec", ns_b),
    )
    for p in (lead, fol):
        code, err = finish(p, 60)
        assert code == 0, err
    L, F = rows(lrec), rows(frec)
    assert L is not None and F is not None
    # The namespaces cannot reach each other's loopback: only the veth endpoint joins them.
    assert F["fresh"].mean() > 0.8 and L["fresh"].mean() > 0.8
    assert np.nanmedian(L["rtt"]) > 0
    check_live_invariants(L, F)


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare (time namespaces)")
def test_clocks_of_two_machines_are_estimated_and_recordings_align(
    netns_pair: tuple[str, str, str], tmp_path: Path
) -> None:
    """The follower runs in its own time namespace, its monotonic clock 1000 s ahead (two
    machines' clocks never agree): each side's estimate of the other's clock is within
    2 ms of the truth, and the recordings align on one clock through it and by epoch."""
    from tbps_teleop.runtime.recording import epoch, load
    from tbps_teleop.studies.export import log_times

    ns_a, ns_b, leader_ip = netns_pair
    lrec, frec = tmp_path / "leader.rec", tmp_path / "follower.rec"
    key = write_key_file(tmp_path / "two.key")
    common = ["--session", "clk", "--duration", "4", "--key-file", str(key)]
    lead = start(
        "leader",
        "--listen",
        f"tcp/{leader_ip}:7447",
        "--record",
        str(lrec),
        *common,
        prefix=("ip", "netns", "exec", ns_a),
    )
    fol = start(
        "follower",
        "--connect",
        f"tcp/{leader_ip}:7447",
        "--record",
        str(frec),
        *common,
        prefix=("ip", "netns", "exec", ns_b, "unshare", "--time", "--monotonic", "1000"),
    )
    for p in (lead, fol):
        code, err = finish(p, 60)
        assert code == 0, err
    L, F = load(lrec), load(frec)
    assert F["meta"]["clock"]["monotonic_s"] - L["meta"]["clock"]["monotonic_s"] == pytest.approx(1000, abs=5)
    ok_l, ok_f = np.isfinite(L["clock_offset"]), np.isfinite(F["clock_offset"])
    for ok in (ok_l, ok_f):  # once estimated, at every tick after (start-up order aside)
        assert ok.sum() > 1000 and ok[np.argmax(ok) :].all()
    assert np.abs(L["clock_offset"][ok_l][-500:] - 1000).max() < 2e-3  # follower − leader
    assert np.abs(F["clock_offset"][ok_f][-500:] + 1000).max() < 2e-3  # leader − follower
    # The sender's stamp against the arrival mixes both clocks (≈ 1000 s); on one clock it
    # is the transport latency.
    got = np.isfinite(F["rx_latency"]) & ok_f
    assert np.nanmedian(F["rx_latency"]) > 999
    latency = F["rx_latency"][got] + F["clock_offset"][got]  # arrival on the leader's clock − stamp
    assert 0 < np.median(latency) < 0.02 and np.percentile(latency, 5) > -1e-3
    # Epoch times (one machine's wall clock here) and the offset put the follower's
    # rows on the leader's timeline alike: both within 2 ms.
    on_leader = log_times({"leader": L, "follower": F}, align=True)["follower"] * 1e-9
    assert np.nanmax(np.abs(on_leader - epoch(F))[-1000:]) < 2e-3
    assert abs(epoch(F)[0] - epoch(L)[0]) < 5.0
