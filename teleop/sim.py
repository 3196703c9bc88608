"""Offline multi-rate simulator: leader and follower halves at their own periods,
through a simulated channel, deterministically, for a batch of trials at once.

The simulator calls the very stabilizer halves (:mod:`teleop.stabilizers`) and
device models (:mod:`teleop.models`) that the live processes run. Per trial it:

1. draws each direction's delay/loss realisation from :class:`teleop.channel.LinkParams`
   with a generator seeded by ``(seed, direction)``, so a trial's channel does not
   depend on which batch it runs in;
2. turns it into, for each receiver tick, the index of the freshest message held
   (:func:`teleop.channel.freshest_index`), the same rule a live receiver applies;
   and whether it is fresh (arrived at most ``live.timeout`` s before the tick);
3. steps the leader (every ``ΔT_L``) and follower (every ``ΔT_F``) nodes
   (:class:`teleop.node.LeaderNode`, :class:`teleop.node.FollowerNode`: the very ticks
   the live processes run, safe state, gain ramp, link-up reset and budgets included)
   in time order on an integer-nanosecond clock; at equal times the leader goes first.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from teleop.channel import NEVER, LinkParams, freshest_index
from teleop.config import Config
from teleop.metrics import Accumulator
from teleop.models import Environment
from teleop.node import FOLLOWER_SERIES, LEADER_SERIES, FollowerNode, LeaderNode, is_fresh
from teleop.stabilizers import F2L, L2F

__all__ = ["FOLLOWER_SERIES", "LEADER_SERIES", "METRIC_RECORD", "Schedule", "SimResult", "replay", "simulate"]

#: What :meth:`SimResult.metrics` needs recorded (the Spearman coefficients rank whole series).
METRIC_RECORD = ("leader.f1", "leader.f0", "follower.v2", "follower.v3")
#: Ticks buffered in float64 before reductions run and recordings are stored.
CHUNK = 256


@dataclass
class SimResult:
    """Output of :func:`simulate`.

    Attributes:
        leader_t: Leader tick times, s, shape ``(n_leader,)``.
        follower_t: Follower tick times, s, shape ``(n_follower,)``.
        leader: Recorded leader series (:data:`LEADER_SERIES`), each ``(n_leader, batch, dof)``
            (per-trial scalars such as ``fresh`` repeated over the DoF).
        follower: Recorded follower series (:data:`FOLLOWER_SERIES`), ``(n_follower, batch, dof)``.
        reductions: The metric reductions over every tick (:class:`teleop.metrics.Accumulator`).
        detail: Series kept for the ``detail`` trials only, keyed ``"leader.x0"`` etc.
        configs: The trial configurations.
    """

    leader_t: np.ndarray
    follower_t: np.ndarray
    leader: dict[str, np.ndarray]
    follower: dict[str, np.ndarray]
    reductions: Accumulator
    detail: dict[str, np.ndarray] = field(default_factory=dict)
    configs: list[Config] = field(default_factory=list)

    def metrics(self) -> list[dict[str, float | None]]:
        """Per trial, the metrics of ``teleop sim --json`` (see :class:`teleop.metrics.Accumulator`)."""
        return self.reductions.metrics(self.leader, self.follower)


def _check_batch(configs: Sequence[Config]) -> None:
    c0 = configs[0]
    same = ("dof", "duration")
    for c in configs[1:]:
        for key in same:
            if getattr(c, key) != getattr(c0, key):
                raise ValueError(f"all trials of a batch need the same {key}")
        same_leader = dataclasses.replace(c.leader, force=c0.leader.force) == c0.leader
        if (c.stabilizer != c0.stabilizer or not same_leader or c.follower.period != c0.follower.period
                or (c.live.timeout, c.live.ramp) != (c0.live.timeout, c0.live.ramp)):  # fmt: skip
            raise ValueError(
                "all trials of a batch need the same stabilizer, leader (but for its force), follower period "
                "and live timeout and ramp"
            )


def _max_lag(arrivals: np.ndarray, t_send_ns: np.ndarray) -> int:
    """Longest time (ns) from sending a message to its first delivered copy."""
    first = arrivals.min(axis=1)
    ok = first != NEVER
    return int((first[ok] - t_send_ns[ok]).max()) if ok.any() else 0


class _Inbox:
    """What one receiver gets, precomputed for every tick of a trial batch.

    Attributes:
        take: Per tick, flat ring-buffer rows (``slot·batch + trial``) of the freshest
            message held, shape ``(n_recv, batch)``.
        new: Per tick, which trials hold a newer message than at the previous tick.
        any_new: Per tick, whether any trial does (Python bools, for the event loop).
        all_new: Per tick, whether every trial does.
        held: Per tick, index of the held message (−1: none yet), shape ``(n_recv, batch)``.
        fresh: Per tick, which trials' held message is fresh (:func:`teleop.node.is_fresh`).
        all_fresh: Per tick, whether every trial's is (Python bools).
        have: Per tick, which trials hold a message at all; ``None`` once all do.
        ring: Ring-buffer length, in sender ticks.
    """

    def __init__(self, idx: np.ndarray, fresh: np.ndarray, ring: int) -> None:
        batch = idx.shape[1]
        self.new = np.empty(idx.shape, bool)
        self.new[0] = idx[0] >= 0
        np.greater(idx[1:], idx[:-1], out=self.new[1:])
        self.any_new = self.new.any(axis=1).tolist()
        self.all_new = self.new.all(axis=1).tolist()
        self.take = np.maximum(idx, 0)
        self.take %= ring
        self.take *= batch
        self.take += np.arange(batch, dtype=np.int32)
        self.held = idx
        self.fresh = fresh
        self.all_fresh = fresh.all(axis=1).tolist()
        have = idx >= 0
        all_have = have.all(axis=1).tolist()
        self.have: list[np.ndarray | None] = [None if h else have[k] for k, h in enumerate(all_have)]
        self.ring = ring


def _inbox(
    link: Sequence[LinkParams], seeds: Sequence[int], direction: int, t_send_ns: np.ndarray,
    recv_period_ns: int, n_recv: int, sender_first: bool, send_period_ns: int, timeout: float,
) -> _Inbox:  # fmt: skip
    """Per trial, the freshest message index at each receiver tick and whether it is
    fresh (arrived at most ``timeout`` s before the tick); deterministic links are
    computed once."""
    cache: dict[LinkParams, int] = {}
    cols: list[np.ndarray] = []
    fresh_cols: list[np.ndarray] = []
    t_recv = np.arange(n_recv, dtype=np.int64) * recv_period_ns
    which = np.empty(len(link), np.intp)
    worst = 0
    for b, (lp, seed) in enumerate(zip(link, seeds, strict=True)):
        hit = cache.get(lp) if lp.deterministic else None
        if hit is None:
            arr = lp.arrivals(t_send_ns, np.random.default_rng([seed, direction]))
            hit = len(cols)
            held = freshest_index(arr, recv_period_ns, n_recv, sender_first)
            cols.append(held.astype(np.int32))
            first = arr.min(axis=1)  # arrival of each message's first copy, ns
            since = np.where(held >= 0, (t_recv - first[np.maximum(held, 0)]) * 1e-9, np.inf)
            fresh_cols.append(is_fresh(since, timeout))
            worst = max(worst, _max_lag(arr, t_send_ns))
            if lp.deterministic:
                cache[lp] = hit
        which[b] = hit
    uniq = np.ascontiguousarray(np.stack(cols).T)  # (n_recv, distinct), -1 before the first message
    ufresh = np.ascontiguousarray(np.stack(fresh_cols).T)
    idx, fresh = (uniq, ufresh) if len(cols) == len(link) else (uniq[:, which], ufresh[:, which])
    return _Inbox(idx, fresh, worst // send_period_ns + 3)


class _Recorder:
    """Per-tick series of one side: float64 chunks, reduced and stored every :data:`CHUNK` ticks."""

    def __init__(self, names: Iterable[str], keep: set[str], n: int, shape: tuple[int, int], dtype: type) -> None:
        self.chunks = {name: np.zeros((CHUNK, *shape)) for name in names}
        self.items = list(self.chunks.items())
        # Stored trial-major, (batch, dof, n), so that per-trial analysis (ranking) reads
        # contiguous memory; :meth:`series` gives the documented (n, batch, dof) views.
        self._kept = {name: np.zeros((*shape, n), dtype) for name in self.chunks if name in keep}
        self.done = 0

    def series(self) -> dict[str, np.ndarray]:
        """Recorded series as ``(n, batch, dof)`` views."""
        return {name: arr.transpose(2, 0, 1) for name, arr in self._kept.items()}

    def flush(self, upto: int, reduce: Callable[[dict[str, np.ndarray]], None]) -> None:
        """Store and reduce ticks ``done..upto`` (exclusive) held in the chunks."""
        m = upto - self.done
        if m <= 0:
            return
        view = {name: arr[:m] for name, arr in self.chunks.items()}
        for name, arr in self._kept.items():
            arr[:, :, self.done : upto] = view[name].transpose(1, 2, 0)
        reduce(view)
        self.done = upto


def simulate(
    configs: Sequence[Config],
    record: Iterable[str] | None = None,
    dtype: type = np.float64,
    progress: Callable[[int], None] | None = None,
    detail: Sequence[int] = (),
    detail_record: Iterable[str] = (),
) -> SimResult:
    """Run a batch of trials; one trial per configuration.

    All trials share ``dof``, ``duration``, the stabilizer, the leader configuration
    and the follower period; environment parameters, channels and seeds may differ.

    Args:
        configs: Trial configurations.
        record: Series names to keep: ``"all"``-like ``None`` records everything,
            otherwise names prefixed ``leader.`` or ``follower.`` (e.g. ``"leader.f0"``).
        dtype: Storage type of recorded series (``np.float32`` halves memory).
        progress: Called with the number of events done, now and then.
        detail: Trials (indices into ``configs``) for which ``detail_record`` is also kept.
        detail_record: Series names as for ``record``, kept only for the ``detail``
            trials, in :attr:`SimResult.detail` as ``(n, len(detail), dof)`` float64.

    Returns:
        A :class:`SimResult`.
    """
    configs = list(configs)
    if not configs:
        raise ValueError("simulate needs at least one configuration")
    _check_batch(configs)
    c0 = configs[0]
    dtl_ns, dtf_ns = round(c0.leader.period * 1e9), round(c0.follower.period * 1e9)
    dur_ns = round(c0.duration * 1e9)
    n_l, n_f = dur_ns // dtl_ns, dur_ns // dtf_ns
    tl_ns = np.arange(n_l, dtype=np.int64) * dtl_ns
    tf_ns = np.arange(n_f, dtype=np.int64) * dtf_ns
    seeds = [c.seed for c in configs]

    timeout = c0.live.timeout
    in_f = _inbox([c.channel.l2f for c in configs], seeds, 0, tl_ns, dtf_ns, n_f, True, dtl_ns, timeout)
    in_l = _inbox([c.channel.f2l for c in configs], seeds, 1, tf_ns, dtl_ns, n_l, False, dtf_ns, timeout)
    return _run(configs, in_l, in_f, _event_order(tl_ns, tf_ns), (tl_ns, tf_ns), (n_l, n_f), record, dtype,
                progress, detail, detail_record)  # fmt: skip


def _event_order(tl_ns: np.ndarray, tf_ns: np.ndarray) -> list[int]:
    """Which side ticks at each event (0: leader, 1: follower), in time order of the tick
    times ``tl_ns`` / ``tf_ns`` (ns); at equal times the leader goes first."""
    times = np.concatenate([tl_ns, tf_ns])
    kinds = np.concatenate([np.zeros(len(tl_ns), np.int8), np.ones(len(tf_ns), np.int8)])
    return kinds[np.lexsort((kinds, times))].tolist()


@dataclass(frozen=True)
class Schedule:
    """One side's ticks as they happened: when each ran and which packet it held.

    Attributes:
        wall: Clock at each tick, s, shape ``(n,)``, increasing; the peer's schedule is
            on the same clock.
        held: Sequence number (the sender's tick index) of the packet held at each
            tick, ``(n,)`` int, −1: none yet.
        fresh: Whether the held packet was fresh at each tick, ``(n,)`` bool.
    """

    wall: np.ndarray
    held: np.ndarray
    fresh: np.ndarray

    @classmethod
    def of_recording(cls, rec: dict[str, np.ndarray]) -> Schedule:
        """The schedule of a live recording (:func:`teleop.recording.load`: ``wall``,
        ``rx_seq``, ``fresh``)."""
        return cls(np.asarray(rec["wall"], float), np.asarray(rec["rx_seq"]).astype(np.int64),
                   np.asarray(rec["fresh"]) > 0.5)  # fmt: skip


def replay(
    config: Config, leader: Schedule, follower: Schedule, record: Iterable[str] | None = None,
    dtype: type = np.float64,
) -> SimResult:  # fmt: skip
    """Run one trial on a given message schedule instead of a simulated channel.

    Each side ticks ``len(schedule.wall)`` times, in the order of the two clocks, and at
    its tick ``k`` holds the peer's message ``schedule.held[k]``, fresh or not as
    ``schedule.fresh[k]`` says: what a live pair's recordings show it did. The nodes are
    the ones :func:`simulate` runs, so a live run replayed from its own recordings is
    reproduced to rounding (the remaining difference between a live run and
    :func:`simulate` is the schedule: the loops' lateness and phase, the transport).
    ``rx_age`` is the time since the held message's sender tick on the shared clock.

    Raises:
        ValueError: a schedule is not increasing, holds a message its peer had not sent
            by then (the schedules are not on one clock), or the lengths differ.
    """
    n_l, n_f = len(leader.wall), len(follower.wall)
    for name, s in (("leader", leader), ("follower", follower)):
        if not (len(s.held) == len(s.fresh) == len(s.wall)):
            raise ValueError(f"{name} schedule: wall, held and fresh differ in length")
        if len(s.wall) and not (np.diff(s.wall) > 0).all():
            raise ValueError(f"{name} schedule: wall is not increasing")
    wl_ns = np.round(leader.wall * 1e9).astype(np.int64)
    wf_ns = np.round(follower.wall * 1e9).astype(np.int64)
    inboxes = []
    for name, s, peer_ns, own_ns in (("leader", leader, wf_ns, wl_ns), ("follower", follower, wl_ns, wf_ns)):
        sent = np.searchsorted(peer_ns, own_ns, side="left")  # peer ticks run before each of ours
        if (s.held >= sent).any():
            k = int(np.argmax(s.held >= sent))
            raise ValueError(f"{name} schedule: tick {k} holds message {int(s.held[k])}, "
                             f"but its peer had sent only {int(sent[k])} by then (not one clock)")  # fmt: skip
        lag = int((sent - s.held).max(initial=0))
        inboxes.append(_Inbox(s.held.astype(np.int32)[:, None], s.fresh[:, None], lag + 3))
    return _run([config], inboxes[0], inboxes[1], _event_order(wl_ns, wf_ns), (wl_ns, wf_ns), (n_l, n_f), record,
                dtype, None, (), ())  # fmt: skip


def _run(
    configs: list[Config], in_l: _Inbox, in_f: _Inbox, is_f: list[int], clocks: tuple[np.ndarray, np.ndarray],
    n: tuple[int, int], record: Iterable[str] | None, dtype: type, progress: Callable[[int], None] | None,
    detail: Sequence[int], detail_record: Iterable[str],
) -> SimResult:  # fmt: skip
    """The event loop: ``is_f`` lists the ticks in time order (0: leader, 1: follower);
    ``clocks`` are each side's tick times, ns (for ``rx_age``); ``n`` the tick counts."""
    c0 = configs[0]
    batch, dof = len(configs), c0.dof
    dtl_ns, dtf_ns = round(c0.leader.period * 1e9), round(c0.follower.period * 1e9)
    n_l, n_f = n
    tl_ns = np.arange(n_l, dtype=np.int64) * dtl_ns
    tf_ns = np.arange(n_f, dtype=np.int64) * dtf_ns
    clock_l, clock_f = clocks
    leader = LeaderNode(c0, batch)
    follower = FollowerNode(c0, Environment.stack([c.follower.environment for c in configs]))
    forces = list(dict.fromkeys(c.leader.force for c in configs))
    f_unique = np.stack([f(tl_ns * 1e-9, dof) for f in forces], axis=1)  # (n_l, distinct, dof)
    which_f = np.array([forces.index(c.leader.force) for c in configs])
    f_star = f_unique[:, 0] if len(forces) == 1 else None

    shape = (batch, dof)
    run0 = np.zeros(batch, np.int64)  # offline, each peer runs once
    n_l2f, n_f2l = len(L2F._fields), len(F2L._fields)
    rx_l_arr = np.zeros((batch, n_f2l, dof))
    rx_f_arr = np.zeros((batch, n_l2f, dof))
    buf_l = np.zeros((in_f.ring * batch, n_l2f, dof))
    buf_f = np.zeros((in_l.ring * batch, n_f2l, dof))

    want = set(record) if record is not None else None
    keep_l = {n for n in LEADER_SERIES if want is None or f"leader.{n}" in want}
    keep_f = {n for n in FOLLOWER_SERIES if want is None or f"follower.{n}" in want}
    names_l = [n for n in LEADER_SERIES if n in keep_l or n in Accumulator.LEADER]
    names_f = [n for n in FOLLOWER_SERIES if n in keep_f or n in Accumulator.FOLLOWER]
    rec_l = _Recorder(names_l, keep_l, n_l, shape, dtype)
    rec_f = _Recorder(names_f, keep_f, n_f, shape, dtype)
    sel = np.asarray(detail, dtype=np.intp)
    det_names = set(detail_record) if len(sel) else set()
    unknown = det_names - {f"leader.{n}" for n in LEADER_SERIES} - {f"follower.{n}" for n in FOLLOWER_SERIES}
    if unknown:
        raise ValueError(f"unknown series {sorted(unknown)}")
    det_l = [(n, np.zeros((n_l, len(sel), dof))) for n in LEADER_SERIES if f"leader.{n}" in det_names]
    det_f = [(n, np.zeros((n_f, len(sel), dof))) for n in FOLLOWER_SERIES if f"follower.{n}" in det_names]
    age_l = "rx_age" in names_l or any(n == "rx_age" for n, _ in det_l)
    age_f = "rx_age" in names_f or any(n == "rx_age" for n, _ in det_f)
    acc = Accumulator(batch, dof, n_f, leader.half.has_pc, follower.half.has_pc)

    k_l = k_f = 0
    every = max(1, len(is_f) // 100)
    chl, chf = rec_l.items, rec_f.items
    for i, f_event in enumerate(is_f):
        if not f_event:
            k = k_l
            if in_l.any_new[k]:
                got = buf_f.take(in_l.take[k], axis=0)
                rx_l_arr = got if in_l.all_new[k] else np.where(in_l.new[k][:, None, None], got, rx_l_arr)
                leader.receive(rx_l_arr, run0, in_l.have[k])
            fk = f_star[k] if f_star is not None else f_unique[k][which_f]
            age = _age(in_l.held[k], clock_l[k], clock_f) if age_l else None
            msg, vals = leader.tick(in_l.fresh[k], in_l.all_fresh[k], fk, age)
            base = (k % in_f.ring) * batch
            row = buf_l[base : base + batch]
            for n, x in enumerate(msg):
                row[:, n] = x
            c = k % CHUNK
            for n, arr in chl:
                arr[c] = vals[n]
            for n, arr in det_l:
                arr[k] = vals[n][sel]
            k_l += 1
            if c == CHUNK - 1:
                rec_l.flush(k_l, acc.leader)
        else:
            k = k_f
            if in_f.any_new[k]:
                got = buf_l.take(in_f.take[k], axis=0)
                rx_f_arr = got if in_f.all_new[k] else np.where(in_f.new[k][:, None, None], got, rx_f_arr)
                follower.receive(rx_f_arr, run0, in_f.have[k])
            age = _age(in_f.held[k], clock_f[k], clock_l) if age_f else None
            msg, vals = follower.tick(in_f.fresh[k], in_f.all_fresh[k], age)
            base = (k % in_l.ring) * batch
            row = buf_f[base : base + batch]
            for n, x in enumerate(msg):
                row[:, n] = x
            c = k % CHUNK
            for n, arr in chf:
                arr[c] = vals[n]
            for n, arr in det_f:
                arr[k] = vals[n][sel]
            k_f += 1
            if c == CHUNK - 1:
                rec_f.flush(k_f, acc.follower)
        if progress is not None and i % every == 0:
            progress(i)
    rec_l.flush(k_l, acc.leader)
    rec_f.flush(k_f, acc.follower)
    return SimResult(
        leader_t=tl_ns * 1e-9,
        follower_t=tf_ns * 1e-9,
        leader=rec_l.series(),
        follower=rec_f.series(),
        reductions=acc,
        detail={**{f"leader.{n}": a for n, a in det_l}, **{f"follower.{n}": a for n, a in det_f}},
        configs=configs,
    )


def _age(held: np.ndarray, t_ns: int, sent_ns: np.ndarray) -> np.ndarray:
    """Per trial, time from the held message's sender tick (``sent_ns``, ns, per sender
    tick) to ``t_ns``, s, ``(batch, 1)`` (NaN: none)."""
    return np.where(held >= 0, (t_ns - sent_ns[np.maximum(held, 0)]) * 1e-9, np.nan)[:, None]
