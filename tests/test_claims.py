"""The paper's five claims (``docs/algorithms.md``, "The paper's five claims") on reduced
grids and shorter trials: each asserts the direction and a margin."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import spearmanr, wilcoxon

from tbps_teleop.core import config
from tbps_teleop.core.sim import METRIC_RECORD as RECORD
from tbps_teleop.core.sim import simulate

DELAYS = (0.05, 0.15, 0.3)
RESISTIVE = (0.0, 45.0, 90.0)
ASSISTIVE = (-90.0, -45.0, 0.0)
CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@cache
def grid(name: str, bes: tuple[float, ...], duration: float = 15.0) -> dict[str, np.ndarray]:
    """Metrics over DELAYS × bes, each shaped (len(DELAYS), len(bes))."""
    cfgs = [
        config.from_dict(
            {
                "duration": duration,
                "stabilizer": {"name": name},
                "follower": {"environment": {"damping": be}},
                "channel": {"l2f": {"delay": {"base": d}}, "f2l": {"delay": {"base": d}}},
            }
        )
        for d in DELAYS
        for be in bes
    ]
    rows = simulate(cfgs, record=RECORD).metrics()
    return {
        k: np.array([np.nan if r[k] is None else r[k] for r in rows]).reshape(len(DELAYS), len(bes)) for k in rows[0]
    }


def med(name: str, metric: str, bes: tuple[float, ...] = RESISTIVE) -> float:
    return float(np.median(grid(name, bes)[metric]))


def test_claim1_resistive_drift_tbps2_near_zero_cf_ps_grow_with_delay() -> None:
    tb = grid("tbps2", RESISTIVE)["drift_mean_m"]
    assert np.median(tb) < 0.05
    for other in ("tdpa-cf", "tdpa-ps"):
        d = grid(other, RESISTIVE)["drift_mean_m"]
        assert np.median(tb) < np.median(d) / 3, other
        # Drift grows with delay: at the largest delay several times that at the smallest.
        by_delay = d.mean(axis=1)
        assert by_delay[-1] > 3 * by_delay[0], (other, by_delay)
        rho = spearmanr(np.repeat(DELAYS, len(RESISTIVE)), d.ravel()).statistic
        assert rho > 0.7, (other, rho)
        # Significantly lower (Wilcoxon signed-rank over the paired grid, 5 %).
        assert wilcoxon(tb.ravel(), d.ravel(), alternative="less").pvalue < 0.05, other


def test_claim2_velocity_tracking_tbps2_near_one_and_above_cf_ps() -> None:
    sv = med("tbps2", "spearman_v")
    assert sv > 0.95
    for other in ("tdpa-cf", "tdpa-ps"):
        assert sv > med(other, "spearman_v") + 0.05, other
        tb = grid("tbps2", RESISTIVE)["spearman_v"].ravel()
        assert wilcoxon(tb, grid(other, RESISTIVE)["spearman_v"].ravel(), alternative="greater").pvalue < 0.05


def test_claim3_force_tracking_tbps2_above_ps_eng_rad_and_eng_lowest_of_group1() -> None:
    sf = med("tbps2", "spearman_f")
    for other in ("tdpa-ps", "tdpa-eng", "tdpa-rad"):
        assert sf > med(other, "spearman_f") + 0.05, other
    group1 = {n: med(n, "spearman_f") for n in ("tbps2", "tdpa-cf", "tdpa-ps", "tdpa-eng")}
    assert min(group1, key=group1.__getitem__) == "tdpa-eng", group1


@cache
def impulse(name: str, duration: float = 30.0) -> dict[str, np.ndarray]:
    cfg = config.load(CONFIGS / "assistive-impulse.yaml", [f"stabilizer.name={name}", f"duration={duration}"])
    res = simulate([cfg], record=("follower.x3", "follower.v3"))
    return {"t": res.follower_t, "x3": res.follower["x3"][:, 0, 0], "v3": res.follower["v3"][:, 0, 0]}


@pytest.mark.parametrize("name", ["tdpa-cf", "tdpa-ps", "tdpa-eng"])
def test_claim4_assistive_impulse_channel_family_diverges(name: str) -> None:
    r = impulse(name)
    x = np.abs(r["x3"])
    early = x[r["t"] < 10].max()
    late = x[r["t"] > 20].max()
    assert late > 100.0 and late > 100 * early, (early, late)


def test_claim4_assistive_impulse_tbps2_settles() -> None:
    r = impulse("tbps2")
    assert np.abs(r["x3"]).max() < 1.0
    tail = r["t"] > 20
    assert np.abs(r["v3"][tail]).max() < 0.01
    assert np.abs(r["x3"][tail]).max() < 0.05


def test_claim5_assistive_grid_tbps2_tracks_velocity_drift_small() -> None:
    g = grid("tbps2", ASSISTIVE)
    assert np.nanmin(g["spearman_v"]) > 0.95
    drift = g["drift_mean_m"]
    assert drift.max() < 0.05
    # Largest at the largest delay (with this reading the follower PC rarely acts
    # in assistive trials, so the drift may be zero throughout; see docs/algorithms.md).
    assert drift[-1].max() >= drift[:-1].max()
    assert g["min_leader_margin_j"].min() >= -1e-9 and g["min_follower_margin_j"].min() >= -1e-9
