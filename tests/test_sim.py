"""The batched multi-rate simulator."""

from __future__ import annotations

import numpy as np
import pytest

from tbps_teleop.core import config
from tbps_teleop.core.sim import simulate

from .conftest import ROOT


def cfg(**tree: object) -> config.Config:
    return config.from_dict(tree)  # type: ignore[arg-type]


def test_multirate_tick_counts_and_times() -> None:
    res = simulate([cfg(duration=1.0, leader={"period": 1e-3}, follower={"period": 1.25e-3})])
    assert res.leader_t.shape == (1000,) and res.follower_t.shape == (800,)
    assert np.allclose(np.diff(res.follower_t), 1.25e-3)
    assert res.follower["v2"].shape == (800, 1, 1)


def test_a_trial_gives_the_same_result_alone_or_in_a_batch() -> None:
    base = {"duration": 2.0, "stabilizer": {"name": "tdpa-ps"}, "dof": 2}
    trials = [
        cfg(
            **base,
            seed=s,
            follower={"environment": {"damping": be}},
            channel={
                "l2f": {
                    "delay": {"base": d, "jitter": {"dist": "normal", "scale": 0.01}},
                    "loss": {"kind": "bernoulli", "p": 0.1},
                },
                "f2l": {"delay": {"base": d}},
            },
        )
        for s, be, d in ((1, 10.0, 0.1), (2, 60.0, 0.25), (3, -20.0, 0.0))
    ]
    batch = simulate(trials)
    for i, t in enumerate(trials):
        alone = simulate([t])
        for name, arr in alone.follower.items():
            assert np.array_equal(arr[:, 0], batch.follower[name][:, i], equal_nan=True), name
        for name, arr in alone.leader.items():
            assert np.array_equal(arr[:, 0], batch.leader[name][:, i], equal_nan=True), name


@pytest.mark.parametrize("stabilizer", ["tbps2", "tdpa-ps", "none"])
def test_metrics_folded_in_the_loop_equal_the_recording_reducer(stabilizer: str) -> None:
    """The event loop folds the reductions tick by tick; a live run's recordings are
    reduced chunk by chunk (:func:`tbps_teleop.core.metrics.recording_metrics`). Both must give the
    same metrics from the same series (the drift's sum is grouped differently: 1e-12)."""
    from tbps_teleop.core.metrics import recording_metrics

    base = {"duration": 3.0, "stabilizer": {"name": stabilizer}, "dof": 2, "follower": {"period": 1.25e-3}}
    trials = [
        cfg(
            **base,
            seed=s,
            channel={
                "l2f": {
                    "delay": {"base": d, "jitter": {"dist": "normal", "scale": 0.01}},
                    "loss": {"kind": "bernoulli", "p": 0.1},
                },
                "f2l": {"delay": {"base": d}},
            },
        )
        for s, d in ((1, 0.05), (2, 0.2))
    ]
    res = simulate(trials)
    for i, got in enumerate(res.metrics()):
        lrec = {k: v[:, i] for k, v in res.leader.items()}
        frec = {k: v[:, i] for k, v in res.follower.items()}
        want = recording_metrics(lrec, frec)
        assert set(got) == set(want)
        for k, v in want.items():
            if k == "drift_mean_m":
                assert got[k] == pytest.approx(v, rel=1e-12), k
            else:
                assert got[k] == v, (k, got[k], v)


def test_zero_delay_follower_sees_the_same_tick_and_leader_the_previous() -> None:
    res = simulate([cfg(duration=0.5)])
    assert np.array_equal(res.follower["e_in_rx"][:, 0], res.leader["e1_in"][:, 0])
    assert np.array_equal(res.follower["v2"][:, 0], res.leader["v0"][:, 0])
    assert np.array_equal(res.leader["e_ret_rx"][1:, 0], res.follower["e_ret"][:-1, 0])


def test_constant_delay_is_the_age_of_the_held_message() -> None:
    c = cfg(
        duration=2.0,
        follower={"period": 1.25e-3},
        channel={
            "l2f": {"delay": {"kind": "constant", "base": 0.1}},
            "f2l": {"delay": {"kind": "constant", "base": 0.05}},
        },
    )
    res = simulate([c])
    age_f = res.follower["rx_age"][:, 0, 0]
    age_l = res.leader["rx_age"][:, 0, 0]
    assert np.nanmin(age_f) >= 0.1 - 1e-12 and np.nanmax(age_f) < 0.1 + 1e-3 + 1e-12
    assert np.nanmin(age_l) > 0.05 - 1e-12 and np.nanmax(age_l) <= 0.05 + 1.25e-3 + 1e-12
    assert np.isnan(age_f[res.follower_t < 0.1]).all()
    c = cfg(duration=8.0, channel={"l2f": {"delay": {"kind": "constant", "base": 0.2}}})
    age = simulate([c], record=["follower.rx_age"]).follower["rx_age"][:, 0, 0]
    assert np.nanmax(age) < 0.2 + 1e-3 + 1e-12  # also after the message index passes 2³¹ ns of send time


def test_follower_tracks_the_leader() -> None:
    delay = {"delay": {"base": 0.05}}
    res = simulate([cfg(duration=10.0, follower={"period": 1.25e-3}, channel={"l2f": delay, "f2l": delay})])
    x0 = np.interp(res.follower_t - 0.05, res.leader_t, res.leader["x0"][:, 0, 0])
    x3 = res.follower["x3"][:, 0, 0]
    late = res.follower_t > 1.0
    assert np.abs(x3[late] - x0[late]).max() < 0.05 * np.abs(x0).max()


def test_float32_recording_and_selection() -> None:
    res = simulate([cfg(duration=0.5)], record=["follower.x3", "leader.f0"], dtype=np.float32)
    assert set(res.follower) == {"x3"} and set(res.leader) == {"f0"}
    assert res.follower["x3"].dtype == np.float32


def test_true_tracking_error_is_the_held_leader_position_minus_the_follower() -> None:
    """``tracking_error`` = x0 in the packet in use − x3 at the tick's start; metrics agree."""
    c = cfg(
        duration=3.0,
        follower={"period": 1.25e-3},
        channel={"l2f": {"delay": {"kind": "constant", "base": 0.1}}, "f2l": {"delay": {"base": 0.1}}},
    )
    res = simulate([c])
    F, L = res.follower, res.leader
    held = np.searchsorted(res.leader_t, res.follower_t - 0.1 + 1e-9, side="right") - 1
    ok = held >= 0
    # The leader sends the position it measured at its tick (before integrating it).
    x0_sent = np.concatenate([np.zeros((1, 1, 1)), L["x0"][:-1]])
    assert np.allclose(F["x0_rx"][ok], x0_sent[held[ok]], atol=1e-12)
    x3_pre = np.concatenate([np.zeros((1, 1, 1)), F["x3"][:-1]])
    assert np.allclose(F["tracking_error"][ok], F["x0_rx"][ok] - x3_pre[ok], atol=1e-12)
    assert np.isnan(F["tracking_error"][~ok]).all()
    m = res.metrics()[0]
    e = np.abs(F["tracking_error"][ok, 0, 0])
    assert np.isclose(m["tracking_error_mean_m"], e.mean(), rtol=1e-5)
    assert np.isclose(m["tracking_error_p95_m"], np.percentile(e, 95), rtol=1e-5)
    assert np.isclose(m["tracking_error_max_m"], e.max(), rtol=1e-5)


def test_position_reference_removes_the_true_error_of_the_case_point() -> None:
    """Sec. IV case (TBPS², D = 200 ms, B_e = 12): the paper's reference leaves the
    follower centimetres from the leader; the position reference brings it under 1 cm."""
    runs = {
        ref: simulate([config.load(ROOT / "configs" / "case.yaml", [f"stabilizer.options.drift_ref={ref}"])])
        for ref in ("velocity", "position")
    }
    vel, pos = (runs[r].metrics()[0] for r in ("velocity", "position"))
    assert vel["tracking_error_mean_m"] > 0.05
    assert pos["tracking_error_mean_m"] < 0.01
    assert pos["min_leader_margin_j"] >= 0 and pos["min_follower_margin_j"] >= -1e-12
    assert pos["drift_mean_m"] < 0.01 and pos["spearman_v"] > 0.99


def test_an_outage_puts_both_sides_in_their_safe_state_offline_as_live() -> None:
    """A 1 s outage both ways: each side goes stale ``live.timeout`` after the last
    message arrived, the follower commands zero velocity and does not step its half, the
    leader's feedback gain ramps to zero over ``live.ramp`` and back up; the follower's
    reference restarts at the leader's position at link-up; margins stay ≥ 0."""
    link = {"delay": {"kind": "constant", "base": 0.02}, "outages": [[2.0, 1.0]]}
    c = cfg(duration=5.0, stabilizer={"name": "tbps2"}, channel={"l2f": link, "f2l": link})
    res = simulate([c])
    L, F = res.leader, res.follower
    tl, tf = res.leader_t, res.follower_t
    timeout, ramp = c.live.timeout, c.live.ramp
    stale_f = F["fresh"][:, 0, 0] == 0
    stale_l = L["fresh"][:, 0, 0] == 0
    # Messages due inside [2, 3) are dropped: the last arrives just before 2 s.
    first_stale = tf[stale_f & (tf > 1.0)][0]
    assert 2.0 + timeout - 0.02 <= first_stale <= 2.0 + timeout + 2e-3
    assert np.all(F["v3"][stale_f & (tf > 1.0), 0] == 0.0)
    held = stale_f & (tf > 1.0)
    assert np.ptp(F["x3"][held, 0]) == 0.0 and np.ptp(F["e2_out"][held, 0]) == 0.0  # the half is not stepped
    gain = L["gain"][:, 0, 0]
    t_zero = tl[(gain == 0.0) & (tl > 2.0)][0]
    t_stale = tl[stale_l & (tl > 1.0)][0]
    assert t_zero - t_stale == pytest.approx(ramp, abs=2e-3)
    assert gain[-1] == 1.0 and not stale_f[-1] and not stale_l[-1]  # resumed by itself
    back = tf[(tf > 2.5) & ~stale_f][0]  # messages sent just before 3 s arrive after the outage
    i = int(np.searchsorted(tf, back))
    assert F["x2"][i, 0, 0] == pytest.approx(F["x0_rx"][i, 0, 0] + c.follower.period * F["v2"][i, 0, 0], abs=1e-12)
    assert np.nanmin(L["margin"]) >= -1e-9 and np.nanmin(F["margin"]) >= -1e-9
