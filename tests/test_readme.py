"""Every command in the README's ``sh`` blocks, run as written from a directory outside
the checkout against the installed wheel (not the source tree): a command that the README
shows and that fails, fails this test.

Each command is classified by :data:`RULES`: run as written (``run``); run with
arguments appended where the README's would take long (a tiny grid, a short demo: the
last value of a repeated option wins, so a live study runs one stabilizer); started in the background with the following
``during`` commands run while it lives; or skipped with the reason (two machines,
certificates, the installation and this suite). A command no rule matches fails the
test, so a new README command is either run here or skipped with a reason.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from .conftest import ROOT, ROOT_PACKAGE, pip

pytestmark = pytest.mark.live  # the demo takes the default ports (7447-7449, 8080)


@dataclass(frozen=True)
class Rule:
    """How the README commands matching ``pattern`` (a regex, from the start) run.

    Attributes:
        pattern: Regular expression matched against the command.
        action: ``run``, ``background``, ``during`` (while the background command
            lives; retried until it succeeds, the background command still starting),
            ``after`` (once the background command has finished) or ``skip``.
        extra: Arguments appended (``run``, ``background``, ``after``), or the reason
            (``skip``).
    """

    pattern: str
    action: str
    extra: str = ""


RULES = (
    Rule(r"pip install", "skip", "installs the checkout; this test runs the installed wheel"),
    Rule(r"python -m pytest", "skip", "the test suite itself"),
    Rule(r"teleop demo$", "run", "--duration 8"),
    Rule(r"teleop demo --config arm-wall$", "run", "--duration 8"),
    Rule(r"teleop (sim|configs) ", "run"),
    Rule(r"teleop grid --out", "run", "--n 2 --duration 1 --stabilizers tbps2 --workers 1 --no-figures --no-showcases"),
    Rule(r"teleop experiment --out", "run", "--stabilizers tbps2 --set duration=2"),
    Rule(r"teleop study --scenario", "run", "--stabilizers tbps2 --no-progress"),
    Rule(r"teleop demo --record", "background", "--duration 20"),
    Rule(r"teleop (netem set|netem get|status) --session demo", "during"),
    Rule(r"teleop dashboard --replay", "after", "--duration 4"),
    Rule(r"teleop export", "after"),
    Rule(r"teleop keygen", "run"),
    Rule(r"(mkdir|cd|openssl|printf) ", "skip", "certificates for a second machine's address"),
    Rule(r"sed -i s/LEADER_HOST/", "run"),
    Rule(
        r"teleop (leader|follower|status|netem) +--session lab .*--zenoh-mode",
        "skip",
        "three hosts (tests/test_router.py)",
    ),
    Rule(r"teleop router", "skip", "three hosts (tests/test_router.py)"),
    Rule(r"teleop (leader|follower|status) +--session lab", "skip", "two machines (tests/test_two_machines.py)"),
)


def readme_commands(text: str) -> list[str]:
    """The commands of the ``sh`` blocks of ``text``: continuation lines joined, comments
    dropped, ``a && b`` split in two."""
    out = []
    for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if line and not line.startswith("#"):
                out += [" ".join(part.split()) for part in line.split(" && ")]
    return out


def rule_of(cmd: str) -> Rule:
    for rule in RULES:
        if re.match(rule.pattern, cmd):
            return rule
    raise AssertionError(f"README command {cmd!r} matches no rule of tests/test_readme.py: run it or skip it there")


def test_every_readme_command_has_a_rule() -> None:
    commands = readme_commands((ROOT / "README.md").read_text())
    assert len(commands) > 20
    for cmd in commands:
        rule_of(cmd)


@pytest.fixture(scope="module")
def installed(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The environment of a shell where the wheel is what ``teleop`` and ``import
    tbps_teleop`` find (installed into a directory of its own, first on the paths; its
    dependencies are this environment's)."""
    target = tmp_path_factory.mktemp("site")
    pip("install", "--no-deps", "-q", "--target", str(target), str(wheel))
    env = dict(os.environ)
    env["PYTHONPATH"] = str(target)
    env["PATH"] = f"{target / 'bin'}{os.pathsep}{Path(sys.executable).parent}{os.pathsep}{env['PATH']}"
    where = subprocess.run(
        ["python", "-c", f"import {ROOT_PACKAGE}; print({ROOT_PACKAGE}.__file__)"],
        env=env,
        capture_output=True,
        text=True,
        cwd=target,
    )
    assert where.stdout.startswith(str(target)), where
    return env


def shell(cmd: str, env: dict[str, str], cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["bash", "-c", cmd], env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def test_every_readme_command_runs_as_written(installed: dict[str, str], tmp_path: Path) -> None:
    """From a new directory, in order: a failing command fails the test with its output."""
    commands = readme_commands((ROOT / "README.md").read_text())
    background: subprocess.Popen[str] | None = None
    ran, skipped = [], []
    try:
        for cmd in commands:
            rule = rule_of(cmd)
            if rule.action == "skip":
                skipped.append((cmd, rule.extra))
                continue
            line = f"{cmd} {rule.extra}".strip()
            if rule.action == "background":
                background = subprocess.Popen(
                    ["bash", "-c", line],
                    env=installed,
                    cwd=tmp_path,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                    start_new_session=True,
                )
            elif rule.action == "during":
                assert background is not None, cmd
                deadline = time.monotonic() + 60
                while True:  # the background command may still be starting its processes
                    r = shell(line, installed, tmp_path, 60)
                    if r.returncode == 0 or time.monotonic() > deadline or background.poll() is not None:
                        break
                    time.sleep(0.5)
                assert r.returncode == 0, (cmd, r.stdout[-2000:], r.stderr[-2000:])
            else:
                if rule.action == "after" and background is not None:
                    out, err = background.communicate(timeout=120)
                    assert background.returncode == 0, (background.args, out[-2000:], err[-2000:])
                    background = None
                r = shell(line, installed, tmp_path, 900)
                assert r.returncode == 0, (line, r.stdout[-2000:], r.stderr[-3000:])
            ran.append(line)
    finally:
        if background is not None and background.poll() is None:
            os.killpg(background.pid, 2)
            background.communicate(timeout=60)
    print(f"ran {len(ran)} README commands; skipped {len(skipped)}:", *(f"  {c}  ({why})" for c, why in skipped))
    # What the commands left is what the README says they leave.
    assert (tmp_path / "my-case.yaml").is_file() and (tmp_path / "results" / "results.json").is_file()
    assert (tmp_path / "rec1" / "leader.rec").is_file() and (tmp_path / "rec1" / "follower.rec").is_file()
    assert (tmp_path / "rec1.mcap").stat().st_size > 0 and (tmp_path / "rec1-csv" / "leader.csv").is_file()
    assert (tmp_path / "study" / "results.json").is_file() and (tmp_path / "runs" / "lossy.npz").is_file()
    assert "LEADER_HOST" not in (tmp_path / "follower-tls.json5").read_text()


def test_a_shipped_name_is_refused_with_the_close_matches(installed: dict[str, str], tmp_path: Path) -> None:
    r = shell("teleop sim --config cas --stabilizer tbps2", installed, tmp_path, 120)
    assert r.returncode == 2 and "cas" in r.stderr and "case" in r.stderr and "teleop configs list" in r.stderr
    (tmp_path / "case.yaml").write_text("duration: 1.5\n")  # a file that exists wins over the shipped name
    r = shell("teleop sim --config case.yaml --stabilizer tbps2 --json", installed, tmp_path, 120)
    assert r.returncode == 0 and json.loads(r.stdout)["duration_s"] == 1.5, r.stdout[-500:]
    r = shell("touch out && teleop grid --out out/sub --n 2", installed, tmp_path, 120)
    assert r.returncode == 2 and "out/sub" in r.stderr
    r = shell("teleop configs copy case", installed, tmp_path, 60)  # never over an existing file
    assert r.returncode == 2 and "--force" in r.stderr and (tmp_path / "case.yaml").read_text() == "duration: 1.5\n"
