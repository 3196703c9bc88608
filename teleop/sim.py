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
    "v2", "v3", "x2", "x3", "f3", "beta", "v_fc", "e2_out", "e_fc", "e_ret",
    "e_in_rx", "e_hand_rx", "e_lc_rx", "margin", "rx_age",
)  # fmt: skip
#: What the metrics need.
METRIC_SERIES = (("f1", "f0"), ("v2", "v3", "x2", "x3"))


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
        if c.stabilizer != c0.stabilizer or c.leader != c0.leader or c.follower.period != c0.follower.period:
            raise ValueError("all trials of a batch need the same stabilizer, leader and follower period")


def _ring_size(arrivals: list[np.ndarray], t_send_ns: np.ndarray, period_ns: int) -> int:
    """Ticks a sent message must be kept so that every first delivery finds it."""
    worst = 0
    for a in arrivals:
        ok = a[:, 0] != NEVER
        lags = [a[ok, 0] - t_send_ns[ok]]
        ok1 = a[:, 1] != NEVER
        lags.append(a[ok1, 1] - t_send_ns[ok1])
        for lag in lags:
            if lag.size:
                worst = max(worst, int(lag.max()))
    return worst // period_ns + 3


def _link_indices(
    link: Sequence[LinkParams], seeds: Sequence[int], direction: int, t_send_ns: np.ndarray,
    recv_period_ns: int, n_recv: int, sender_first: bool, send_period_ns: int,
) -> tuple[np.ndarray, int]:  # fmt: skip
    arrivals = [
        lp.arrivals(t_send_ns, np.random.default_rng([seed, direction])) for lp, seed in zip(link, seeds, strict=True)
    ]
    idx = np.stack([freshest_index(a, recv_period_ns, n_recv, sender_first) for a in arrivals], axis=1)
    return idx, _ring_size(arrivals, t_send_ns, send_period_ns)


def simulate(
    configs: Sequence[Config],
    record: Iterable[str] | None = None,
    dtype: type = np.float64,
    progress: Callable[[int], None] | None = None,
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

    idx_l2f, ring_l = _link_indices([c.channel.l2f for c in configs], seeds, 0, tl_ns, dtf_ns, n_f, True, dtl_ns)
    idx_f2l, ring_f = _link_indices([c.channel.f2l for c in configs], seeds, 1, tf_ns, dtl_ns, n_l, False, dtf_ns)

    stab = get(c0.stabilizer.name)
    leader, follower = stab.make(dtl, dtf, c0.leader.xi, c0.stabilizer.build_options())
    env = Environment.stack([c.follower.environment for c in configs])
    op_params = c0.leader.operator
    f_star = c0.leader.force(tl_ns * 1e-9, dof)

    shape = (batch, dof)
    ls, fs = leader.init(shape), follower.init(shape)
    op, robot = operator_init(shape), robot_init(shape)
    rx_l, rx_f = F2L(*(np.zeros(shape) for _ in F2L._fields)), L2F(*(np.zeros(shape) for _ in L2F._fields))
    last_l, last_f = np.full(batch, -1), np.full(batch, -1)
    buf_l = np.zeros((ring_l, batch, len(L2F._fields), dof))
    buf_f = np.zeros((ring_f, batch, len(F2L._fields), dof))
    rows = np.arange(batch)

    want = set(record) if record is not None else None
    rec_l = {n: np.zeros((n_l, batch, dof), dtype) for n in LEADER_SERIES if want is None or f"leader.{n}" in want}
    rec_f = {n: np.zeros((n_f, batch, dof), dtype) for n in FOLLOWER_SERIES if want is None or f"follower.{n}" in want}
    min_ml = np.full(batch, np.inf)
    min_mf = np.full(batch, np.inf)
    max_f0 = np.zeros(batch)
    max_v3 = np.zeros(batch)

    times = np.concatenate([tl_ns, tf_ns])
    kinds = np.concatenate([np.zeros(n_l, np.int8), np.ones(n_f, np.int8)])
    order = np.lexsort((kinds, times))
    is_f = kinds[order].astype(bool)
    k_l = k_f = 0
    every = max(1, len(order) // 100)
    for i, f_event in enumerate(is_f):
        if not f_event:
            k = k_l
            j = idx_f2l[k]
            new = j > last_f
            if new.any():
                got = buf_f[j % ring_f, rows]
                rx_l = F2L(*(np.where(new[:, None], got[:, n], old) for n, old in enumerate(rx_l)))
                last_f = np.maximum(last_f, j)
            v0 = op.v
            ls, out = leader.step(ls, v0, rx_l)
            op = operator_step(op_params, op, f_star[k], out.f0, dtl)
            buf_l[k % ring_l] = np.stack(out.msg, axis=1)
            min_ml = np.minimum(min_ml, out.margin.min(axis=1))
            max_f0 = np.maximum(max_f0, np.abs(out.f0).max(axis=1))
            if rec_l:
                vals = {"x0": op.x, "v0": v0, "f_star": f_star[k], "f1": rx_l.f, "f0": out.f0,
                        "alpha": out.alpha, "e1_in": ls.e1_in, "e1_out": ls.e1_out,
                        "e_hand": ls.e_hand, "e_lc": ls.e_lc, "e_ret_rx": rx_l.e_ret,
                        "margin": out.margin}  # fmt: skip
                if "rx_age" in rec_l:
                    age = np.where(last_f >= 0, (tl_ns[k] - last_f * dtf_ns) * 1e-9, np.nan)
                    vals["rx_age"] = age[:, None]
                for n, arr in rec_l.items():
                    arr[k] = vals[n]
            k_l += 1
        else:
            k = k_f
            j = idx_l2f[k]
            new = j > last_l
            if new.any():
                got = buf_l[j % ring_l, rows]
                rx_f = L2F(*(np.where(new[:, None], got[:, n], old) for n, old in enumerate(rx_f)))
                last_l = np.maximum(last_l, j)
            f3 = env.force(robot, dtf)
            fs, out_f = follower.step(fs, f3, rx_f)
            robot = env.step(robot, out_f.v3, dtf)
            buf_f[k % ring_f] = np.stack(out_f.msg, axis=1)
            min_mf = np.minimum(min_mf, out_f.margin.min(axis=1))
            max_v3 = np.maximum(max_v3, np.abs(out_f.v3).max(axis=1))
            if rec_f:
                vals = {"v2": rx_f.v, "v3": out_f.v3, "x2": fs.x2, "x3": fs.x3, "f3": f3,
                        "beta": out_f.beta, "v_fc": out_f.v_fc, "e2_out": fs.e2_out, "e_fc": fs.e_fc,
                        "e_ret": fs.e_ret, "e_in_rx": rx_f.e_in, "e_hand_rx": rx_f.e_hand,
                        "e_lc_rx": rx_f.e_lc, "margin": out_f.margin}  # fmt: skip
                if "rx_age" in rec_f:
                    age = np.where(last_l >= 0, (tf_ns[k] - last_l * dtl_ns) * 1e-9, np.nan)
                    vals["rx_age"] = age[:, None]
                for n, arr in rec_f.items():
                    arr[k] = vals[n]
            k_f += 1
        if progress is not None and i % every == 0:
            progress(i)

    def nan_if_none(m: np.ndarray, has_pc: bool) -> np.ndarray:
        return m if has_pc else np.full(batch, math.nan)

    return SimResult(
        leader_t=tl_ns * 1e-9,
        follower_t=tf_ns * 1e-9,
        leader=rec_l,
        follower=rec_f,
        min_leader_margin=nan_if_none(min_ml, leader.has_pc),
        min_follower_margin=nan_if_none(min_mf, follower.has_pc),
        max_abs_f0=max_f0,
        max_abs_v3=max_v3,
        configs=configs,
    )
