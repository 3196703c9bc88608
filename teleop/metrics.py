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
from scipy.stats import rankdata

if TYPE_CHECKING:
    from teleop.sim import SimResult

#: Metric names in the order ``teleop sim --json`` prints them.
METRICS = (
    "drift_mean_m",
    "spearman_v",
    "spearman_f",
    "max_abs_x3_m",
    "final_abs_v3_mps",
    "min_leader_margin_j",
    "min_follower_margin_j",
    "max_abs_f0_n",
    "max_abs_v3_mps",
)


def spearman(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spearman rank correlation along axis 0, for every other index.

    ``a`` and ``b`` have shape ``(n, ...)``; the result has shape ``(...)``. Ties get
    average ranks (as ``scipy.stats.spearmanr``); constant columns give NaN.
    """
    ra = rankdata(a, axis=0)
    rb = rankdata(b, axis=0)
    ra -= ra.mean(axis=0)
    rb -= rb.mean(axis=0)
    num = (ra * rb).sum(axis=0)
    den = np.sqrt((ra * ra).sum(axis=0) * (rb * rb).sum(axis=0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def _clean(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def trial_metrics(res: SimResult) -> list[dict[str, float | None]]:
    """Per-trial metrics from a simulation that recorded the metric series.

    * ``drift_mean_m``: mean over follower ticks of ``|x2 − x3|``, m.
    * ``spearman_v``: Spearman(``v2``, ``v3``) over follower ticks.
    * ``spearman_f``: Spearman(``f1``, ``f0``) over leader ticks.
    * ``max_abs_x3_m``: max ``|x3|``, m. ``final_abs_v3_mps``: ``|v3|`` at the end, m/s.
    * ``min_leader_margin_j`` / ``min_follower_margin_j``: min of the stabilizer's own
      invariants (J), ``None`` where that side has no PC.
    * ``max_abs_f0_n`` / ``max_abs_v3_mps``: bounds of rendered force and velocity.
    """
    lf, ff = res.leader, res.follower
    for name, d in (("f1", lf), ("f0", lf), ("v2", ff), ("v3", ff), ("x2", ff), ("x3", ff)):
        if name not in d:
            raise ValueError(f"metrics need the recorded series {name!r}")
    drift = np.abs(ff["x2"].astype(float) - ff["x3"]).mean(axis=(0, 2))
    with warnings.catch_warnings():  # all-NaN axes (constant series) give NaN, reported as None
        warnings.simplefilter("ignore", RuntimeWarning)
        sv = (
            np.nanmean(spearman(ff["v2"], ff["v3"]), axis=-1) if ff["v2"].shape[0] > 1 else np.full(drift.shape, np.nan)
        )
        sf = (
            np.nanmean(spearman(lf["f1"], lf["f0"]), axis=-1) if lf["f1"].shape[0] > 1 else np.full(drift.shape, np.nan)
        )
    max_x3 = np.abs(ff["x3"]).max(axis=(0, 2))
    final_v3 = np.abs(ff["v3"][-1]).max(axis=-1)
    out = []
    for b in range(drift.shape[0]):
        out.append(
            {
                "drift_mean_m": _clean(drift[b]),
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
