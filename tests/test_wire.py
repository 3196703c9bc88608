"""Wire format, receiver rule, restart baselines, recordings, the real-time loop."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleop.realtime import Rate
from teleop.recording import Recorder, load
from teleop.stabilizers import F2L, L2F
from teleop.wire import MAX_SEQ_JUMP, Baseline, MalformedPacket, Receiver, decode, encode, new_run


def l2f(v: float = 0.5, e: float = 1.0, dof: int = 2) -> L2F:
    return L2F(*(np.full(dof, x) for x in (v, e, e, e)))


def pkt(seq: int, run: int = 1_000, e: float = 1.0, dof: int = 2) -> bytes:
    return encode("l2f", run, seq, 1.0 + seq * 1e-3, 1e-3, l2f(e=e, dof=dof), echo=(0.5, 1e-4))


def test_roundtrip() -> None:
    p = decode(pkt(7), "l2f", 2)
    assert p.seq == 7 and p.run == 1000 and p.dof == 2 and p.echo == (0.5, 1e-4)
    assert np.array_equal(p.signals.e_hand, [1.0, 1.0])
    f = decode(encode("f2l", 3, 0, 0.0, 1.25e-3, F2L(np.array([1.0]), np.array([0.0]))), "f2l", 1)
    assert isinstance(f.signals, F2L) and f.signals.f[0] == 1.0


def mutate(**changes: object) -> bytes:
    obj = msgpack.unpackb(pkt(1))
    for k, v in changes.items():
        if v is KeyError:
            del obj[k]
        else:
            obj[k] = v
    return msgpack.packb(obj)


@pytest.mark.parametrize(
    ("data", "field"),
    [
        (b"\x00\x01garbage", "payload"),
        (pkt(1)[:-3], "payload"),
        (msgpack.packb([1, 2, 3]), "payload"),
        (b"x" * 5000, "payload"),
        (mutate(ver=2), "ver"),
        (mutate(k="f2l"), "k"),
        (mutate(seq=-1), "seq"),
        (mutate(seq="1"), "seq"),
        (mutate(seq=True), "seq"),
        (mutate(t=math.nan), "t"),
        (mutate(dt=0.0), "dt"),
        (mutate(dof=3), "dof"),
        (mutate(v=[0.1]), "v"),
        (mutate(v=[0.1, math.inf]), "v"),
        (mutate(v=[0.1, "a"]), "v"),
        (mutate(e_in=[-1.0, 0.0]), "e_in"),
        (mutate(e_lc=KeyError), "e_lc"),
        (mutate(v=list(range(60))), "v"),
        (mutate(echo=[1.0]), "echo"),
    ],
)
def test_malformed_packets_are_refused_naming_the_field(data: bytes, field: str) -> None:
    with pytest.raises(MalformedPacket, match=field):
        decode(data, "l2f", 2)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_decoder_never_raises_anything_else(data: bytes) -> None:
    with contextlib.suppress(MalformedPacket):
        decode(data, "l2f", 2)


def test_receiver_keeps_the_freshest_and_counts() -> None:
    r = Receiver("l2f", 2)
    assert r.offer(pkt(5), 1.0)
    assert not r.offer(pkt(5), 1.1)  # duplicate
    assert not r.offer(pkt(3), 1.2)  # stale
    assert r.offer(pkt(9), 1.3)  # 3 lost in between
    assert not r.offer(b"junk", 1.4)
    assert not r.offer(pkt(9 + MAX_SEQ_JUMP + 1), 1.5)  # far-future seq
    best, arrival = r.latest()
    assert best is not None and best.seq == 9 and arrival == 1.3
    s = r.stats
    assert (s.received, s.accepted, s.duplicate, s.stale, s.lost, s.malformed) == (6, 2, 1, 1, 3, 2)


def test_receiver_follows_a_restart_and_ignores_the_old_run() -> None:
    r = Receiver("l2f", 2)
    r.offer(pkt(100, run=1000), 0.0)
    assert r.offer(pkt(0, run=2000), 0.1)  # the peer restarted: seq starts again
    assert not r.offer(pkt(101, run=1000), 0.2)  # a late packet of the old run
    assert r.stats.restarts == 1 and r.stats.stale == 1
    assert not r.offer(pkt(1, run=new_run() + 10**13), 0.3)  # a run from the far future


def test_baseline_first_contact_and_restart() -> None:
    b = Baseline("l2f")
    first = b.apply(decode(pkt(50, run=1, e=5.0), "l2f", 2))
    assert np.array_equal(first.e_in, [0.0, 0.0])  # energy sent before we started is not ours
    later = b.apply(decode(pkt(60, run=1, e=7.0), "l2f", 2))
    assert np.array_equal(later.e_in, [2.0, 2.0])
    restarted = b.apply(decode(pkt(0, run=2, e=0.5), "l2f", 2))
    assert np.array_equal(restarted.e_in, [2.5, 2.5])  # keeps what came before, adds the new run
    assert np.array_equal(restarted.v, [0.5, 0.5])  # signals pass through


def test_recording_roundtrip_and_truncated_tail(tmp_path: Path) -> None:
    p = tmp_path / "r.rec"
    rec = Recorder(p, [("t", 0), ("x", 3)], meta={"role": "leader"}, flush_interval=1e9)
    for i in range(2500):
        rec.append([i, i, 2 * i, 3 * i])
    rec.flush()
    rec.append([9, 9, 9, 9])  # buffered, not flushed: what SIGKILL would lose
    d = load(p)
    assert d["t"].shape == (2500,) and d["x"].shape == (2500, 3) and d["meta"]["role"] == "leader"
    with open(p, "ab") as f:
        f.write(b"\x00" * 12)  # half a row
    assert load(p)["t"].shape == (2500,)
    rec.close()
    rec.close()


def test_not_a_recording(tmp_path: Path) -> None:
    p = tmp_path / "x"
    p.write_bytes(b"hello\n")
    with pytest.raises(ValueError, match="not a tbps-teleop-recording"):
        load(p)


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s


def test_rate_sleeps_to_deadlines_catches_up_and_drops() -> None:
    c = FakeClock()
    r = Rate(0.001, max_catchup=5, clock=c, sleep=c.sleep)
    for _ in range(10):
        assert r.wait() == 0.0
        r.done()
    assert c.t == pytest.approx(0.009)
    c.t += 0.0034  # now 12.4 ms, tick 10 was due at 10 ms: run missed ticks back to back
    lat = [r.wait() for _ in range(4)]
    assert lat == pytest.approx([0.0024, 0.0014, 0.0004, 0.0])
    assert r.stats.skipped == 0 and r.stats.late == 2
    c.t += 0.050  # a long stall (tick 14 due at 14 ms, now 63.0 ms): 5 catch-up ticks kept
    assert r.wait() == pytest.approx(0.005)
    assert r.stats.skipped == 44
    c.t += 0.002  # work that overruns the period
    r.done()
    assert r.stats.overruns == 1
    s = r.stats.summary()
    assert s["ticks"] == 15 and s["lateness_max_s"] == pytest.approx(0.005) and s["skipped"] == 44
