"""``teleop study``: the real leader, follower and proxy through a scenario, per stabilizer."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from teleop.launch import command
from teleop.recording import load
from teleop.study import load_scenario, recording_metrics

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


def teleop(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(command(*args), capture_output=True, text=True, timeout=timeout, cwd=ROOT, check=False)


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
    md = (out / "report.md").read_text()
    assert "# Live study: faults" in md and "| `tbps2` |" in md and "| `tdpa-cf` |" in md
    arr = np.load(out / "arrays.npz")
    assert arr["faults/tbps2/drift_mean_m"].shape == (1, 1)
    for stem in ("box_faults", "tracking", "rtt"):
        assert (out / "figures" / f"{stem}.png").stat().st_size > 10_000
        assert (out / "figures" / f"{stem}.svg").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("duration: -1\n", "duration must be in (0, 3600] s"),
        ("speed: 3\n", "unknown key 'speed'"),
        ("config: {follower: {period: -0.001}}\n", "config.follower.period"),
        ("netem: {l2f: {loss: {p: 2}}}\n", "netem.l2f.loss.p"),
        ("events: [{at: 1.0, jump: {}}]\n", "events[0]"),
    ],
)
def test_bad_scenarios_exit_2_naming_the_key_and_start_nothing(tmp_path: Path, text: str, message: str) -> None:
    scn = tmp_path / "bad.yaml"
    scn.write_text(text)
    out = tmp_path / "out"
    r = teleop("study", "--scenario", str(scn), "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert message in r.stderr
    assert not out.exists()


def test_shipped_study_scenario_is_valid() -> None:
    scn = load_scenario(ROOT / "configs" / "study-faults.yaml")
    assert scn.duration == 20.0 and len(scn.events) == 4
    assert scn.config["follower"]["period"] == 0.00125  # live defaults under the file
