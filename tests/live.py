"""Helpers to run the live processes as real processes in tests."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tbps_teleop.runtime.launch import free_port, spawn
from tbps_teleop.runtime.process import add_process_args, load_process_config
from tbps_teleop.runtime.recording import load
from tbps_teleop.studies.study import warm_sides

from .conftest import ROOT

__all__ = ["finish", "free_port", "json_lines", "poll", "rows", "start", "stop", "warm"]


def start(role: str, *args: str, prefix: Sequence[str] = ()) -> subprocess.Popen[str]:
    """Start ``teleop <role> ...`` as a process (``prefix``: e.g. ``ip netns exec ns``)."""
    return spawn([role, "--quiet", *args], cwd=ROOT, stdout=subprocess.PIPE, prefix=prefix, text=True)


def warm(*args: str) -> None:
    """Load in this process (on an empty compile cache, compile) the kernels that ``teleop
    leader`` and ``teleop follower`` with the options ``args`` will run
    (:func:`tbps_teleop.studies.study.warm_sides`), so that in a run of a few seconds
    neither side spends its time compiling while the other ticks."""
    p = argparse.ArgumentParser()
    add_process_args(p, "leader")
    warm_sides(load_process_config(p.parse_args(list(args))))


def finish(proc: subprocess.Popen[str], timeout: float = 60.0) -> tuple[int, str]:
    """Wait for a process (killing it at the deadline); return (code, stderr)."""
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"process did not finish in {timeout} s: {err}") from None
    return proc.returncode, err


def stop(proc: subprocess.Popen[str], sig: int = signal.SIGTERM, timeout: float = 20.0) -> tuple[int, str]:
    proc.send_signal(sig)
    return finish(proc, timeout)


def poll(cond: Callable[[], Any], timeout: float, what: str, every: float = 0.2) -> Any:
    """Poll ``cond`` until truthy or the deadline; return its value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def rows(path: Path) -> dict[str, Any] | None:
    """The recording so far (None if not yet written)."""
    try:
        r = load(path)
    except (OSError, ValueError, KeyError):
        return None
    return r if len(r["t"]) else None


def last_before(t_sender: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Sender's value at its last tick at or before each time ``t`` (0 before any)."""
    k = np.searchsorted(t_sender, t, side="right") - 1
    v = values[np.maximum(k, 0)]
    return np.where((k >= 0)[:, None], v, 0.0) if v.ndim == 2 else np.where(k >= 0, v, 0.0)


def json_lines(proc: subprocess.Popen[str]) -> list[dict[str, Any]]:
    """The JSON lines ``proc`` prints (e.g. ``teleop status --json``), appended as they
    come by a reader thread: the list grows while the process runs."""
    out: list[dict[str, Any]] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            out.append(json.loads(line))

    threading.Thread(target=read, daemon=True).start()
    return out
