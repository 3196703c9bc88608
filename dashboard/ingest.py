"""What the dashboard takes in: the sessions' telemetry and liveliness, into the store.

Telemetry is authenticated (:func:`tbps_teleop.runtime.auth.open_telemetry`); a message
whose tag fails is counted in :attr:`Ingest.refused` and never shown. While no page is
open the bytes are only kept (the last :data:`BACKLOG_S` s), undecoded, and decoded in
order when the first page opens.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import zenoh

from tbps_teleop.dashboard.buffers import Store
from tbps_teleop.runtime.auth import Authenticator, open_telemetry
from tbps_teleop.runtime.presence import Presence

#: Seconds of telemetry kept undecoded while no page is open (the longest window).
BACKLOG_S = 60.0


class Ingest:
    """Telemetry and liveliness of one or two sessions into ``store``.

    Args:
        store: The buffers the views read.
        auths: Per session suffix (``""``, and the compared session's), its authenticator.
        watched: Whether a page is open (telemetry is then decoded as it arrives).
        notify: Shows ``(title, body, colour)`` on every page (a role gone or back).
        session: The session's name, for the notices.
    """

    def __init__(
        self,
        store: Store,
        auths: dict[str, Authenticator],
        watched: Callable[[], bool],
        notify: Callable[[str, str, str], None],
        session: str,
    ) -> None:
        self.store, self.auths, self.watched, self.notify, self.session = store, auths, watched, notify, session
        self.presence = Presence()  # a role is alive on its token and its tagged telemetry
        self.refused = 0  # telemetry messages whose tag failed (dropped)
        self.backlog: deque[tuple[float, str, bytes]] = deque()  # (arrival s, suffix, bytes)
        self.lock = threading.Lock()

    def on_telemetry(self, sample: zenoh.Sample, suffix: str = "") -> None:
        """A telemetry batch: decoded into the buffers while a page is open; kept as bytes
        (the last :data:`BACKLOG_S` s) while none is."""
        data, now = sample.payload.to_bytes(), time.monotonic()
        with self.lock:
            if not self.watched():
                self.backlog.append((now, suffix, data))
                while self.backlog and self.backlog[0][0] < now - BACKLOG_S:
                    self.backlog.popleft()
                return
        self.decode(data, suffix, now)

    def decode(self, data: bytes, suffix: str, arrival: float) -> None:
        """Authenticate and store one batch that arrived at ``arrival`` (s, monotonic)."""
        msg = open_telemetry(self.auths[suffix], data)
        if msg is None:  # forged, another session's or key's, malformed: counted, never shown
            self.refused += 1
            return
        self.presence.evidence(f"{msg.get('role')}{suffix}")
        try:
            if msg.get("role") == "netem":
                self.store.add_netem(msg, arrival, role="netem" + suffix)
            else:
                self.store.add_batch({**msg, "role": f"{msg['role']}{suffix}"}, arrival)
        except Exception:  # foreign or malformed telemetry never stops the dashboard
            return

    def page_opened(self, register: Callable[[], None]) -> None:
        """Decode what arrived unwatched, in order, at its arrival times; then
        ``register`` the page, atomically with respect to arriving telemetry."""
        with self.lock:
            for arrival, suffix, data in self.backlog:
                self.decode(data, suffix, arrival)
            self.backlog.clear()
            register()

    def on_alive(self, sample: zenoh.Sample) -> None:
        """A liveliness token appeared or went: track it, and say so when a role that was
        seen goes or comes back."""
        role = str(sample.key_expr).rsplit("/", 1)[-1]
        up_now = sample.kind == zenoh.SampleKind.PUT
        was = self.presence.token(role, up_now)
        if was and not up_now:
            self.notify(f"{role} disappeared", f"The {role} of session {self.session!r} is gone.", "red")
        elif up_now and was is False:
            self.notify(f"{role} is back", f"The {role} rejoined the session.", "green")
