"""The live sides' compiled tick against the same tick in Python, to the bit: packets
sent, recorded rows, what is kept between ticks; and the clock-offset estimate against
the rule it implements."""

from __future__ import annotations

import itertools
import math
from collections import deque

import numpy as np
import pytest

from tbps_teleop.core import config
from tbps_teleop.core.compiler import is_carray
from tbps_teleop.follower.endpoint import FollowerEndpoint
from tbps_teleop.leader.endpoint import LeaderEndpoint
from tbps_teleop.runtime import process
from tbps_teleop.runtime.auth import TAG, Authenticator
from tbps_teleop.runtime.tick import SEQ
from tbps_teleop.runtime.timesync import BLOCK, WINDOW, OffsetEstimator
from tbps_teleop.runtime.wire import ENERGIES, SIGNALS, Packet, decode

AUTH = Authenticator("s", bytes(range(32)))


def endpoints(cls: type, cfg: config.Config, monkeypatch: pytest.MonkeyPatch) -> tuple[object, object]:
    """Two endpoints of one side with the same run id and send clock."""
    monkeypatch.setattr(process, "new_run", lambda: 1_797_601_153_965_988)
    pair = cls(cfg, AUTH), cls(cfg, AUTH)
    for e in pair:
        clock = itertools.count(1)
        e.clock = lambda c=clock: 10.0 + 1e-3 * next(c) + 1.5e-5  # type: ignore[attr-defined]
    return pair


def packets(sender: object, n: int, rng: np.random.Generator) -> list[tuple[Packet | None, float]]:
    """What a receiver hands the loop over ``n`` ticks: none at first, then the peer's
    packets, each held a few ticks, some without an echo, one restart of the peer (a new
    run, its seq from 0), some arriving too long ago to be fresh."""
    out: list[tuple[Packet | None, float]] = [(None, -math.inf)] * 5
    kind = sender.kind  # type: ignore[attr-defined]
    dof = sender.dof  # type: ignore[attr-defined]
    pkt: Packet | None = None
    arrival = -math.inf
    for k in range(n - 5):
        if k == n // 2:  # the peer restarts
            sender.run += 1  # type: ignore[attr-defined]
            sender.writer.run = sender.run  # type: ignore[attr-defined]
            sender.ints[:] = 0  # type: ignore[attr-defined]
        if pkt is None or rng.random() < 0.7:
            echo = None if rng.random() < 0.2 else (9.99 + 1e-3 * k, float(rng.uniform(0, 2e-3)))
            raw = sender.writer.write_source(sender.seq, 10.0 + 1e-3 * k, echo)  # type: ignore[attr-defined]
            sender.ints[SEQ] += 1  # type: ignore[attr-defined]
            values = rng.normal(size=sender.node.sent.shape)  # type: ignore[attr-defined]
            energies = [j for j, name in enumerate(SIGNALS[kind]) if name in ENERGIES]
            values[energies] = np.abs(values[energies])
            sender.node.sent[:] = values  # type: ignore[attr-defined]
            pkt = decode(raw[TAG:], kind, dof)
            arrival = 10.0 + 1e-3 * k + float(rng.uniform(1e-4, 2e-3))
        late = 0.5 if rng.random() < 0.05 else 0.0  # now much later than the arrival: not fresh
        out.append((pkt, arrival - late))
    return out


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize(
    ("side", "stabilizer"),
    [("leader", "tbps2"), ("leader", "tdpa-cf"), ("leader", "none"), ("follower", "tbps2"), ("follower", "tdpa-eng")],
)
def test_the_compiled_tick_is_the_python_tick(side: str, stabilizer: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """1,500 ticks of each through :func:`packets`; the leader's gizmo spring from tick 700."""
    cfg = config.load_live("demo", [f"stabilizer.name={stabilizer}"])
    leader = side == "leader"
    cls, peer_cls = (LeaderEndpoint, FollowerEndpoint) if leader else (FollowerEndpoint, LeaderEndpoint)
    fast, ref = endpoints(cls, cfg, monkeypatch)
    assert fast._wire is not None  # type: ignore[attr-defined]
    period = 1e-3 if leader else 1.25e-3
    rng = np.random.default_rng(1 if leader else 2)
    fresh_echoes = 0
    for k, (pkt, arrival) in enumerate(packets(peer_cls(cfg, AUTH), 1500, rng)):
        force: tuple[object, ...] = ()
        if leader:
            if k == 700:  # the gizmo's spring instead of the scripted force
                for e in (fast, ref):
                    e.target = (np.array([0.01, -0.02, 0.0]), 300.0)  # type: ignore[attr-defined]
            force = ref._force(k)  # type: ignore[attr-defined]
        now, lateness = 10.0 + period * k, 1e-5 * (k % 7)
        a = fast.tick(k, now, lateness, pkt, arrival)  # type: ignore[attr-defined]
        b = ref.tick_python(k, now, lateness, pkt, arrival, *force)  # type: ignore[attr-defined]
        assert a == b, k
        assert same(fast.row, ref.row) and same(fast.ints, ref.ints), k  # type: ignore[attr-defined]
        assert same(fast.sync.state, ref.sync.state), k  # type: ignore[attr-defined]
        if leader:
            fresh_echoes += math.isfinite(ref.row[ref.columns["rtt"]])  # type: ignore[attr-defined]
    if leader:
        assert fresh_echoes > 1000 and ref.sync.samples > 500  # type: ignore[attr-defined]
    assert np.any(ref.row[ref.columns["f0" if leader else "v3"] :] != 0)  # type: ignore[attr-defined]


def test_only_a_receivers_kind_of_values_goes_to_the_compiled_tick() -> None:
    """A decoded packet's values (float64, C order) go to the compiled call; values of
    another layout, dtype or a read-only buffer (no receiver makes them) do not: the
    Python tick would take them."""
    cfg = config.load_live("demo", ["dof=3"])
    lead = LeaderEndpoint(cfg, AUTH)
    raw = FollowerEndpoint(cfg, AUTH).tick(0, 1.0, 0.0, None, -math.inf)
    pkt = decode(raw[TAG:], "f2l", cfg.dof)
    held = lead.held_args(pkt)
    assert held is not None and held[:4] == (True, pkt.run, 0, pkt.t) and held[4] is pkt.values
    wide = np.zeros((2, 2 * cfg.dof))
    readonly = pkt.values.copy()
    readonly.setflags(write=False)
    for values in (wide[:, ::2], pkt.values.astype(np.float32), readonly, pkt.values.T):
        assert lead.held_args(pkt._replace(values=values)) is None
    assert lead.held_args(None) == (False, 0, 0, 0.0, lead.no_values, False, 0.0, 0.0)


def test_only_float64_c_arrays_may_go_to_a_bound_kernel() -> None:
    """The guard before a bound kernel (the compiled tick's packet values): float64, the
    dimensions asked, C order, aligned, writeable, a plain ndarray."""
    a = np.zeros((4, 3))
    readonly = a.copy()
    readonly.setflags(write=False)
    unaligned = np.frombuffer(bytes(8 * 12 + 1), np.float64, 12, 1).reshape(4, 3)
    subclass = a.view(type("Sub", (np.ndarray,), {}))
    assert is_carray(a, 2) and is_carray(a[1:3], 2)
    for bad in (a[:, ::2], np.asfortranarray(a), a.astype(np.float32), readonly, unaligned, subclass, a[0], [a]):
        assert not is_carray(bad, 2), bad
    assert not is_carray(a, 1) and is_carray(a[0], 1)


class ReferenceEstimator:
    """The clock-offset rule as first written: a deque of block minima."""

    def __init__(self) -> None:
        self.blocks: deque[tuple[float, float]] = deque(maxlen=WINDOW)
        self.best, self.kept = (math.inf, math.nan), (math.inf, math.nan)
        self.n = 0
        self.offset = math.nan

    def add(self, t1: float, t3: float, held: float, t4: float) -> None:
        delay = (t4 - t1) - held
        if not (0.0 <= delay < math.inf and -math.inf < t3 < math.inf):
            return
        if delay < self.best[0]:
            self.best = (delay, ((t3 - held - t1) + (t3 - t4)) / 2)
        self.n += 1
        if self.n >= BLOCK:
            self.blocks.append(self.best)
            self.best, self.n = (math.inf, math.nan), 0
            self.kept = min(self.blocks, key=lambda b: b[0])
        self.offset = (self.best if self.best[0] < self.kept[0] else self.kept)[1]


def test_the_offset_estimate_follows_the_block_minimum_rule() -> None:
    """Equal delays (the oldest block wins), refused samples (negative or NaN delay, an
    infinite stamp), more blocks than the window keeps."""
    rng = np.random.default_rng(4)
    est, ref = OffsetEstimator(), ReferenceEstimator()
    for k in range(2 * BLOCK * (WINDOW + 5)):
        t1 = float(rng.uniform(0, 100))
        d = float(rng.choice([rng.uniform(0, 1e-2), 5e-3, -1e-3, math.nan, rng.uniform(0, 1e-3)]))
        held = float(rng.uniform(0, 1e-3))
        t3 = t1 + 1000.0 + float(rng.choice([0.0, 1e-4, math.inf if k % 97 == 0 else 0.0]))
        est.add(t1, t3, held, t1 + d + held)
        ref.add(t1, t3, held, t1 + d + held)
        assert est.offset == ref.offset or (math.isnan(est.offset) and math.isnan(ref.offset)), k
    assert math.isfinite(est.offset) and est.samples > BLOCK * (WINDOW + 2)  # the ring went round
