"""Trial metrics: drift, Spearman correlations, bounds and invariant margins.

Conventions for n-DoF trials: per-axis values are averaged over axes for
``drift_mean_m`` and the Spearman coefficients; maxima are taken over axes.
A Spearman coefficient of a constant series is undefined and reported as ``None``.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from teleop.sim import SimResult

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


#: Trials ranked together: small enough that the temporaries stay in cache.
_RANK_BLOCK = 4


def _doubled_ranks(x: np.ndarray) -> np.ndarray:
    """Twice the average ranks (1-based, ties averaged) along axis 1 of a 2-D array.

    The values are ranked as float32: each becomes an order-preserving int32 key
    packed with its index into an int64, so one integer sort gives both order and
    ties. Doubling keeps tied averages integral.
    """
    b, n = x.shape
    i = (x.astype(np.float32) + np.float32(0.0)).view(np.int32)  # + 0 turns −0 into +0
    key = (i ^ ((i >> 31) & np.int32(0x7FFFFFFF))).astype(np.int64)
    key <<= 32
    key |= np.arange(n, dtype=np.int64)
    key.sort(axis=1)
    order = key & np.int64(0xFFFFFFFF)
    key >>= 32
    brk = np.ones((b, n), bool)
    np.not_equal(key[:, 1:], key[:, :-1], out=brk[:, 1:])
    starts = np.flatnonzero(brk)
    sizes = np.diff(starts, append=b * n)
    # Tie group at sorted positions s..s+m−1 (0-based in its row): doubled rank 2s + m + 1.
    val = (2 * (starts % n) + sizes + 1).astype(np.int32)
    out = np.empty((b, n), np.int32)
    np.put_along_axis(out, order, np.repeat(val, sizes).reshape(b, n), axis=1)
    return out


def spearman(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spearman rank correlation along axis 0, for every other index.

    ``a`` and ``b`` have shape ``(n, ...)``; the result has shape ``(...)``. Ties get
    average ranks (as ``scipy.stats.spearmanr``), values are ranked at float32
    precision; constant columns and columns holding NaN give NaN.
    """
    shape = a.shape[1:]
    at = np.ascontiguousarray(a.reshape(a.shape[0], -1).T)
    bt = np.ascontiguousarray(b.reshape(b.shape[0], -1).T)
    out = np.empty(at.shape[0])
    for lo in range(0, at.shape[0], _RANK_BLOCK):
        ra = _doubled_ranks(at[lo : lo + _RANK_BLOCK]).astype(np.float64)
        rb = _doubled_ranks(bt[lo : lo + _RANK_BLOCK]).astype(np.float64)
        ra -= ra.mean(axis=1, keepdims=True)
        rb -= rb.mean(axis=1, keepdims=True)
        num = np.einsum("ij,ij->i", ra, rb)
        den = np.sqrt(np.einsum("ij,ij->i", ra, ra) * np.einsum("ij,ij->i", rb, rb))
        with np.errstate(invalid="ignore", divide="ignore"):
            out[lo : lo + _RANK_BLOCK] = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    bad = np.isnan(at).any(axis=1) | np.isnan(bt).any(axis=1)
    out[bad] = np.nan
    return out.reshape(shape)


def _clean(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def tracking_stats(abs_err: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, 95th percentile and max of the true tracking error per trial, m.

    Args:
        abs_err: ``|e| = |x0,rx − x3|`` per trial, shape ``(batch, n)`` (ticks × axes
            flattened); NaN where the follower held no packet yet (not counted).

    Returns:
        Three arrays of shape ``(batch,)``; NaN for a trial with no packet at all.
    """
    b = abs_err.shape[0]
    mean, p95, mx = (np.full(b, np.nan) for _ in range(3))
    for i in range(b):
        row = abs_err[i]
        v = row[~np.isnan(row)]
        if len(v):
            mean[i] = float(v.mean(dtype=np.float64))
            p95[i] = float(np.percentile(v, 95))
            mx[i] = float(v.max())
    return mean, p95, mx


def trial_metrics(res: SimResult) -> list[dict[str, float | None]]:
    """Per-trial metrics from a simulation that recorded the metric series.

    * ``drift_mean_m``: mean over follower ticks of ``|x2 − x3|``, m (the paper's Δx).
    * ``tracking_error_mean_m`` / ``_p95_m`` / ``_max_m``: the true leader–follower
      error ``|x0,rx − x3|`` over follower ticks and axes (``x0,rx``: the leader
      position carried by the packet in use; ticks before the first packet excluded), m.
    * ``spearman_v``: Spearman(``v2``, ``v3``) over follower ticks.
    * ``spearman_f``: Spearman(``f1``, ``f0``) over leader ticks.
    * ``max_abs_x3_m``: max ``|x3|``, m. ``final_abs_v3_mps``: ``|v3|`` at the end, m/s.
    * ``min_leader_margin_j`` / ``min_follower_margin_j``: min of the stabilizer's own
      invariants (J), ``None`` where that side has no PC.
    * ``max_abs_f0_n`` / ``max_abs_v3_mps``: bounds of rendered force and velocity.
    """
    lf, ff = res.leader, res.follower
    for name, d in (("f1", lf), ("f0", lf), ("v2", ff), ("v3", ff)):
        if name not in d:
            raise ValueError(f"metrics need the recorded series {name!r}")
    drift = res.drift_mean
    with warnings.catch_warnings():  # all-NaN axes (constant series) give NaN, reported as None
        warnings.simplefilter("ignore", RuntimeWarning)
        sv = (
            np.nanmean(spearman(ff["v2"], ff["v3"]), axis=-1) if ff["v2"].shape[0] > 1 else np.full(drift.shape, np.nan)
        )
        sf = (
            np.nanmean(spearman(lf["f1"], lf["f0"]), axis=-1) if lf["f1"].shape[0] > 1 else np.full(drift.shape, np.nan)
        )
    max_x3 = res.max_abs_x3
    final_v3 = res.final_abs_v3
    out = []
    for b in range(drift.shape[0]):
        out.append(
            {
                "drift_mean_m": _clean(drift[b]),
                "tracking_error_mean_m": _clean(res.tracking_error_mean[b]),
                "tracking_error_p95_m": _clean(res.tracking_error_p95[b]),
                "tracking_error_max_m": _clean(res.tracking_error_max[b]),
                "spearman_v": _clean(sv[b]),
                "spearman_f": _clean(sf[b]),
                "max_abs_x3_m": _clean(max_x3[b]),
                "final_abs_v3_mps": _clean(final_v3[b]),
                "min_leader_margin_j": _clean(res.min_leader_margin[b]),
                "min_follower_margin_j": _clean(res.min_follower_margin[b]),
                "max_abs_f0_n": _clean(res.max_abs_f0[b]),
                "max_abs_v3_mps": _clean(res.max_abs_v3[b]),
            }
        )
    return out
