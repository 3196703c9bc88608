"""What ``teleop demo`` runs by default (``configs/demo.yaml``): a desktop device's scale,
offline through the same nodes, and how the page and the banner present it (no processes)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tbps_teleop.core.config import load_live, read_yaml, shipped
from tbps_teleop.core.metrics import device_limits
from tbps_teleop.core.sim import simulate
from tbps_teleop.core.stabilizers import REGISTRY
from tbps_teleop.dashboard.scene import SMALL_GAIN, magnification
from tbps_teleop.tools.demo import compare_rates, delay_text

from .conftest import run_teleop


def test_the_demo_moves_centimetres_within_the_device_and_tracks_under_a_millimetre() -> None:
    cfg = load_live(str(shipped("demo.yaml")))
    assert cfg.leader.device.preset == "sigma7" and (cfg.leader.period, cfg.follower.period) == (1e-3, 1.25e-3)
    res = simulate([load_live(str(shipped("demo.yaml")), ["duration=30"])])
    x0, v0, f0 = (res.leader[k][:, 0, 0] for k in ("x0", "v0", "f0"))
    assert 0.02 < np.abs(x0).max() <= 0.065  # centimetres, inside the sigma.7's ±65 mm
    assert 0.05 < np.abs(v0).max() < 0.5  # tenths of a metre per second
    assert np.abs(f0).max() <= 20.0  # the device's peak force
    err = np.abs(res.follower["tracking_error"][:, 0, 0])
    assert np.nanpercentile(err, 95) < 1e-3
    assert np.nanmin(res.leader["margin"]) >= -1e-9 and np.nanmin(res.follower["margin"]) >= -1e-9


def test_the_demo_runs_with_every_stabilizer() -> None:
    """``teleop demo --stabilizer S`` and ``--compare A,B`` give each side ``--stabilizer``
    over the demo scenario: it sets no option that only some stabilizers have."""
    for name in REGISTRY:
        cfg = load_live(str(shipped("demo.yaml")), [f"stabilizer.name={name}"])
        assert cfg.stabilizer.name == name and cfg.leader.device.preset == "sigma7"


def test_the_page_magnifies_a_desktop_workspace_and_the_banner_names_the_delay() -> None:
    assert magnification({"device": {"preset": "sigma7", "reach": 0.065}}) == SMALL_GAIN
    assert magnification({"device": {"preset": "point", "reach": None}}) == 1.0
    assert magnification({}) == 1.0  # a leader of another version: drawn as it is
    channel = read_yaml(str(shipped("demo.yaml")))["channel"]
    assert delay_text(channel) == "delay 100 + 20 sin(t) ms each way through the proxy"
    assert (
        delay_text(read_yaml(str(shipped("arm-wall.yaml")))["channel"])
        == "delay 200 ms ± 5 ms each way through the proxy"
    )
    assert (
        delay_text({"l2f": {"delay": {"kind": "trace", "path": "d.csv"}}}) == "the scenario's channel through the proxy"
    )


def test_compare_slows_both_pairs_on_a_small_machine_and_says_so() -> None:
    sets, line = compare_rates(0.001, 0.00125, cores=2, full_rate=False)
    assert sets == ["--set", "leader.period=0.004", "--set", "follower.period=0.005"]
    assert "2 cores" in line and "250 / 200 Hz instead of 1000 / 800 Hz" in line and "--full-rate" in line
    assert compare_rates(0.001, 0.00125, cores=4, full_rate=False) == ([], "")
    assert compare_rates(0.001, 0.00125, cores=2, full_rate=True) == ([], "")


def test_a_scenario_one_compared_stabilizer_cannot_run_exits_2_before_anything_starts() -> None:
    """``arm-6dof`` sets TBPS²'s drift time constant, which TDPA has not: refused naming
    the key, with no process started (no pid line)."""
    r = run_teleop("demo", "--compare", "tbps2,tdpa", "--config", "arm-6dof", "--duration", "5", timeout=60)
    assert r.returncode == 2 and "stabilizer.options.drift_tau" in r.stderr and "for tdpa" in r.stderr
    assert "pids" not in r.stdout and "Traceback" not in r.stderr


def test_a_run_is_held_against_its_device_ratings() -> None:
    """RMS force and the time above the continuous force and the velocity rating, worst
    axis; ``teleop sim`` prints them for a rated device (the demo's sigma.7 stays within)."""
    f0 = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 3.0]])
    v0 = np.array([[0.1], [2.5], [0.2], [3.0]])
    got = device_limits(f0, v0, 0.5, continuous_force=1.5, max_velocity=2.0)
    assert got == {
        "rms_f0_n": pytest.approx(1.5),  # the y axis: sqrt(9 / 4)
        "time_above_continuous_force_s": 0.5,
        "time_above_max_velocity_s": 1.0,
    }
    r = run_teleop("sim", "--config", "demo", "--duration", "5", "--json")
    row = json.loads(r.stdout)
    assert r.returncode == 0 and row["device"] == "sigma7" and row["time_above_continuous_force_s"] == 0.0
    assert 0.5 < row["rms_f0_n"] < 20.0
