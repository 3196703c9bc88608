"""The dashboard's netem sliders against the proxy's settings layout (no processes)."""

from __future__ import annotations

from typing import Any

import pytest

from tbps_teleop.core import config as cfgmod
from tbps_teleop.dashboard.controls import NETEM_SLIDERS, netem_controls, netem_update
from tbps_teleop.netem import settings as st


def running(*sets: str) -> dict[str, Any]:
    return cfgmod.to_dict(st.load(None, list(sets)))


def test_sliders_show_the_running_settings_in_their_units() -> None:
    s = running(
        "l2f.delay.kind=sine",
        "l2f.delay.base=0.1",
        "l2f.delay.amplitude=0.02",
        "l2f.delay.frequency=0.5",
        "l2f.delay.jitter.dist=uniform",
        "l2f.delay.jitter.scale=0.003",
        "l2f.loss.kind=bernoulli",
        "l2f.loss.p=0.05",
    )
    got = netem_controls(s, "l2f")
    assert got == pytest.approx({"delay": 100, "amp": 20, "freq": 0.5, "jitter": 3, "loss": 5})
    assert set(got) == set(NETEM_SLIDERS)
    assert netem_controls(s, "f2l") == pytest.approx(
        {"delay": 0, "amp": 0, "freq": 1 / (2 * 3.141592653589793), "jitter": 0, "loss": 0}
    )
    assert netem_controls(None, "l2f")["delay"] == 0  # no statistics yet


def test_a_slider_changes_only_what_it_shows() -> None:
    s = running(
        "l2f.delay.kind=sine",
        "l2f.delay.base=0.1",
        "l2f.delay.amplitude=0.02",
        "l2f.delay.jitter.dist=pareto",
        "l2f.delay.jitter.scale=0.003",
        "l2f.loss.kind=gilbert_elliott",
        "l2f.loss.p=0.05",
        "l2f.loss.r=0.5",
    )
    current = st.build(s)
    for key, value in (("delay", 150.0), ("jitter", 4.0), ("amp", 0.0), ("freq", 1.0), ("loss", 10.0)):
        new = cfgmod.to_dict(st.merge(current, {"l2f": netem_update(key, value, s, "l2f")}))["l2f"]
        old = s["l2f"]
        shown = netem_controls({"l2f": new}, "l2f")
        assert shown[key] == pytest.approx(value), key
        if key != "loss":
            assert new["loss"] == old["loss"], key  # Gilbert–Elliott kept
        if key not in ("jitter",):
            assert new["delay"]["jitter"] == old["delay"]["jitter"], key
        if key not in ("delay",):
            assert new["delay"]["base"] == old["delay"]["base"], key
    assert netem_update("jitter", 4.0, s, "l2f")["delay"]["jitter"]["dist"] == "pareto"  # its distribution kept
    assert netem_update("jitter", 0.0, s, "l2f")["delay"]["jitter"]["dist"] == "none"
    with pytest.raises(ValueError, match="unknown netem control 'x'"):
        netem_update("x", 1.0, s, "l2f")


def test_a_late_batch_keeps_the_ring_times_increasing_and_a_cumulative_series_rising() -> None:
    """Batch 1 is placed 30 ms late, batch 2 on time: its first samples would be placed
    before batch 1's last ones. The window's times stay strictly increasing, so what the
    plots interpolate from a non-decreasing energy stays non-decreasing."""
    import numpy as np

    from tbps_teleop.dashboard.buffers import Store
    from tbps_teleop.dashboard.plots import interp

    store = Store(seconds=10.0)
    t = np.arange(1, 51) * 1e-3  # sender's nominal clock, s

    def batch(t: np.ndarray) -> dict[str, object]:
        return {"role": "leader", "samples": {"t": t.tolist(), "e_hand": (t * 2.0).tolist()}}

    store.add_batch(batch(t), now=10.050 + 0.030)  # late by 30 ms
    store.add_batch(batch(t + 0.050), now=10.100)  # on time
    times, fields = store.ring("leader").window(0.0)
    assert len(times) == 100 and np.all(np.diff(times) > 0)
    assert times[-1] == pytest.approx(10.100)
    e = fields["e_hand"][:, 0]
    drawn = interp(np.linspace(times[0], times[-1], 37), times, e)
    assert np.all(np.diff(drawn) >= 0)
