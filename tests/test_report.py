"""Statistics and claim evaluation of :mod:`tbps_teleop.studies.report` on synthetic tables, and
the integer-key Spearman of :mod:`tbps_teleop.core.metrics` against scipy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from tbps_teleop.core import config
from tbps_teleop.core.metrics import spearman, tracking_stats
from tbps_teleop.core.sim import METRIC_RECORD, simulate
from tbps_teleop.studies import report

DELAYS = np.linspace(0.0, 0.3, 4)
BES = np.linspace(0.0, 90.0, 4)
NAMES = ("tbps2", "tdpa", "tdpa-cf", "tdpa-ps", "tdpa-eng", "tdpa-rad")


def paper_like(tb_drift: float = 0.0, cf_slope: float = 5.0) -> report.Table:
    """A resistive table shaped like the paper's result (TBPS² best)."""
    rng = np.random.default_rng(1)
    grow = DELAYS[:, None] * np.ones((1, len(BES)))

    def noisy(x: np.ndarray) -> np.ndarray:
        return x + rng.normal(0, 1e-3, x.shape)

    sf = {"tbps2": 0.99, "tdpa": 0.8, "tdpa-cf": 0.8, "tdpa-ps": 0.8, "tdpa-eng": 0.6, "tdpa-rad": 0.7}
    values = {}
    for s in NAMES:
        drift = tb_drift * np.ones_like(grow) if s == "tbps2" else cf_slope * grow + (2.0 if cf_slope < 0 else 0.01)
        values[s] = {
            "drift_mean_m": noisy(drift),
            "spearman_v": noisy(np.full_like(grow, 0.99 if s == "tbps2" else 0.85)),
            "spearman_f": noisy(np.full_like(grow, sf[s])),
            "max_abs_x3_m": np.ones_like(grow),
        }
    return report.Table(DELAYS, {"resistive": BES}, {"resistive": values})


def by_number(t: report.Table) -> dict[int, report.Claim]:
    return {c.number: c for c in report.claims(t)}


def test_paper_like_table_confirms_claims_1_to_3_and_the_rest_are_not_evaluated() -> None:
    c = by_number(paper_like())
    assert [c[i].status for i in (1, 2, 3)] == ["holds"] * 3
    assert c[4].status == "not evaluated" and "impulse" in c[4].evidence
    assert c[5].status == "not evaluated" and "assistive" in c[5].evidence


def test_claims_fail_when_the_data_says_otherwise() -> None:
    c = by_number(paper_like(tb_drift=0.3))  # TBPS² drifts: not ≈ 0 and not lower than CF everywhere
    assert c[1].status in ("partly holds", "does not hold") and "✗ TBPS² drift ≈ 0" in c[1].evidence
    c = by_number(paper_like(cf_slope=-5.0))  # CF drift falls with delay
    assert c[1].status == "partly holds" and "✗ tdpa-cf drift grows" in c[1].evidence
    t = paper_like()
    t.values["resistive"]["tdpa-eng"]["spearman_f"] += 0.5  # Eng no longer lowest, and above TBPS²
    assert by_number(t)[3].status == "partly holds"


def test_missing_stabilizers_make_a_claim_not_evaluated() -> None:
    t = paper_like()
    del t.values["resistive"]["tdpa-ps"]
    c = by_number(t)
    assert c[1].status == c[2].status == c[3].status == "not evaluated"
    assert "tdpa-ps" in c[1].evidence


def test_statistics_match_scipy_and_handle_degenerate_input() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=40), rng.normal(0.5, 1, size=40)
    b[3] = np.nan
    ok = np.isfinite(b)
    p, n = report.wilcoxon_p(a, b)  # type: ignore[misc]
    assert p == pytest.approx(stats.wilcoxon(a[ok], b[ok]).pvalue) and n == 39
    assert report.wilcoxon_p(a, a) is None  # no pair differs
    assert report.lilliefors(np.ones(10)) is None  # no spread
    assert report.summary(np.array([np.nan, np.inf])).n == 0
    assert [report.stars(x) for x in (1e-4, 5e-3, 0.02, 0.2, None)] == ["***", "**", "*", "ns", "n/a"]


def test_lilliefors_is_calibrated_where_a_plain_ks_on_z_scores_is_not() -> None:
    """Under H0 (normal data, parameters estimated) the Lilliefors p is uniform: about 5 %
    of samples fall below 0.05; the plain KS test on z-scored data gives far fewer."""
    rng = np.random.default_rng(7)
    p_lf, p_ks = [], []
    for _ in range(400):
        v = rng.normal(3.0, 2.0, size=30)
        r = report.lilliefors(v)
        assert r is not None
        p_lf.append(r[1])
        p_ks.append(stats.kstest((v - v.mean()) / v.std(ddof=1), "norm").pvalue)
    assert 0.025 < np.mean(np.array(p_lf) < 0.05) < 0.085
    assert np.mean(np.array(p_ks) < 0.05) < 0.01  # the test it replaces almost never rejects
    skewed = rng.exponential(size=60)
    assert report.lilliefors(skewed)[1] < 0.01  # type: ignore[index]


def test_holm_matches_its_definition_and_keeps_untested_entries() -> None:
    adj = report.holm({"a": 0.01, "b": 0.04, "c": 0.03, "none": None})
    assert adj == pytest.approx({"a": 0.03, "b": 0.06, "c": 0.06, "none": None})
    assert report.holm({}) == {}
    rng = np.random.default_rng(0)
    raw = dict(enumerate(rng.uniform(size=25)))
    out = report.holm(raw)
    order = sorted(raw, key=raw.__getitem__)
    assert all(out[k] >= raw[k] for k in raw) and all(out[k] <= 1 for k in raw)
    assert [out[k] for k in order] == sorted(out[k] for k in order)  # monotone in the raw p


@settings(max_examples=80, deadline=None)
@given(
    st.integers(2, 300),
    st.integers(1, 9),
    st.integers(0, 2**32 - 1),
    st.sampled_from([0, 2, 5]),
    st.sampled_from([0.0, 0.01, 0.1, 0.13, 1.0]),
)
def test_spearman_equals_scipy_with_ties_signed_zeros_nan_and_constants(
    n: int, cols: int, seed: int, dec: int, changed: float
) -> None:
    rng = np.random.default_rng(seed)
    a = np.round(rng.normal(size=(n, cols)), dec).astype(np.float32)  # dec = 0: heavy ties
    b = np.round(a + rng.normal(scale=0.5, size=(n, cols)), dec).astype(np.float32)
    b = np.where(rng.random((n, cols)) < changed, b, a)  # b equals a but at a fraction of the values
    a[: n // 3, 0] = -0.0
    b[:, -1] = 2.5  # constant column
    if cols > 2:
        a[n // 2, 1] = np.nan
    got = spearman(a, b)
    for j in range(cols):
        if np.isnan(a[:, j]).any() or np.ptp(b[:, j]) == 0 or np.ptp(a[:, j]) == 0:
            assert np.isnan(got[j])
        else:
            assert got[j] == pytest.approx(stats.spearmanr(a[:, j], b[:, j]).statistic, abs=1e-12)
            if np.array_equal(a[:, j], b[:, j]):
                assert got[j] == 1.0


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 400), st.integers(0, 2**32 - 1), st.sampled_from(["normal", "ties", "sorted", "nan"]))
def test_tracking_stats_equal_numpy_bit_for_bit(n: int, seed: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    x = np.abs(rng.normal(size=(3, n))).astype(np.float32)
    if kind == "ties":
        x = np.round(x, 1)
    elif kind == "sorted":
        x = np.sort(x, axis=1)
    elif kind == "nan":
        x[:, : n // 3] = np.nan  # before the first packet
        x[rng.random(x.shape) < 0.2] = np.nan
    x[2] = np.nan  # a trial with no packet at all
    mean, p95, mx = tracking_stats(x.copy())
    for i in range(3):
        v = x[i][~np.isnan(x[i])]
        want = (v.mean(dtype=np.float64), np.percentile(v, 95), v.max()) if len(v) else (np.nan,) * 3
        assert np.array_equal([mean[i], p95[i], mx[i]], np.array(want, float), equal_nan=True)


def test_detail_trials_and_per_trial_forces_equal_their_own_runs() -> None:
    grid = config.from_dict({"duration": 2.0})
    case = config.load(None, ["duration=2.0", "leader.force.kind=square", "channel.l2f.delay.base=0.2"])
    res = simulate([grid, case, grid], record=METRIC_RECORD, detail=[1], detail_record=["leader.x0", "follower.x3"])
    alone = simulate([case], record=["leader.x0", "follower.x3", *METRIC_RECORD])
    assert np.array_equal(res.detail["leader.x0"][:, 0], alone.leader["x0"][:, 0])
    assert np.array_equal(res.detail["follower.x3"][:, 0], alone.follower["x3"][:, 0])
    assert res.metrics()[1] == alone.metrics()[0]
    assert res.metrics()[0] == res.metrics()[2]
    with pytest.raises(ValueError, match="unknown series"):
        simulate([grid], detail=[0], detail_record=["leader.nope"])
