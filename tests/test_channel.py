"""Channel models: exact timing, ordering, loss statistics, jitter, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from tbps_teleop.core.channel import NEVER, DelayParams, JitterParams, LinkParams, LossParams, freshest_index

MS = 1_000_000  # ns


def send_times(n: int, period_ns: int = MS) -> np.ndarray:
    return np.arange(n, dtype=np.int64) * period_ns


def test_constant_delay_gives_exact_freshest_index_and_tie_rules() -> None:
    link = LinkParams(delay=DelayParams(kind="constant", base=0.005))
    a = link.arrivals(send_times(100), np.random.default_rng(0))
    assert (a[:, 0] == send_times(100) + 5 * MS).all() and (a[:, 1] == NEVER).all()
    first = freshest_index(a, MS, 100, sender_first=True)
    assert first[4] == -1 and first[5] == 0 and first[50] == 45
    second = freshest_index(a, MS, 100, sender_first=False)  # tie goes to the receiver
    assert second[5] == -1 and second[6] == 0 and second[50] == 44


def test_freshest_index_never_goes_back() -> None:
    link = LinkParams(delay=DelayParams(kind="constant", base=0.05, jitter=JitterParams("normal", 0.02)))
    a = link.arrivals(send_times(5000), np.random.default_rng(1))
    idx = freshest_index(a, MS, 5000, sender_first=True)
    assert (np.diff(idx) >= 0).all()
    # A message is only used after it arrived.
    used = idx[idx >= 0]
    k = np.nonzero(idx >= 0)[0]
    assert (a[used].min(axis=1) <= k * MS).all()


def test_fifo_never_reorders_and_timestamp_does() -> None:
    jit = DelayParams(kind="constant", base=0.02, jitter=JitterParams("uniform", 0.01))
    ts = LinkParams(delay=jit, order="timestamp").arrivals(send_times(10_000), np.random.default_rng(2))
    fifo = LinkParams(delay=jit, order="fifo").arrivals(send_times(10_000), np.random.default_rng(2))
    assert (np.diff(fifo[:, 0]) >= 0).all()
    assert (np.diff(ts[:, 0]) < 0).sum() > 1000


def test_sine_delay_reorders_only_when_it_falls_faster_than_time() -> None:
    # d = D + A sin(2πft): inversions at 1 kHz need 2πfA > 1.
    slow = LinkParams(delay=DelayParams(kind="sine", base=0.1, amplitude=0.02, frequency=1.0))
    fast = LinkParams(delay=DelayParams(kind="sine", base=0.1, amplitude=0.05, frequency=5.0))
    t = send_times(5000)
    assert (np.diff(slow.arrivals(t, np.random.default_rng(0))[:, 0]) < 0).sum() == 0
    assert (np.diff(fast.arrivals(t, np.random.default_rng(0))[:, 0]) < 0).sum() > 0


def test_paper_delay_is_d_plus_tenth_d_cos_t() -> None:
    d = DelayParams(kind="paper", base=0.2)
    t = np.linspace(0, 10, 101)
    assert np.allclose(d.nominal(t), 0.2 + 0.02 * np.cos(t))


def binom_ok(k: int, n: int, p: float, z: float = 4.0) -> bool:
    return abs(k - n * p) <= z * np.sqrt(n * p * (1 - p))


def test_bernoulli_loss_rate_within_binomial_bounds() -> None:
    n = 100_000
    lost = LossParams(kind="bernoulli", p=0.1).sample(n, np.random.default_rng(3))
    assert binom_ok(int(lost.sum()), n, 0.1)


def test_gilbert_elliott_rate_and_burst_length() -> None:
    p, r, lb, lg = 0.02, 0.25, 1.0, 0.0
    n = 200_000
    lost = LossParams("gilbert_elliott", p=p, r=r, loss_bad=lb, loss_good=lg).sample(n, np.random.default_rng(4))
    expected = (p * lb + r * lg) / (p + r)
    assert abs(lost.mean() - expected) < 0.01
    # Burst (bad-run) lengths: geometric with mean 1/r.
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    runs = np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]
    assert abs(runs.mean() - 1 / r) < 0.05 * (1 / r) + 3 * runs.std() / np.sqrt(len(runs))


@pytest.mark.parametrize("dist", ["normal", "uniform"])
def test_correlated_jitter_keeps_spread_and_autocorrelation(dist: str) -> None:
    j = JitterParams(dist=dist, scale=0.01, corr=0.9)  # type: ignore[arg-type]
    x = j.sample(200_000, np.random.default_rng(5))
    lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert 0.85 < lag1 < 0.93
    thin = x[::200]  # nearly independent samples for a KS test of the marginal
    if dist == "normal":
        assert stats.kstest(thin, "norm", args=(0, 0.01)).pvalue > 0.001
        assert abs(x.std() - 0.01) < 0.0005
    else:
        assert np.abs(x).max() <= 0.01
        assert stats.kstest(thin, "uniform", args=(-0.01, 0.02)).pvalue > 0.001


def test_duplicates_and_outages() -> None:
    link = LinkParams(delay=DelayParams(kind="constant", base=0.01), duplicate=0.2, outages=((1.0, 0.5),))
    a = link.arrivals(send_times(5000), np.random.default_rng(6))
    first, dup = a[:, 0] != NEVER, a[:, 1] != NEVER
    assert not (dup & ~first).any()  # a copy only of a message that arrives
    assert binom_ok(int(dup.sum()), int(first.sum()), 0.2)  # 0.2 of the arrived ones
    arrived = a[a != NEVER]
    assert not ((arrived >= 1000 * MS) & (arrived < 1500 * MS)).any()


def test_same_seed_same_decisions_other_seed_differs() -> None:
    link = LinkParams(
        delay=DelayParams(kind="paper", base=0.1, jitter=JitterParams("normal", 0.01, 0.5)),
        loss=LossParams("gilbert_elliott", p=0.05, r=0.3),
        duplicate=0.1,
    )
    t = send_times(3000)
    a1 = link.arrivals(t, np.random.default_rng([9, 0]))
    a2 = link.arrivals(t, np.random.default_rng([9, 0]))
    a3 = link.arrivals(t, np.random.default_rng([10, 0]))
    assert (a1 == a2).all()
    assert (a1[:, 0] != a3[:, 0]).mean() > 0.9  # normal jitter: nearly every arrival moves


@pytest.mark.parametrize(
    "delay",
    [
        DelayParams("constant", base=0.05),
        DelayParams("paper", base=0.2),
        DelayParams("sine", base=0.1, amplitude=0.02, frequency=0.3, phase=0.7),
    ],
    ids=lambda d: d.kind,
)
def test_the_proxys_scalar_nominal_delay_is_the_array_one(delay: DelayParams) -> None:
    """``nominal_at`` (the proxy's per-message path, written without arrays) and ``nominal``
    are one delay law: a formula changed in one and not the other fails here."""
    t = np.linspace(0.0, 30.0, 301)
    assert np.allclose([delay.nominal_at(float(x)) for x in t], delay.nominal(t), rtol=1e-15, atol=0.0)
