"""Trial metrics: drift, Spearman correlations, bounds and invariant margins.

Conventions for n-DoF trials: per-axis values are averaged over axes for
``drift_mean_m`` and the Spearman coefficients; maxima are taken over axes.
A Spearman coefficient of a constant series is undefined and reported as ``None``.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from tbps_teleop.core.compiler import kernel
from tbps_teleop.core.stabilizers.base import maximum

#: Metric names in the order ``teleop sim --json`` prints them.
METRICS = (
    "drift_mean_m",
    "tracking_error_mean_m",
    "tracking_error_p95_m",
    "tracking_error_max_m",
    "spearman_v",
    "spearman_f",
    "max_abs_x3_m",
    "final_abs_v3_mps",
    "min_leader_margin_j",
    "min_follower_margin_j",
    "max_abs_f0_n",
    "max_abs_v3_mps",
)


@kernel
def _pack(bits: np.ndarray, pos: np.ndarray, m: int, work: np.ndarray, count: np.ndarray) -> None:
    """Pack ``m`` values ``bits[pos[j]]`` (or ``bits[j]`` when ``pos`` is empty) as
    ``key << 32 | index`` into ``work`` (uint64), the key an order-preserving uint32 of
    the float32 bit pattern, and count the three radix digits (11, 11, 10 bits) of
    every key into ``count`` (``(3, 2048)`` int64, zeroed here)."""
    count[:] = 0
    whole = pos.shape[0] == 0
    for j in range(m):
        i = j if whole else pos[j]
        u = bits[i]
        k = ~u if u >> np.uint32(31) else u | np.uint32(0x80000000)
        work[j] = (np.uint64(k) << np.uint64(32)) | np.uint64(i)
        count[0, k & np.uint32(0x7FF)] += 1
        count[1, (k >> np.uint32(11)) & np.uint32(0x7FF)] += 1
        count[2, k >> np.uint32(22)] += 1


@kernel
def _radix(work: np.ndarray, out: np.ndarray, m: int, count: np.ndarray) -> None:
    """Sort the first ``m`` packed values of ``work`` (:func:`_pack`, which counted
    their digits into ``count``) into ``out`` by a stable LSD radix sort on the key:
    three passes, ``work`` reused as scratch; equal keys keep index order, so ``out`` is
    sorted as uint64."""
    for p in range(3):
        total = 0
        for j in range(2048):
            c = count[p, j]
            count[p, j] = total
            total += c
    src, dst = work, out
    for p in range(3):
        sh = np.uint64(32 + 11 * p)
        for i in range(m):
            w = src[i]
            j = (w >> sh) & np.uint64(0x7FF)
            q = count[p, j]
            count[p, j] = q + 1
            dst[q] = w
        src, dst = dst, src  # three passes: work → out → work → out


@kernel
def _tie_ranks(srt: np.ndarray, out: np.ndarray) -> None:
    """Twice the average ranks (1-based, ties averaged) from the sorted packed values
    ``srt`` into ``out`` (int64, by index); doubling keeps tied averages integral."""
    n = srt.shape[0]
    s = 0
    while s < n:  # tie group at sorted positions s..s+m−1 (0-based): doubled rank 2s + m + 1
        key = srt[s] >> np.uint64(32)
        e = s + 1
        while e < n and srt[e] >> np.uint64(32) == key:
            e += 1
        r = 2 * s + (e - s) + 1
        for i in range(s, e):
            out[srt[i] & np.uint64(0xFFFFFFFF)] = r
        s = e


@kernel
def _merge_changed(sa: np.ndarray, changed: np.ndarray, sc: np.ndarray, m: int, out: np.ndarray) -> None:
    """``out``: the sorted packed values of a row that equals the row sorted in ``sa``
    but at the ``m`` indices flagged in ``changed``, whose own packed values are sorted
    in ``sc[:m]`` (one merge: the unchanged values keep their order)."""
    j = o = 0
    for i in range(sa.shape[0]):
        w = sa[i]
        if changed[w & np.uint64(0xFFFFFFFF)]:
            continue
        while j < m and sc[j] < w:
            out[o] = sc[j]
            o += 1
            j += 1
        out[o] = w
        o += 1
    while j < m:
        out[o] = sc[j]
        o += 1
        j += 1


@kernel
def _rounded_float32(col: np.ndarray, f32: np.ndarray) -> bool:
    """``col`` (1-D, any float type and stride) rounded to float32 into ``f32``, ``−0``
    made ``+0``; False if ``col`` holds a NaN (one pass with no early exit, so that it
    vectorises)."""
    nan = False
    for i in range(col.shape[0]):
        x = np.float32(col[i])
        nan |= x != x
        f32[i] = x + np.float32(0.0)  # −0 + 0 = +0 (round to nearest)
    return not nan


@kernel
def _spearman_columns(
    a: np.ndarray,
    b: np.ndarray,
    out: np.ndarray,
    fa: np.ndarray,
    fb: np.ndarray,
    ra: np.ndarray,
    rb: np.ndarray,
    w1: np.ndarray,
    w2: np.ndarray,
    w3: np.ndarray,
    changed: np.ndarray,
    pos: np.ndarray,
    count: np.ndarray,
) -> None:
    """Spearman coefficient of each column pair ``a[:, c]``, ``b[:, c]`` (``(n, m)``,
    any float type and layout) into ``out[c]``: the Pearson correlation of the doubled
    ranks (:func:`_tie_ranks`) of the float32-rounded values, whose sums are exact
    integers (their mean is ``n + 1``); NaN for a constant column or one holding NaN.

    Where ``b`` equals ``a`` but at an eighth of the ticks or fewer (a stabilizer that
    seldom acts: ``v3 = v2``, ``f0 = f1`` elsewhere), ``b``'s sorted order is ``a``'s
    merged with its changed values sorted alone; the ranks are the same as a full sort
    gives. Where ``b`` equals ``a`` everywhere, the coefficient is 1 (NaN if constant)
    without ranking: the formula gives ``saa / sqrt(saa · saa)``, exactly 1 in binary
    floating point. The other arguments are scratch of length ``n`` (``fa``, ``fb``:
    float32; ``changed``: bool; ``pos``: int64; ``w*``: uint64; ``ra``, ``rb``: int64).
    """
    n = a.shape[0]
    ba, bb = fa.view(np.uint32), fb.view(np.uint32)
    whole = pos[:0]
    for c in range(a.shape[1]):
        if not (_rounded_float32(a[:, c], fa) and _rounded_float32(b[:, c], fb)):
            out[c] = math.nan
            continue
        m = 0
        constant = True
        for i in range(n):  # the ticks where b differs from a, in order
            d = ba[i] != bb[i]
            changed[i] = d
            pos[m] = i
            m += d
            constant &= ba[i] == ba[0]
        if m == 0:  # equal ranks: num = saa = sbb, and sqrt(saa · saa) is saa exactly (binary floats)
            out[c] = math.nan if constant else 1.0
            continue
        _pack(ba, whole, n, w1, count)
        _radix(w1, w2, n, count)
        _tie_ranks(w2, ra)
        if 8 * m <= n:  # the merge beats a full sort up to ~15 % changed (docs/benchmarks.md)
            _pack(bb, pos, m, w1, count)
            _radix(w1, w3, m, count)
            _merge_changed(w2, changed, w3, m, w1)
            _tie_ranks(w1, rb)
        else:
            _pack(bb, whole, n, w1, count)
            _radix(w1, w3, n, count)
            _tie_ranks(w3, rb)
        num = saa = sbb = 0
        for i in range(n):
            x = ra[i] - (n + 1)
            y = rb[i] - (n + 1)
            num += x * y
            saa += x * x
            sbb += y * y
        den = math.sqrt(float(saa) * float(sbb))
        out[c] = num / den if den > 0 else math.nan


def spearman(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spearman rank correlation along axis 0, for every other index.

    ``a`` and ``b`` have shape ``(n, ...)``; the result has shape ``(...)``. Ties get
    average ranks (as ``scipy.stats.spearmanr``), values are ranked at float32
    precision; constant columns and columns holding NaN give NaN. The columns are read
    where they are (a view of ``a`` when its layout allows), with scratch of ``O(n)``.
    """
    shape = a.shape[1:]
    n = a.shape[0]
    a2, b2 = a.reshape(n, -1), b.reshape(n, -1)
    out = np.full(a2.shape[1], np.nan)
    if n:
        u64 = [np.empty(n, np.uint64) for _ in range(3)]
        scratch = (
            np.empty(n, np.float32),
            np.empty(n, np.float32),
            np.empty(n, np.int64),
            np.empty(n, np.int64),
            *u64,
            np.empty(n, np.bool_),
            np.empty(n, np.int64),
            np.empty((3, 2048), np.int64),
        )
        _spearman_columns(a2, b2, out, *scratch)
    return out.reshape(shape)


def _clean(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


@kernel
def _valid(row: np.ndarray, out: np.ndarray) -> int:
    """Copy the non-NaN values of ``row`` into ``out`` in order; their count."""
    m = 0
    for x in row:
        out[m] = x
        m += x == x
    return m


@kernel
def _select(v: np.ndarray, k: int) -> float:
    """The ``k``-th smallest value (0-based) of ``v`` (no NaN), which is partly reordered
    in place (quickselect, Hoare partition about the median of three)."""
    lo, hi = 0, v.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) // 2
        a, b, c = v[lo], v[mid], v[hi]
        p = max(min(a, b), min(max(a, b), c))
        i, j = lo, hi
        while i <= j:
            while v[i] < p:
                i += 1
            while v[j] > p:
                j -= 1
            if i <= j:
                v[i], v[j] = v[j], v[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return v[k]


@kernel
def _order_pair(v: np.ndarray, k: int) -> tuple[float, float, float]:
    """The ``k``-th and ``k+1``-th smallest values of ``v`` (no NaN; the last index
    repeats at the end) and its maximum; ``v`` is reordered."""
    lo = _select(v, k)
    n = v.shape[0]
    hi = lo if k + 1 >= n else v[k + 1]
    top = lo
    for i in range(k + 1, n):  # after the selection, everything past k is ≥ v[k]
        hi = min(hi, v[i])
        top = max(top, v[i])
    return lo, hi, top


def tracking_stats(abs_err: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, 95th percentile and max of the true tracking error per trial, m.

    The mean is numpy's (float64 accumulation) and the percentile numpy's ``linear``
    method (``np.percentile(v, 95)``), bit for bit, with the order statistics found by a
    compiled selection.

    Args:
        abs_err: ``|e| = |x0,rx − x3|`` per trial, shape ``(batch, n)`` (ticks × axes
            flattened), float32; NaN where the follower held no packet yet (not counted).

    Returns:
        Three arrays of shape ``(batch,)``; NaN for a trial with no packet at all.
    """
    b = abs_err.shape[0]
    mean, p95, mx = (np.full(b, np.nan) for _ in range(3))
    scratch = np.empty(abs_err.shape[1], abs_err.dtype)
    for i in range(b):
        m = _valid(abs_err[i], scratch)
        if m:
            v = scratch[:m]
            mean[i] = float(v.mean(dtype=np.float64))
            vi = (m - 1) * 0.95  # numpy's linear method: virtual index, its floor and weight
            k = math.floor(vi)
            t = vi - k
            lo, hi, top = _order_pair(v, k)
            a, c = v.dtype.type(lo), v.dtype.type(hi)
            d = c - a
            p95[i] = float(c - d * v.dtype.type(1 - t) if t >= 0.5 else a + d * v.dtype.type(t))
            mx[i] = float(top)
    return mean, p95, mx


#: Per-trial leader reductions (columns of :attr:`Accumulator.leader_acc`): the running
#: minimum of the margin (J) and maximum of ``|f0|`` (N).
LEADER_REDUCTIONS = ("min_margin", "max_abs_f0")
#: Per-trial follower reductions (:attr:`Accumulator.follower_acc`): minimum margin (J),
#: maximum ``|v3|`` (m/s) and ``|x3|`` (m), ``Σ|x2 − x3|`` over ticks and axes (m) and
#: ``|v3|`` at the last tick (m/s, max over axes).
FOLLOWER_REDUCTIONS = ("min_margin", "max_abs_v3", "max_abs_x3", "drift_sum", "final_abs_v3")
RL_MIN_MARGIN, RL_MAX_F0 = range(len(LEADER_REDUCTIONS))
RF_MIN_MARGIN, RF_MAX_V3, RF_MAX_X3, RF_DRIFT_SUM, RF_FINAL_V3 = range(len(FOLLOWER_REDUCTIONS))


@kernel
def fold_leader(lo: float, hi: float, margin: float, f0: float, pc: bool) -> tuple[float, float]:
    """One leader tick and axis folded into the running minimum ``lo`` of the margin (J;
    with a PC only, NaN skipped) and maximum ``hi`` of ``|f0|`` (N; NaN propagates:
    unbounded)."""
    if pc and margin < lo:
        lo = margin
    return lo, maximum(hi, abs(f0))


@kernel
def fold_follower(
    lo: float,
    hv: float,
    hx: float,
    drift: float,
    last: float,
    margin: float,
    v3: float,
    x2: float,
    x3: float,
    first_axis: bool,
    pc: bool,
) -> tuple[float, float, float, float, float]:
    """One follower tick and axis folded into the running minimum margin (J, as
    :func:`fold_leader`), maxima of ``|v3|`` and ``|x3|``, the sum of ``|x2 − x3|`` and
    ``last``, this tick's ``|v3|`` (m/s, max over axes: restarted at ``first_axis``)."""
    if pc and margin < lo:
        lo = margin
    last = abs(v3) if first_axis else maximum(last, abs(v3))
    return lo, maximum(hv, abs(v3)), maximum(hx, abs(x3)), drift + abs(x2 - x3), last


@kernel
def _reduce_leader(margin: np.ndarray, f0: np.ndarray, pc: bool, acc: np.ndarray) -> None:
    """Fold leader ticks ``(ticks, batch, dof)`` into ``acc`` (``(batch,``
    :data:`LEADER_REDUCTIONS` ``)``), tick by tick (:func:`fold_leader`)."""
    for b in range(f0.shape[1]):
        lo, hi = acc[b, RL_MIN_MARGIN], acc[b, RL_MAX_F0]
        for t in range(f0.shape[0]):
            for d in range(f0.shape[2]):
                lo, hi = fold_leader(lo, hi, margin[t, b, d], f0[t, b, d], pc)
        acc[b, RL_MIN_MARGIN], acc[b, RL_MAX_F0] = lo, hi


@kernel
def _reduce_follower(
    margin: np.ndarray,
    v3: np.ndarray,
    x2: np.ndarray,
    x3: np.ndarray,
    err: np.ndarray,
    pc: bool,
    acc: np.ndarray,
    abs_err: np.ndarray,
    n_done: int,
) -> None:
    """Fold follower ticks ``(ticks, batch, dof)`` into ``acc`` (``(batch,``
    :data:`FOLLOWER_REDUCTIONS` ``)``, :func:`fold_follower`) and ``|err|`` into ``abs_err``
    (``(batch, dof, n)``, from tick ``n_done`` on). The drift is summed per chunk, then
    added to the trial's total."""
    n, dof = v3.shape[0], v3.shape[2]
    for b in range(v3.shape[1]):
        lo, hv, hx, drift, last = acc[b, RF_MIN_MARGIN], acc[b, RF_MAX_V3], acc[b, RF_MAX_X3], 0.0, acc[b, RF_FINAL_V3]
        for t in range(n):
            for d in range(dof):
                lo, hv, hx, drift, last = fold_follower(
                    lo, hv, hx, drift, last, margin[t, b, d], v3[t, b, d], x2[t, b, d], x3[t, b, d], d == 0, pc
                )
                abs_err[b, d, n_done + t] = abs(err[t, b, d])
        acc[b, RF_MIN_MARGIN], acc[b, RF_MAX_V3], acc[b, RF_MAX_X3], acc[b, RF_FINAL_V3] = lo, hv, hx, last
        acc[b, RF_DRIFT_SUM] += drift


class Accumulator:
    """Per-trial metric reductions, fed chunk by chunk (a live run's recordings,
    :func:`recording_metrics`) or folded tick by tick in the simulator's event loop, by
    the same kernels (:func:`fold_leader`, :func:`fold_follower`): one definition of every
    metric.

    * ``drift_mean_m``: mean over follower ticks of ``|x2 − x3|``, m (the paper's Δx).
    * ``tracking_error_mean_m`` / ``_p95_m`` / ``_max_m``: the true leader–follower
      error ``|x0,rx − x3|`` over follower ticks and axes (``x0,rx``: the leader
      position carried by the message in use; ticks before the first one excluded), m.
    * ``spearman_v``: Spearman(``v2``, ``v3``) over follower ticks.
    * ``spearman_f``: Spearman(``f1``, ``f0``) over leader ticks.
    * ``max_abs_x3_m``: max ``|x3|``, m. ``final_abs_v3_mps``: ``|v3|`` at the last
      follower tick, m/s.
    * ``min_leader_margin_j`` / ``min_follower_margin_j``: min of the stabilizer's own
      invariants (J; NaN ticks skipped), ``None`` where that side has no PC.
    * ``max_abs_f0_n`` / ``max_abs_v3_mps``: bounds of rendered force and velocity.

    Chunks are dicts of ``(ticks, batch, dof)`` arrays keyed by series name.

    Args:
        batch: Number of trials.
        dof: Degrees of freedom.
        n_follower: Follower ticks in all (the tracking error is kept for percentiles).
        leader_pc: Whether the leader half has a PC (else its margin is ``None``).
        follower_pc: Likewise for the follower.

    Attributes:
        leader_acc: ``(batch,`` :data:`LEADER_REDUCTIONS` ``)``, folded by :func:`fold_leader`.
        follower_acc: ``(batch,`` :data:`FOLLOWER_REDUCTIONS` ``)``, by :func:`fold_follower`.
        abs_err: ``|x0,rx − x3|`` per trial, axis and follower tick, m (float32; NaN
            before the first packet), for the percentiles.
        n_f: Follower ticks folded so far.
    """

    def __init__(self, batch: int, dof: int, n_follower: int, leader_pc: bool = True, follower_pc: bool = True) -> None:
        self.leader_pc, self.follower_pc = leader_pc, follower_pc
        self.leader_acc = np.zeros((batch, len(LEADER_REDUCTIONS)))
        self.leader_acc[:, RL_MIN_MARGIN] = np.inf
        self.follower_acc = np.zeros((batch, len(FOLLOWER_REDUCTIONS)))
        self.follower_acc[:, RF_MIN_MARGIN] = np.inf
        self.follower_acc[:, RF_FINAL_V3] = np.nan
        self.abs_err = np.full((batch, dof, n_follower), np.nan, np.float32)
        self.n_f = 0

    def leader(self, v: dict[str, np.ndarray]) -> None:
        """Reduce a chunk of leader ticks (``margin``, ``f0``)."""
        if len(v["f0"]) == 0:
            return
        _reduce_leader(v["margin"], v["f0"], self.leader_pc, self.leader_acc)

    def follower(self, v: dict[str, np.ndarray]) -> None:
        """Reduce a chunk of follower ticks (``margin``, ``v3``, ``x2``, ``x3``, ``tracking_error``)."""
        m = len(v["x3"])
        if m == 0:
            return
        _reduce_follower(
            v["margin"],
            v["v3"],
            v["x2"],
            v["x3"],
            v["tracking_error"],
            self.follower_pc,
            self.follower_acc,
            self.abs_err,
            self.n_f,
        )
        self.n_f += m

    def metrics(self, leader: dict[str, np.ndarray], follower: dict[str, np.ndarray]) -> list[dict[str, float | None]]:
        """Per-trial metrics (:data:`METRICS` order); ``leader`` holds the recorded
        ``f1`` and ``f0``, ``follower`` ``v2`` and ``v3``, each ``(ticks, batch, dof)``."""
        for name, d in (("f1", leader), ("f0", leader), ("v2", follower), ("v3", follower)):
            if name not in d:
                raise ValueError(f"metrics need the recorded series {name!r}")
        batch = self.leader_acc.shape[0]
        nan = np.full(batch, np.nan)
        with warnings.catch_warnings():  # all-NaN axes (constant series) give NaN, reported as None
            warnings.simplefilter("ignore", RuntimeWarning)
            sv = np.nanmean(spearman(follower["v2"], follower["v3"]), axis=-1) if len(follower["v2"]) > 1 else nan
            sf = np.nanmean(spearman(leader["f1"], leader["f0"]), axis=-1) if len(leader["f1"]) > 1 else nan
        n = self.n_f
        la, fa = self.leader_acc, self.follower_acc
        drift = fa[:, RF_DRIFT_SUM] / max(1, n * self.abs_err.shape[1])
        te_mean, te_p95, te_max = tracking_stats(self.abs_err[:, :, :n].reshape(batch, -1))
        min_ml = la[:, RL_MIN_MARGIN] if self.leader_pc else nan
        min_mf = fa[:, RF_MIN_MARGIN] if self.follower_pc else nan
        cols = (
            drift,
            te_mean,
            te_p95,
            te_max,
            sv,
            sf,
            fa[:, RF_MAX_X3],
            fa[:, RF_FINAL_V3],
            min_ml,
            min_mf,
            la[:, RL_MAX_F0],
            fa[:, RF_MAX_V3],
        )
        return [{name: _clean(col[b]) for name, col in zip(METRICS, cols, strict=True)} for b in range(batch)]


def recording_metrics(leader: dict[str, np.ndarray], follower: dict[str, np.ndarray]) -> dict[str, float | None]:
    """The metrics of one live run from its leader and follower recordings
    (:func:`tbps_teleop.runtime.recording.load`): the same :class:`Accumulator` as the simulator."""

    def trial(r: dict[str, np.ndarray], name: str) -> np.ndarray:
        a = np.asarray(r[name], dtype=float)
        return a.reshape(len(a), 1, -1)  # (ticks, 1 trial, dof)

    dof = trial(follower, "x3").shape[-1]
    acc = Accumulator(1, dof, len(follower["x3"]))
    lv = {n: trial(leader, n) for n in ("margin", "f0", "f1")}
    fv = {n: trial(follower, n) for n in ("margin", "v3", "x2", "x3", "v2")}
    nan = np.full_like(fv["x3"], np.nan)  # recordings of protocol version 1 have no tracking error
    fv["tracking_error"] = trial(follower, "tracking_error") if "tracking_error" in follower else nan
    acc.leader(lv)
    acc.follower(fv)
    return acc.metrics(lv, fv)[0]


#: Contact begins when the measured force along the wall's axis exceeds this, N …
CONTACT_ON_N = 0.5
#: … and is lost when it falls below this (a hysteresis against sensor noise), N.
CONTACT_OFF_N = 0.1
#: Window of the moving average the force oscillation is measured about, s.
OSCILLATION_WINDOW_S = 0.05
#: A loss of contact counts as a bounce when the tool stays off the surface this long, s.
BOUNCE_S = 0.01


def device_limits(
    f0: np.ndarray, v0: np.ndarray, dt: float, continuous_force: float, max_velocity: float
) -> dict[str, float]:
    """How one run used its leader device's ratings (``HapticDevice``): the rendered force
    ``f0`` (N) and the handle velocity ``v0`` (m/s), ``(ticks, dof)`` or ``(ticks, 1, dof)``,
    one tick every ``dt`` s; the worst axis of each.

    Returns:
        ``rms_f0_n``: RMS of the rendered force over the run (N), to hold against the
        continuous rating; ``time_above_continuous_force_s``: time with ``|f0|`` above
        ``continuous_force`` (s); ``time_above_max_velocity_s``: time with ``|v0|`` above
        ``max_velocity`` (s). A device is not clamped at either rating (the peak force and
        the workspace are: :class:`~tbps_teleop.core.devices.HapticDevice`); these say
        how far a script or a stabilizer asks beyond them.
    """
    f = np.abs(np.asarray(f0, float).reshape(len(f0), -1))
    v = np.abs(np.asarray(v0, float).reshape(len(v0), -1))
    return {
        "rms_f0_n": float(np.sqrt((f**2).mean(axis=0)).max()) if len(f) else 0.0,
        "time_above_continuous_force_s": float((f > continuous_force).sum(axis=0).max() * dt) if len(f) else 0.0,
        "time_above_max_velocity_s": float((v > max_velocity).sum(axis=0).max() * dt) if len(v) else 0.0,
    }


def contact_metrics(leader: dict[str, np.ndarray], follower: dict[str, np.ndarray], axis: int = 0) -> dict[str, Any]:
    """Contact quality of one run on its wall axis ``axis``, from the leader and follower
    recordings (live, :func:`tbps_teleop.runtime.recording.load`, or a simulation's
    series with ``wall`` set to each side's tick times).

    A *press* is a span in which the operator pushes towards the wall: the scripted
    exogenous force ``f*`` above half its largest value (the leader's ``f_star``, taken to
    the follower's ticks on the shared clock ``wall``). Contact is ``f3 > CONTACT_ON_N``,
    until ``f3 < CONTACT_OFF_N``. Per press, from its first contact to its end:

    * ``peak_force_n``: the largest measured force ``f3`` (N);
    * ``mean_force_n``: the mean ``f3`` (N);
    * ``contact_losses``: how often contact was lost for at least :data:`BOUNCE_S` s while
      the operator still pushed (bounces off the wall; shorter losses are chatter, which
      ``oscillation_n`` measures);
    * ``in_contact``: fraction of the ticks in contact;
    * ``oscillation_n``: RMS of ``f3`` about its :data:`OSCILLATION_WINDOW_S` s moving
      average (N): chatter and bouncing, not the press's slow rise and fall.

    Returns:
        ``presses`` (the list above, each with its ``start_s`` / ``end_s`` on the
        follower's clock from its first tick, and ``touched``), and over the touched
        presses: ``touched``, ``peak_contact_force_n`` (max), ``contact_losses`` (sum),
        ``mean_contact_force_n``, ``contact_oscillation_n`` and ``in_contact`` (means);
        ``None`` where no press touched.
    """
    tf = np.asarray(follower["wall"], float)
    f3 = np.asarray(follower["f3"], float).reshape(len(tf), -1)[:, axis]
    tl = np.asarray(leader["wall"], float)
    fs = np.asarray(leader["f_star"], float).reshape(len(tl), -1)[:, axis]
    push = np.interp(tf, tl, fs, left=0.0, right=0.0) > 0.5 * max(float(fs.max(initial=0.0)), 1e-12)
    contact = np.zeros(len(f3), bool)
    on = False
    for i, f in enumerate(f3):  # hysteresis
        on = f > CONTACT_ON_N if not on else f >= CONTACT_OFF_N
        contact[i] = on
    dt = float(np.median(np.diff(tf))) if len(tf) > 1 else 1.0
    width = max(1, round(OSCILLATION_WINDOW_S / dt))
    smooth = np.convolve(f3, np.ones(width) / width, mode="same")
    edges = np.flatnonzero(np.diff(np.concatenate([[0], push.astype(np.int8), [0]])))
    presses = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        row: dict[str, Any] = {"start_s": float(tf[a] - tf[0]), "end_s": float(tf[b - 1] - tf[0])}
        hit = np.flatnonzero(contact[a:b])
        row["touched"] = bool(hit.size)
        if hit.size:
            s = slice(a + int(hit[0]), b)
            c = contact[s]
            row |= {
                "peak_force_n": float(f3[s].max()),
                "mean_force_n": float(f3[s].mean()),
                "contact_losses": _bounces(c, max(1, round(BOUNCE_S / dt))),
                "in_contact": float(c.mean()),
                "oscillation_n": float(np.sqrt(np.mean((f3[s] - smooth[s]) ** 2))),
            }
        presses.append(row)
    touched = [p for p in presses if p["touched"]]

    def over(key: str, how: Any) -> float | int | None:
        return how([p[key] for p in touched]) if touched else None

    return {
        "presses": presses,
        "touched": len(touched),
        "peak_contact_force_n": over("peak_force_n", max),
        "contact_losses": over("contact_losses", sum),
        "mean_contact_force_n": over("mean_force_n", lambda v: float(np.mean(v))),
        "contact_oscillation_n": over("oscillation_n", lambda v: float(np.mean(v))),
        "in_contact": over("in_contact", lambda v: float(np.mean(v))),
    }


def _bounces(contact: np.ndarray, ticks: int) -> int:
    """Losses of contact (``True`` → ``False``) that last at least ``ticks`` ticks (a loss
    still running at the end counts if it has lasted that long)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[1], contact.astype(np.int8), [1]])))  # off spans
    starts, ends = edges[::2], edges[1::2]
    return int(np.count_nonzero((ends - starts) >= ticks))
