"""Property tests: every invariant of ``docs/algorithms.md`` at every tick.

Random time-varying delays (0–0.5 s plus correlated jitter), loss (Bernoulli and
Gilbert–Elliott), duplication, reordering (``timestamp`` order) or FIFO, both rates
(ΔT_L ≠ ΔT_F), 1–6 DoF, environments with B_e from −150 to 150 Ns/m. The invariants
are recomputed from the recorded series, independently of the halves' own margins.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tbps_teleop.core import config
from tbps_teleop.core.sim import SimResult, simulate
from tbps_teleop.core.stabilizers import CHANNEL_FAMILY, REGISTRY, get
from tbps_teleop.core.stabilizers.base import DriftOptions

PERIODS = [(1e-3, 1e-3), (1e-3, 1.25e-3), (1.25e-3, 1e-3), (1e-3, 2e-3), (0.8e-3, 1e-3)]

jitter = st.fixed_dictionaries(
    {
        "dist": st.sampled_from(["none", "uniform", "normal"]),
        "scale": st.floats(0.0, 0.05),
        "corr": st.floats(0.0, 0.95),
    }
)
delay = st.fixed_dictionaries(
    {
        "kind": st.sampled_from(["constant", "paper", "sine"]),
        "base": st.floats(0.0, 0.5),
        "amplitude": st.floats(0.0, 0.1),
        "frequency": st.floats(0.05, 5.0),
        "jitter": jitter,
    }
)
loss = st.one_of(
    st.just({"kind": "none"}),
    st.fixed_dictionaries({"kind": st.just("bernoulli"), "p": st.floats(0.0, 0.5)}),
    st.fixed_dictionaries(
        {
            "kind": st.just("gilbert_elliott"),
            "p": st.floats(0.0, 0.2),
            "r": st.floats(0.05, 1.0),
            "loss_bad": st.floats(0.0, 1.0),
            "loss_good": st.floats(0.0, 0.1),
        }
    ),
)
link = st.fixed_dictionaries(
    {
        "delay": delay,
        "loss": loss,
        "duplicate": st.floats(0.0, 0.3),
        "order": st.sampled_from(["timestamp", "fifo"]),
    }
)
trial = st.fixed_dictionaries(
    {
        "seed": st.integers(0, 2**31 - 1),
        "follower": st.fixed_dictionaries(
            {"environment": st.fixed_dictionaries({"damping": st.floats(-150.0, 150.0)})}
        ),
        "channel": st.fixed_dictionaries({"l2f": link, "f2l": link}),
    }
)
scenario = st.fixed_dictionaries(
    {
        "dof": st.integers(1, 6),
        "periods": st.sampled_from(PERIODS),
        "env_kind": st.sampled_from(["spring_damper", "spring_damper", "wall", "free", "operator"]),
        "force": st.sampled_from(["sines", "square", "impulse"]),
        "trials": st.lists(trial, min_size=1, max_size=3),
    }
)


def build(
    name: str, sc: dict[str, Any], duration: float = 1.5, options: dict[str, Any] | None = None
) -> list[config.Config]:
    dtl, dtf = sc["periods"]
    out = []
    for t in sc["trials"]:
        tree = {
            "dof": sc["dof"],
            "duration": duration,
            "seed": t["seed"],
            "stabilizer": {"name": name, "options": dict(options or {})},
            "leader": {"period": dtl, "force": {"kind": sc["force"], "start": 0.2}},
            "follower": {
                "period": dtf,
                "environment": {
                    "kind": sc["env_kind"],
                    "damping": t["follower"]["environment"]["damping"],
                    "position": 0.05,
                },
            },
            "channel": t["channel"],
        }
        out.append(config.from_dict(tree))
    return out


def held_sender_value(sender_t: np.ndarray, sender_v: np.ndarray, recv_t: np.ndarray, sender_first: bool) -> np.ndarray:
    """For each receive time, the sender's value at its last tick before it (0 if none)."""
    side = "right" if sender_first else "left"
    k = np.searchsorted(sender_t, recv_t, side=side) - 1
    out = np.where(k[:, None, None] >= 0, sender_v[np.maximum(k, 0)], 0.0)
    return out


def tol(*energies: np.ndarray) -> np.ndarray:
    scale = sum(np.abs(e) for e in energies)
    return 1e-9 + 1e-9 * scale


def check_invariants(name: str, res: SimResult) -> None:
    L, F = res.leader, res.follower
    finite = np.isfinite(L["e1_out"]).all() and np.isfinite(F["e2_out"]).all()
    if not finite:
        assert name in ("none", *CHANNEL_FAMILY), f"{name}: non-finite energies"
        return

    # Leader invariants, recomputed from energies and from Σ f0·v0·ΔT_L directly.
    port = np.cumsum(L["f0"] * L["v0"], axis=0) * res.configs[0].leader.period
    if name == "tbps2":
        inv = L["e1_in"] - L["e1_out"] + L["e_lc"] + L["e_hand"]
        assert (inv >= -tol(L["e1_in"], L["e1_out"], L["e_lc"], L["e_hand"])).all()
        assert (port + L["e_hand"] >= -1e-6 - 1e-9 * np.abs(L["e1_in"] + L["e1_out"] + L["e_lc"])).all()
    elif name == "tdpa-rad":
        inv = L["e1_in"] - L["e1_out"] + L["e_lc"]
        assert (inv >= -tol(L["e1_in"], L["e1_out"], L["e_lc"])).all()
        assert (port >= -1e-6 - 1e-9 * np.abs(L["e1_in"] + L["e1_out"] + L["e_lc"])).all()
    elif name in CHANNEL_FAMILY:
        inv = L["e_ret_rx"] - L["e1_out"] + L["e_lc"]
        assert (inv >= -tol(L["e_ret_rx"], L["e1_out"], L["e_lc"])).all()
    if get(name).law.leader_pc:
        assert (L["margin"] >= -tol(L["e1_in"], L["e1_out"], L["e_lc"], L["e_hand"], L["e_ret_rx"])).all()
        assert (L["alpha"] >= 0).all()
        # The PC never pushes harder than the received force: |f_Lc| = d/(ΔT_L·|v0|) ≤ |f1|,
        # up to the rounding of the energies d is computed from (a few ulps of their
        # scale), which that division amplifies at small |v0|.
        scale = np.abs(L["e1_in"]) + np.abs(L["e1_out"]) + np.abs(L["e_lc"]) + np.abs(L["e_ret_rx"]) + L["e_hand"]
        rounding = 1e-15 * scale / (res.configs[0].leader.period * np.maximum(np.abs(L["v0"]), 1e-300))
        assert (np.abs(L["f0"] - L["f1"]) <= np.abs(L["f1"]) * (1 + 1e-9) + 1e-6 + rounding).all()

    # Follower invariants.
    budgets = {
        "tdpa": F["e_in_rx"],
        "tdpa-cf": F["e_in_rx"],
        "tdpa-ps": F["e_in_rx"],
        "tdpa-eng": F["e_in_rx"] + F["e_lc_rx"],
        "tbps2": F["e_in_rx"] + F["e_hand_rx"],
    }
    if name in budgets:
        b = budgets[name]
        inv = b - F["e2_out"] + F["e_fc"]
        assert (inv >= -tol(b, F["e2_out"], F["e_fc"])).all()
        assert (F["margin"] >= -tol(b, F["e2_out"], F["e_fc"])).all()
    opts = res.configs[0].stabilizer.build_options()
    v_max = opts.drift_v_max if isinstance(opts, DriftOptions) and get(name).law.drift else 0.0
    assert (np.abs(F["v3"]) <= np.abs(F["v2"]) + v_max + 1e-9).all()

    # Received cumulative energies: non-decreasing, never above the most the sender had sent
    # (a saturated device can lower E_Lc, which the receiver, holding the largest, ignores).
    for rx, tx in (("e_in_rx", "e1_in"), ("e_hand_rx", "e_hand"), ("e_lc_rx", "e_lc")):
        assert (np.diff(F[rx], axis=0) >= 0).all()
        sent = held_sender_value(res.leader_t, np.maximum.accumulate(L[tx], axis=0), res.follower_t, sender_first=True)
        assert (F[rx] <= sent).all(), rx
    assert (np.diff(L["e_ret_rx"], axis=0) >= 0).all()
    sent = held_sender_value(res.follower_t, F["e_ret"], res.leader_t, sender_first=False)
    assert (L["e_ret_rx"] <= sent).all()


@pytest.mark.parametrize("name", sorted(REGISTRY))
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(sc=scenario)
def test_invariants_hold_at_every_tick(name: str, sc: dict[str, Any]) -> None:
    check_invariants(name, simulate(build(name, sc)))


@pytest.mark.parametrize("name", ["tbps2", "tdpa-eng", "tdpa-ps"])
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(sc=scenario, one_step=st.booleans())
def test_invariants_hold_with_the_position_reference(name: str, sc: dict[str, Any], one_step: bool) -> None:
    """The same invariants when drift is measured against the received leader position,
    with the bounded law and with the paper's one-step law."""
    opts: dict[str, Any] = {"drift_ref": "position"}
    if one_step:
        opts |= {"drift_tau": 0.0, "drift_v_max": 1000.0}
    res = simulate(build(name, sc, options=opts))
    check_invariants(name, res)
    F = res.follower
    # At every tick the half steps (a fresh message held), x2 is the received leader
    # position advanced by one tick of the received velocity (x0,rx is NaN before the
    # first message; in the safe state x2 is held and v2 recorded as 0).
    dt = res.configs[0].follower.period
    held = np.isfinite(F["x0_rx"])
    stepped = held & (F["fresh"] > 0.5)
    assert held[-1].all() and np.allclose(F["x2"][stepped], (F["x0_rx"] + dt * F["v2"])[stepped], atol=1e-12)


def test_assistive_extreme_tbps2_holds_and_stays_bounded() -> None:
    """B_e = −150, 0.5 s delay, lossy, reordering: the TBPS² leader invariant holds and
    the hand stays bounded (the operator port cannot be driven by the environment)."""
    sc = {
        "dof": 3,
        "periods": (1e-3, 1.25e-3),
        "env_kind": "spring_damper",
        "force": "impulse",
        "trials": [
            {
                "seed": 7,
                "follower": {"environment": {"damping": -150.0}},
                "channel": {
                    d: {
                        "delay": {"kind": "paper", "base": 0.5, "jitter": {"dist": "normal", "scale": 0.02}},
                        "loss": {"kind": "bernoulli", "p": 0.3},
                        "duplicate": 0.2,
                        "order": "timestamp",
                    }
                    for d in ("l2f", "f2l")
                },
            }
        ],
    }
    res = simulate(build("tbps2", sc, duration=10.0))
    check_invariants("tbps2", res)
    assert np.abs(res.leader["x0"]).max() < 5.0


def test_device_limits_bound_commands_and_the_margin_tells_the_truth() -> None:
    """f_max / v_max saturate what is rendered and commanded; the PC energies count what
    was actually rendered, so the leader margin equals the true port energy identity
    Σ f0·v0·ΔT + Ê_hand (TBPS²) at every tick, even while the limit binds."""
    from tbps_teleop.core import config
    from tbps_teleop.core.sim import simulate

    cfg = config.load(
        None,
        [
            "duration=5",
            "channel.l2f.delay.base=0.2",
            "channel.f2l.delay.base=0.2",
            "stabilizer.options.f_max=60",
            "stabilizer.options.v_max=0.8",
        ],
    )
    free = simulate([config.load(None, ["duration=5", "channel.l2f.delay.base=0.2", "channel.f2l.delay.base=0.2"])])
    res = simulate([cfg])
    L, F = res.leader, res.follower
    assert np.abs(free.leader["f0"]).max() > 60 and np.abs(free.follower["v3"]).max() > 0.8  # the limits bind
    assert np.abs(L["f0"]).max() <= 60.0 + 1e-12
    assert np.abs(F["v3"]).max() <= 0.8 + 1e-12
    port = np.cumsum(L["f0"] * L["v0"], axis=0) * cfg.leader.period + L["e_hand"]
    assert np.allclose(port, L["margin"], atol=1e-9)
    x3 = np.cumsum(F["v3"], axis=0) * cfg.follower.period
    assert np.allclose(x3, F["x3"], atol=1e-9)  # the follower's x3 is the saturated motion
