"""Clean shutdown on SIGINT/SIGTERM, shared by every long-running command."""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable


def stop_on_signals() -> tuple[threading.Event, Callable[[], None]]:
    """Install handlers that set an event on SIGINT/SIGTERM.

    Returns:
        The event, and a function that restores the previous handlers (call it in a
        ``finally``).
    """
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)

    return stop, restore


def wait_until_stopped(stop: threading.Event, duration: float = 0.0, poll: float = 0.2) -> None:
    """Block until ``stop`` is set or ``duration`` s have passed (0: no limit), waking
    every ``poll`` s so that signal handlers run promptly."""
    end = time.monotonic() + duration if duration > 0 else math.inf
    while not stop.wait(poll) and time.monotonic() < end:
        pass
