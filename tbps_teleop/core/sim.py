"""Offline multi-rate simulator: leader and follower halves at their own periods,
through a simulated channel, deterministically, for a batch of trials at once.

The simulator calls the very stabilizer halves (:mod:`tbps_teleop.core.stabilizers`) and
device models (:mod:`tbps_teleop.core.models`) that the live processes run. Per trial it:

1. draws each direction's delay/loss realisation from :class:`tbps_teleop.core.channel.LinkParams`
   with a generator seeded by ``(seed, direction)``, so a trial's channel does not
   depend on which batch it runs in;
2. turns it into, for each receiver tick, the index of the freshest message held
   (:func:`tbps_teleop.core.channel.freshest_index`), the same rule a live receiver applies;
   and whether it is fresh (arrived at most ``live.timeout`` s before the tick);
3. steps the leader (every ``ΔT_L``) and follower (every ``ΔT_F``) nodes
   (:class:`tbps_teleop.core.node.LeaderNode`, :class:`tbps_teleop.core.node.FollowerNode`: the very ticks
   the live processes run, safe state, gain ramp, link-up reset and budgets included)
   in time order on an integer-nanosecond clock; at equal times the leader goes first.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from tbps_teleop.core.channel import NEVER, LinkParams, freshest_index
from tbps_teleop.core.compiler import kernel
from tbps_teleop.core.config import Config
from tbps_teleop.core.devices import DEVICE_PRESETS
from tbps_teleop.core.messages import F2L, L2F
from tbps_teleop.core.metrics import (
    RF_DRIFT_SUM,
    RF_FINAL_V3,
    RF_MAX_V3,
    RF_MAX_X3,
    RF_MIN_MARGIN,
    RL_MAX_F0,
    RL_MIN_MARGIN,
    Accumulator,
    fold_follower,
    fold_leader,
)
from tbps_teleop.core.models import Environment, end_stop, env_force, env_step, hand_element
from tbps_teleop.core.node import (
    FOLLOWER_SERIES,
    LEADER_SERIES,
    R_F0,
    R_F1,
    R_FSTAR,
    R_MARGIN_F,
    R_MARGIN_L,
    R_RX_AGE_F,
    R_RX_AGE_L,
    R_TRACKING_ERROR,
    R_V2,
    R_V3,
    R_X0,
    R_X2,
    R_X3,
    R_XR,
    FollowerNode,
    LeaderNode,
    follower_message,
    follower_receive,
    follower_tick,
    is_fresh,
    leader_message,
    leader_receive,
    leader_tick,
)

__all__ = ["FOLLOWER_SERIES", "LEADER_SERIES", "METRIC_RECORD", "Schedule", "SimResult", "replay", "simulate"]

#: What :meth:`SimResult.metrics` needs recorded (the Spearman coefficients rank whole series).
METRIC_RECORD = ("leader.f1", "leader.f0", "follower.v2", "follower.v3")
#: Ticks of each side per segment of the event loop: the detail trials' series are buffered
#: in float64 for this many ticks, and the drift is summed per segment.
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
        reductions: The metric reductions over every tick (:class:`tbps_teleop.core.metrics.Accumulator`).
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
        """Per trial, the metrics of ``teleop sim --json`` (see :class:`tbps_teleop.core.metrics.Accumulator`)."""
        return self.reductions.metrics(self.leader, self.follower)


def _check_batch(configs: Sequence[Config]) -> None:
    c0 = configs[0]
    same = ("dof", "duration")
    for c in configs[1:]:
        for key in same:
            if getattr(c, key) != getattr(c0, key):
                raise ValueError(f"all trials of a batch need the same {key}")
        same_leader = dataclasses.replace(c.leader, force=c0.leader.force) == c0.leader
        if (
            c.stabilizer != c0.stabilizer
            or not same_leader
            or c.follower.period != c0.follower.period
            or (c.live.timeout, c.live.ramp) != (c0.live.timeout, c0.live.ramp)
        ):
            raise ValueError(
                "all trials of a batch need the same stabilizer, leader (but for its force), follower period "
                "and live timeout and ramp"
            )


def _max_lag(arrivals: np.ndarray, t_send_ns: np.ndarray) -> int:
    """Longest time (ns) from sending a message to its first delivered copy."""
    first = arrivals.min(axis=1)
    ok = first != NEVER
    return int((first[ok] - t_send_ns[ok]).max()) if ok.any() else 0


@dataclass(frozen=True)
class _Inbox:
    """What one receiver gets, precomputed for every tick of a trial batch.

    Attributes:
        held: Per distinct channel realisation and tick, index of the held message (−1:
            none yet), ``(distinct, n_recv)`` int32.
        fresh: Likewise, whether the held message is fresh (:func:`tbps_teleop.core.node.is_fresh`).
        of: Per trial, its row of ``held`` and ``fresh`` (trials on one deterministic link
            share a row), ``(batch,)`` int64.
        ring: Ring-buffer length, in sender ticks (no held message is older).
    """

    held: np.ndarray
    fresh: np.ndarray
    of: np.ndarray
    ring: int


@kernel
def _since_first(held: np.ndarray, first: np.ndarray, recv_period_ns: int, out: np.ndarray) -> None:
    """Per receiver tick ``k`` (at ``k·recv_period_ns``, ns), seconds since the held
    message's first copy arrived (``first``, ns); ``inf`` while none is held."""
    for k in range(held.shape[0]):
        h = held[k]
        out[k] = (k * recv_period_ns - first[h]) * 1e-9 if h >= 0 else math.inf


def _inbox(
    link: Sequence[LinkParams],
    seeds: Sequence[int],
    direction: int,
    t_send_ns: np.ndarray,
    recv_period_ns: int,
    n_recv: int,
    sender_first: bool,
    send_period_ns: int,
    timeout: float,
) -> _Inbox:
    """Per trial, the freshest message index at each receiver tick and whether it is
    fresh (arrived at most ``timeout`` s before the tick); deterministic links are
    computed once."""
    cache: dict[LinkParams, int] = {}
    cols: list[np.ndarray] = []
    fresh_cols: list[np.ndarray] = []
    since = np.empty(n_recv)
    which = np.empty(len(link), np.int64)
    worst = 0
    for b, (lp, seed) in enumerate(zip(link, seeds, strict=True)):
        hit = cache.get(lp) if lp.deterministic else None
        if hit is None:
            arr = lp.arrivals(t_send_ns, np.random.default_rng([seed, direction]))
            hit = len(cols)
            held = freshest_index(arr, recv_period_ns, n_recv, sender_first)
            cols.append(held.astype(np.int32))
            _since_first(held, arr.min(axis=1), recv_period_ns, since)  # first copy of each message, ns
            fresh_cols.append(is_fresh(since, timeout))
            worst = max(worst, _max_lag(arr, t_send_ns))
            if lp.deterministic:
                cache[lp] = hit
        which[b] = hit
    return _Inbox(np.stack(cols), np.stack(fresh_cols), which, worst // send_period_ns + 3)


class _Recorder:
    """Per-tick series of one side, as the event loop writes them.

    * Stored series: ``kept`` (``(batch, stored, dof, n)`` of ``dtype``), trial-major so
      that per-trial analysis (ranking) reads contiguous memory; :meth:`series` gives the
      documented ``(n, batch, dof)`` views. ``to_kept`` pairs each stored series' row
      index with its place in ``kept``.
    * The pair of series the Spearman coefficient ranks (``ranked``: leader ``f1, f0``,
      follower ``v2, v3``), when both are stored: ``pair`` (``(batch, 2, dof, n)``),
      which the event loop writes at fixed rows (a stored value through the index pairs
      costs ~3 ns, a fixed one under 1 ns); ``has_pair`` says whether it is in use.
    * Series the detail trials need: ``chunk`` (float64, ``(batch, slots, CHUNK, dof)``),
      copied out every :data:`CHUNK` ticks; ``to_chunk`` likewise. (The metric reductions
      are folded in the event loop itself.)

    Args:
        series: The side's series names, in row order.
        keep: Names stored for every trial.
        need: Names the detail trials need.
        ranked: The side's ranked pair of series names.
    """

    def __init__(
        self,
        series: Sequence[str],
        keep: set[str],
        need: set[str],
        n: int,
        shape: tuple[int, int],
        dtype: type,
        ranked: tuple[str, str],
    ) -> None:
        self.names = [name for name in series if name in need]
        self.has_pair = set(ranked) <= keep
        self.ranked = ranked
        self.pair = np.zeros((shape[0], 2, shape[1], n) if self.has_pair else (1, 2, 1, 1), dtype)
        self.order = [name for name in series if name in keep]
        stored = [name for name in self.order if not (self.has_pair and name in ranked)]
        self.to_chunk = np.array([(series.index(m), j) for j, m in enumerate(self.names)], np.int64).reshape(-1, 2)
        self.to_kept = np.array([(series.index(m), j) for j, m in enumerate(stored)], np.int64).reshape(-1, 2)
        self.chunk = np.zeros((shape[0], max(1, len(self.names)), CHUNK, shape[1]))
        self.kept = np.zeros((shape[0], max(1, len(stored)), shape[1], n if stored else 1), dtype)  # unused if empty
        self.stored = stored
        self.done = 0

    def series(self) -> dict[str, np.ndarray]:
        """Recorded series as ``(n, batch, dof)`` views."""
        out = {name: self.kept[:, j].transpose(2, 0, 1) for j, name in enumerate(self.stored)}
        if self.has_pair:
            out.update({name: self.pair[:, j].transpose(2, 0, 1) for j, name in enumerate(self.ranked)})
        return {name: out[name] for name in self.order}

    def flush(self, upto: int, detail: list[tuple[str, np.ndarray]], sel: np.ndarray) -> None:
        """Copy the detail trials' ticks ``done..upto`` (exclusive) from the chunk."""
        m = upto - self.done
        if m <= 0:
            return
        view = {name: self.chunk[:, j, :m].transpose(1, 0, 2) for j, name in enumerate(self.names)}
        for name, arr in detail:
            arr[self.done : upto] = view[name][:, sel]
        self.done = upto


def _pow2(n: int) -> int:
    """The least power of two ≥ ``n``."""
    return 1 << max(0, n - 1).bit_length()


@kernel
def _record(
    rows: np.ndarray,
    b: int,
    to_chunk: np.ndarray,
    chunk: np.ndarray,
    c: int,
    to_kept: np.ndarray,
    kept: np.ndarray,
    k: int,
) -> None:
    """Copy trial ``b``'s row to its chunk (tick ``c`` of the chunk) and its stored series
    (tick ``k``), as the ``(row index, place)`` pairs say."""
    if rows.shape[2] == 1:  # one DoF, the common case: no inner loops (~10 % of the event loop)
        for i in range(to_chunk.shape[0]):
            chunk[b, to_chunk[i, 1], c, 0] = rows[b, to_chunk[i, 0], 0]
        for i in range(to_kept.shape[0]):
            kept[b, to_kept[i, 1], 0, k] = rows[b, to_kept[i, 0], 0]
        return
    for i in range(to_chunk.shape[0]):
        for d in range(rows.shape[2]):
            chunk[b, to_chunk[i, 1], c, d] = rows[b, to_chunk[i, 0], d]
    for i in range(to_kept.shape[0]):
        for d in range(rows.shape[2]):
            kept[b, to_kept[i, 1], d, k] = rows[b, to_kept[i, 0], d]


@kernel
def _events(
    lp: np.ndarray,
    fp: np.ndarray,
    step_gain: float,
    ls: np.ndarray,
    gain: np.ndarray,
    lrun: np.ndarray,
    fs: np.ndarray,
    fi: np.ndarray,
    hand: np.ndarray,
    hand_p: np.ndarray,
    env_kind: int,
    env_p: np.ndarray,
    yield_tau: float,
    robot: np.ndarray,
    is_f: np.ndarray,
    k_l0: int,
    k_f0: int,
    held_l: np.ndarray,
    fresh_l: np.ndarray,
    of_l: np.ndarray,
    held_f: np.ndarray,
    fresh_f: np.ndarray,
    of_f: np.ndarray,
    last_l: np.ndarray,
    last_f: np.ndarray,
    buf_l: np.ndarray,
    buf_f: np.ndarray,
    f_star: np.ndarray,
    which_f: np.ndarray,
    clock_l: np.ndarray,
    clock_f: np.ndarray,
    to_chunk_l: np.ndarray,
    to_chunk_f: np.ndarray,
    chunk_l: np.ndarray,
    chunk_f: np.ndarray,
    to_kept_l: np.ndarray,
    to_kept_f: np.ndarray,
    kept_l: np.ndarray,
    kept_f: np.ndarray,
    pair_l: np.ndarray,
    pair_f: np.ndarray,
    has_pair_l: bool,
    has_pair_f: bool,
    row_l: np.ndarray,
    row_f: np.ndarray,
    f3: np.ndarray,
    dtl: float,
    dtf: float,
    acc_l: np.ndarray,
    acc_f: np.ndarray,
    abs_err: np.ndarray,
    pc_l: bool,
    pc_f: bool,
) -> None:
    """The event loop over events ``is_f`` (0: a leader tick, 1: a follower tick), for
    every trial: the nodes' compiled ticks (:mod:`tbps_teleop.core.node`) with the simulated hand
    and robot (:mod:`tbps_teleop.core.models`), each side's sent messages in a ring buffer
    (``buf_l``: ``(batch, ring, L2F fields, dof)``), the held message of each tick given
    by ``held_*`` (``(distinct, n)``, index of the sender tick; trial ``b`` reads row
    ``of_*[b]``) and ``fresh_*``, the rows copied to the ``chunk_*`` (``(batch, slots,
    CHUNK, dof)``) and ``kept_*`` (``(batch, stored, dof, n)``) recordings as ``to_*`` (row
    index, place) pairs say, and the ranked pair (leader ``f1, f0``, follower ``v2, v3``)
    to ``pair_*`` (``(batch, 2, dof, n)``) where ``has_pair_*``. The metric reductions
    are folded in as each tick is made (:func:`tbps_teleop.core.metrics.fold_leader`,
    :func:`~tbps_teleop.core.metrics.fold_follower`) into ``acc_*`` and ``abs_err``, as
    :class:`tbps_teleop.core.metrics.Accumulator` folds a chunk, with the drift summed per
    segment."""
    batch, dof = ls.shape[0], ls.shape[2]
    mask_l, mask_f = buf_l.shape[1] - 1, buf_f.shape[1] - 1  # ring lengths are powers of two
    for b in range(batch):  # one trial at a time: its rings and state stay in cache
        k_l, k_f = k_l0, k_f0
        w, il, jf = which_f[b], of_l[b], of_f[b]
        lo_l, hi_l = acc_l[b, RL_MIN_MARGIN], acc_l[b, RL_MAX_F0]
        lo_f, hv, hx, last = acc_f[b, RF_MIN_MARGIN], acc_f[b, RF_MAX_V3], acc_f[b, RF_MAX_X3], acc_f[b, RF_FINAL_V3]
        drift = 0.0
        for e in range(is_f.shape[0]):
            if is_f[e] == 0:
                h = held_l[il, k_l]
                if h > last_l[b]:
                    leader_receive(ls, lrun, b, buf_f, h & mask_f, 0)
                    last_l[b] = h
                leader_tick(lp, step_gain, ls, gain, b, fresh_l[il, k_l], hand, row_l)
                leader_message(ls, hand, b, buf_l, k_l & mask_l)  # the hand as read at this tick
                for d in range(dof):
                    x, v = hand_element(
                        hand_p[0],
                        hand_p[1],
                        hand_p[2],
                        hand[b, 0, d],
                        hand[b, 1, d],
                        f_star[k_l, w, d],
                        row_l[b, R_F0, d],
                        dtl,
                    )
                    x, v = end_stop(x, v, hand_p[3])
                    hand[b, 0, d], hand[b, 1, d] = x, v
                    row_l[b, R_X0, d] = x
                    row_l[b, R_FSTAR, d] = f_star[k_l, w, d]
                    row_l[b, R_RX_AGE_L, d] = (clock_l[k_l] - clock_f[h]) * 1e-9 if h >= 0 else math.nan
                    lo_l, hi_l = fold_leader(lo_l, hi_l, row_l[b, R_MARGIN_L, d], row_l[b, R_F0, d], pc_l)
                    if has_pair_l:
                        pair_l[b, 0, d, k_l], pair_l[b, 1, d, k_l] = row_l[b, R_F1, d], row_l[b, R_F0, d]
                c = k_l - k_l0
                _record(row_l, b, to_chunk_l, chunk_l, c, to_kept_l, kept_l, k_l)
                k_l += 1
            else:
                h = held_f[jf, k_f]
                if h > last_f[b]:
                    follower_receive(fs, fi, b, buf_l, h & mask_l, 0)
                    last_f[b] = h
                for d in range(dof):
                    f3[b, d] = env_force(
                        env_kind,
                        env_p[b, 0],
                        env_p[b, 1],
                        env_p[b, 2],
                        env_p[b, 3],
                        robot[b, 0, d],
                        robot[b, 1, d],
                        robot[b, 2, d],
                        robot[b, 3, d],
                        dtf,
                    )
                follower_tick(fp, fs, fi, b, fresh_f[jf, k_f], f3, row_f)
                follower_message(fs, f3, b, buf_f, k_f & mask_f)
                for d in range(dof):
                    x, v, vp, anchor = env_step(
                        env_kind, yield_tau, robot[b, 0, d], robot[b, 1, d], robot[b, 3, d], row_f[b, R_V3, d], dtf
                    )
                    robot[b, 0, d], robot[b, 1, d], robot[b, 2, d], robot[b, 3, d] = x, v, vp, anchor
                    row_f[b, R_XR, d] = x
                    row_f[b, R_RX_AGE_F, d] = (clock_f[k_f] - clock_l[h]) * 1e-9 if h >= 0 else math.nan
                    lo_f, hv, hx, drift, last = fold_follower(
                        lo_f,
                        hv,
                        hx,
                        drift,
                        last,
                        row_f[b, R_MARGIN_F, d],
                        row_f[b, R_V3, d],
                        row_f[b, R_X2, d],
                        row_f[b, R_X3, d],
                        d == 0,
                        pc_f,
                    )
                    abs_err[b, d, k_f] = abs(row_f[b, R_TRACKING_ERROR, d])
                    if has_pair_f:
                        pair_f[b, 0, d, k_f], pair_f[b, 1, d, k_f] = row_f[b, R_V2, d], row_f[b, R_V3, d]
                c = k_f - k_f0
                _record(row_f, b, to_chunk_f, chunk_f, c, to_kept_f, kept_f, k_f)
                k_f += 1
        acc_l[b, RL_MIN_MARGIN], acc_l[b, RL_MAX_F0] = lo_l, hi_l
        acc_f[b, RF_MIN_MARGIN], acc_f[b, RF_MAX_V3], acc_f[b, RF_MAX_X3], acc_f[b, RF_FINAL_V3] = lo_f, hv, hx, last
        acc_f[b, RF_DRIFT_SUM] += drift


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
    return _run(
        configs,
        in_l,
        in_f,
        _event_order(tl_ns, tf_ns),
        (tl_ns, tf_ns),
        (n_l, n_f),
        record,
        dtype,
        progress,
        detail,
        detail_record,
    )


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
        """The schedule of a live recording (:func:`tbps_teleop.runtime.recording.load`: ``wall``,
        ``rx_seq``, ``fresh``)."""
        return cls(
            np.asarray(rec["wall"], float), np.asarray(rec["rx_seq"]).astype(np.int64), np.asarray(rec["fresh"]) > 0.5
        )


def replay(
    config: Config,
    leader: Schedule,
    follower: Schedule,
    record: Iterable[str] | None = None,
    dtype: type = np.float64,
) -> SimResult:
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
            raise ValueError(
                f"{name} schedule: tick {k} holds message {int(s.held[k])}, "
                f"but its peer had sent only {int(sent[k])} by then (not one clock)"
            )
        lag = int((sent - s.held).max(initial=0))
        inboxes.append(_Inbox(s.held.astype(np.int32)[None, :], s.fresh[None, :], np.zeros(1, np.int64), lag + 3))
    return _run(
        [config],
        inboxes[0],
        inboxes[1],
        _event_order(wl_ns, wf_ns),
        (wl_ns, wf_ns),
        (n_l, n_f),
        record,
        dtype,
        None,
        (),
        (),
    )


def _run(
    configs: list[Config],
    in_l: _Inbox,
    in_f: _Inbox,
    is_f: list[int],
    clocks: tuple[np.ndarray, np.ndarray],
    n: tuple[int, int],
    record: Iterable[str] | None,
    dtype: type,
    progress: Callable[[int], None] | None,
    detail: Sequence[int],
    detail_record: Iterable[str],
) -> SimResult:
    """The event loop: ``is_f`` lists the ticks in time order (0: leader, 1: follower);
    ``clocks`` are each side's tick times, ns (for ``rx_age``); ``n`` the tick counts.
    The compiled loop (:func:`_events`) runs :data:`CHUNK` ticks of each side at a time,
    between which the chunks are reduced and stored."""
    c0 = configs[0]
    if c0.follower.device.kind == "mujoco":
        return _run_nodes(configs, in_l, in_f, is_f, clocks, n, record, dtype)
    batch, dof = len(configs), c0.dof
    dtl_ns, dtf_ns = round(c0.leader.period * 1e9), round(c0.follower.period * 1e9)
    n_l, n_f = n
    tl_ns = np.arange(n_l, dtype=np.int64) * dtl_ns
    tf_ns = np.arange(n_f, dtype=np.int64) * dtf_ns
    clock_l, clock_f = (np.ascontiguousarray(c, np.int64) for c in clocks)
    leader = LeaderNode(c0, batch)
    env = Environment.stack([c.follower.environment for c in configs])
    follower = FollowerNode(c0, env)
    forces = list(dict.fromkeys(c.leader.force for c in configs))
    f_star = [f.at_ticks(0, n_l, c0.leader.period, dof) for f in forces]  # as a live leader evaluates it
    f_unique = np.ascontiguousarray(np.stack(f_star, axis=1))  # (n_l, distinct, dof)
    which_f = np.array([forces.index(c.leader.force) for c in configs], np.int64)
    op = c0.leader.operator
    hand = np.zeros((batch, 2, dof))  # x0, v0
    robot = np.zeros((batch, 4, dof))  # x3, v3, v_prev, anchor
    env_p = np.ascontiguousarray(env.params((batch, 1))[:, :, 0].T)  # (batch, 4)

    shape = (batch, dof)
    buf_l = np.zeros((batch, _pow2(in_f.ring), len(L2F._fields), dof))
    buf_f = np.zeros((batch, _pow2(in_l.ring), len(F2L._fields), dof))

    want = set(record) if record is not None else None
    keep_l = {n for n in LEADER_SERIES if want is None or f"leader.{n}" in want}
    keep_f = {n for n in FOLLOWER_SERIES if want is None or f"follower.{n}" in want}
    sel = np.asarray(detail, dtype=np.intp)
    det_names = set(detail_record) if len(sel) else set()
    unknown = det_names - {f"leader.{n}" for n in LEADER_SERIES} - {f"follower.{n}" for n in FOLLOWER_SERIES}
    if unknown:
        raise ValueError(f"unknown series {sorted(unknown)}")
    det_l = [(n, np.zeros((n_l, len(sel), dof))) for n in LEADER_SERIES if f"leader.{n}" in det_names]
    det_f = [(n, np.zeros((n_f, len(sel), dof))) for n in FOLLOWER_SERIES if f"follower.{n}" in det_names]
    rec_l = _Recorder(LEADER_SERIES, keep_l, {n for n, _ in det_l}, n_l, shape, dtype, ("f1", "f0"))
    rec_f = _Recorder(FOLLOWER_SERIES, keep_f, {n for n, _ in det_f}, n_f, shape, dtype, ("v2", "v3"))
    acc = Accumulator(batch, dof, n_f, leader.half.has_pc, follower.half.has_pc)

    events = np.asarray(is_f, np.int8)
    cum_l = np.cumsum(events == 0)
    cum_f = np.cumsum(events == 1)
    last_l = np.full(batch, -1, np.int64)
    last_f = np.full(batch, -1, np.int64)
    row_l = np.zeros((batch, len(LEADER_SERIES), dof))
    row_f = np.zeros((batch, len(FOLLOWER_SERIES), dof))
    f3 = np.zeros((batch, dof))
    held_l, held_f = (np.ascontiguousarray(i.held, np.int32) for i in (in_l, in_f))  # (distinct, n)
    fresh_l, fresh_f = (np.ascontiguousarray(i.fresh, np.bool_) for i in (in_l, in_f))
    e0 = k_l = k_f = 0
    while e0 < len(events):
        # the segment ends after the CHUNK-th tick of either side
        e1 = min(
            int(np.searchsorted(cum_l, k_l + CHUNK)) + 1, int(np.searchsorted(cum_f, k_f + CHUNK)) + 1, len(events)
        )
        _events(
            leader.half.params,
            follower.half.params,
            leader.step_gain,
            leader.state,
            leader.gain,
            leader.run,
            follower.state,
            follower.ints,
            hand,
            np.array([op.mass, op.damping, op.stiffness, DEVICE_PRESETS[c0.leader.device.preset].reach]),
            env.code,
            env_p,
            float(env.yield_tau),
            robot,
            events[e0:e1],
            k_l,
            k_f,
            held_l,
            fresh_l,
            in_l.of,
            held_f,
            fresh_f,
            in_f.of,
            last_l,
            last_f,
            buf_l,
            buf_f,
            f_unique,
            which_f,
            clock_l,
            clock_f,
            rec_l.to_chunk,
            rec_f.to_chunk,
            rec_l.chunk,
            rec_f.chunk,
            rec_l.to_kept,
            rec_f.to_kept,
            rec_l.kept,
            rec_f.kept,
            rec_l.pair,
            rec_f.pair,
            rec_l.has_pair,
            rec_f.has_pair,
            row_l,
            row_f,
            f3,
            c0.leader.period,
            c0.follower.period,
            acc.leader_acc,
            acc.follower_acc,
            acc.abs_err,
            acc.leader_pc,
            acc.follower_pc,
        )
        k_l, k_f = int(cum_l[e1 - 1]), int(cum_f[e1 - 1])
        rec_l.flush(k_l, det_l, sel)
        rec_f.flush(k_f, det_f, sel)
        e0 = e1
        if progress is not None:
            progress(e0)
    acc.n_f = k_f  # the loop folded every follower tick
    return SimResult(
        leader_t=tl_ns * 1e-9,
        follower_t=tf_ns * 1e-9,
        leader=rec_l.series(),
        follower=rec_f.series(),
        reductions=acc,
        detail={**{f"leader.{n}": a for n, a in det_l}, **{f"follower.{n}": a for n, a in det_f}},
        configs=configs,
    )


def _run_nodes(
    configs: list[Config],
    in_l: _Inbox,
    in_f: _Inbox,
    is_f: list[int],
    clocks: tuple[np.ndarray, np.ndarray],
    n: tuple[int, int],
    record: Iterable[str] | None,
    dtype: type,
) -> SimResult:
    """The event loop of one trial whose devices are not the compiled models (the MuJoCo
    arm): the nodes' own :meth:`~tbps_teleop.core.node.LeaderNode.step` and
    :meth:`~tbps_teleop.core.node.FollowerNode.step`, the very calls a live process makes,
    in the order ``is_f`` gives; arguments as for :func:`_run`."""
    if len(configs) != 1:
        raise ValueError(f"a MuJoCo arm follower runs one trial at a time, not a batch of {len(configs)}")
    c0 = configs[0]
    dof = c0.dof
    n_l, n_f = n
    clock_l, clock_f = (np.asarray(c, np.int64) for c in clocks)
    leader, follower = LeaderNode(c0, 1), FollowerNode(c0)
    f_star = c0.leader.force.at_ticks(0, n_l, c0.leader.period, dof)
    sent_l = np.zeros((n_l, len(L2F._fields), dof))
    sent_f = np.zeros((n_f, len(F2L._fields), dof))
    rows_l = {name: np.zeros((n_l, 1, dof)) for name in LEADER_SERIES}
    rows_f = {name: np.zeros((n_f, 1, dof)) for name in FOLLOWER_SERIES}
    held_l, fresh_l = in_l.held[in_l.of[0]], in_l.fresh[in_l.of[0]]
    held_f, fresh_f = in_f.held[in_f.of[0]], in_f.fresh[in_f.of[0]]
    last_l, last_f, k_l, k_f = -1, -1, 0, 0
    for side in is_f:
        if side == 0:
            h = int(held_l[k_l])
            if h > last_l:
                leader.receive_one(sent_f[h], 0)
                last_l = h
            age = (clock_l[k_l] - clock_f[h]) * 1e-9 if h >= 0 else math.nan
            leader.step(bool(fresh_l[k_l]), f_star, k_l, age)
            sent_l[k_l] = leader.sent
            for j, name in enumerate(LEADER_SERIES):
                rows_l[name][k_l] = leader.rows[:, j]
            k_l += 1
        else:
            h = int(held_f[k_f])
            if h > last_f:
                follower.receive_one(sent_l[h], 0)
                last_f = h
            age = (clock_f[k_f] - clock_l[h]) * 1e-9 if h >= 0 else math.nan
            follower.step(bool(fresh_f[k_f]), age)
            sent_f[k_f] = follower.sent
            for j, name in enumerate(FOLLOWER_SERIES):
                rows_f[name][k_f] = follower.rows[:, j]
            k_f += 1
    acc = Accumulator(1, dof, n_f, leader.half.has_pc, follower.half.has_pc)
    acc.leader(rows_l)
    acc.follower(rows_f)
    want = {*record, *METRIC_RECORD} if record is not None else None
    keep_l = {k: v.astype(dtype) for k, v in rows_l.items() if want is None or f"leader.{k}" in want}
    keep_f = {k: v.astype(dtype) for k, v in rows_f.items() if want is None or f"follower.{k}" in want}
    return SimResult(
        leader_t=np.arange(n_l) * c0.leader.period,
        follower_t=np.arange(n_f) * c0.follower.period,
        leader=keep_l,
        follower=keep_f,
        reductions=acc,
        configs=configs,
    )
