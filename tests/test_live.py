"""Leader and follower as real processes over real Zenoh sessions on loopback."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.stats import spearmanr

from tbps_teleop.core import config
from tbps_teleop.core.sim import Schedule, replay
from tbps_teleop.runtime.auth import session_key_path
from tbps_teleop.runtime.launch import command
from tbps_teleop.tools.demo import pin_plan

from .live import finish, free_port, last_before, poll, rows, start, stop, warm

pytestmark = pytest.mark.live  # real processes: run serially (see README)


def pair(tmp: Path, seconds: float, *extra: str, session: str = "t") -> tuple[dict[str, Any], dict[str, Any]]:
    port = free_port()
    lrec, frec = tmp / "leader.rec", tmp / "follower.rec"
    common = ["--session", session, "--duration", str(seconds), *extra]
    warm(*common)  # neither side spends the short run compiling while the other ticks
    fol = start("follower", "--listen", f"tcp/127.0.0.1:{port}", "--record", str(frec), *common)
    lead = start("leader", "--connect", f"tcp/127.0.0.1:{port}", "--record", str(lrec), *common)
    for p in (lead, fol):
        code, err = finish(p, timeout=seconds + 30)
        assert code == 0, err
    return rows(lrec), rows(frec)  # type: ignore[return-value]


def check_live_invariants(L: dict[str, Any], F: dict[str, Any], stabilizer: str = "tbps2") -> None:
    tol = 1e-9
    scale_l = L["e1_in"] + L["e1_out"] + L["e_lc"] + L["e_hand"]
    assert (L["margin"] >= -tol - 1e-9 * scale_l).all()
    if stabilizer == "tbps2":
        inv = L["e1_in"] - L["e1_out"] + L["e_lc"] + L["e_hand"]
        assert (inv >= -tol - 1e-9 * scale_l).all()
        budget = F["e_in_rx"] + F["e_hand_rx"]
        inv_f = budget - F["e2_out"] + F["e_fc"]
        assert (inv_f >= -tol - 1e-9 * (budget + F["e2_out"] + np.abs(F["e_fc"]))).all()
    # Received cumulative energies never exceed what the sender had sent (one machine:
    # both recordings share the monotonic clock), and never decrease.
    for rx, tx in (("e_in_rx", "e1_in"), ("e_hand_rx", "e_hand"), ("e_lc_rx", "e_lc")):
        sent = last_before(L["wall"], L[tx], F["wall"])
        assert (F[rx] <= sent + 1e-12).all(), rx
        assert (np.diff(F[rx], axis=0) >= 0).all()
    sent = last_before(F["wall"], F["e_ret"], L["wall"])
    assert (L["e_ret_rx"] <= sent + 1e-12).all()
    assert (np.diff(L["e_ret_rx"], axis=0) >= 0).all()


def test_processes_keep_invariants_periods_and_track(tmp_path: Path) -> None:
    L, F = pair(tmp_path, 3.0)
    # Both periods: exactly duration/period ticks, spanning the run on their own period (the
    # span, not single intervals: a starved machine runs late ticks back to back).
    assert len(L["t"]) == 3000 and len(F["t"]) == 2400
    assert L["wall"][-1] - L["wall"][0] == pytest.approx(2999 * 1e-3, rel=0.05)
    assert F["wall"][-1] - F["wall"][0] == pytest.approx(2399 * 1.25e-3, rel=0.05)
    assert L["meta"]["config"]["follower"]["period"] == 0.00125
    check_live_invariants(L, F)
    # The follower tracked the leader: displacement since first contact. When the link comes
    # up depends on which process started first and how loaded the machine is: the share
    # of fresh ticks is counted from first contact, which must come in the run's first half.
    fresh = F["fresh"] > 0
    i0 = int(np.argmax(fresh))
    assert fresh.any() and i0 < 0.5 * len(fresh) and fresh[i0:].mean() > 0.9
    x0 = np.interp(F["wall"], L["wall"], L["x0"][:, 0])
    err = (F["xr"][:, 0] - F["xr"][i0, 0]) - (x0 - x0[i0])
    span = np.ptp(L["x0"][:, 0])
    assert span > 0.5
    assert np.abs(err[i0:]).max() < 0.05 * span
    # Round trip measured by echo on loopback: well under 10 ms.
    assert 0 < np.nanmedian(L["rtt"]) < 0.01


WINDOW = (1.0, 6.0)  # s of leader time: both processes are up and exchanging


def window_metrics(
    tl: np.ndarray,
    f1: np.ndarray,
    f0: np.ndarray,
    tf: np.ndarray,
    v2: np.ndarray,
    v3: np.ndarray,
    x2: np.ndarray,
    x3: np.ndarray,
) -> dict[str, float]:
    wl = (tl >= WINDOW[0]) & (tl < WINDOW[1])
    wf = (tf >= WINDOW[0]) & (tf < WINDOW[1])
    return {
        "drift_mean_m": float(np.abs(x2[wf] - x3[wf]).mean()),
        "spearman_v": float(spearmanr(v2[wf], v3[wf]).statistic),
        "spearman_f": float(spearmanr(f1[wl], f0[wl]).statistic),
    }


def test_live_run_is_the_simulator_on_its_own_schedule(tmp_path: Path) -> None:
    """A fixed 100 ms in-process delay each way, classic TDPA (so the PCs act and drift
    builds up). Replayed offline on the message schedule the recordings show (which
    packet each tick held, fresh or not, ticks in the order of the one clock), the
    simulator reproduces every recorded series of both processes to rounding.

    So the live processes run the simulator's nodes and nothing else: start-up gain
    ramp, link-up reset, budgets and safe state included. What separates a live run
    from :func:`tbps_teleop.core.sim.simulate` with the same delay is only the schedule (tick
    lateness, the phase between the two loops, transport), which depends on the load
    of the machine and is measured by ``bench/live_timing.py``, not asserted here."""
    seconds = 5.0
    sets = ["--stabilizer", "tdpa", "--set", "live.rx_delay=0.1", "--set", "follower.environment.damping=30"]
    L, F = pair(tmp_path, seconds, *sets)
    cfg = config.from_dict(L["meta"]["config"])
    assert config.to_dict(config.from_dict(F["meta"]["config"])) == config.to_dict(cfg)
    r = replay(cfg, Schedule.of_recording(L), Schedule.of_recording(F))
    assert (F["fresh"] > 0).mean() > 0.5 and np.abs(F["x2"] - F["x3"]).max() > 0.05  # linked; the PCs act
    # The operator's force is the simulator's to the bit, f*(k·ΔT_L): an ulp of it, amplified
    # by the PCs' ill-conditioned gains, would leave the hand's velocity beyond rounding.
    assert np.array_equal(L["f_star"], r.leader["f_star"][:, 0])
    assert_reproduced(L, F, r)


#: Series that divide a PC's energy by a small measured flow. The PCs' damping gains
#: ``α = d/(ΔT·v0²)`` and ``β = v_Fc/f3``, and the PCs' own outputs ``f_Lc = f0 − f1 =
#: d/(ΔT·v0)`` and ``v_Fc = v2 − v3 ≈ d/(ΔT·f3)``: the dissipated energy ``d`` is a small
#: deficit (a difference of large cumulative energies), so over a small flow a one-ulp
#: difference in those energies becomes an arbitrarily large one in the ratio. Each is
#: compared as the power it dissipates (W), which is well conditioned: ``α·v0²``,
#: ``β·v2²``, ``(f0 − f1)·v0``, ``v_Fc·f3`` and ``(v2 − v3)·f3``. ``f1`` and ``v2`` are
#: compared as they are.
POWERS: dict[str, Callable[[dict[str, np.ndarray]], np.ndarray]] = {
    "alpha": lambda s: s["alpha"] * s["v0"] ** 2,
    "beta": lambda s: s["beta"] * s["v2"] ** 2,
    "f0": lambda s: (s["f0"] - s["f1"]) * s["v0"],
    "v_fc": lambda s: s["v_fc"] * s["f3"],
    "v3": lambda s: (s["v2"] - s["v3"]) * s["f3"],
}


def assert_reproduced(L: dict[str, Any], F: dict[str, Any], r: Any) -> None:
    """Every series the replay ``r`` recorded equals the live one to rounding (the
    ill-conditioned ones as the power they stand for, :data:`POWERS`)."""
    for side, live, sim in (("leader", L, r.leader), ("follower", F, r.follower)):
        got_all = {n: live[n] if live[n].ndim == 2 else live[n][:, None] for n in sim}
        want_all = {n: a[:, 0] for n, a in sim.items()}
        for name in sim:
            if name == "rx_age":  # the live one is measured from the sender's send stamp
                continue
            got, want = got_all[name], want_all[name]
            if name in POWERS:
                got, want = POWERS[name](got_all), POWERS[name](want_all)
            scale = 1.0 + np.nanmax(np.abs(got))
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9 * scale, err_msg=f"{side}.{name}")


def test_live_arm_run_is_the_simulator_on_its_own_schedule(tmp_path: Path) -> None:
    """The same with the MuJoCo arm as the follower pressing on its wall (100 ms each way
    in-process): its physics, controller and force sensor replay to rounding too."""
    sets = ["--config", "arm-wall", "--set", "live.rx_delay=0.1", "--set", "leader.force.start=0.2"]
    L, F = pair(tmp_path, 4.0, *sets)
    cfg = config.from_dict(L["meta"]["config"])
    r = replay(cfg, Schedule.of_recording(L), Schedule.of_recording(F))
    assert (F["fresh"] > 0).mean() > 0.5 and F["f3"][:, 0].max() > 1.0  # linked, and pressing on the wall
    assert_reproduced(L, F, r)


def gain_zero_time(L: dict[str, Any], after: float) -> float:
    i = np.nonzero((L["wall"] > after) & (L["gain"] == 0.0))[0]
    return float(L["wall"][i[0]]) if len(i) else np.inf


@pytest.mark.parametrize("victim", ["follower", "leader"])
def test_kill_and_restart_a_side_resumes_without_restarting_the_other(tmp_path: Path, victim: str) -> None:
    port = free_port()
    survivor = "leader" if victim == "follower" else "follower"
    srec = tmp_path / f"{survivor}.rec"
    listen = ["--listen", f"tcp/127.0.0.1:{port}"]
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    surv = start(survivor, *listen, "--record", str(srec), "--session", "k")
    try:
        v1 = start(victim, *connect, "--session", "k")
        poll(lambda: (r := rows(srec)) is not None and r["fresh"][-200:].all(), 20, "teleoperation")
        t_kill = time.monotonic()
        v1.kill()
        v1.wait()
        # Safe state: leader force gain ramps to 0 / follower commands zero velocity.
        poll(lambda: (r := rows(srec)) is not None and r["wall"][-1] > t_kill + 1.0, 20, "survivor rows")
        v2 = start(victim, *connect, "--session", "k")
        t_restart = time.monotonic()
        poll(
            lambda: (r := rows(srec)) is not None and r["wall"][-1] > t_restart and r["fresh"][-300:].all(),
            30,
            "resume",
        )
        t_resumed = time.monotonic()
        stop(v2)
    finally:
        code, err = stop(surv)
    assert code == 0, err
    R = rows(srec)
    assert R is not None
    timeout, ramp = 0.1, 0.05
    after = (R["wall"] > t_kill) & (R["wall"] < t_restart)
    if survivor == "leader":
        t0 = gain_zero_time(R, t_kill)
        assert t0 <= t_kill + timeout + ramp + 0.1, t0 - t_kill
        assert (np.abs(R["f1"][(R["wall"] >= t0) & after]) == 0).all()
    else:
        safe = after & (R["wall"] > t_kill + timeout + 0.1)
        assert safe.any() and (R["v3"][safe] == 0).all() and (R["fresh"][safe] == 0).all()
    resumed = (R["wall"] > t_restart) & (R["wall"] < t_resumed)
    assert R["fresh"][resumed][-300:].all()
    if survivor == "leader":
        assert R["gain"][resumed][-1] == 1.0
    assert (R["margin"] >= -1e-9).all()


def test_sigterm_flushes_the_recording_and_exits_0(tmp_path: Path) -> None:
    rec = tmp_path / "l.rec"
    p = start("leader", "--listen", f"tcp/127.0.0.1:{free_port()}", "--record", str(rec), "--session", "s")
    poll(lambda: rows(rec), 20, "first flush")
    time.sleep(0.3)  # let ticks accumulate past the last flush: SIGTERM must save them
    t_stop = time.monotonic()
    code, err = stop(p, signal.SIGTERM)
    assert code == 0, err
    R = rows(rec)
    assert R is not None and R["wall"][-1] > t_stop - 0.05  # nothing before the signal lost
    assert np.all(np.diff(R["t"]) > 0)


def listening(port: int) -> bool:
    """Whether something accepts TCP connections on 127.0.0.1:``port``."""
    import socket

    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_port_in_use_exits_2_naming_the_endpoint(tmp_path: Path) -> None:
    port = free_port()
    first = start("leader", "--listen", f"tcp/127.0.0.1:{port}", "--session", "p")
    try:
        poll(lambda: first.poll() is None and listening(port), 30, "first leader listening")
        code, err = finish(start("leader", "--listen", f"tcp/127.0.0.1:{port}", "--session", "p"), 30)
        assert code == 2 and "zenoh" in err and "Traceback" not in err
    finally:
        stop(first)


def test_status_reports_both_sides_live(tmp_path: Path) -> None:
    port = free_port()
    fol = start("follower", "--listen", f"tcp/127.0.0.1:{port}", "--session", "st", "--duration", "8")
    lead = start("leader", "--connect", f"tcp/127.0.0.1:{port}", "--session", "st", "--duration", "8")
    try:
        out = run_status(
            "--session", "st", "--connect", f"tcp/127.0.0.1:{port}", "--json", "--count", "3", "--interval", "0.5"
        )
    finally:
        for p in (lead, fol):
            stop(p)
    reports = [json.loads(line) for line in out.splitlines()]
    last = reports[-1]["processes"]
    assert last["leader"]["alive"] and last["follower"]["alive"]
    assert last["leader"]["stabilizer"] == "tbps2" and last["follower"]["period_s"] == 0.00125
    first_ticks = reports[0]["processes"].get("leader", {}).get("ticks") or 0
    assert last["leader"]["ticks"] > first_ticks
    assert 0 < last["leader"]["rtt_s"] < 0.05
    assert len(last["follower"]["drift_m"]) == 1 and last["leader"]["link"]["accepted"] > 0
    assert last["leader"]["margin_j"] >= 0


def run_status(*args: str) -> str:
    r = subprocess.run([*command(), "status", *args], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout


def cores_of(pid: int) -> set[str]:
    """The cores each thread of ``pid`` may run on, as ``Cpus_allowed_list`` shows them."""
    out = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):  # the thread ended meanwhile
            status = (task / "status").read_text()
            out.add(next(line.split()[1] for line in status.splitlines() if line.startswith("Cpus_allowed_list")))
    return out


def test_demo_starts_everything_and_stops_without_orphans(tmp_path: Path) -> None:
    """The demo with ``--pin`` (on two cores or more): every process up and seen by
    ``teleop status``, each live process's threads on its core, the dashboard's on any;
    Ctrl-C stops them all."""
    port = free_port()
    session = f"demo{port}"
    base = 26000 + (port % 500) * 10  # --zenoh-port moves the demo off the standard 7447..7449
    pin = len(os.sched_getaffinity(0)) >= 2
    p = subprocess.Popen(
        [*command(), "demo", "--session", session, "--port", str(port), "--zenoh-port", str(base)]
        + (["--pin"] if pin else []),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stdout is not None
        lines = [p.stdout.readline() for _ in range(3)]
        assert f"http://127.0.0.1:{port}/" in lines[1]
        pids = {kv.split("=")[0]: int(kv.split("=")[1]) for kv in lines[2].split("pids ")[1].split()}
        assert set(pids) == {"leader", "follower", "netem", "dashboard"}
        out = run_status("--session", session, "--json", "--count", "6", "--interval", "0.5", "--zenoh-port", str(base))
        report = json.loads(out.splitlines()[-1])
        seen = report["processes"]
        assert all(seen.get(r, {}).get("alive") for r in ("leader", "follower", "netem", "dashboard")), seen
        # The demo's per-run key is the session's stored key while it runs: `teleop status`
        # from another terminal reads its (tagged) telemetry with nothing to pass.
        assert session_key_path(session).is_file()
        assert seen["leader"]["period_s"] == 1e-3 and seen["leader"]["stabilizer"] == "tbps2", seen
        assert report["telemetry_refused"] == 0
        if pin:
            (lead_core, fol_core), *_ = pin_plan(1, os.sched_getaffinity(0))
            want = {"leader": lead_core, "follower": fol_core, "netem": fol_core}
            assert {r: cores_of(pids[r]) for r in want} == {r: {c} for r, c in want.items()}
            assert cores_of(pids["dashboard"]) == cores_of(os.getpid())
        # Without --session: the sessions seen on the mesh, and the endpoints tried.
        listing = json.loads(
            run_status("--json", "--count", "2", "--interval", "0.5", "--zenoh-port", str(base)).splitlines()[-1]
        )
        assert listing["sessions"][session] == ["dashboard", "follower", "leader", "netem"]
        assert listing["endpoints"] == [f"tcp/127.0.0.1:{base + i}" for i in range(3)]
        text = run_status("--count", "1", "--interval", "0.3", "--zenoh-port", str(base + 5))
        assert "no session seen yet (tried tcp/127.0.0.1:" in text
    finally:
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    assert not session_key_path(session).exists()  # removed when the demo stops
    for name, pid in pids.items():
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text(), name
