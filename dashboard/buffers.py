"""Fixed-size ring buffers of telemetry, on the dashboard's own clock.

Telemetry arrives in batches from processes whose clocks need not agree with the
dashboard's (two machines). Each sample is placed at ``arrival − (t_last − t_i)``:
its age within the batch, measured on the sender's nominal clock, subtracted from the
dashboard's receive time. All series then share one time axis, and memory is fixed
by ``capacity`` whatever the run length. A batch that arrives late is placed late, so the
next one, on time, would start before its end: each ring keeps its times strictly
increasing (the plots interpolate on them), moving such samples to just after the last
one stored.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

#: Spacing given to samples moved to just after the last one stored, s.
STEP = 1e-6


@dataclass
class Ring:
    """One role's samples: times (s, dashboard clock) and named per-DoF fields."""

    capacity: int
    times: np.ndarray = field(init=False)
    fields: dict[str, np.ndarray] = field(default_factory=dict, init=False)
    per_dof: set[str] = field(default_factory=set, init=False)  # fields sent as one value per DoF
    n: int = field(default=0, init=False)  # samples written in total
    lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    def __post_init__(self) -> None:
        self.times = np.full(self.capacity, np.nan)

    def add(self, times: np.ndarray, values: dict[str, np.ndarray]) -> None:
        """Append samples: ``times`` (k,) in s, each value (k, width). A time not after the
        last one stored becomes that time plus :data:`STEP` per sample, so that the ring's
        times stay strictly increasing."""
        k = len(times)
        if k == 0:
            return
        with self.lock:
            times = np.maximum.accumulate(np.asarray(times, dtype=float))
            if self.n:
                last = self.times[(self.n - 1) % self.capacity]
                times = np.maximum(times, last + STEP * np.arange(1, k + 1))
            idx = (self.n + np.arange(k)) % self.capacity
            self.times[idx] = times
            for name, v in values.items():
                v = np.asarray(v, dtype=float).reshape(k, -1)
                buf = self.fields.get(name)
                if buf is None or buf.shape[1] != v.shape[1]:
                    buf = self.fields[name] = np.full((self.capacity, v.shape[1]), np.nan)
                buf[idx] = v
            self.n += k

    def window(self, start: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Samples with time ≥ ``start``, oldest first (copies)."""
        with self.lock:
            m = min(self.n, self.capacity)
            order = (self.n - m + np.arange(m)) % self.capacity
            t = self.times[order]
            keep = t >= start
            return t[keep].copy(), {k: v[order][keep].copy() for k, v in self.fields.items()}


class Store:
    """Rings per role; thread-safe (zenoh callbacks write, the update loop reads)."""

    def __init__(self, seconds: float = 60.0, rate: float = 100.0) -> None:
        self.capacity = int(seconds * rate * 1.2)
        self.rings: dict[str, Ring] = {}
        self.lock = threading.Lock()
        self.meta: dict[str, dict[str, object]] = {}

    def ring(self, role: str) -> Ring:
        with self.lock:
            r = self.rings.get(role)
            if r is None:
                r = self.rings[role] = Ring(self.capacity)
            return r

    def add_batch(self, msg: dict[str, object], now: float) -> None:
        """Store one process telemetry batch received at ``now`` (s)."""
        role = str(msg["role"])
        samples = msg["samples"]
        assert isinstance(samples, dict)
        t = np.asarray(samples["t"], dtype=float).reshape(-1)
        times = now - (t[-1] - t)
        values = {k: np.asarray(v, dtype=float).reshape(len(t), -1) for k, v in samples.items() if k != "t"}
        ring = self.ring(role)
        ring.per_dof.update(k for k, v in samples.items() if isinstance(v, list) and v and isinstance(v[0], list))
        ring.add(times, {**values, **derived(role.split(":")[0], values)})
        with self.lock:
            self.meta[role] = {k: v for k, v in msg.items() if k != "samples"}

    def add_netem(self, msg: dict[str, object], now: float, role: str = "netem") -> None:
        """Store one netem statistics message received at ``now`` (s), as ``role``."""
        snap = msg["netem"]
        assert isinstance(snap, dict)
        stats = snap["stats"]
        vals: dict[str, np.ndarray] = {}
        for d in ("l2f", "f2l"):
            s = stats[d]
            for key in ("configured_delay_s", "applied_delay_mean_s", "loss_rate", "queue"):
                v = s.get(key)
                vals[f"{d}_{key}"] = np.array([[np.nan if v is None else float(v)]])
        self.ring(role).add(np.array([now]), {**vals, **derived("netem", vals)})
        with self.lock:
            self.meta[role] = {"settings": snap.get("settings"), "stats": stats}


#: Per role, the series derived from two of its telemetry's: name → (inputs, function).
ROLE_DERIVED: dict[str, dict[str, tuple[tuple[str, str], Callable[[np.ndarray, np.ndarray], np.ndarray]]]] = {
    "follower": {"drift": (("x2", "x3"), np.subtract)},
    "leader": {"f_lc": (("alpha", "v0"), np.multiply)},
}


def derived(role: str, v: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Series the plots show that the telemetry does not carry, from those it does
    (each ``(samples, width)``): the paper's drift ``x2 − x3`` (m) and the leader PC's
    force ``f_Lc = α·v0`` (N); delays in ms and loss in %."""
    out: dict[str, np.ndarray] = {}
    for name, (inputs, f) in ROLE_DERIVED.get(role, {}).items():
        if all(k in v for k in inputs):
            out[name] = f(*(v[k] for k in inputs))
    for name in ("rtt", "rx_latency"):
        if name in v:
            out[f"{name}_ms"] = v[name] * 1e3
    for d in ("l2f", "f2l"):
        if f"{d}_configured_delay_s" in v:
            out[f"{d}_configured_delay_ms"] = v[f"{d}_configured_delay_s"] * 1e3
        if f"{d}_loss_rate" in v:
            out[f"{d}_loss_pct"] = v[f"{d}_loss_rate"] * 100
    return out
