"""Shared test helpers."""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path

import pytest

from tbps_teleop.runtime.auth import ENV_KEY_DIR
from tbps_teleop.runtime.launch import command

ROOT = Path(__file__).resolve().parents[1]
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
