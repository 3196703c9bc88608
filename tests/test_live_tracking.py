"""The follower ends where the leader is: ``teleop demo`` with its defaults (``configs/demo.yaml``:
a sigma.7-class device moved a few centimetres), recorded, true leader–follower error over
seconds 10–35 (the dashboard and proxy running too)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.recording import load

from .conftest import ROOT
from .live import free_port

pytestmark = pytest.mark.live


def test_demo_defaults_track_the_leader_within_a_millimetre(tmp_path: Path) -> None:
    cmd = [
        *command(),
        "demo",
        "--duration",
        "37",
        "--record",
        str(tmp_path),
        "--port",
        str(free_port()),
        "--session",
        "track",
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    url_line = next(line for line in done.stdout.splitlines() if "dashboard at" in line)
    assert "not answering" not in url_line  # the URL is printed once the page answers
    F, L = load(tmp_path / "follower.rec"), load(tmp_path / "leader.rec")
    assert F["meta"]["config"]["stabilizer"]["options"]["drift_ref"] == "position"
    t = F["wall"] - F["wall"][0]
    window = (t >= 10.0) & (t <= 35.0)
    assert window.sum() > 0.9 * 25 / 1.25e-3  # the follower ran at 800 Hz through the window
    e = np.abs(F["tracking_error"][window, 0])
    assert np.isfinite(e).all()
    median, p95 = float(np.median(e)), float(np.percentile(e, 95))
    print(f"true error over 10-35 s: median {median * 1e3:.2f} mm, p95 {p95 * 1e3:.2f} mm")
    assert median < 1e-3 and p95 < 3e-3
    # ... while passivity held at every tick on both sides.
    assert np.nanmin(F["margin"]) >= -1e-9 and np.nanmin(L["margin"]) >= -1e-9
    # The hand really moved, centimetres, inside the device's workspace (±65 mm).
    assert L["meta"]["config"]["leader"]["device"]["preset"] == "sigma7"
    assert 0.01 < np.abs(L["x0"][:, 0]).max() <= 0.065
