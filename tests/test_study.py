"""``teleop study``: the real leader, follower and proxy through a scenario, per stabilizer."""

from __future__ import annotations

import json
import os
import socket
import subprocess
from pathlib import Path

import pytest

from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.recording import load
from tbps_teleop.studies import study
from tbps_teleop.studies.study import StudyError, load_scenario, recording_metrics

from .conftest import ROOT

SCENARIO = """
duration: 3.0
config:
  follower: {environment: {damping: 30.0}}
netem:
  l2f: {delay: {kind: constant, base: 0.05}}
  f2l: {delay: {kind: constant, base: 0.05}}
events:
  - {at: 1.0, blackout: {duration: 0.3, direction: both}}
  - {at: 1.8, set: {l2f: {loss: {kind: bernoulli, p: 0.3}}}}
"""


def teleop(*args: str, timeout: float = 300, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        command(*args), capture_output=True, text=True, timeout=timeout, cwd=ROOT, check=False, env=env
    )


@pytest.mark.live
def test_on_an_empty_compile_cache_the_leader_runs_through_the_timeline(tmp_path: Path) -> None:
    """A first study on a machine (no compiled kernels yet): the leader's first tick comes
    before the first event on the proxy's clock, so the run meets every event (a leader
    that compiled its kernels after the proxy started began about 12 s late here)."""
    scn = tmp_path / "faults.yaml"
    scn.write_text(SCENARIO)
    out = tmp_path / "out"
    env = {**os.environ, "TELEOP_CACHE_DIR": str(tmp_path / "cache")}
    r = teleop("study", "--scenario", str(scn), "--stabilizers", "tbps2", "--out", str(out), env=env)
    assert r.returncode == 0, r.stderr
    run = out / "runs" / "tbps2-0"
    zero = json.loads((run / "netem.jsonl").read_text().splitlines()[0])["start_monotonic"]
    first_event = load_scenario(scn).events[0]["at"]
    assert load(run / "leader.rec")["wall"][0] - zero < first_event
    assert load(run / "follower.rec")["wall"][0] - zero < first_event


@pytest.mark.live
def test_a_follower_that_cannot_start_fails_the_run_naming_it_with_nothing_else_started(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The follower is started first and waited for: its port held by another socket, it
    exits before its control loop, and neither the proxy nor the leader is started."""
    scn = tmp_path / "faults.yaml"
    scn.write_text(SCENARIO)
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        monkeypatch.setattr(study, "free_port", lambda: held.getsockname()[1])
        with pytest.raises(StudyError, match=r"tbps2 run 0: follower exited with 2 before its control loop started"):
            study.run_one(load_scenario(scn), "tbps2", 0, tmp_path / "run")
    assert "cannot open session" in (tmp_path / "run" / "follower.log").read_text()
    assert not (tmp_path / "run" / "netem.log").exists() and not (tmp_path / "run" / "leader.log").exists()


@pytest.mark.live
def test_study_runs_live_processes_and_writes_the_grid_style_report(tmp_path: Path) -> None:
    scn = tmp_path / "faults.yaml"
    scn.write_text(SCENARIO)
    out = tmp_path / "out"
    r = teleop("study", "--scenario", str(scn), "--stabilizers", "tbps2,tdpa-cf", "--out", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "results.json").read_text())
    assert [t["stabilizer"] for t in data["trials"]] == ["tbps2", "tdpa-cf"]
    assert data["args"]["events"][0]["blackout"]["duration"] == 0.3
    by = {t["stabilizer"]: t for t in data["trials"]}
    for s, t in by.items():
        lrec, frec = load(out / "runs" / f"{s}-0" / "leader.rec"), load(out / "runs" / f"{s}-0" / "follower.rec")
        assert len(lrec["t"]) >= 2500 and len(frec["t"]) >= 2000  # 1 kHz / 800 Hz for ~3 s
        assert recording_metrics(lrec, frec) == {k: t[k] for k in recording_metrics(lrec, frec)}
        # Invariants held at every tick of the live run, through blackout and loss.
        assert t["min_leader_margin_j"] >= -1e-9 and t["min_follower_margin_j"] >= -1e-9
        assert (lrec["fresh"] == 0).any()  # the blackout put the leader in its safe state ...
        assert lrec["fresh"][-200:].all()  # ... and it resumed by itself
    assert by["tbps2"]["drift_mean_m"] < by["tdpa-cf"]["drift_mean_m"]
    # Per-event metrics: the blackout sent both sides to their safe state and they resumed.
    blackout = by["tbps2"]["events"][0]
    assert blackout["kind"] == "blackout" and blackout["end_s"] == pytest.approx(1.3)
    assert 0 <= blackout["leader"]["safe_s"] < 0.3 and blackout["follower"]["resume_s"] is not None
    md = (out / "report.md").read_text()
    assert "# Live study: faults" in md and "## Per stabilizer" in md and "| all | `tbps2` |" in md
    assert "### Event 0: blackout at 1 s" in md
    assert "not tested (1 < 6 pairs)" in md  # one run each: no test, and the report says why
    assert "Kolmogorov" not in md and "grid point" not in md
    for stem in ("tracking", "rtt"):
        assert (out / "figures" / f"{stem}.png").stat().st_size > 10_000
        assert (out / "figures" / f"{stem}.svg").exists()
    assert not (out / "partial").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("duration: -1\n", "duration must be in (0, 3600] s"),
        ("speed: 3\n", "unknown key 'speed'"),
        ("config: {follower: {period: -0.001}}\n", "config.follower.period"),
        ("netem: {l2f: {loss: {p: 2}}}\n", "netem.l2f.loss.p"),
        ("events: [{at: 1.0, jump: {}}]\n", "events[0]"),
        ("sweep: {netem.l2f.nope: [1]}\n", "netem.l2f.nope"),
        ("sweep: {config.follower.period: []}\n", "sweep config.follower.period: expected a non-empty list"),
        ("sweep: {config.follower.period: [0.001, fast]}\n", "config.follower.period = 'fast'"),
        ("sweep: {events.0.blackout.duration: [1]}\n", "events.0.blackout.duration"),
        ("sweep: {speed: [1]}\n", "sweep key 'speed'"),
    ],
)
def test_bad_scenarios_exit_2_naming_the_key_and_start_nothing(tmp_path: Path, text: str, message: str) -> None:
    scn = tmp_path / "bad.yaml"
    scn.write_text(text)
    out = tmp_path / "out"
    r = teleop("study", "--scenario", str(scn), "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert message in r.stderr
    assert not (out / "runs").exists()  # nothing started
    assert not out.exists()


def test_shipped_study_scenario_is_valid() -> None:
    scn = load_scenario(ROOT / "configs" / "study-faults.yaml")
    assert scn.duration == 20.0 and len(scn.events) == 4
    assert scn.config["follower"]["period"] == 0.00125  # live defaults under the file


SWEEP = """
duration: 10.0
netem:
  l2f: {delay: {kind: constant, base: 0.02}}
  f2l: {delay: {kind: constant, base: 0.02}}
events:
  - {at: 8.0, blackout: {duration: 0.3, direction: both}}
sweep:
  events.0.blackout.duration: [0.2, 0.6]
"""


@pytest.mark.live
def test_a_live_sweep_on_two_dask_workers_reports_per_event_metrics(tmp_path: Path) -> None:
    """2 settings × 2 stabilizers × 1 repeat, one trio per Dask worker at a time."""
    from tbps_teleop.studies.batches import LoopbackCluster

    scn = tmp_path / "sweep.yaml"
    scn.write_text(SWEEP)
    out = tmp_path / "out"
    with LoopbackCluster(2, log_dir=tmp_path) as cluster:
        r = teleop(
            "study",
            "--scenario",
            str(scn),
            "--stabilizers",
            "tbps2,tdpa-cf",
            "--scheduler",
            cluster.address,
            "--out",
            str(out),
            timeout=600,
        )
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "results.json").read_text())
    runs = data["trials"]
    assert len(runs) == 4 and data["args"]["sweep"] == {"events.0.blackout.duration": [0.2, 0.6]}
    assert sorted((t["values"]["events.0.blackout.duration"], t["stabilizer"]) for t in runs) == [
        (0.2, "tbps2"),
        (0.2, "tdpa-cf"),
        (0.6, "tbps2"),
        (0.6, "tdpa-cf"),
    ]
    for t in runs:
        ev = t["events"][0]
        assert ev["end_s"] - ev["start_s"] == pytest.approx(t["values"]["events.0.blackout.duration"])
        assert ev["follower"]["safe_s"] is not None and ev["follower"]["resume_s"] is not None
        assert ev["leader"]["peak_abs_f0_n"] > 0 and ev["follower"]["error_after_m"] is not None
        assert t["min_leader_margin_j"] >= -1e-9 and t["min_follower_margin_j"] >= -1e-9
    md = (out / "report.md").read_text()
    assert "## By `events.0.blackout.duration`" in md and "| 0.6 | `tdpa-cf` |" in md
    assert "### Event 0: blackout at 8 s" in md and "not tested (2 < 6 pairs)" in md
    assert (out / "figures" / "sweep_0.png").stat().st_size > 10_000


@pytest.mark.live
def test_a_killed_study_resumes_and_runs_only_the_rest(tmp_path: Path) -> None:
    import os
    import signal

    from .live import poll

    scn = tmp_path / "faults.yaml"
    scn.write_text(SCENARIO)
    out = tmp_path / "out"
    run = subprocess.Popen(
        [
            *command(),
            "study",
            "--scenario",
            str(scn),
            "--stabilizers",
            "tbps2,tdpa-cf,tdpa-ps",
            "--out",
            str(out),
            "--no-figures",
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    poll(lambda: list((out / "partial").glob("job-*.pkl")), 120, "a first run kept")
    os.killpg(run.pid, signal.SIGKILL)  # the study and its trio, at once
    run.wait()
    kept = {p.name for p in (out / "partial").glob("job-*.pkl")}
    assert 1 <= len(kept) < 3 and not (out / "results.json").exists()
    first = (out / "runs" / "tbps2-0" / "leader.rec").stat().st_mtime_ns
    r = teleop("study", "--resume", str(out), "--no-figures")
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "results.json").read_text())
    assert [t["stabilizer"] for t in data["trials"]] == ["tbps2", "tdpa-cf", "tdpa-ps"]
    assert all(t["min_leader_margin_j"] >= -1e-9 for t in data["trials"])
    assert len(r.stdout.strip().splitlines()) == 4 and not (out / "partial").exists()
    assert (out / "runs" / "tbps2-0" / "leader.rec").stat().st_mtime_ns == first  # kept, not run again
