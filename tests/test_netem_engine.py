"""The proxy's decisions, statistically, with fixed seeds (no network)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, stats

from tbps_teleop.core.channel import DelayParams, JitterParams, LinkParams, LossParams
from tbps_teleop.core.config import ConfigError
from tbps_teleop.netem import scenario
from tbps_teleop.netem import settings as st
from tbps_teleop.netem.engine import Impairer
from tbps_teleop.netem.proxy import DirectionStats

DT = 1e-3  # arrivals at 1 kHz


def run(link: LinkParams, n: int = 20_000, seed: int = 1, rate: float = 0.0, size: int = 100) -> list:
    eng = Impairer(link, seed=seed, rate=rate, start=0.0)
    return [eng.decide(i * DT, size) for i in range(n)]


def delays(decs: list) -> np.ndarray:
    return np.array([d.delay for d in decs if not math.isnan(d.delay)])


def binom_ok(k: int, n: int, p: float, z: float = 4.0) -> bool:
    return abs(k - n * p) <= z * math.sqrt(n * p * (1 - p))


def test_normal_jitter_matches_its_distribution() -> None:
    link = LinkParams(delay=DelayParams("constant", base=0.1, jitter=JitterParams("normal", 0.005)))
    d = delays(run(link))
    assert stats.kstest(d, "norm", args=(0.1, 0.005)).pvalue > 0.01


def test_uniform_jitter_matches_its_distribution() -> None:
    link = LinkParams(delay=DelayParams("constant", base=0.05, jitter=JitterParams("uniform", 0.01)))
    d = delays(run(link))
    assert stats.kstest(d, "uniform", args=(0.04, 0.02)).pvalue > 0.01


def test_correlated_jitter_keeps_spread_and_lag1_autocorrelation() -> None:
    link = LinkParams(delay=DelayParams("constant", base=0.1, jitter=JitterParams("normal", 0.005, corr=0.8)))
    d = delays(run(link, n=50_000))
    assert d.std() == pytest.approx(0.005, rel=0.05)  # tc-netem's correlation would shrink it
    assert np.corrcoef(d[:-1], d[1:])[0, 1] == pytest.approx(0.8, abs=0.02)
    assert stats.kstest(d[::100], "norm", args=(0.1, 0.005)).pvalue > 0.001


PARETO_MEAN, PARETO_SD = 1.5, math.sqrt(0.75)  # Pareto(α = 3, x_m = 1)


def test_pareto_jitter_matches_a_standardised_pareto_and_keeps_its_spread() -> None:
    link = LinkParams(delay=DelayParams("constant", base=0.1, jitter=JitterParams("pareto", 0.005)))
    d = delays(run(link, n=30_000))
    back = (d - 0.1) / 0.005 * PARETO_SD + PARETO_MEAN  # undo the standardisation
    assert stats.kstest(back, "pareto", args=(3.0,)).pvalue > 0.01
    assert d.std() == pytest.approx(0.005, rel=0.1) and d.mean() == pytest.approx(0.1, abs=2e-4)
    assert stats.skew(d) > 1.0  # the heavy right tail


def test_paretonormal_jitter_matches_tc_netems_mix() -> None:
    link = LinkParams(delay=DelayParams("constant", base=0.1, jitter=JitterParams("paretonormal", 0.004)))
    d = delays(run(link, n=20_000))
    rng = np.random.default_rng(5)
    pareto = (rng.pareto(3.0, 200_000) + 1 - PARETO_MEAN) / PARETO_SD  # numpy's is Lomax: + 1
    mix = (0.25 * rng.standard_normal(200_000) + 0.75 * pareto) / math.sqrt(0.625)
    assert stats.ks_2samp((d - 0.1) / 0.004, mix).pvalue > 0.01
    # The spread is the scale: a heavy tail makes a sample's deviation itself spread
    # widely (at this size a fifth of samples are more than 10 % off), so it is held to
    # the 0.5-99.5 % range of the deviations of 200 samples of the mix of its size.
    n = (200, len(d))
    ref = (
        (0.25 * rng.standard_normal(n) + 0.75 * (rng.pareto(3.0, n) + 1 - PARETO_MEAN) / PARETO_SD) / math.sqrt(0.625)
    ).std(axis=1)
    lo, hi = np.percentile(ref, [0.5, 99.5])
    assert lo <= d.std() / 0.004 <= hi


def test_table_jitter_follows_the_samples_and_correlation_stays_high(tmp_path) -> None:
    samples = np.random.default_rng(9).exponential(0.01, 2000)
    path = tmp_path / "jitter.txt"
    np.savetxt(path, samples)
    link = LinkParams(delay=DelayParams("constant", base=0.05, jitter=JitterParams("table", path=str(path))))
    d = delays(run(link, n=20_000))
    assert stats.ks_2samp(d - 0.05, samples).pvalue > 0.01
    corr = LinkParams(delay=DelayParams("constant", base=0.05, jitter=JitterParams("table", corr=0.9, path=str(path))))
    dc = delays(run(corr, n=20_000))
    assert 0.75 < np.corrcoef(dc[:-1], dc[1:])[0, 1] < 0.9  # the copula's, a little under ρ
    assert stats.ks_2samp(dc[::50] - 0.05, samples).pvalue > 0.001


def test_batch_and_sequential_jitter_share_one_marginal(tmp_path) -> None:
    np.savetxt(tmp_path / "j.txt", [0.0, 0.001, 0.004])
    z = np.linspace(-3, 3, 7)
    for p in (
        JitterParams("normal", 0.01),
        JitterParams("uniform", 0.01),
        JitterParams("pareto", 0.01),
        JitterParams("paretonormal", 0.01),
        JitterParams("table", path=str(tmp_path / "j.txt")),
    ):
        m = p.marginal(z)
        assert np.all(np.diff(m) >= 0), p.dist  # monotone in z: the copula keeps the order
        assert p.sample(5000, np.random.default_rng(0)).std() > 0


def test_table_jitter_without_a_usable_file_is_a_config_error(tmp_path) -> None:
    from tbps_teleop.core import config

    with pytest.raises(ConfigError, match="needs a path"):
        config.load(None, ["channel.l2f.delay.jitter.dist=table"])
    missing = f"channel.l2f.delay.jitter.path={tmp_path}/no_such.txt"
    with pytest.raises(ConfigError, match=r"no_such\.txt"):
        config.load(None, ["channel.l2f.delay.jitter.dist=table", missing])


def test_sinusoidal_delay_recovered_by_least_squares() -> None:
    link = LinkParams(
        delay=DelayParams(
            "sine", base=0.1, amplitude=0.02, frequency=0.5, phase=0.3, jitter=JitterParams("normal", 0.001)
        )
    )
    decs = run(link, n=20_000)
    t = np.array([d.arrival for d in decs])
    d = delays(decs)

    def model(t: np.ndarray, off: float, amp: float, f: float, ph: float) -> np.ndarray:
        return off + amp * np.sin(2 * np.pi * f * t + ph)

    (off, amp, f, _ph), _ = optimize.curve_fit(model, t, d, p0=(0.09, 0.015, 0.49, 0.0))
    assert off == pytest.approx(0.1, abs=2e-4)
    assert abs(amp) == pytest.approx(0.02, abs=3e-4)
    assert f == pytest.approx(0.5, abs=1e-3)


def test_paper_delay() -> None:
    decs = run(LinkParams(delay=DelayParams("paper", base=0.2)), n=5000)
    t = np.array([d.arrival for d in decs])
    assert np.allclose(delays(decs), 0.2 + 0.02 * np.cos(t))


def test_bernoulli_loss_within_binomial_bounds() -> None:
    decs = run(LinkParams(delay=DelayParams("constant"), loss=LossParams("bernoulli", p=0.2)), n=50_000)
    assert binom_ok(sum(d.dropped for d in decs), len(decs), 0.2)


def test_gilbert_elliott_loss_rate_and_burst_lengths() -> None:
    p, r, lb, lg = 0.01, 0.2, 1.0, 0.0
    decs = run(LinkParams(delay=DelayParams("constant"), loss=LossParams("gilbert_elliott", p, r, lb, lg)), n=100_000)
    lost = np.array([d.dropped for d in decs])
    assert lost.mean() == pytest.approx((p * lb + r * lg) / (p + r), abs=0.01)
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    runs = np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]
    # Bad runs are geometric with mean 1/r: the sample mean is within 4 standard errors.
    assert abs(runs.mean() - 1 / r) < 4 * math.sqrt((1 - r) / r**2 / len(runs))


def inversions(decs: list) -> int:
    rel = [d.releases[0] for d in decs if d.releases]
    return int(np.sum(np.diff(rel) < 0))


def test_fifo_never_reorders() -> None:
    link = LinkParams(delay=DelayParams("constant", base=0.05, jitter=JitterParams("normal", 0.01)), order="fifo")
    assert inversions(run(link)) == 0


def test_timestamp_order_gives_the_expected_inversions() -> None:
    # d(t) = D + A sin(2πft): consecutive messages swap exactly where d falls by more
    # than the 1 ms spacing between them.
    dp = DelayParams("sine", base=0.1, amplitude=0.05, frequency=5.0)
    decs = run(LinkParams(delay=dp, order="timestamp"), n=5000)
    t = np.arange(5000) * DT
    due = t + dp.nominal(t)
    expected = int(np.sum(np.diff(due) < 0))
    assert expected > 100
    assert inversions(decs) == expected
    assert inversions(run(LinkParams(delay=dp, order="fifo"), n=5000)) == 0


def test_identical_seeds_identical_decisions() -> None:
    link = LinkParams(
        delay=DelayParams("paper", base=0.1, jitter=JitterParams("normal", 0.01, 0.5)),
        loss=LossParams("gilbert_elliott", 0.05, 0.3, 0.9, 0.01),
        duplicate=0.1,
    )
    a, b, c = run(link, 5000, seed=7), run(link, 5000, seed=7), run(link, 5000, seed=8)
    assert a == b
    assert sum(x != y for x, y in zip(a, c, strict=True)) > 0.9 * len(a)  # jitter: nearly every one moves


def test_duplicates_rate_limit_and_outages() -> None:
    dup = run(LinkParams(delay=DelayParams("constant", base=0.01), duplicate=0.25), n=20_000)
    n_dup = sum(d.duplicated for d in dup)
    assert binom_ok(n_dup, 20_000, 0.25) and all(len(d.releases) == 2 for d in dup if d.duplicated)
    # 100-byte messages at 1 kHz through 50 kB/s: one every 2 ms, the queue grows.
    lim = run(LinkParams(delay=DelayParams("constant", base=0.0)), n=1000, rate=50_000.0)
    rel = np.array([d.releases[0] for d in lim])
    assert np.diff(rel).min() >= 0.002 - 1e-12
    out = run(LinkParams(delay=DelayParams("constant", base=0.01), outages=((1.0, 0.5),)), n=3000)
    released = np.concatenate([d.releases for d in out])
    assert not ((released >= 1.0) & (released < 1.5)).any()
    assert sum(d.dropped for d in out) == 500


def test_live_blackout() -> None:
    eng = Impairer(LinkParams(delay=DelayParams("constant", base=0.0)), seed=0)
    eng.blackout(1.0, 0.25)
    decs = [eng.decide(i * DT) for i in range(2000)]
    assert sum(d.dropped for d in decs) == 250


def test_settings_refuse_bad_values_and_keep_partial_defaults() -> None:
    s = st.build({"l2f": {"delay": {"base": 0.1}}})
    assert s.l2f.delay.kind == "constant" and s.l2f.order == "fifo" and s.f2l.delay.base == 0.0
    cases = (
        ({"l2f": {"loss": {"p": 1.5}}}, "l2f.loss.p"),
        ({"l2f": {"dealy": {}}}, "l2f.dealy"),
        ({"f2l": {"rate": -1}}, "f2l.rate"),
        ({"l2f": {"outages": [[-1, 2]]}}, "l2f.outages"),
    )
    for bad, key in cases:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            st.merge(s, bad)


def test_scenario_timeline_validates_and_expands_ramps() -> None:
    base = st.NetemSettings()
    steps = scenario.compile_timeline(
        {
            "events": [
                {"at": 1.0, "set": {"l2f": {"delay": {"base": 0.2}}}},
                {"at": 2.0, "blackout": {"duration": 0.5}},
                {"at": 3.0, "ramp": {"key": "f2l.delay.jitter.scale", "to": 0.02, "duration": 1.0}},
            ]
        },
        base,
    )
    assert steps[0].at == 1.0 and "blackout" in steps[1].update
    ramp = [s for s in steps if s.at >= 3.0]
    assert len(ramp) == 20 and ramp[-1].update["f2l"]["delay"]["jitter"]["scale"] == pytest.approx(0.02)
    for bad, msg in (
        ({"events": [{"at": 1.0, "set": {"l2f": {"loss": {"p": 3}}}}]}, r"events\[0\].*l2f.loss.p"),
        ({"events": [{"at": 2.0, "set": {}}, {"at": 1.0, "set": {}}]}, r"events\[1\].at"),
        ({"events": [{"at": 1.0, "explode": {}}]}, r"events\[0\]"),
        ({"events": [{"at": 1.0, "ramp": {"key": "l2f.nope", "to": 1, "duration": 1}}]}, "ramp.key"),
        ({"events": [{"at": 1.0, "blackout": {"duration": -1}}]}, "blackout.duration"),
        ({"nothing": 1}, "events"),
    ):
        with pytest.raises(ConfigError, match=msg):
            scenario.compile_timeline(bad, base)


def test_statistics_are_summarised_from_a_copy_taken_at_once() -> None:
    """The proxy summarises a copy of a direction's statistics outside its lock: the
    copy's summary is the statistics' at the time of the copy, whatever comes after."""
    s = DirectionStats(received=10, sent=8, dropped=2)
    s.applied.extend([0.1, 0.2, 0.3])
    s.residual.extend(np.linspace(0.0, 1e-3, 101))
    snap = s.copy()
    s.applied.append(9.0)
    s.residual.append(9.0)
    s.sent += 1
    got = snap.summary(queue=3, configured=0.1)
    assert got["sent"] == 8 and got["loss_rate"] == 0.2 and got["queue"] == 3
    assert got["applied_delay_mean_s"] == pytest.approx(0.2) and got["applied_delay_last_s"] == 0.3
    assert got["residual_p50_s"] == pytest.approx(5e-4) and got["residual_p99_s"] == pytest.approx(9.9e-4)
    empty = DirectionStats().summary(queue=0, configured=0.0)
    assert empty["residual_p99_s"] is None and empty["applied_delay_mean_s"] is None
