"""The netem proxy over real Zenoh with the real leader and follower."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from tbps_teleop.runtime.launch import command

from .conftest import ROOT
from .live import finish, free_port, poll, rows, start, stop

pytestmark = pytest.mark.live  # real processes: run serially (see README)


def mesh() -> tuple[list[str], list[str], list[str], str]:
    pl, pf = free_port(), free_port()
    lead = ["--listen", f"tcp/127.0.0.1:{pl}"]
    fol = ["--listen", f"tcp/127.0.0.1:{pf}", "--connect", f"tcp/127.0.0.1:{pl}"]
    net = ["--connect", f"tcp/127.0.0.1:{pl}", "--connect", f"tcp/127.0.0.1:{pf}"]
    return lead, fol, net, f"tcp/127.0.0.1:{pl}"


def netem_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*command(), "netem", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_constant_100ms_each_way_gives_200ms_round_trip_and_live_changes(tmp_path: Path) -> None:
    lead_ep, fol_ep, net_ep, ep = mesh()
    rec = tmp_path / "l.rec"
    s = ["--session", "rtt"]
    net = start("netem", *net_ep, *s, "--set", "l2f.delay.base=0.1", "--set", "f2l.delay.base=0.1")
    fol = start("follower", *fol_ep, *s, "--link", "proxy")
    lead = start("leader", *lead_ep, *s, "--link", "proxy", "--record", str(rec))
    try:
        poll(
            lambda: (r := rows(rec)) is not None and r["fresh"][-2000:].all() and len(r["t"]) > 4000,
            30,
            "2 s of teleoperation through the proxy",
        )
        # A bad setting is refused with a reason and the old one stays.
        bad = netem_cli("set", "--session", "rtt", "--connect", ep, "--set", "l2f.loss.p=3")
        assert bad.returncode == 2 and "l2f.loss.p" in bad.stderr
        t_ask = time.monotonic()
        ok = netem_cli("set", "--session", "rtt", "--connect", ep, "--delay", "0.05", "--json")
        assert ok.returncode == 0, ok.stderr
        t_change = time.monotonic()  # the reply came back: the new settings are in force
        rep = json.loads(ok.stdout)
        assert rep["settings"]["l2f"]["delay"]["base"] == 0.05 and rep["settings"]["f2l"]["delay"]["base"] == 0.05
        poll(lambda: (r := rows(rec)) is not None and r["wall"][-1] > t_change + 1.5, 20, "rows after the change")
        got = json.loads(netem_cli("get", "--session", "rtt", "--connect", ep).stdout)
        assert got["stats"]["l2f"]["received"] > 1000 and got["stats"]["l2f"]["configured_delay_s"] == 0.05
        # No delay: the round trip of transport and processing alone, measured the same way.
        t_ask0 = time.monotonic()
        assert netem_cli("set", "--session", "rtt", "--connect", ep, "--delay", "0").returncode == 0
        t_zero = time.monotonic()
        poll(lambda: (r := rows(rec)) is not None and r["wall"][-1] > t_zero + 1.5, 20, "rows without delay")
    finally:
        for p in (lead, fol, net):
            stop(p)
    R = rows(rec)
    assert R is not None
    before = (R["wall"] < t_ask) & (R["wall"] > R["wall"][0] + 1.0)
    after = (R["wall"] > t_change + 0.5) & (R["wall"] < t_ask0)
    base = R["wall"] > t_zero + 0.5
    # Nothing released early: no round trip below the configured 200 ms. Above it by the
    # transport and processing (four zenoh-python hops and two release residuals: about
    # 1.5 ms here when idle, several ms when these 2 cores are loaded), which the
    # zero-delay round trip measures. That overhead only ever adds, and its lower
    # envelope (5th percentile) moves less than its median with the load: on it, the delay
    # the proxy added is 200 ms (then 100 ms) within 5 ms (2.4 ms seen on a loaded machine).
    assert np.nanmin(R["rtt"][before]) >= 0.200, np.nanmin(R["rtt"][before])
    low = {name: np.nanpercentile(R["rtt"][w], 5) for name, w in (("before", before), ("after", after), ("base", base))}
    assert low["base"] < 0.010, low
    assert abs((low["before"] - low["base"]) - 0.200) <= 0.005, low
    assert abs((low["after"] - low["base"]) - 0.100) <= 0.005, low
    assert (R["margin"] >= -1e-9).all()


def test_restarting_the_proxy_sends_both_sides_to_safe_state_and_they_resume(tmp_path: Path) -> None:
    lead_ep, fol_ep, net_ep, _ = mesh()
    lrec, frec = tmp_path / "l.rec", tmp_path / "f.rec"
    s = ["--session", "rp"]
    net = start("netem", *net_ep, *s)
    fol = start("follower", *fol_ep, *s, "--link", "proxy", "--record", str(frec))
    lead = start("leader", *lead_ep, *s, "--link", "proxy", "--record", str(lrec))
    net2 = None
    try:
        poll(lambda: (r := rows(lrec)) is not None and r["fresh"][-500:].all(), 30, "teleoperation")
        t_kill = time.monotonic()
        net.kill()
        finish(net)
        poll(lambda: (r := rows(lrec)) is not None and r["wall"][-1] > t_kill + 1.0, 20, "rows without proxy")
        net2 = start("netem", *net_ep, *s)
        t_restart = time.monotonic()
        poll(
            lambda: (
                (r := rows(lrec)) is not None
                and r["wall"][-1] > t_restart
                and r["fresh"][-500:].all()
                and (f := rows(frec)) is not None
                and f["fresh"][-400:].all()
            ),
            30,
            "resume",
        )
        t_resumed = time.monotonic()
    finally:
        for p in (lead, fol, net2):
            if p is not None:
                stop(p)
    L, F = rows(lrec), rows(frec)
    assert L is not None and F is not None
    dark_l = (L["wall"] > t_kill + 0.3) & (L["wall"] < t_restart)
    dark_f = (F["wall"] > t_kill + 0.3) & (F["wall"] < t_restart)
    assert dark_l.any() and (L["gain"][dark_l] == 0).all() and (L["f1"][dark_l] == 0).all()
    assert dark_f.any() and (F["v3"][dark_f] == 0).all()
    back = (L["wall"] > t_restart) & (L["wall"] < t_resumed)
    assert L["fresh"][back][-500:].all() and L["gain"][back][-1] == 1.0
    assert (L["margin"] >= -1e-9).all() and (F["margin"][np.isfinite(F["margin"])] >= -1e-9).all()


def test_scenario_and_decision_log(tmp_path: Path) -> None:
    scen = tmp_path / "s.yaml"
    scen.write_text(
        "events:\n  - {at: 1.0, set: {l2f: {delay: {base: 0.05}}}}\n"
        "  - {at: 2.0, blackout: {duration: 0.5, direction: l2f}}\n"
    )
    log = tmp_path / "d.jsonl"
    lead_ep, _fol_ep, net_ep, _ = mesh()
    s = ["--session", "sc"]
    net = start("netem", *net_ep, *s, "--scenario", str(scen), "--log", str(log), "--duration", "4")
    lead = start("leader", *lead_ep, *s, "--link", "proxy", "--duration", "4.5")
    for p in (net, lead):
        code, err = finish(p, 60)
        assert code == 0, err
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    l2f = [x for x in lines if x["dir"] == "l2f"]
    decided = [x for x in l2f if "arrival" in x]
    assert {x["delay"] for x in decided if x["arrival"] < 0.9} == {0.0}
    assert {x["delay"] for x in decided if 1.1 < x["arrival"] < 1.9} == {0.05}
    # Everything due in the blackout was dropped: at decision time, or at release time
    # if it was already queued when the blackout began.
    late_drops = {x["i"] for x in l2f if "at_release" in x}
    dark = [x for x in decided if x["releases"] and 2.0 <= x["releases"][0] < 2.5]
    assert all(x["i"] in late_drops for x in dark)
    assert sum(1 for x in l2f if x.get("dropped")) > 400  # ~500 messages in 0.5 s at 1 kHz


def test_bad_scenario_exits_2_with_nothing_started(tmp_path: Path) -> None:
    scen = tmp_path / "s.yaml"
    scen.write_text("events:\n  - {at: 1.0, set: {l2f: {loss: {p: 9}}}}\n")
    r = netem_cli("--scenario", str(scen), "--session", "bad", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode == 2 and "events[0]" in r.stderr and "l2f.loss.p" in r.stderr
