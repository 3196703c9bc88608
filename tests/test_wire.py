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

from tbps_teleop.core import config
from tbps_teleop.core.messages import F2L, L2F
from tbps_teleop.core.node import RX_EIN, RX_ERET, FollowerNode, LeaderNode
from tbps_teleop.runtime.auth import Authenticator
from tbps_teleop.runtime.realtime import Rate, quantiles
from tbps_teleop.runtime.recording import Recorder, load
from tbps_teleop.runtime.wire import (
    ENERGIES,
    MAX_SEQ_JUMP,
    SIGNALS,
    Kind,
    MalformedPacket,
    PacketReader,
    PacketWriter,
    Receiver,
    decode,
    encode,
    encode_body,
    new_run,
)

AUTH = Authenticator("s", bytes(range(32)))


def l2f(v: float = 0.5, e: float = 1.0, dof: int = 2) -> L2F:
    return L2F(*(np.full(dof, x) for x in (v, e, e, e, 0.25)))


def body(seq: int, run: int = 1_000, e: float = 1.0, dof: int = 2) -> bytes:
    return encode_body("l2f", run, seq, 1.0 + seq * 1e-3, 1e-3, l2f(e=e, dof=dof), echo=(0.5, 1e-4))


def pkt(seq: int, run: int = 1_000, e: float = 1.0, dof: int = 2, auth: Authenticator = AUTH) -> bytes:
    return encode(auth, "l2f", run, seq, 1.0 + seq * 1e-3, 1e-3, l2f(e=e, dof=dof), echo=(0.5, 1e-4))


def test_roundtrip() -> None:
    data = pkt(7)
    assert data[16:] == body(7) and AUTH.open("l2f", data) == body(7)
    p = decode(body(7), "l2f", 2)
    assert p.seq == 7 and p.run == 1000 and p.dof == 2 and p.echo == (0.5, 1e-4)
    assert np.array_equal(p.signals.e_hand, [1.0, 1.0]) and np.array_equal(p.signals.x, [0.25, 0.25])
    f = decode(encode_body("f2l", 3, 0, 0.0, 1.25e-3, F2L(np.array([1.0]), np.array([0.0]))), "f2l", 1)
    assert isinstance(f.signals, F2L) and f.signals.f[0] == 1.0 and f.echo is None


def test_tags_bind_key_session_and_direction() -> None:
    data = pkt(1)
    assert AUTH.open("f2l", data) is None  # another direction
    assert Authenticator("t", AUTH.key).open("l2f", data) is None  # another session
    assert Authenticator("s").open("l2f", data) is None  # the public key
    assert AUTH.open("l2f", data[:-1] + bytes([data[-1] ^ 1])) is None  # one bit of the body
    assert AUTH.open("l2f", b"short") is None


def mutate(index: int, value: object) -> bytes:
    obj = msgpack.unpackb(body(1))
    obj[index] = value
    return msgpack.packb(obj)


def flat(values: list[object]) -> bytes:
    return mutate(7, values)


GOOD = [0.5, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.25, 0.25]


@pytest.mark.parametrize(
    ("data", "field"),
    [
        (b"\x00\x01garbage", "payload"),
        (body(1)[:-3], "payload"),
        (msgpack.packb([1, 2, 3]), "payload"),
        (msgpack.packb({"ver": 2}), "payload"),
        (b"x" * 5000, "payload"),
        (mutate(0, 1), "ver"),
        (mutate(1, "f2l"), "kind"),
        (mutate(3, -1), "seq"),
        (mutate(3, "1"), "seq"),
        (mutate(3, True), "seq"),
        (mutate(4, math.nan), "t"),
        (mutate(5, 0.0), "dt"),
        (mutate(6, 3), "dof"),
        (flat([0.1]), "signals"),
        (flat([*GOOD[:-1], math.inf]), "x"),
        (flat([0.1, "a", *GOOD[2:]]), "signals"),
        (flat([0.1, True, *GOOD[2:]]), "signals"),
        (flat([*GOOD[:2], -1.0, *GOOD[3:]]), "e_in"),
        (flat(list(range(60))), "signals"),
        (mutate(8, "x"), "echo_t"),
        (mutate(9, None), "echo_held"),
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


ANY_ITEM = st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(), st.text(max_size=3))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(ANY_ITEM, st.floats(-1.0, 1e6)), max_size=12), st.data())
def test_decoder_refuses_any_signal_array_cleanly(signals: list[object], data: st.DataObject) -> None:
    """A packet whose signal array is anything: accepted exactly when it holds 5 × 2 finite
    numbers with non-negative energies (rows 1-3), and then decoded to those numbers."""
    if data.draw(st.booleans()):  # half the examples: a valid array with one item drawn
        signals = [0.5, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.25, 0.25]
        signals[data.draw(st.integers(0, 9))] = data.draw(st.one_of(ANY_ITEM, st.floats(0.0, 1e6)))
    obj = msgpack.unpackb(body(1))
    obj[7] = signals
    numbers = all(type(x) in (int, float) for x in signals)
    valid = (
        len(signals) == 10
        and numbers
        and all(math.isfinite(x) for x in signals)  # type: ignore[arg-type]
        and min(signals[2:8]) >= 0  # type: ignore[type-var]
    )
    try:
        p = decode(msgpack.packb(obj), "l2f", 2)
    except MalformedPacket:
        assert not valid, signals
    else:
        assert valid, signals
        assert np.array_equal(np.concatenate(p.signals), np.array(signals, dtype=float))


def test_receiver_keeps_the_freshest_and_counts() -> None:
    r = Receiver("l2f", 2, AUTH)
    assert r.offer(pkt(5), 1.0)
    assert not r.offer(pkt(5), 1.01)  # duplicate
    assert not r.offer(pkt(3), 1.02)  # stale
    assert r.offer(pkt(9), 1.03)  # 3 lost in between
    assert not r.offer(AUTH.seal("l2f", b"junk"), 1.04)  # right tag, malformed body
    assert not r.offer(pkt(9 + MAX_SEQ_JUMP + 1), 1.05)  # far-future seq
    assert not r.offer(pkt(10, auth=Authenticator("s")), 1.06)  # forged: the public key
    assert not r.offer(b"junk", 1.07)
    best, arrival = r.latest()
    assert best is not None and best.seq == 9 and arrival == 1.03
    s = r.stats
    assert (s.received, s.accepted, s.duplicate, s.stale, s.lost, s.malformed, s.auth) == (8, 2, 1, 1, 3, 2, 2)


def test_receiver_follows_a_restart_once_the_old_run_is_silent() -> None:
    r = Receiver("l2f", 2, AUTH, timeout=0.1)
    r.offer(pkt(100, run=1000), 0.0)
    assert not r.offer(pkt(0, run=500), 0.05)  # another run while the followed one is alive
    assert r.offer(pkt(0, run=500), 0.2)  # the followed run went silent: the other one is taken
    assert not r.offer(pkt(101, run=1000), 0.25)  # a late packet of the old run
    assert r.stats.restarts == 1 and r.stats.foreign == 2


def test_a_forged_future_run_cannot_lock_the_real_peer_out() -> None:
    r = Receiver("l2f", 2, AUTH, timeout=0.1)
    t = 0.0
    for seq in range(50):  # the real peer
        t += 0.001
        assert r.offer(pkt(seq, run=1000), t)
    assert not r.offer(pkt(0, run=new_run() + 10**13), t + 0.0005)  # far-future run: foreign while the real one runs
    for seq in range(50, 100):
        t += 0.001
        assert r.offer(pkt(seq, run=1000), t)
    assert r.latest()[0].run == 1000  # type: ignore[union-attr]


def test_budgets_first_contact_and_restart() -> None:
    node = FollowerNode(config.from_dict({"dof": 2}))

    def apply(p: bytes) -> np.ndarray:
        pkt = decode(p, "l2f", 2)
        node.receive(np.stack(pkt.signals)[None], np.array([pkt.run]))
        return node.state[:, RX_EIN]  # effective E1in

    assert np.array_equal(apply(body(50, run=1, e=5.0)), [[0.0, 0.0]])  # energy sent before we started is not ours
    assert np.array_equal(apply(body(60, run=1, e=7.0)), [[2.0, 2.0]])
    assert np.array_equal(apply(body(0, run=2, e=0.5)), [[2.5, 2.5]])  # keeps what came before, adds the new run
    assert np.array_equal(apply(body(1, run=2, e=0.2)), [[2.5, 2.5]])  # never decreases


def test_budgets_per_trial_first_contact() -> None:
    """Batched: a trial that holds no message yet keeps no baseline; its first message sets it."""
    node = LeaderNode(config.from_dict({"dof": 1}), batch=2)
    msg = np.array([[[0.0], [3.0]], [[0.0], [9.0]]])  # (trials, fields f and e_ret, dof)
    node.receive(msg, np.zeros(2, np.int64), have=np.array([True, False]))
    assert node.state[0, RX_ERET, 0] == 0.0 and node.run.tolist() == [0, -1]
    msg[:, 1] += 1.0
    node.receive(msg, np.zeros(2, np.int64))
    assert np.array_equal(node.state[:, RX_ERET, 0], [1.0, 0.0])
    msg[:, 1] += 1.0
    node.receive(msg, np.zeros(2, np.int64))
    assert np.array_equal(node.state[:, RX_ERET, 0], [2.0, 1.0])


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
    lat = np.frombuffer(r.stats.lateness)[:15]
    assert s["lateness_p50_s"] == float(np.percentile(lat, 50)) and s["lateness_p99_s"] == float(np.percentile(lat, 99))


def test_loop_quantiles_are_numpys() -> None:
    """The loop statistics' quantiles (one partial sort) are numpy's default quantiles to
    the bit, for rings of every length, ties and zeros included."""
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 5, 100, 4095, 4096, *rng.integers(1, 4097, 40)):
        a = rng.random((2, int(n))) * 1e-3
        a[:, rng.random(int(n)) < 0.5] = 0.0  # a loop on time: most lateness values are 0
        got = quantiles(a, (0.0, 0.5, 0.99, 1.0))
        for q, row in zip((0.0, 0.5, 0.99, 1.0), got, strict=True):
            assert row == np.quantile(a, q, axis=1).tolist(), (n, q)


def test_thread_raiser_raises_each_calling_thread_once_enabled() -> None:
    """Threads that take the GIL beside a real-time loop get SCHED_FIFO once enabled (or
    the refusal is kept); before that, and on other threads, nothing changes."""
    import os
    import threading

    from tbps_teleop.runtime.realtime import ThreadRaiser, request_realtime

    raiser = ThreadRaiser()
    seen: dict[str, int] = {}

    def run(name: str) -> None:
        raiser()
        seen[name] = os.sched_getscheduler(0)

    def in_thread(name: str) -> None:
        t = threading.Thread(target=run, args=(name,))
        t.start()
        t.join()

    in_thread("before")
    raiser.enable(10)
    in_thread("after")
    assert seen["before"] == os.SCHED_OTHER
    if request_realtime(10) is None:  # permitted here (root, CAP_SYS_NICE or rlimit): it took
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # this thread back to normal
        assert seen["after"] == os.SCHED_FIFO and raiser.refused is None
    else:
        assert seen["after"] == os.SCHED_OTHER and raiser.refused
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the caller's own thread untouched


def test_cpu_lists_parse_and_name_what_is_wrong() -> None:
    """``--cpus`` lists: single cores, ranges and commas; anything else, or a core this
    process may not use, is refused naming the flag and the list."""
    import os

    from tbps_teleop.core.config import ConfigError
    from tbps_teleop.runtime.realtime import parse_cpus

    mine = sorted(os.sched_getaffinity(0))
    assert parse_cpus(str(mine[0])) == {mine[0]}
    if mine == list(range(mine[0], mine[-1] + 1)):
        assert parse_cpus(f"{mine[0]}-{mine[-1]}") == set(mine)
    assert parse_cpus(",".join(map(str, mine))) == set(mine)
    for bad in ("", "x", "1-0", "-1", "0,,1", "0-", "1.5"):
        with pytest.raises(ConfigError, match=r"--cpus .*not a list of cores"):
            parse_cpus(bad)
    with pytest.raises(ConfigError, match=r"--cpus '100000': 100000 not among the cores"):
        parse_cpus("100000")


def test_pin_plan_gives_each_pair_two_of_the_last_cores() -> None:
    """``teleop demo --pin``: the leader on one of the last two cores, its follower and
    proxy on the other; a second pair on the two cores before those, or mirrored on the
    same two when there are only two; one core is refused."""
    from tbps_teleop.core.config import ConfigError
    from tbps_teleop.tools.demo import pin_plan

    assert pin_plan(1, {0, 1}) == [("0", "1")]
    assert pin_plan(1, {0, 1, 2, 3}) == [("2", "3")]
    assert pin_plan(2, {0, 1}) == [("0", "1"), ("1", "0")]
    assert pin_plan(2, {0, 1, 2}) == [("1", "2"), ("2", "1")]
    assert pin_plan(2, {0, 1, 2, 3, 5}) == [("3", "5"), ("1", "2")]
    with pytest.raises(ConfigError, match="--pin: needs two cores"):
        pin_plan(1, {3})


READERS: dict[tuple[Kind, int], PacketReader] = {}


def equal_or_same_refusal(data: bytes, kind: Kind, dof: int) -> bool:
    """Whether the compiled reader (called by the dispatcher, and bound as a receiver's
    reader binds it) and the full decoder give the same packet (values to the bit) or
    refuse with the same message."""
    reader = READERS.setdefault((kind, dof), PacketReader(kind, dof))
    out = []
    for read in (lambda b: decode(b, kind, dof), reader.read, lambda b: decode(b, kind, dof, compiled=False)):
        try:
            p = read(data)
        except MalformedPacket as e:
            out.append(("refused", str(e)))
        else:
            out.append((p.kind, p.run, p.seq, p.t, p.dt, p.echo, p.values.shape, p.values.tobytes()))
    return out[0] == out[1] == out[2]


FLOATS = st.one_of(st.floats(), st.floats(0.0, 10.0), st.sampled_from([0.0, -0.0, 5e-324, 1e-310, 1e308, -1e-3]))
INTS = st.one_of(st.integers(0, 300), st.integers(0, 2**64 - 1), st.integers(-(2**63), -1))


def finite(x: float, positive: bool = False) -> float:
    """``x`` made finite (and ≥ 0 when ``positive``; ``-0.0`` stays)."""
    x = x if math.isfinite(x) else 1.0
    return abs(x) if positive and x < 0 else x


@settings(max_examples=400, deadline=None)
@given(
    st.sampled_from(["l2f", "f2l"]),
    st.integers(1, 6),
    INTS,
    INTS,
    FLOATS,
    FLOATS,
    st.data(),
    st.one_of(st.none(), st.tuples(FLOATS, FLOATS)),
    st.booleans(),
    st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=2),
)
def test_the_compiled_reader_is_the_full_decoder(
    kind: Kind,
    dof: int,
    run: int,
    seq: int,
    t: float,
    dt: float,
    data: st.DataObject,
    echo: tuple[float, float] | None,
    valid: bool,
    flips: list[tuple[int, int]],
) -> None:
    """Any packet in the encoder's layout (every size of integer, any float: NaN, ±inf,
    subnormal, −0), half of them made valid and the others with up to two bytes
    overwritten: the compiled reader accepts what the full decoder accepts, to the bit,
    and refuses the rest with its message."""
    names = SIGNALS[kind]
    values = np.array(data.draw(st.lists(FLOATS, min_size=len(names) * dof, max_size=len(names) * dof)))
    values = values.reshape(-1, dof)
    if valid:
        run, seq, t, dt = run % 2**63, seq % 2**63, finite(t), min(abs(finite(dt)), 1.0) or 1e-3
        values = np.array([[finite(x, n in ENERGIES) for x in row] for n, row in zip(names, values, strict=True)])
        echo = None if echo is None else (finite(echo[0]), finite(echo[1]))
    obj = [2, kind, run, seq, t, dt, dof, values.ravel().tolist(), *(echo or (None, None))]
    raw = bytearray(msgpack.packb(obj))
    for i, b in flips if not valid else ():
        if i < len(raw):
            raw[i] = b
    if valid:
        assert decode(bytes(raw), kind, dof).values.tobytes() == values.tobytes()
    for d in (dof, dof % 6 + 1):  # the DoF it was sent with, and another
        assert equal_or_same_refusal(bytes(raw), kind, d)
        assert equal_or_same_refusal(bytes(raw), "f2l" if kind == "l2f" else "l2f", d)


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["l2f", "f2l"]), st.integers(1, 6), INTS, FLOATS, st.data())
def test_a_senders_writer_writes_what_encode_writes(
    kind: Kind, dof: int, seq: int, t: float, data: st.DataObject
) -> None:
    """Tag and body to the byte, with and without an echo; and the packet decodes back."""
    names = SIGNALS[kind]
    values = np.array(data.draw(st.lists(FLOATS, min_size=len(names) * dof, max_size=len(names) * dof)))
    values = values.reshape(-1, dof)
    source = np.zeros_like(values)
    writer = PacketWriter(AUTH, kind, 1_797_601_153_965_988, 1.25e-3, dof, source=source)
    for echo in (None, (t, 1e-4), (-0.0, t)):
        sent = writer.write(seq, t, values, echo)
        assert sent == encode(AUTH, kind, writer.run, seq, t, 1.25e-3, values, echo)
        source[:] = values  # the compiled writer of a sender's own buffer: the same bytes
        if 0 <= seq < 2**63:
            assert writer.write_source(seq, t, echo) == sent
        else:
            with pytest.raises(ValueError, match="seq"):
                writer.write_source(seq, t, echo)
    ok = writer.write(7, 1.0, np.abs(np.nan_to_num(values)), (0.5, 1e-4))
    p = decode(AUTH.open(kind, ok) or b"", kind, dof)
    assert (p.seq, p.t, p.echo) == (7, 1.0, (0.5, 1e-4)) and np.array_equal(p.values, np.abs(np.nan_to_num(values)))


@pytest.mark.parametrize("kind", ["l2f", "f2l"])
def test_the_compiled_writer_writes_each_integer_width_as_msgpack_does(kind: Kind) -> None:
    """``run`` and ``seq`` at every boundary of msgpack's integer widths, an array of 16
    signals or more (6 DoF: array 16), and a source buffer that is not the right one refused."""
    dof = 6
    source = np.random.default_rng(5).normal(size=(len(SIGNALS[kind]), dof))
    edges = [0, 127, 128, 255, 256, 65535, 65536, 2**32 - 1, 2**32, 2**63 - 1]
    for run in edges:
        writer = PacketWriter(AUTH, kind, run, 1e-3, dof, source=source)
        for seq in edges:
            assert writer.write_source(seq, 2.5, (1.0, 2.0)) == writer.write(seq, 2.5, source, (1.0, 2.0))
    with pytest.raises(ValueError, match="write_source"):
        PacketWriter(AUTH, kind, 1, 1e-3, dof).write_source(0, 0.0, None)
    for bad in (source[:, :3], source.T.copy(), source.astype(np.float32), np.asfortranarray(source)):
        with pytest.raises(ValueError, match="source"):
            PacketWriter(AUTH, kind, 1, 1e-3, dof, source=bad)
    with pytest.raises(ValueError, match="run"):
        PacketWriter(AUTH, kind, 2**63, 1e-3, dof, source=source)
