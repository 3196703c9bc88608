"""What a live run's recordings say about each event of its network timeline.

An event of a study scenario's timeline (``netem/scenario.py``) acts over a window in
proxy time: a ``blackout`` from ``at`` for its ``duration``, a ``set`` or ``ramp`` from
``at`` to the next event (or the end of the run). The proxy's decision log gives the
proxy clock's zero on the machine's monotonic clock (the recordings' ``wall``). Per
event and side (:func:`event_metrics`):

* ``safe_s``: from the window's start to the first tick in the safe state (``None``: the
  side did not go there before :data:`AROUND` s after the window, nor before the next
  event began: a safe state the next event caused is the next event's);
* ``resume_s``: from the window's end to the first tick from which the side stays fresh
  (leader: its gain back at 1) for :data:`RESUME_HOLD` s (``None``: never);
* ``peak_abs_f0_n`` (leader) / ``peak_abs_v3_mps`` (follower): the largest rendered force
  or commanded velocity from :data:`AROUND` s before the window to :data:`AROUND` s after;
* ``error_before_m`` / ``error_after_m`` (follower): the mean true leader–follower error
  ``|x0,rx − x3|`` over the :data:`AROUND` s before the window and after it has resumed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tbps_teleop.runtime.recording import load as load_recording

#: How long a side must stay up to count as resumed, s.
RESUME_HOLD = 0.5
#: Span before and after an event's window that its peaks and errors cover, s.
AROUND = 1.0


def first_time(t: np.ndarray, mask: np.ndarray, after: float) -> float | None:
    """First ``t`` ≥ ``after`` where ``mask`` holds, or ``None``."""
    idx = np.flatnonzero(mask & (t >= after))
    return float(t[idx[0]]) if idx.size else None


def resumed_from(t: np.ndarray, ok: np.ndarray, after: float, hold: float = RESUME_HOLD) -> float | None:
    """First time ≥ ``after`` from which ``ok`` holds at every tick of the next ``hold`` s
    (or up to the end, if that is sooner); ``None`` if there is none."""
    for i in np.flatnonzero(ok & (t >= after)):
        span = (t >= t[i]) & (t < t[i] + hold)
        if ok[span].all():
            return float(t[i])
    return None


def windows(events: Sequence[dict[str, Any]], duration: float) -> list[tuple[str, float, float, float]]:
    """``(kind, start, end, next)`` of each timeline event, s of proxy time (see the
    module text); ``next`` is the next event's start (the run's end for the last)."""
    starts = sorted(float(e["at"]) for e in events)
    out = []
    for e in events:
        at = float(e["at"])
        kind = next(k for k in ("blackout", "set", "ramp") if k in e)
        later = [s for s in starts if s > at]
        following = later[0] if later else duration
        end = at + float(e["blackout"]["duration"]) if kind == "blackout" else following
        out.append((kind, at, min(end, duration), following))
    return out


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def event_metrics(files: dict[str, Path], events: Sequence[dict[str, Any]], duration: float) -> list[dict[str, Any]]:
    """Per timeline event, the metrics of the module text, from one run's recordings and
    proxy log (``files``: ``leader``, ``follower``, ``log``)."""
    header = json.loads(Path(files["log"]).read_text().splitlines()[0])
    zero = float(header["start_monotonic"])
    recs = {side: load_recording(files[side]) for side in ("leader", "follower")}
    out = []
    for i, (kind, start, end, following) in enumerate(windows(events, duration)):
        t_on, t_off = zero + start, zero + end
        limit = min(t_off + AROUND, zero + following)
        entry: dict[str, Any] = {"event": i, "kind": kind, "start_s": start, "end_s": end}
        for side, r in recs.items():
            t, fresh = r["wall"], r["fresh"] > 0.5
            safe_at = first_time(t, ~fresh, t_on)
            ok = fresh & (r["gain"] >= 1.0) if side == "leader" else fresh
            back = resumed_from(t, ok, t_off)
            near = (t >= t_on - AROUND) & (t <= t_off + AROUND)
            cmd = r["f0"] if side == "leader" else r["v3"]
            m: dict[str, Any] = {
                "safe_s": None if safe_at is None or safe_at > limit else safe_at - t_on,
                "resume_s": None if back is None else max(0.0, back - t_off),
            }
            peak = float(np.abs(cmd[near]).max()) if near.any() else math.nan
            m["peak_abs_f0_n" if side == "leader" else "peak_abs_v3_mps"] = _finite_or_none(peak)
            if side == "follower":
                err = np.abs(r["tracking_error"]).max(axis=1)
                before = (t >= t_on - AROUND) & (t < t_on)
                after_from = back if back is not None else t_off
                after = (t >= after_from) & (t < after_from + AROUND)
                m["error_before_m"] = _finite_or_none(float(np.nanmean(err[before]))) if before.any() else None
                m["error_after_m"] = _finite_or_none(float(np.nanmean(err[after]))) if after.any() else None
            entry[side] = m
        out.append(entry)
    return out
