"""Two sites that cannot reach each other, joined by ``teleop router`` on a third host:
three network namespaces, the leader's and the follower's each joined to the router's
by a veth pair and to nothing else; the netem proxy on the router's host, in the path."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from tbps_teleop.runtime.auth import write_key_file

from .live import finish, rows, start, stop
from .test_live import check_live_invariants
from .test_two_machines import sh

pytestmark = [
    pytest.mark.live,
    pytest.mark.skipif(
        os.geteuid() != 0 or shutil.which("ip") is None, reason="needs root and iproute2 (.ci/run installs it)"
    ),
]

#: Router host's address towards the leader's site and towards the follower's.
ROUTER_L, ROUTER_F, FOLLOWER_IP = "10.78.1.2", "10.78.2.2", "10.78.2.1"


@pytest.fixture
def three_sites() -> Iterator[tuple[str, str, str]]:
    """(leader's, router's, follower's) namespaces: L ↔ R ↔ F, no route from L to F."""
    tag = uuid.uuid4().hex[:6]
    ns = [f"tbL{tag}", f"tbR{tag}", f"tbF{tag}"]
    for n in ns:
        sh("ip", "netns", "add", n)
    try:
        for (a, b), (ip_a, ip_b), i in ((ns[:2], ("10.78.1.1", ROUTER_L), 1), (ns[2:0:-1], (FOLLOWER_IP, ROUTER_F), 2)):
            va, vb = f"v{i}a{tag}", f"v{i}b{tag}"
            sh("ip", "link", "add", va, "type", "veth", "peer", "name", vb)
            sh("ip", "link", "set", va, "netns", a)
            sh("ip", "link", "set", vb, "netns", b)
            sh("ip", "-n", a, "addr", "add", f"{ip_a}/24", "dev", va)
            sh("ip", "-n", b, "addr", "add", f"{ip_b}/24", "dev", vb)
            for n, dev in ((a, va), (b, vb)):
                sh("ip", "-n", n, "link", "set", dev, "up")
        for n in ns:
            sh("ip", "-n", n, "link", "set", "lo", "up")
        yield ns[0], ns[1], ns[2]
    finally:
        for n in ns:
            subprocess.run(["ip", "netns", "del", n], capture_output=True)


def test_a_session_through_the_router_with_the_proxy_in_the_path(
    three_sites: tuple[str, str, str], tmp_path: Path
) -> None:
    ns_l, ns_r, ns_f = three_sites
    in_ns = {role: ("ip", "netns", "exec", n) for role, n in (("l", ns_l), ("r", ns_r), ("f", ns_f))}
    # The leader's site cannot reach the follower's.
    probe = subprocess.run(
        [*in_ns["l"], sys.executable, "-c", f"import socket; socket.create_connection(('{FOLLOWER_IP}', 9), 1)"],
        capture_output=True,
        text=True,
    )
    assert probe.returncode != 0 and "unreachable" in probe.stderr.lower(), probe.stderr
    key = write_key_file(tmp_path / "relay.key")
    router = start("router", "--listen", f"tcp/{ROUTER_L}:7447", "--listen", f"tcp/{ROUTER_F}:7447", prefix=in_ns["r"])
    client = ["--zenoh-mode", "client", "--session", "relay"]
    try:
        # Through the router as beyond loopback anywhere: no key, no start.
        code, err = finish(start("leader", *client, "--connect", f"tcp/{ROUTER_L}:7447", prefix=in_ns["l"]), 60)
        assert code == 2 and "teleop keygen" in err, err
        keyed = [*client, "--key-file", str(key)]
        delay = ["--set", "l2f.delay.base=0.02", "--set", "f2l.delay.base=0.02"]
        net = start("netem", *keyed, "--connect", f"tcp/{ROUTER_L}:7447", *delay, prefix=in_ns["r"])
        lrec, frec = tmp_path / "l.rec", tmp_path / "f.rec"
        run = [*keyed, "--link", "proxy", "--duration", "6"]
        lead = start("leader", *run, "--connect", f"tcp/{ROUTER_L}:7447", "--record", str(lrec), prefix=in_ns["l"])
        fol = start("follower", *run, "--connect", f"tcp/{ROUTER_F}:7447", "--record", str(frec), prefix=in_ns["f"])
        for p in (lead, fol):
            code, err = finish(p, 90)
            assert code == 0, err
        stop(net)
    finally:
        stop(router)
    L, F = rows(lrec), rows(frec)
    assert L is not None and F is not None
    late = L["wall"] > L["wall"][0] + 2.0  # once both sides run
    assert F["fresh"][F["wall"] > F["wall"][0] + 2.0].mean() > 0.5 and L["fresh"][late].mean() > 0.5
    rtt = L["rtt"][late]
    print(f"round trip through the router and the proxy (20 ms each way): median {np.nanmedian(rtt) * 1e3:.2f} ms")
    # The proxy is in the path: nothing comes back sooner than its 2 × 20 ms; the four hops
    # through the router add to it (milliseconds idle, tens when these 2 cores are loaded).
    assert np.nanmin(rtt) >= 0.040 and np.nanmedian(rtt) < 0.200
    check_live_invariants(L, F)
