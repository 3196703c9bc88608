"""Each stabilizer half against ticks computed by hand (ΔT = 1 ms, one DoF)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tbps_teleop.core.messages import F2L, L2F
from tbps_teleop.core.stabilizers import REGISTRY, base, get, kernels
from tbps_teleop.core.stabilizers.base import DriftOptions
from tbps_teleop.core.stabilizers.tdpa_cf import CFOptions

DT = 1e-3


def a(x: float) -> np.ndarray:
    return np.array([[x]])


def f2l(f: float = 0.0, e_ret: float = 0.0) -> F2L:
    return F2L(f=a(f), e_ret=a(e_ret))


def l2f(v: float = 0.0, e_in: float = 0.0, e_hand: float = 0.0, e_lc: float = 0.0, x: float = 0.0) -> L2F:
    return L2F(v=a(v), e_in=a(e_in), e_hand=a(e_hand), e_lc=a(e_lc), x=a(x))


def halves(name: str, options: object | None = None, xi: float = 25.0):
    return get(name).make(DT, DT, xi, options)  # type: ignore[arg-type]


def follower_with_drift(name: str, dx: float, e_fc: float = 0.0, **opts: float):
    stab = get(name)
    _, fol = stab.make(DT, DT, 25.0, stab.options(**opts))
    s = fol.init((1, 1))._replace(x2=a(dx), e_fc=a(e_fc))
    return fol, s


# ---------------------------------------------------------------- leader


def test_channel_leader_pc_activation_dissipates_exactly_the_deficit() -> None:
    # p1 = f1·v0 = −10 W → E1out = 0.01 J; η = E_ret − E1out + E_Lc = −0.01 J.
    lead, _ = halves("tdpa")
    s, out = lead.step(lead.init((1, 1)), a(1.0), f2l(f=-10.0), a(0.0))
    assert s.e1_out[0, 0] == pytest.approx(0.01)
    assert out.alpha[0, 0] == pytest.approx(10.0)  # −η/(ΔT v0²) = 0.01/(1e-3·1)
    assert out.f0[0, 0] == pytest.approx(0.0)  # f1 + α v0 = −10 + 10
    assert s.e_lc[0, 0] == pytest.approx(0.01)
    assert out.margin[0, 0] == pytest.approx(0.0, abs=1e-15)


def test_channel_leader_uses_received_e_ret() -> None:
    lead, _ = halves("tdpa")
    _, out = lead.step(lead.init((1, 1)), a(1.0), f2l(f=-10.0, e_ret=0.004), a(0.0))
    assert out.alpha[0, 0] == pytest.approx(6.0)  # deficit 0.006 J
    assert out.margin[0, 0] == pytest.approx(0.0, abs=1e-15)


def test_tbps2_leader_hand_margin_absorbs_the_same_tick() -> None:
    # Ê_hand = ΔT ξ v0² = 1e-3·25·1 = 0.025 J covers E1out = 0.01 J: no PC action.
    lead, _ = halves("tbps2")
    s, out = lead.step(lead.init((1, 1)), a(1.0), f2l(f=-10.0), a(0.0))
    assert s.e_hand[0, 0] == pytest.approx(0.025)
    assert out.alpha[0, 0] == 0.0
    assert out.f0[0, 0] == -10.0
    assert out.margin[0, 0] == pytest.approx(0.015)


def test_tbps2_leader_activates_beyond_the_hand_margin() -> None:
    # f1 = −40 N: E1out = 0.04, Ê_hand = 0.025 → η = −0.015 → α = 15 Ns/m.
    lead, _ = halves("tbps2")
    s, out = lead.step(lead.init((1, 1)), a(1.0), f2l(f=-40.0), a(0.0))
    assert out.alpha[0, 0] == pytest.approx(15.0)
    assert out.f0[0, 0] == pytest.approx(-25.0)
    assert s.e_lc[0, 0] == pytest.approx(0.015)


def test_rad_leader_counts_its_own_input_energy() -> None:
    lead, _ = halves("tdpa-rad")
    s = lead.init((1, 1))._replace(e1_in=a(0.004))
    s, out = lead.step(s, a(1.0), f2l(f=-10.0, e_ret=100.0), a(0.0))  # E_ret is ignored
    assert out.alpha[0, 0] == pytest.approx(6.0)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_v0_zero_means_no_leader_action_and_no_energy(name: str) -> None:
    lead, _ = halves(name)
    s0 = lead.init((1, 1))._replace(e1_in=a(1.0))
    s, out = lead.step(s0, a(0.0), f2l(f=-50.0), a(0.0))
    assert out.alpha[0, 0] == 0.0 and out.f0[0, 0] == -50.0
    assert s.e1_out[0, 0] == 0.0 and s.e_hand[0, 0] == 0.0 and s.e_lc[0, 0] == 0.0


def test_cf_leader_follows_the_reference_energy_smoothly() -> None:
    # η = +0.01 J < E_ref = 0.05 J: dissipate (E_ref − η)·ΔT/τ, capped by ΔT α_max v0².
    opts = CFOptions(e_ref=0.05, tau_cf=0.05, alpha_max=20.0)
    lead, _ = halves("tdpa-cf", opts)
    # f1 = −30 N: E_out = 0.03 J this tick; η = 0.04 − 0.03 = 0.01 J.
    s = lead.init((1, 1))._replace(e_lc=a(0.04))
    s, out = lead.step(s, a(1.0), f2l(f=-30.0), a(0.0))
    want = min((0.05 - 0.01) * DT / 0.05, DT * 20.0 * 1.0, 0.03)
    assert s.e_lc[0, 0] - 0.04 == pytest.approx(want)
    assert out.alpha[0, 0] == pytest.approx(want / DT)
    # No outflow this tick (f1 = 0): nothing to take back, however far below E_ref.
    _, out = lead.step(lead.init((1, 1)), a(1.0), f2l(f=0.0), a(0.0))
    assert out.alpha[0, 0] == 0.0


def test_none_passes_force_through() -> None:
    lead, _ = halves("none")
    _, out = lead.step(lead.init((1, 1)), a(1.0), f2l(f=-1e6), a(0.0))
    assert out.f0[0, 0] == -1e6 and np.isnan(out.margin[0, 0])


# ---------------------------------------------------------------- follower


def test_follower_pc_activation() -> None:
    # p2 = f3 v2 = 10 W → E2out = 0.01; η = 0.001 − 0.01 = −0.009 →
    # v_Fc = 0.009/(ΔT·10) = 0.9 m/s, β = 0.09, v3 = 0.1 m/s.
    _, fol = halves("tdpa")
    s, out = fol.step(fol.init((1, 1)), a(10.0), l2f(v=1.0, e_in=0.001))
    assert out.v_fc[0, 0] == pytest.approx(0.9)
    assert out.beta[0, 0] == pytest.approx(0.09)
    assert out.v3[0, 0] == pytest.approx(0.1)
    assert s.e_fc[0, 0] == pytest.approx(0.009)
    assert out.margin[0, 0] == pytest.approx(0.0, abs=1e-15)
    assert s.x2[0, 0] == pytest.approx(1e-3) and s.x3[0, 0] == pytest.approx(1e-4)


def test_drift_correction_that_costs_energy_within_budget() -> None:
    # Δx = 1 cm, f3 = 5 N, η = 1 J: one-step law c = 0.01 m costs f3·c = 0.05 J.
    fol, s = follower_with_drift("tbps2", 0.01, drift_tau=0.0, drift_v_max=100.0)
    s, out = fol.step(s, a(5.0), l2f(v=0.0, e_in=1.0))
    assert out.v3[0, 0] == pytest.approx(10.0)  # c/ΔT
    assert s.e_fc[0, 0] == pytest.approx(-0.05)
    assert out.margin[0, 0] == pytest.approx(0.95)
    assert s.x2[0, 0] - s.x3[0, 0] == pytest.approx(0.0, abs=1e-15)


def test_drift_correction_limited_by_the_margin() -> None:
    # η = 0.02 J allows |c| ≤ η/|f3| = 0.004 m (the paper's Δx_max).
    fol, s = follower_with_drift("tbps2", 0.01, drift_tau=0.0, drift_v_max=100.0)
    s, out = fol.step(s, a(5.0), l2f(v=0.0, e_in=0.01, e_hand=0.01))
    assert out.v3[0, 0] == pytest.approx(4.0)
    assert out.margin[0, 0] == pytest.approx(0.0, abs=1e-15)
    assert s.x2[0, 0] - s.x3[0, 0] == pytest.approx(0.006)


def test_drift_correction_that_dissipates_is_free() -> None:
    # f3 = −5 N opposes the correction: f3·c = −0.05 J ≤ 0, allowed with zero margin.
    fol, s = follower_with_drift("tbps2", 0.01, drift_tau=0.0, drift_v_max=100.0)
    s, out = fol.step(s, a(-5.0), l2f(v=0.0))
    assert out.v3[0, 0] == pytest.approx(10.0)
    assert s.e_fc[0, 0] == pytest.approx(0.05)


def test_drift_correction_in_free_space_f3_zero() -> None:
    fol, s = follower_with_drift("tbps2", -0.02, drift_tau=0.0, drift_v_max=100.0)
    s, out = fol.step(s, a(0.0), l2f(v=1.0))
    assert out.v3[0, 0] == pytest.approx(1.0 - 20.0)
    assert s.e_fc[0, 0] == 0.0 and out.beta[0, 0] == 0.0
    assert s.x2[0, 0] - s.x3[0, 0] == pytest.approx(0.0, abs=1e-15)


def test_drift_correction_rate_limit_and_time_constant() -> None:
    # τ = 10 ms → gain ΔT/τ = 0.1: c = 1 mm; v_max = 0.5 m/s caps it at 0.5 mm.
    fol, s = follower_with_drift("tbps2", 0.01, drift_tau=0.01, drift_v_max=0.5)
    _, out = fol.step(s, a(0.0), l2f())
    assert out.v3[0, 0] == pytest.approx(0.5)
    fol, s = follower_with_drift("tdpa-ps", 0.01)  # PS defaults: τ = 50 ms, v_max 0.5 m/s
    _, out = fol.step(s, a(0.0), l2f())
    assert out.v3[0, 0] == pytest.approx(0.01 * DT / 0.05 / DT)


def test_no_drift_correction_while_the_pc_dissipates() -> None:
    fol, s = follower_with_drift("tbps2", 0.01, drift_tau=0.0, drift_v_max=100.0)
    s, out = fol.step(s, a(10.0), l2f(v=1.0, e_in=0.001))
    assert out.v3[0, 0] == pytest.approx(0.1)  # as in test_follower_pc_activation


def test_eng_budget_includes_leader_pc_energy() -> None:
    _, fol = halves("tdpa-eng")
    # Budget E1in + E_Lc = 0.012 J covers E2out = 0.01 J: no PC action.
    _, out = fol.step(fol.init((1, 1)), a(10.0), l2f(v=1.0, e_in=0.001, e_lc=0.011))
    assert out.v_fc[0, 0] == 0.0 and out.margin[0, 0] == pytest.approx(0.002)
    _, out = fol.step(fol.init((1, 1)), a(10.0), l2f(v=1.0, e_in=0.001))
    assert out.v_fc[0, 0] == pytest.approx(0.9)


def test_tbps2_budget_includes_hand_margin() -> None:
    _, fol = halves("tbps2")
    _, out = fol.step(fol.init((1, 1)), a(10.0), l2f(v=1.0, e_in=0.001, e_hand=0.004))
    assert out.v_fc[0, 0] == pytest.approx(0.5)  # deficit 0.005 J / (ΔT·10 N)


@pytest.mark.parametrize("name", ["tdpa", "tdpa-cf", "tdpa-ps", "tdpa-eng", "tbps2"])
def test_f3_zero_never_divides(name: str) -> None:
    _, fol = halves(name)
    s = fol.init((1, 1))._replace(e2_out=a(1.0))  # η < 0 already
    _, out = fol.step(s, a(0.0), l2f(v=1.0))
    assert np.isfinite(out.v3).all() and np.isfinite(out.beta).all()


@pytest.mark.parametrize("name", ["none", "tdpa-rad"])
def test_no_follower_pc_passes_velocity_through(name: str) -> None:
    _, fol = halves(name)
    _, out = fol.step(fol.init((1, 1)), a(1e3), l2f(v=3.0))
    assert out.v3[0, 0] == 3.0 and np.isnan(out.margin[0, 0])


# ---------------------------------------------------------------- batching


def _cell(i: int, j: int):
    return lambda x: x[i : i + 1, j : j + 1]


@pytest.mark.parametrize("ref", ["velocity", "position"])
@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_batched_step_equals_elementwise_steps(name: str, ref: str) -> None:
    """A (batch, dof) step gives exactly what separate scalar steps give."""
    rng = np.random.default_rng(1)
    stab = get(name)
    opts = stab.options()
    if isinstance(opts, DriftOptions):
        opts = stab.options(drift_tau=0.0, drift_v_max=10.0, drift_ref=ref)
    elif ref == "position":
        pytest.skip("no drift compensation")
    lead, fol = stab.make(DT, 1.25e-3, 25.0, opts)
    shape = (4, 6)
    v0, f1, e_ret = rng.normal(size=shape), rng.normal(size=shape) * 20, rng.random(shape) * 0.01
    f3, v2 = rng.normal(size=shape) * 20, rng.normal(size=shape)
    e_in, e_hand, e_lc = (rng.random(shape) * 0.01 for _ in range(3))
    x2, x0 = rng.normal(size=shape) * 0.01, rng.normal(size=shape) * 0.01
    _, lo = lead.step(lead.init(shape), v0, F2L(f1, e_ret), x0)
    _, fo = fol.step(fol.init(shape)._replace(x2=x2), f3, L2F(v2, e_in, e_hand, e_lc, x0))
    assert np.array_equal(lo.msg.x, x0)
    for i in range(shape[0]):
        for j in range(shape[1]):
            one = _cell(i, j)
            _, lo1 = lead.step(lead.init((1, 1)), one(v0), F2L(one(f1), one(e_ret)), one(x0))
            _, fo1 = fol.step(
                fol.init((1, 1))._replace(x2=one(x2)),
                one(f3),
                L2F(one(v2), one(e_in), one(e_hand), one(e_lc), one(x0)),
            )
            assert lo1.f0[0, 0] == lo.f0[i, j]
            assert fo1.v3[0, 0] == fo.v3[i, j]


def test_position_reference_pulls_the_follower_to_the_received_leader_position() -> None:
    """``drift_ref = position``: Δx = x0,rx − x3 (not x2 − x3), paid from the margin."""
    opts = get("tbps2").options(drift_tau=0.0, drift_v_max=100.0, drift_ref="position")
    _, fol = halves("tbps2", opts)
    s = fol.init((1, 1))._replace(x2=a(0.0), x3=a(0.0))
    s, out = fol.step(s, a(0.0), l2f(v=0.0, e_in=1.0, x=0.05))  # free space: the correction is free
    assert s.x3[0, 0] == pytest.approx(0.05) and s.x2[0, 0] == pytest.approx(0.05)
    s, out = fol.step(fol.init((1, 1)), a(10.0), l2f(v=0.0, e_in=0.0, x=0.05))  # f3·c > 0 costs: no margin
    assert out.v3[0, 0] == 0.0 and out.margin[0, 0] >= 0.0


def test_every_hook_is_compiled_and_reached_through_its_table() -> None:
    """The compiled halves reach each hook by index: every registered law's hooks are in
    the tables, and each table index calls exactly that hook."""
    for stab in REGISTRY.values():
        stab.law.check()
        assert stab.law.observe in kernels.OBSERVERS and stab.law.budget in kernels.BUDGETS
        assert stab.law.dissipation in kernels.DISSIPATIONS
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.normal(size=8)
        x[5:] = np.abs(x[5:]) + 0.1  # law parameters are positive
        for i, f in enumerate(kernels.OBSERVERS):
            np.testing.assert_equal(kernels.observe(i, *x[:5]), f(*x[:5]))
        for i, f in enumerate(kernels.BUDGETS):
            np.testing.assert_equal(kernels.budget(i, *x[:3]), f(*x[:3]))
        for i, f in enumerate(kernels.DISSIPATIONS):
            np.testing.assert_equal(kernels.dissipation(i, *x), f(*x))


def test_a_hook_that_is_not_compiled_is_refused() -> None:
    law = get("tdpa").law
    with pytest.raises(TypeError, match="observe"):
        dataclasses.replace(law, observe=lambda *a: 0.0).check()
    with pytest.raises(ValueError, match="budget"):
        dataclasses.replace(law, budget=base.no_budget).check()
