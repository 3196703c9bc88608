"""Starting the processes: one launcher for the demo, studies, reliability runs,
benchmarks and tests.

Every process is ``python -m tbps_teleop ROLE ...`` with the running interpreter (so a
venv's processes stay in it), unbuffered output, and optionally a command prefix such as
``ip netns exec NS`` to start it on another (network-namespace) host.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

#: What a live process (``teleop leader`` / ``teleop follower``) prints to stderr, unless
#: ``--quiet``, as its control loop starts: a launcher waits for it (its first tick follows).
LOOP_STARTED = "control loop scheduling"


def command(*args: str, prefix: Sequence[str] = ()) -> list[str]:
    """The command line of ``teleop ARGS...`` (``prefix``: e.g. ``ip netns exec ns``)."""
    return [*prefix, sys.executable, "-m", "tbps_teleop", *args]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free on ``host`` a moment ago."""
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    with contextlib.suppress(OSError):  # not Linux: children just lack the safety net
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def spawn(
    args: Sequence[str],
    *,
    log: Path | None = None,
    stdout: int | IO[Any] | None = subprocess.DEVNULL,
    stderr: int | IO[Any] | None = subprocess.PIPE,
    env: Mapping[str, str] | None = None,
    cwd: str | Path | None = None,
    prefix: Sequence[str] = (),
    text: bool = False,
    die_with_parent: bool = False,
) -> subprocess.Popen[Any]:
    """Start ``teleop ARGS...`` as a process.

    Args:
        args: The subcommand and its options, e.g. ``["leader", "--session", "s"]``.
        log: Write its stderr to this file (instead of ``stderr``).
        stdout: Its standard output (default: discarded).
        stderr: Its standard error (default: a pipe), unless ``log`` is given.
        env: Environment (default: this process's), ``PYTHONUNBUFFERED=1`` added.
        cwd: Working directory.
        prefix: Command prefix, e.g. ``["ip", "netns", "exec", "ns"]``.
        text: Text-mode pipes.
        die_with_parent: SIGTERM it when this process dies (Linux).
    """
    full_env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1")
    kw: dict[str, Any] = {"stdout": stdout, "env": full_env, "cwd": cwd, "text": text}
    if die_with_parent:
        kw["preexec_fn"] = _die_with_parent
    if log is not None:
        with open(log, "wb") as f:
            return subprocess.Popen(command(*args, prefix=prefix), stderr=f, **kw)
    return subprocess.Popen(command(*args, prefix=prefix), stderr=stderr, **kw)


def terminate(procs: Iterable[subprocess.Popen[Any]], timeout: float = 10.0) -> None:
    """SIGTERM every process still running, then wait; SIGKILL what outlives ``timeout`` s."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
