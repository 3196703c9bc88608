"""Clean shutdown on SIGINT/SIGTERM, shared by every long-running command."""

from __future__ import annotations

import signal
import threading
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
