"""Replay of recordings into the dashboard, as if they were live telemetry.

``teleop dashboard --replay PATH...`` loads leader and follower recordings (``--record``
files, or a directory holding ``leader.rec`` / ``follower.rec``, as ``teleop study`` and
``teleop demo --record`` write them) and feeds their rows, decimated to the telemetry
rate, into the dashboard's ring buffers at ``speed`` × real time from a playback cursor.
Pausing stops the feed (the plots hold); seeking refills the window that ends at the new
cursor. Time is the recordings' ``wall`` clock (one machine's monotonic clock), counted
from each session's earliest first row; two sessions (two directories) are replayed
side by side, as ``teleop demo --compare`` shows them live.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tbps_teleop.core.config import ConfigError
from tbps_teleop.dashboard.buffers import Store
from tbps_teleop.runtime.recording import sessions

#: Samples per second fed to the buffers (the live telemetry rate).
RATE = 100.0
#: Feed period, s.
STEP = 0.02
#: How much history a seek refills, s (the largest plot window).
HISTORY = 60.0


def recordings(paths: Sequence[str]) -> list[dict[str, dict[str, Any]]]:
    """The sessions named by ``paths`` (:func:`tbps_teleop.runtime.recording.sessions`): at most two
    (two to compare).

    Raises:
        ConfigError: a path that does not exist, is not a recording, repeats a role
            within a session, or more than two sessions.
    """
    try:
        return sessions(paths, "--replay", most=2)
    except ValueError as e:
        raise ConfigError(str(e)) from None


def configured(session: dict[str, dict[str, Any]], section: str, key: str) -> str:
    """``section.key`` of a recorded session's configuration (the first of its recordings
    that has it), ``"?"`` if none has."""
    for rec in session.values():
        value = rec["meta"].get("config", {}).get(section, {}).get(key)
        if value:
            return str(value)
    return "?"


def stabilizer_of(session: dict[str, dict[str, Any]]) -> str:
    """The stabilizer a recorded session ran."""
    return configured(session, "stabilizer", "name")


def session_of(session: dict[str, dict[str, Any]]) -> str:
    """The session name a recorded session ran under (``live.session``)."""
    return configured(session, "live", "session")


def title_of(sessions: Sequence[dict[str, dict[str, Any]]]) -> str:
    """The page's title for a replay: each recorded session with its stabilizer."""
    return "replay " + " vs ".join(f"{session_of(s)} ({stabilizer_of(s)})" for s in sessions)


class Replay:
    """Feeds recordings into ``store`` from a cursor, in real time × ``speed``.

    Args:
        store: The dashboard's buffers.
        sessions: One or two recorded sessions (:func:`recordings`); the second's roles
            are stored with ``suffix`` (compare), each session timed from its own start.
        suffix: Role suffix of the second session.
        watched: Whether a page is open; the cursor moves only while one is, so a page
            opened late still sees the recording from its start.
    """

    def __init__(
        self,
        store: Store,
        sessions: list[dict[str, dict[str, Any]]],
        suffix: str = ":b",
        watched: Callable[[], bool] = lambda: True,
    ) -> None:
        self.store, self.watched = store, watched
        self.duration = 0.0
        self.roles: dict[str, tuple[np.ndarray, dict[str, np.ndarray], dict[str, Any]]] = {}
        for j, recs in enumerate(sessions):
            t0 = min(float(r["wall"][0]) for r in recs.values())
            self.duration = max(self.duration, max(float(r["wall"][-1]) for r in recs.values()) - t0)
            for role, r in recs.items():
                self._add(role + (suffix if j else ""), r, t0)
        self.cursor = 0.0
        self.speed = 1.0
        self.playing = True
        self.lock = threading.Lock()
        self.running = True
        self.thread = threading.Thread(target=self._loop, name="dashboard-replay", daemon=True)
        self.seek(0.0)
        self.thread.start()

    def _add(self, role: str, r: dict[str, Any], t0: float) -> None:
        """One recording, decimated to :data:`RATE`, timed from ``t0`` (s), as ``role``."""
        every = max(1, round(1.0 / (RATE * float(np.median(np.diff(r["t"]))))))
        names = [k for k, v in r.items() if isinstance(v, np.ndarray) and k not in ("t", "wall")]
        t = np.asarray(r["wall"][::every], float) - t0
        cfg = r["meta"].get("config", {})
        meta = {
            "role": role,
            "stabilizer": cfg.get("stabilizer", {}).get("name", ""),
            "replay": True,
            "dt": float(np.median(np.diff(r["t"]))),
            "dof": int(cfg.get("dof", 1)),
        }
        head = r["meta"].get("telemetry_head")
        if isinstance(head, dict):  # what the process's live telemetry carried (environment, arm, device)
            meta.update(head)
        elif role == "follower":  # a recording from before the header was kept: its configuration
            fol = cfg.get("follower", {})
            meta["environment"] = fol.get("environment", {})
            if fol.get("device", {}).get("kind") == "mujoco":  # the arm, drawn from its recorded arm_q
                meta["arm"] = fol.get("arm", {})
        self.roles[role] = (t, {k: np.asarray(r[k][::every], float) for k in names}, meta)

    def seek(self, cursor: float) -> None:
        """Move the cursor to ``cursor`` s (clamped to the recordings) and refill the window
        that ends there."""
        with self.lock:
            self.cursor = min(max(0.0, float(cursor)), self.duration)
            with self.store.lock:
                self.store.rings.clear()
            self._feed(self.cursor - HISTORY, self.cursor, inclusive=True)

    def _feed(self, a: float, b: float, inclusive: bool = False) -> None:
        """Hand the samples with time in ``(a, b]`` (``[a, b]`` if ``inclusive``) to the store."""
        now = time.monotonic()
        for t, vals, meta in self.roles.values():
            lo = np.searchsorted(t, a, side="left" if inclusive else "right")
            hi = np.searchsorted(t, b, side="right")
            if hi <= lo:
                continue
            samples = {"t": t[lo:hi], **{k: v[lo:hi] for k, v in vals.items()}}
            # The newest sample is placed at ``now − (b − t_last)``: the cursor is "now".
            self.store.add_batch({**meta, "ticks": int(hi), "samples": samples}, now - (b - float(t[hi - 1])))

    def _loop(self) -> None:
        t_next = time.monotonic()
        while self.running:
            t_next += STEP
            time.sleep(max(0.0, t_next - time.monotonic()))
            with self.lock:
                if not self.playing or self.cursor >= self.duration or not self.watched():
                    continue
                new = min(self.cursor + STEP * self.speed, self.duration)
                self._feed(self.cursor, new)
                self.cursor = new

    def close(self) -> None:
        """Stop the feed thread."""
        self.running = False
        self.thread.join(timeout=1.0)
