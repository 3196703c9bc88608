"""Replay of recordings into the dashboard, as if they were live telemetry.

``teleop dashboard --replay PATH...`` loads leader and follower recordings (``--record``
files, or a directory holding ``leader.rec`` / ``follower.rec``, as ``teleop study`` and
``teleop demo --record`` write them) and feeds their rows, decimated to the telemetry
rate, into the dashboard's ring buffers at ``speed`` × real time from a playback cursor.
Pausing stops the feed (the plots hold); seeking refills the window that ends at the new
cursor. Time is the recordings' ``wall`` clock (one machine's monotonic clock), counted
from the earliest first row.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dashboard.buffers import Store
from teleop.config import ConfigError
from teleop.recording import load

#: Samples per second fed to the buffers (the live telemetry rate).
RATE = 100.0
#: Feed period, s.
STEP = 0.02
#: How much history a seek refills, s (the largest plot window).
HISTORY = 60.0


def recordings(paths: Sequence[str]) -> dict[str, dict[str, Any]]:
    """The recordings named by ``paths`` (files, or directories with ``leader.rec`` /
    ``follower.rec``), by role (from each file's header).

    Raises:
        ConfigError: a path that does not exist, is not a recording, or repeats a role.
    """
    files: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = [p / f"{r}.rec" for r in ("leader", "follower") if (p / f"{r}.rec").is_file()]
            if not found:
                raise ConfigError(f"--replay {p}: no leader.rec or follower.rec in the directory")
            files += found
        elif p.is_file():
            files.append(p)
        else:
            raise ConfigError(f"--replay {p}: no such file or directory")
    out: dict[str, dict[str, Any]] = {}
    for f in files:
        try:
            rec = load(f)
        except (ValueError, OSError) as e:
            raise ConfigError(f"--replay {f}: {e}") from None
        role = str(rec["meta"].get("role", ""))
        if role not in ("leader", "follower"):
            raise ConfigError(f"--replay {f}: role {role!r} is not leader or follower")
        if role in out:
            raise ConfigError(f"--replay {f}: a second {role} recording (one session at a time)")
        if len(rec["wall"]) < 2:
            raise ConfigError(f"--replay {f}: fewer than two rows")
        out[role] = rec
    return out


class Replay:
    """Feeds recordings into ``store`` from a cursor, in real time × ``speed``.

    Args:
        store: The dashboard's buffers.
        recs: Recordings by role (:func:`recordings`).
    """

    def __init__(self, store: Store, recs: dict[str, dict[str, Any]]) -> None:
        self.store = store
        self.t0 = min(float(r["wall"][0]) for r in recs.values())
        self.duration = max(float(r["wall"][-1]) for r in recs.values()) - self.t0
        self.roles: dict[str, tuple[np.ndarray, dict[str, np.ndarray], dict[str, Any]]] = {}
        for role, r in recs.items():
            every = max(1, round(1.0 / (RATE * float(np.median(np.diff(r["t"]))))))
            names = [k for k, v in r.items() if isinstance(v, np.ndarray) and k not in ("t", "wall")]
            t = np.asarray(r["wall"][::every], float) - self.t0
            cfg = r["meta"].get("config", {})
            meta = {"role": role, "stabilizer": cfg.get("stabilizer", {}).get("name", ""), "replay": True,
                    "dt": float(np.median(np.diff(r["t"]))), "dof": int(cfg.get("dof", 1))}  # fmt: skip
            if role == "follower":
                meta["environment"] = cfg.get("follower", {}).get("environment", {})
            self.roles[role] = (t, {k: np.asarray(r[k][::every], float) for k in names}, meta)
        self.cursor = 0.0
        self.speed = 1.0
        self.playing = True
        self.lock = threading.Lock()
        self.running = True
        self.thread = threading.Thread(target=self._loop, name="dashboard-replay", daemon=True)
        self.seek(0.0)
        self.thread.start()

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
                if not self.playing or self.cursor >= self.duration:
                    continue
                new = min(self.cursor + STEP * self.speed, self.duration)
                self._feed(self.cursor, new)
                self.cursor = new

    def close(self) -> None:
        """Stop the feed thread."""
        self.running = False
        self.thread.join(timeout=1.0)
