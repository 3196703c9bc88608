"""Offline multi-rate simulator: leader and follower halves at their own periods,
through a simulated channel, deterministically, for a batch of trials at once.

The simulator calls the very stabilizer halves (:mod:`teleop.stabilizers`) and
device models (:mod:`teleop.models`) that the live processes run. Per trial it:

1. draws each direction's delay/loss realisation from :class:`teleop.channel.LinkParams`
   with a generator seeded by ``(seed, direction)``, so a trial's channel does not
   depend on which batch it runs in;
2. turns it into, for each receiver tick, the index of the freshest message held
   (:func:`teleop.channel.freshest_index`), the same rule a live receiver applies;
3. steps the leader (every ``ΔT_L``) and follower (every ``ΔT_F``) events in time
   order on an integer-nanosecond clock; at equal times the leader goes first.

A leader tick: held follower message + operator velocity ``v0`` →
``LeaderHalf.step`` → operator integrates one ``ΔT_L`` under ``f0`` → message stored.
A follower tick: held leader message + measured ``f3`` → ``FollowerHalf.step`` →
robot applies ``v3`` for one ``ΔT_F`` → message stored.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from teleop import metrics
from teleop.channel import NEVER, LinkParams, freshest_index
from teleop.config import Config
from teleop.models import Environment, operator_init, operator_step, robot_init
from teleop.stabilizers import F2L, L2F, get

#: Per-tick leader series that can be recorded, (n_leader, batch, dof) each.
LEADER_SERIES = (
    "x0", "v0", "f_star", "f1", "f0", "alpha", "e1_in", "e1_out", "e_hand", "e_lc",
    "e_ret_rx", "margin", "rx_age",
)  # fmt: skip
#: Per-tick follower series that can be recorded, (n_follower, batch, dof) each.
FOLLOWER_SERIES = (
    "v2", "v3", "x2", "x3", "x0_rx", "tracking_error", "f3", "beta", "v_fc", "e2_out", "e_fc", "e_ret",
    "e_in_rx", "e_hand_rx", "e_lc_rx", "margin", "rx_age",
)  # fmt: skip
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
        leader: Recorded leader series, each ``(n_leader, batch, dof)``.
        follower: Recorded follower series, each ``(n_follower, batch, dof)``.
        min_leader_margin: Per trial, min over ticks and DoF of the leader invariant, J.
        min_follower_margin: Same for the follower invariant, J.
        max_abs_f0: Per trial, max rendered force magnitude, N.
        max_abs_v3: Per trial, max commanded velocity magnitude, m/s.
        drift_mean: Per trial, mean over follower ticks and DoF of ``|x2 − x3|``, m.
        tracking_error_mean: Per trial, mean of the true error ``|x0,rx − x3|``, m
            (:func:`teleop.metrics.tracking_stats`).
        tracking_error_p95: Its 95th percentile, m.
        tracking_error_max: Its maximum, m.
        max_abs_x3: Per trial, max follower position magnitude, m.
        final_abs_v3: Per trial, max over DoF of ``|v3|`` at the last follower tick, m/s.
        detail: Series kept for the ``detail`` trials only, keyed ``"leader.x0"`` etc.
        configs: The trial configurations.
    """

    leader_t: np.ndarray
    follower_t: np.ndarray
    leader: dict[str, np.ndarray]
    follower: dict[str, np.ndarray]
    min_leader_margin: np.ndarray
    min_follower_margin: np.ndarray
    max_abs_f0: np.ndarray
    max_abs_v3: np.ndarray
    drift_mean: np.ndarray
    tracking_error_mean: np.ndarray
    tracking_error_p95: np.ndarray
    tracking_error_max: np.ndarray
    max_abs_x3: np.ndarray
    final_abs_v3: np.ndarray
    detail: dict[str, np.ndarray] = field(default_factory=dict)
    configs: list[Config] = field(default_factory=list)

    def metrics(self) -> list[dict[str, float | None]]:
        """Per trial, the metrics of ``teleop sim --json`` (see :mod:`teleop.metrics`)."""
        return metrics.trial_metrics(self)


def _check_batch(configs: Sequence[Config]) -> None:
    c0 = configs[0]
    same = ("dof", "duration")
    for c in configs[1:]:
        for key in same:
            if getattr(c, key) != getattr(c0, key):
                raise ValueError(f"all trials of a batch need the same {key}")
        same_leader = dataclasses.replace(c.leader, force=c0.leader.force) == c0.leader
        if c.stabilizer != c0.stabilizer or not same_leader or c.follower.period != c0.follower.period:
            raise ValueError(
                "all trials of a batch need the same stabilizer, leader (but for its force) and follower period"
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
        ring: Ring-buffer length, in sender ticks.
    """

    def __init__(self, idx: np.ndarray, ring: int) -> None:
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
        self.ring = ring


def _inbox(
    link: Sequence[LinkParams], seeds: Sequence[int], direction: int, t_send_ns: np.ndarray,
    recv_period_ns: int, n_recv: int, sender_first: bool, send_period_ns: int,
) -> _Inbox:  # fmt: skip
    """Per trial, the freshest message index at each receiver tick; deterministic links are computed once."""
    cache: dict[LinkParams, int] = {}
    cols: list[np.ndarray] = []
    which = np.empty(len(link), np.intp)
    worst = 0
    for b, (lp, seed) in enumerate(zip(link, seeds, strict=True)):
        hit = cache.get(lp) if lp.deterministic else None
        if hit is None:
            arr = lp.arrivals(t_send_ns, np.random.default_rng([seed, direction]))
            hit = len(cols)
            cols.append(freshest_index(arr, recv_period_ns, n_recv, sender_first).astype(np.int32))
            worst = max(worst, _max_lag(arr, t_send_ns))
            if lp.deterministic:
                cache[lp] = hit
        which[b] = hit
    uniq = np.ascontiguousarray(np.stack(cols).T)  # (n_recv, distinct), -1 before the first message
    idx = uniq if len(cols) == len(link) else uniq[:, which]
    return _Inbox(idx, worst // send_period_ns + 3)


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
    batch, dof = len(configs), c0.dof
    dtl, dtf = c0.leader.period, c0.follower.period
    dtl_ns, dtf_ns = round(dtl * 1e9), round(dtf * 1e9)
    dur_ns = round(c0.duration * 1e9)
    n_l, n_f = dur_ns // dtl_ns, dur_ns // dtf_ns
    tl_ns = np.arange(n_l, dtype=np.int64) * dtl_ns
    tf_ns = np.arange(n_f, dtype=np.int64) * dtf_ns
    seeds = [c.seed for c in configs]

    in_f = _inbox([c.channel.l2f for c in configs], seeds, 0, tl_ns, dtf_ns, n_f, True, dtl_ns)
    in_l = _inbox([c.channel.f2l for c in configs], seeds, 1, tf_ns, dtl_ns, n_l, False, dtf_ns)

    stab = get(c0.stabilizer.name)
    leader, follower = stab.make(dtl, dtf, c0.leader.xi, c0.stabilizer.build_options())
    env = Environment.stack([c.follower.environment for c in configs])
    op_params = c0.leader.operator
    forces = list(dict.fromkeys(c.leader.force for c in configs))
    f_unique = np.stack([f(tl_ns * 1e-9, dof) for f in forces], axis=1)  # (n_l, distinct, dof)
    which_f = np.array([forces.index(c.leader.force) for c in configs])
    f_star = f_unique[:, 0] if len(forces) == 1 else None

    shape = (batch, dof)
    ls, fs = leader.init(shape), follower.init(shape)
    op, robot = operator_init(shape), robot_init(shape)
    n_l2f, n_f2l = len(L2F._fields), len(F2L._fields)
    rx_l_arr = np.zeros((batch, n_f2l, dof))
    rx_f_arr = np.zeros((batch, n_l2f, dof))
    rx_l = F2L(*(rx_l_arr[:, n] for n in range(n_f2l)))
    rx_f = L2F(*(rx_f_arr[:, n] for n in range(n_l2f)))
    buf_l = np.zeros((in_f.ring * batch, n_l2f, dof))
    buf_f = np.zeros((in_l.ring * batch, n_f2l, dof))

    want = set(record) if record is not None else None
    keep_l = {n for n in LEADER_SERIES if want is None or f"leader.{n}" in want}
    keep_f = {n for n in FOLLOWER_SERIES if want is None or f"follower.{n}" in want}
    names_l = [n for n in LEADER_SERIES if n in keep_l or n in ("f0", "margin")]
    names_f = [n for n in FOLLOWER_SERIES if n in keep_f or n in ("v3", "x2", "x3", "tracking_error", "margin")]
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
    min_ml = np.full(batch, np.inf)
    min_mf = np.full(batch, np.inf)
    max_f0 = np.zeros(batch)
    max_v3 = np.zeros(batch)
    drift_sum = np.zeros(batch)
    abs_err = np.zeros((batch, dof, n_f), np.float32)  # |x0,rx − x3|, for the tracking metrics
    first_f = np.zeros(in_f.held.shape, bool)  # follower ticks where the link comes up
    first_f[0] = in_f.held[0] >= 0
    first_f[1:] = (in_f.held[1:] >= 0) & (in_f.held[:-1] < 0)
    any_first_f = first_f.any(axis=1).tolist()
    none_yet = in_f.held < 0
    max_x3 = np.zeros(batch)

    def reduce_l(v: dict[str, np.ndarray]) -> None:
        np.minimum(min_ml, v["margin"].min(axis=(0, 2)), out=min_ml)
        np.maximum(max_f0, np.abs(v["f0"]).max(axis=(0, 2)), out=max_f0)

    def reduce_f(v: dict[str, np.ndarray]) -> None:
        np.minimum(min_mf, v["margin"].min(axis=(0, 2)), out=min_mf)
        np.maximum(max_v3, np.abs(v["v3"]).max(axis=(0, 2)), out=max_v3)
        np.maximum(max_x3, np.abs(v["x3"]).max(axis=(0, 2)), out=max_x3)
        drift_sum[:] += np.abs(v["x2"] - v["x3"]).sum(axis=(0, 2))
        m = len(v["x3"])
        abs_err[:, :, rec_f.done : rec_f.done + m] = np.abs(v["tracking_error"]).transpose(1, 2, 0)

    times = np.concatenate([tl_ns, tf_ns])
    kinds = np.concatenate([np.zeros(n_l, np.int8), np.ones(n_f, np.int8)])
    is_f = kinds[np.lexsort((kinds, times))].tolist()
    k_l = k_f = 0
    every = max(1, len(is_f) // 100)
    chl, chf = rec_l.items, rec_f.items
    for i, f_event in enumerate(is_f):
        if not f_event:
            k = k_l
            if in_l.any_new[k]:
                got = buf_f.take(in_l.take[k], axis=0)
                rx_l_arr = got if in_l.all_new[k] else np.where(in_l.new[k][:, None, None], got, rx_l_arr)
                rx_l = F2L(*(rx_l_arr[:, n] for n in range(n_f2l)))
            v0 = op.v
            ls, out = leader.step(ls, v0, rx_l, op.x)
            fk = f_star[k] if f_star is not None else f_unique[k][which_f]
            op = operator_step(op_params, op, fk, out.f0, dtl)
            base = (k % in_f.ring) * batch
            row = buf_l[base : base + batch]
            for n, x in enumerate(out.msg):
                row[:, n] = x
            c = k % CHUNK
            vals = {"x0": op.x, "v0": v0, "f_star": fk, "f1": rx_l.f, "f0": out.f0, "alpha": out.alpha,
                    "e1_in": ls.e1_in, "e1_out": ls.e1_out, "e_hand": ls.e_hand, "e_lc": ls.e_lc,
                    "e_ret_rx": rx_l.e_ret, "margin": out.margin}  # fmt: skip
            if age_l:
                held = in_l.held[k]
                vals["rx_age"] = np.where(held >= 0, (tl_ns[k] - held.astype(np.int64) * dtf_ns) * 1e-9, np.nan)[
                    :, None
                ]
            for n, arr in chl:
                arr[c] = vals[n]
            for n, arr in det_l:
                arr[k] = vals[n][sel]
            k_l += 1
            if c == CHUNK - 1:
                rec_l.flush(k_l, reduce_l)
        else:
            k = k_f
            if in_f.any_new[k]:
                got = buf_l.take(in_f.take[k], axis=0)
                rx_f_arr = got if in_f.all_new[k] else np.where(in_f.new[k][:, None, None], got, rx_f_arr)
                rx_f = L2F(*(rx_f_arr[:, n] for n in range(n_l2f)))
            if any_first_f[k]:  # the link comes up: the reference starts at the leader's position
                fs = fs._replace(x2=np.where(first_f[k][:, None], rx_f.x, fs.x2))
            x3_pre = fs.x3
            f3 = env.force(robot, dtf)
            fs, out_f = follower.step(fs, f3, rx_f)
            robot = env.step(robot, out_f.v3, dtf)
            base = (k % in_l.ring) * batch
            row = buf_f[base : base + batch]
            for n, x in enumerate(out_f.msg):
                row[:, n] = x
            c = k % CHUNK
            err = rx_f.x - x3_pre
            if none_yet[k].any():
                err = np.where(none_yet[k][:, None], np.nan, err)
            vals = {"v2": rx_f.v, "v3": out_f.v3, "x2": fs.x2, "x3": fs.x3, "x0_rx": rx_f.x,
                    "tracking_error": err, "f3": f3, "beta": out_f.beta,
                    "v_fc": out_f.v_fc, "e2_out": fs.e2_out, "e_fc": fs.e_fc, "e_ret": fs.e_ret,
                    "e_in_rx": rx_f.e_in, "e_hand_rx": rx_f.e_hand, "e_lc_rx": rx_f.e_lc,
                    "margin": out_f.margin}  # fmt: skip
            if age_f:
                held = in_f.held[k]
                vals["rx_age"] = np.where(held >= 0, (tf_ns[k] - held.astype(np.int64) * dtl_ns) * 1e-9, np.nan)[
                    :, None
                ]
            for n, arr in chf:
                arr[c] = vals[n]
            for n, arr in det_f:
                arr[k] = vals[n][sel]
            k_f += 1
            if c == CHUNK - 1:
                rec_f.flush(k_f, reduce_f)
        if progress is not None and i % every == 0:
            progress(i)
    rec_l.flush(k_l, reduce_l)
    rec_f.flush(k_f, reduce_f)
    final_v3 = np.abs(robot.v).max(axis=-1)

    te_mean, te_p95, te_max = metrics.tracking_stats(abs_err.reshape(batch, -1))

    def nan_if_none(m: np.ndarray, has_pc: bool) -> np.ndarray:
        return m if has_pc else np.full(batch, math.nan)

    return SimResult(
        leader_t=tl_ns * 1e-9,
        follower_t=tf_ns * 1e-9,
        leader=rec_l.series(),
        follower=rec_f.series(),
        min_leader_margin=nan_if_none(min_ml, leader.has_pc),
        min_follower_margin=nan_if_none(min_mf, follower.has_pc),
        max_abs_f0=max_f0,
        max_abs_v3=max_v3,
        drift_mean=drift_sum / max(1, n_f * dof),
        tracking_error_mean=te_mean,
        tracking_error_p95=te_p95,
        tracking_error_max=te_max,
        max_abs_x3=max_x3,
        final_abs_v3=final_v3,
        detail={**{f"leader.{n}": a for n, a in det_l}, **{f"follower.{n}": a for n, a in det_f}},
        configs=configs,
    )
