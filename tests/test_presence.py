"""A role is alive on its liveliness token and its tagged telemetry, never on a token alone."""

from __future__ import annotations

from tbps_teleop.runtime.presence import Presence


def test_presence_needs_a_token_and_recent_tagged_telemetry() -> None:
    now = [100.0]
    p = Presence(evidence_s=3.0, clock=lambda: now[0])
    p.token("leader", True)
    assert p.state("leader") == "unverified" and not p.alive("leader") and p.unverified() == ["leader"]
    p.evidence("leader")
    assert p.state("leader") == "up" and p.alive("leader") and p.unverified() == []
    now[0] += 3.5  # the telemetry stopped: a token alone again
    assert p.state("leader") == "unverified"
    p.evidence("leader")
    p.token("leader", False)
    assert p.state("leader") == "silent" and not p.alive("leader")
    now[0] += 4.0
    assert p.state("leader") == "down"


def test_roles_without_telemetry_are_up_on_their_token() -> None:
    p = Presence()
    assert p.token("dashboard", True) is None  # the previous state: never seen
    assert p.state("dashboard") == "up" and p.roles() == ["dashboard"]
    assert p.token("dashboard", False) is True
    assert p.state("dashboard") == "down"
    assert p.token("dashboard", True) is False
