"""``teleop sim`` as a process: JSON output, --out files, and bad input (exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from tbps_teleop.core import config
from tbps_teleop.core.metrics import METRICS

from .conftest import ROOT, run_teleop


def test_sim_json_prints_one_object_with_the_metrics(tmp_path: Path) -> None:
    out = tmp_path / "run.npz"
    r = run_teleop(
        "sim",
        "--stabilizer",
        "tbps2",
        "--delay",
        "0.2",
        "--be",
        "12",
        "--duration",
        "3",
        "--force",
        "square",
        "--out",
        str(out),
        "--json",
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1
    row = json.loads(lines[0])
    for key in METRICS:
        assert key in row
    assert row["stabilizer"] == "tbps2" and row["delay_s"] == 0.2 and row["be_ns_per_m"] == 12.0
    assert row["min_leader_margin_j"] >= -1e-9 and row["min_follower_margin_j"] >= -1e-9

    # The series load with one numpy call and reproduce the printed drift.
    data = np.load(out)
    assert data["leader.t"].shape == (3000,) and data["follower.x3"].shape == (3000, 1)
    drift = np.abs(data["follower.x2"] - data["follower.x3"]).mean()
    assert drift == pytest.approx(row["drift_mean_m"], rel=1e-12, abs=1e-15)
    assert json.loads(str(data["config_json"]))["stabilizer"]["name"] == "tbps2"
    assert not list(tmp_path.glob("*.part*"))


def test_none_has_null_margins() -> None:
    r = run_teleop("sim", "--stabilizer", "none", "--duration", "1", "--json")
    row = json.loads(r.stdout)
    assert row["min_leader_margin_j"] is None and row["min_follower_margin_j"] is None


def test_sim_is_deterministic_with_jitter_and_loss() -> None:
    args = ("sim", "--config", "configs/multirate-lossy.yaml", "--duration", "2", "--json")
    a, b = run_teleop(*args), run_teleop(*args)
    assert a.returncode == 0, a.stderr
    assert a.stdout == b.stdout
    c = run_teleop(*args, "--seed", "1")
    ra, rc = json.loads(a.stdout), json.loads(c.stdout)
    for metric in ("drift_mean_m", "tracking_error_mean_m", "tracking_error_max_m", "max_abs_f0_n", "max_abs_x3_m"):
        assert ra[metric] != rc[metric], metric  # another seed, another network: every one moves


def test_human_readable_output() -> None:
    r = run_teleop("sim", "--duration", "1")
    assert r.returncode == 0 and "{" not in r.stdout
    row = json.loads(run_teleop("sim", "--duration", "1", "--json").stdout)
    shown = dict(line.split(None, 1) for line in r.stdout.splitlines() if line.strip())
    for metric in ("tracking_error_mean_m", "max_abs_x3_m", "final_abs_v3_mps"):
        assert float(shown[metric]) == pytest.approx(row[metric], rel=1e-5), metric


def test_output_directories_are_created_when_missing(tmp_path: Path) -> None:
    out = tmp_path / "new" / "deeper" / "x.npz"
    r = run_teleop("sim", "--duration", "0.1", "--out", str(out), timeout=600)
    assert r.returncode == 0 and out.is_file(), r.stderr
    grid = ["grid", "--n", "2", "--duration", "0.1", "--stabilizers", "tbps2", "--no-figures", "--no-showcases"]
    r = run_teleop(*grid, "--workers", "1", "--out", str(tmp_path / "a" / "b"), timeout=600)
    assert r.returncode == 0 and (tmp_path / "a" / "b" / "results.json").is_file(), r.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--set", "leader.perod=0.001"], "leader.perod"),
        (["--set", "leader.period=fast"], "leader.period"),
        (["--set", "leader.period=-0.001"], "leader.period"),
        (["--set", "follower.period=0"], "follower.period"),
        (["--set", "stabilizer.name=tbps3"], "stabilizer.name"),
        (["--stabilizer", "tbps3"], "--stabilizer"),
        (["--set", "stabilizer.options.drift_tau=-1"], "drift_tau"),
        (["--set", "stabilizer.options.e_ref=1"], "stabilizer.options.e_ref"),
        (["--set", "dof=7"], "dof"),
        (["--set", "channel.l2f.loss.p=1.5"], "channel.l2f.loss.p"),
        (["--set", "channel.f2l.order=lifo"], "channel.f2l.order"),
        (
            ["--set", "leader.force.kind=trace", "--set", "leader.force.path=/nonexistent.csv"],
            "leader.force.path",
        ),
        (["--set", "noequals"], "noequals"),
        (["--delay", "abc"], "--delay"),
        (["--env", "assistive", "--be", "30"], "assistive"),
        (["--out", "/etc/hostname/x.npz"], "/etc/hostname"),  # under a file
        (["--out", "x.csv"], ".npz"),
        (["--config", "/nonexistent.yaml"], "/nonexistent.yaml"),
    ],
)
def test_bad_input_exits_2_naming_the_problem(args: list[str], needle: str, tmp_path: Path) -> None:
    r = run_teleop("sim", "--duration", "0.1", *args, cwd=tmp_path if "x.csv" in args else ROOT)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr
    assert r.stdout == ""
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize(
    ("role", "cpus", "needle"),
    [
        ("leader", "x", "--cpus 'x': not a list of cores"),
        ("follower", "1-0", "--cpus '1-0': not a list of cores"),
        ("netem", "4096", "--cpus '4096': 4096 not among the cores"),
    ],
)
def test_bad_cpus_exit_2_before_anything_starts(role: str, cpus: str, needle: str) -> None:
    """A live process given cores it cannot run on says so and exits 2, before it builds
    its node or opens a session."""
    r = run_teleop(role, "--cpus", cpus, "--session", "cpus", "--duration", "1", timeout=60)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("leader:\n  perod: 0.001\n", "leader.perod"),
        ("leader: [1, 2]\n", "leader"),
        ("- 1\n- 2\n", "top level"),
        ("a: [1\n", "invalid YAML"),
        ("follower:\n  environment:\n    kind: jelly\n", "follower.environment.kind"),
    ],
)
def test_bad_config_file_exits_2(text: str, needle: str, tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    r = run_teleop("sim", "--config", str(f), "--duration", "0.1")
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr


def test_shipped_sim_config_is_the_defaults() -> None:
    assert config.load(ROOT / "configs" / "sim.yaml") == config.Config()


@pytest.mark.parametrize("path", sorted((ROOT / "configs").glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_config_loads(path: Path) -> None:
    """Each shipped scenario validates, and every value it sets is the loaded one."""
    if path.name.startswith("study-"):  # a `teleop study` scenario, not a trial configuration
        from tbps_teleop.studies.study import load_study

        assert load_study(path).conditions  # every condition of its sweep validates
        return
    loaded = config.to_dict(config.load(path))

    def check(given: object, got: object, key: str) -> None:
        if isinstance(given, dict):
            assert isinstance(got, dict), key
            for k, v in given.items():
                check(v, got[k], f"{key}.{k}" if key else k)
        elif isinstance(given, list):
            assert list(got) == given or [list(g) for g in got] == given, key  # type: ignore[arg-type]
        else:
            assert got == given, f"{path.name}: {key} is {got!r}, the file says {given!r}"

    check(yaml.safe_load(path.read_text()) or {}, loaded, "")


def test_version_and_every_subcommand_has_a_description_and_shows_its_defaults() -> None:
    from tbps_teleop.cli import build_parser
    from tbps_teleop.runtime.args import HelpFormatter, version_string

    r = run_teleop("--version")
    assert r.returncode == 0 and r.stdout.strip() == version_string() and version_string().startswith("tbps-teleop ")
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    names = set(sub.choices)  # type: ignore[union-attr]
    assert {
        "sim",
        "grid",
        "experiment",
        "report",
        "study",
        "export",
        "leader",
        "follower",
        "netem",
        "dashboard",
        "demo",
        "status",
        "keygen",
    } <= names
    for name, p in sub.choices.items():  # type: ignore[union-attr]
        assert p.description and len(p.description) > 20, name
        assert issubclass(p.formatter_class, HelpFormatter), name
        fmt = HelpFormatter(name)
        for a in p._actions:
            if a.option_strings and a.default not in (None, False, [], "==SUPPRESS==") and a.help:
                assert "default" in fmt._get_help_string(a), f"{name} {a.option_strings[0]}: no default in --help"
    assert "(default: 7447)" in sub.choices["demo"].format_help()  # type: ignore[union-attr]
