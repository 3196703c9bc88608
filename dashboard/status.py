"""The dashboard's text: the processes' status table, statistics of a chosen series, the
replay's position, and the alerts (a negative leader margin, drift above a threshold).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from tbps_teleop.dashboard.plots import PLOTS, Frame
from tbps_teleop.dashboard.replay import Replay

#: The processes of a session, in the status table's order.
ROLES = ("leader", "follower", "netem", "dashboard")
#: How each presence state reads in the status table.
ALIVE_WORDS = {"up": "yes", "down": "no", "unverified": "unverified token", "silent": "no token"}
#: Least time between two alerts of one kind, s.
ALERT_EVERY_S = 5.0


class StatusView:
    """The markdown the right panel shows, redrawn a few times a second.

    Args:
        status_md: The status tab's markdown handle.
        stats_md: The statistics markdown handle; ``stat_dd``: its series dropdown
            (``"plot title / series label"``).
        replay_md: The replay tab's markdown handle, or None when live.
        notify: Shows ``(title, body, colour)`` on every page.
    """

    def __init__(
        self, status_md: Any, stats_md: Any, stat_dd: Any, replay_md: Any, notify: Callable[[str, str, str], None]
    ) -> None:
        self.status_md, self.stats_md, self.stat_dd, self.replay_md = status_md, stats_md, stat_dd, replay_md
        self.notify = notify
        self.drift_alert = 0.05  # m
        self.last_alert: dict[str, float] = {}

    def table(self, meta: dict[str, Any], presence: dict[str, str]) -> list[str]:
        """One row per process: alive (:mod:`tbps_teleop.runtime.presence`: ``yes`` on its
        token and tagged telemetry, ``unverified token`` on a token alone), stabilizer,
        rate, ticks, p99 lateness, link counters."""
        lines = [
            "| process | alive | stabilizer | rate | ticks | p99 lateness | rx / lost / late / dup / bad |",
            "|---|---|---|---|---|---|---|",
        ]
        for role in ROLES:
            m = meta.get(role, {})
            loop = m.get("loop") or {}
            link = m.get("link") or {}
            rate = f"{1 / m['dt']:.0f} Hz" if m.get("dt") else ""
            p99 = f"{loop['lateness_p99_s'] * 1e3:.2f} ms" if "lateness_p99_s" in loop else ""
            counts = ("accepted", "lost", "stale", "duplicate", "malformed")
            lk = " / ".join(str(link.get(c, "")) for c in counts) if link else ""
            lines.append(
                f"| {role} | {ALIVE_WORDS.get(presence.get(role, 'down'), 'no')} | {m.get('stabilizer', '')} | {rate} "
                f"| {m.get('ticks', '')} | {p99} | {lk} |"
            )
        return lines

    def draw(
        self, frame: Frame, meta: dict[str, Any], presence: dict[str, str], footer: str, player: Replay | None
    ) -> None:
        """Redraw the table (with ``footer`` below it), the replay's position, the
        statistics of the chosen series over the window, and raise the alerts."""
        self.status_md.content = "\n".join([*self.table(meta, presence), f"\n{footer}"])
        if player is not None and self.replay_md is not None:
            state = "playing" if player.playing and player.cursor < player.duration else "paused"
            self.replay_md.content = f"**{player.cursor:.1f} s** of {player.duration:.1f} s, {state}, ×{player.speed:g}"
        title, label = self.stat_dd.value.split(" / ", 1)
        spec = next(s for s in PLOTS[title] if s[0] == label)
        _, v = frame.series(spec[1], spec[2], spec[3])
        v = v[np.isfinite(v)]
        if len(v):
            self.stats_md.content = (
                f"**{label}** over {frame.window:g} s: min {v.min():.4g}, max {v.max():.4g}, "
                f"mean {v.mean():.4g}, RMS {math.sqrt(float(np.mean(v * v))):.4g}"
            )
        self.alerts(frame)

    def alerts(self, frame: Frame) -> None:
        """A negative leader margin, drift above :attr:`drift_alert` (m): at most one
        notice of each per :data:`ALERT_EVERY_S`."""
        _, lf = frame.role("leader")
        _, ff = frame.role("follower")
        if "margin" in lf and len(lf["margin"]) and np.nanmin(lf["margin"][-10:]) < -1e-9:
            self.alert("margin", "Leader margin negative", "The leader invariant went below zero.")
        if "drift" in ff and len(ff["drift"]) and np.nanmax(np.abs(ff["drift"][-1])) > self.drift_alert:
            drift = np.nanmax(np.abs(ff["drift"][-1]))
            self.alert("drift", "Drift above threshold", f"|Δx| = {drift:.3f} m > {self.drift_alert:g} m")

    def alert(self, key: str, title: str, body: str) -> None:
        now = time.monotonic()
        if now - self.last_alert.get(key, -math.inf) >= ALERT_EVERY_S:
            self.last_alert[key] = now
            self.notify(title, body, "yellow")
