"""Isolation and access: TLS between leader and follower on loopback with certificates
made here, a peer with the wrong CA cannot join, two sessions on one machine never see
each other's data, and bad process input exits 2 with nothing started."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from .live import finish, free_port, poll, rows, start, stop


def openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def make_ca(d: Path, name: str) -> None:
    openssl(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        f"{name}.key",
        "-out",
        f"{name}.pem",
        "-days",
        "2",
        "-subj",
        f"/CN={name}",
        cwd=d,
    )


def make_leader_cert(d: Path, ca: str) -> None:
    openssl(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "leader.key",
        "-out",
        "leader.csr",
        "-subj",
        "/CN=leader",
        cwd=d,
    )
    (d / "san.cnf").write_text("subjectAltName=IP:127.0.0.1\n")
    openssl(
        "x509",
        "-req",
        "-in",
        "leader.csr",
        "-CA",
        f"{ca}.pem",
        "-CAkey",
        f"{ca}.key",
        "-CAcreateserial",
        "-out",
        "leader.pem",
        "-days",
        "2",
        "-extfile",
        "san.cnf",
        cwd=d,
    )


def json5(path: Path, body: str) -> Path:
    path.write_text(body)
    return path


@pytest.mark.live
@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl (.ci/run installs it)")
def test_tls_link_works_and_a_peer_with_the_wrong_ca_cannot_join(tmp_path: Path, key_file: Path) -> None:
    make_ca(tmp_path, "ca")
    make_ca(tmp_path, "other-ca")
    make_leader_cert(tmp_path, "ca")
    port = free_port()
    lead_conf = json5(
        tmp_path / "leader.json5",
        f"""{{
      mode: "peer", scouting: {{ multicast: {{ enabled: false }} }},
      listen: {{ endpoints: ["tls/127.0.0.1:{port}"] }},
      transport: {{ link: {{ tls: {{ listen_certificate: "{tmp_path}/leader.pem",
                                    listen_private_key: "{tmp_path}/leader.key" }} }} }} }}""",
    )

    def follower_conf(ca: str) -> Path:
        return json5(
            tmp_path / f"follower-{ca}.json5",
            f"""{{
          mode: "peer", scouting: {{ multicast: {{ enabled: false }} }},
          connect: {{ endpoints: ["tls/127.0.0.1:{port}"],
                      retry: {{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2 }} }},
          transport: {{ link: {{ tls: {{ root_ca_certificate: "{tmp_path}/{ca}.pem" }} }} }} }}""",
        )

    lrec, good, bad = tmp_path / "l.rec", tmp_path / "good.rec", tmp_path / "bad.rec"
    k = ("--key-file", str(key_file))  # a zenoh file whose follower listens on every interface needs one
    lead = start("leader", "--session", "tls", "--zenoh-config", str(lead_conf), "--record", str(lrec), *k)
    intruder = start(
        "follower", "--session", "tls", "--zenoh-config", str(follower_conf("other-ca")), "--record", str(bad), *k
    )
    try:
        # The intruder never gets a packet through the TLS handshake ...
        poll(lambda: (r := rows(bad)) is not None and len(r["t"]) > 3000, 30, "intruder running 3 s")
        assert not (rows(bad)["fresh"] > 0).any()  # type: ignore[index]
        assert not (rows(lrec)["fresh"] > 0).any()  # type: ignore[index]
        # ... while the follower with the right CA connects and teleoperates.
        fol = start(
            "follower", "--session", "tls", "--zenoh-config", str(follower_conf("ca")), "--record", str(good), *k
        )
        try:
            poll(lambda: (r := rows(good)) is not None and r["fresh"].sum() > 500, 30, "TLS follower fresh")
            poll(lambda: (r := rows(lrec)) is not None and r["fresh"].sum() > 500, 30, "leader fresh over TLS")
        finally:
            assert stop(fol)[0] == 0
    finally:
        for p in (lead, intruder):
            stop(p)
    assert not (rows(bad)["fresh"] > 0).any()  # type: ignore[index]


@pytest.mark.live
def test_two_sessions_on_one_machine_never_see_each_other(tmp_path: Path) -> None:
    """Two pairs share one Zenoh mesh (the second pair connects to the first leader)."""
    p1 = free_port()
    recs = {n: tmp_path / f"{n}.rec" for n in ("l1", "f1", "l2", "f2")}
    procs = [
        start("leader", "--session", "one", "--listen", f"tcp/127.0.0.1:{p1}", "--record", str(recs["l1"])),
        start(
            "follower",
            "--session",
            "one",
            "--connect",
            f"tcp/127.0.0.1:{p1}",
            "--record",
            str(recs["f1"]),
            "--set",
            "follower.environment.damping=30",
        ),
        start(
            "leader",
            "--session",
            "two",
            "--connect",
            f"tcp/127.0.0.1:{p1}",
            "--record",
            str(recs["l2"]),
            "--set",
            "leader.force.amplitude=20",
        ),
        start("follower", "--session", "two", "--connect", f"tcp/127.0.0.1:{p1}", "--record", str(recs["f2"])),
    ]
    try:
        for n in recs:
            poll(lambda n=n: (r := rows(recs[n])) is not None and r["fresh"].sum() > 1500, 40, f"{n} fresh")
    finally:
        for p in procs:
            assert stop(p)[0] == 0
    f1, f2 = rows(recs["f1"]), rows(recs["f2"])
    l1, l2 = rows(recs["l1"]), rows(recs["l2"])
    assert f1 is not None and f2 is not None and l1 is not None and l2 is not None
    # Each follower tracks its own leader only: session two's hand is pushed 5× less hard.
    # Compared over the span all four recorded (they start and stop at different times).
    t0 = max(r["wall"][0] for r in (l1, f1, l2, f2))
    t1 = min(r["wall"][-1] for r in (l1, f1, l2, f2))
    peak = lambda r, f: np.abs(r[f][(r["wall"] >= t0) & (r["wall"] <= t1)]).max()  # noqa: E731
    assert t1 - t0 > 1.0
    assert peak(l2, "x0") < 0.5 * peak(l1, "x0")
    assert peak(f2, "x3") < 0.5 * peak(f1, "x3")
    assert peak(f2, "v2") < 0.5 * peak(f1, "v2")


@pytest.mark.parametrize(
    ("role", "args", "needle"),
    [
        ("leader", ["--config", "/nonexistent.yaml"], "/nonexistent.yaml"),
        ("follower", ["--set", "follower.period=-1"], "follower.period"),
        ("leader", ["--set", "leader.nope=1"], "leader.nope"),
        ("leader", ["--set", "leader.device.kind=usb"], "leader.device.kind"),
        ("follower", ["--set", "follower.device.timeout=0"], "follower.device.timeout"),
        ("follower", ["--listen", "tcp/10.255.255.1:7447"], "10.255.255.1"),  # not an address of this machine
        ("leader", ["--connect", "not-an-endpoint"], "not-an-endpoint"),
        ("netem", ["--set", "l2f.delay.base=-1"], "l2f.delay.base"),
        ("netem", ["--config", "/nonexistent-netem.yaml"], "/nonexistent-netem.yaml"),
        ("dashboard", ["--host", "0.0.0.0"], "--token-file"),
        ("dashboard", ["--host", "0.0.0.0", "--token-file", "/nonexistent-token"], "/nonexistent-token"),
        ("leader", ["--zenoh-config", "/nonexistent.json5"], "/nonexistent.json5"),
    ],
)
def test_bad_process_input_exits_2_with_one_message(role: str, args: list[str], needle: str, tmp_path: Path) -> None:
    rec = tmp_path / "r.rec"
    extra = ["--record", str(rec)] if role in ("leader", "follower") else []
    code, err = finish(start(role, "--session", "bad", *args, *extra), 60)
    assert code == 2, err
    assert needle in err and err.strip().count("\n") < 3, err  # one clear message
    assert not rec.exists()  # nothing started


@pytest.mark.live
def test_user_password_and_acl_keep_intruders_and_viewers_from_steering(tmp_path: Path, key_file: Path) -> None:
    """The leader authenticates peers by user/password and denies ``put`` in the session
    to the ``viewer`` user: a wrong password never joins, a viewer sees the leader's
    stream but cannot steer it, the follower with its credentials teleoperates."""
    (tmp_path / "users.txt").write_text("follower:f-pass\nviewer:v-pass\n")
    port = free_port()
    acl = (
        '{ enabled: true, default_permission: "allow",'
        '  rules: [{ id: "no-steer", messages: ["put"], flows: ["ingress"], permission: "deny",'
        '            key_exprs: ["teleop/acl/**"] }],'
        '  subjects: [{ id: "viewers", usernames: ["viewer"] }],'
        '  policies: [{ rules: ["no-steer"], subjects: ["viewers"] }] }'
    )
    lead_conf = json5(
        tmp_path / "leader.json5",
        f"""{{
      mode: "peer", scouting: {{ multicast: {{ enabled: false }} }},
      listen: {{ endpoints: ["tcp/127.0.0.1:{port}"] }},
      transport: {{ auth: {{ usrpwd: {{ dictionary_file: "{tmp_path}/users.txt" }} }} }},
      access_control: {acl} }}""",
    )

    def peer_conf(user: str, password: str) -> Path:
        return json5(
            tmp_path / f"{user}-{password}.json5",
            f"""{{
          mode: "peer", scouting: {{ multicast: {{ enabled: false }} }},
          connect: {{ endpoints: ["tcp/127.0.0.1:{port}"],
                      retry: {{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2 }} }},
          transport: {{ auth: {{ usrpwd: {{ user: "{user}", password: "{password}" }} }} }} }}""",
        )

    recs = {n: tmp_path / f"{n}.rec" for n in ("leader", "intruder", "viewer", "follower")}
    s = ["--session", "acl", "--key-file", str(key_file)]
    lead = start("leader", *s, "--zenoh-config", str(lead_conf), "--record", str(recs["leader"]))
    intruder = start(
        "follower", *s, "--zenoh-config", str(peer_conf("follower", "guess")), "--record", str(recs["intruder"])
    )
    viewer = start(
        "follower", *s, "--zenoh-config", str(peer_conf("viewer", "v-pass")), "--record", str(recs["viewer"])
    )
    try:
        poll(lambda: (r := rows(recs["viewer"])) is not None and r["fresh"].sum() > 1000, 30, "viewer sees the leader")
        poll(lambda: (r := rows(recs["intruder"])) is not None and len(r["t"]) > 2000, 30, "intruder running")
        assert not (rows(recs["intruder"])["fresh"] > 0).any()  # type: ignore[index]  # never joined
        assert not (rows(recs["leader"])["fresh"] > 0).any()  # type: ignore[index]  # nobody steered it
        fol = start(
            "follower", *s, "--zenoh-config", str(peer_conf("follower", "f-pass")), "--record", str(recs["follower"])
        )
        try:
            poll(lambda: (r := rows(recs["leader"])) is not None and r["fresh"].sum() > 500, 30, "follower steers")
        finally:
            assert stop(fol)[0] == 0
    finally:
        for p in (lead, intruder, viewer):
            stop(p)
