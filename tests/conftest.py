"""Shared test helpers."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from tbps_teleop.runtime.auth import ENV_KEY_DIR
from tbps_teleop.runtime.launch import command

ROOT = Path(__file__).resolve().parents[1]
#: The one top-level package the distribution installs.
ROOT_PACKAGE = "tbps_teleop"
# Session keys the tests' processes store or look up stay out of the user's own key
# directory (every child process inherits this).
os.environ[ENV_KEY_DIR] = tempfile.mkdtemp(prefix="teleop-keys-")


def run_teleop(*args: str, cwd: Path | None = None, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """Run the ``teleop`` command as a separate process (``python -m tbps_teleop``)."""
    return subprocess.run(
        command(*args),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd or ROOT,
    )


@pytest.fixture
def teleop():
    return run_teleop


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    """A new session key file (what ``teleop keygen`` writes)."""
    from tbps_teleop.runtime.auth import write_key_file

    return write_key_file(tmp_path / "session.key")


@pytest.fixture(scope="session")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel built (``pip wheel``, no dependencies) from a copy of what the build
    reads, so no scratch ``build/`` of an earlier build can leak into it or into the tree."""
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("wheel")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for folder in (ROOT_PACKAGE, "leader", "follower", "netem", "dashboard", "configs"):
        shutil.copytree(ROOT / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__"))
    pip("wheel", "--no-deps", "-q", "-w", str(out), str(src))
    (whl,) = out.glob("tbps_teleop-*.whl")
    return whl


def pip(*args: str) -> None:
    """Run this environment's pip; fails the test with its output if pip fails."""
    r = subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
