"""Who is alive in a session, on evidence a peer without the session key cannot forge.

A Zenoh liveliness token carries no tag: any peer on the mesh can declare
``teleop/<session>/alive/leader``. So a token alone does not make a role alive. A role
that publishes telemetry (:data:`EVIDENCED`) counts as alive only while its token is
declared *and* telemetry that passed the session's tag check arrived from it within
:attr:`Presence.evidence_s`; a token without such telemetry is ``unverified`` (shown and
counted as such, never as alive). Roles that publish no telemetry (the dashboard) are
``up`` on their token, marked unverified in reports.

States, per role: ``up`` (token and tagged telemetry), ``unverified`` (token, no tagged
telemetry within the window), ``silent`` (tagged telemetry, token gone: the process is
stopping or its session was cut), ``down`` (neither).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

#: Roles whose presence needs tagged telemetry as evidence.
EVIDENCED = frozenset({"leader", "follower", "netem"})


class Presence:
    """Liveliness tokens and tagged-telemetry evidence per role (thread-safe).

    Args:
        evidence_s: How recent the last tagged telemetry must be, s.
        clock: Monotonic clock, s.
    """

    def __init__(self, evidence_s: float = 3.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.evidence_s, self.clock = evidence_s, clock
        self.tokens: dict[str, bool] = {}
        self.seen: dict[str, float] = {}
        self.lock = threading.Lock()

    def token(self, role: str, up: bool) -> bool | None:
        """A liveliness token of ``role`` was declared (``up``) or undeclared; returns
        the token's previous state (None: never seen)."""
        with self.lock:
            was = self.tokens.get(role)
            self.tokens[role] = up
            return was

    def evidence(self, role: str) -> None:
        """Telemetry of ``role`` that passed the tag check arrived now."""
        with self.lock:
            self.seen[role] = self.clock()

    def state(self, role: str) -> str:
        """``up``, ``unverified``, ``silent`` or ``down`` (module text)."""
        with self.lock:
            token = self.tokens.get(role, False)
            last = self.seen.get(role)
            fresh = last is not None and self.clock() - last <= self.evidence_s
        if role not in EVIDENCED:
            return "up" if token else "down"
        if token:
            return "up" if fresh else "unverified"
        return "silent" if fresh else "down"

    def alive(self, role: str) -> bool:
        """Whether ``role`` counts as alive (state ``up``)."""
        return self.state(role) == "up"

    def roles(self) -> list[str]:
        """Every role seen, by token or telemetry, sorted."""
        with self.lock:
            return sorted(set(self.tokens) | set(self.seen))

    def unverified(self) -> list[str]:
        """The roles whose token has no tagged telemetry behind it (possibly forged)."""
        return [r for r in self.roles() if self.state(r) == "unverified"]
