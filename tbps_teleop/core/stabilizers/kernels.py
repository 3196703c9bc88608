"""The compiled tick of each half, per element, for every registered stabilizer.

:func:`leader_element` and :func:`follower_element` are the stabilizer halves: the
energy bookkeeping of the paper's terminals T1 and T2 around a stabilizer's hooks
(:class:`tbps_teleop.core.stabilizers.base.Law`). They work on one degree of freedom of one
trial (Python floats in, a tuple out), so that the same compiled code serves the
halves' batched :meth:`~tbps_teleop.core.stabilizers.halves.LeaderHalf.step`, the live nodes
(one trial per tick) and the simulator's compiled event loop (every trial, every
tick, in one call). A half's constants travel as one float64 vector
(:func:`leader_params`, :func:`follower_params`).

Leader, each tick (``ΔT_L = dt``), with ``p1 = f1·v0`` and ``f1`` the held received
force::

    E1in  += ΔT_L·max(p1, 0)        E1out += ΔT_L·max(−p1, 0)
    Ê_hand += ΔT_L·ξ·v0²
    η_L = observe(E1in, E1out, Ê_hand, E_Lc(k−1), E_ret,rx)
    d   = dissipation(η_L, v0, ΔT_L·max(−p1, 0), ...)     # ≥ −η_L where |v0| > ε
    α   = d / (ΔT_L·v0²),  f0 = f1 + α·v0,  E_Lc += d

so the leader invariant ``η_L + d ≥ 0`` holds after every tick.

Follower, each tick (``ΔT_F = dt``), with ``v2`` the held received velocity and the
tentative ``p2 = f3·v2``::

    E2out += ΔT_F·max(p2, 0)
    η_F = budget(E1in, Ê_hand, E_Lc received) − E2out + E_Fc(k−1)
    d   = dissipation(η_F, f3, ΔT_F·max(p2, 0), ...)      # ≥ −η_F where |f3| > ε
    v_Fc = d / (ΔT_F·f3),  E_Fc += d
    if drift compensation and η_F ≥ 0:      # c: wanted position correction, m
        c = clip(Δx·min(1, ΔT_F/τ), ±v_max·ΔT_F)
        if f3·c > 0:  |c| ≤ (η_F + d)/|f3|   # costs energy: paid from the margin
        v_Fc −= c/ΔT_F,  E_Fc −= f3·c      # f3·c ≤ 0 dissipates: free
    v3 = v2 − v_Fc,  x2 += ΔT_F·v2,  x3 += ΔT_F·v3
    E_ret += ΔT_F·max(−f3·v3, 0)

With ``drift_ref = position`` the desired position is re-anchored to the received
leader position every tick, ``x2 := x0,rx`` before ``x2 += ΔT_F·v2``, so
``Δx = x0,rx − x3`` (the true tracking error at the tick's start). The follower
invariant ``budget − E2out + E_Fc ≥ 0`` holds after every tick. The correction is
computed through ``v_Fc``, never by dividing by ``f3``: in free space it is free.

Device limits are saturations accounted as such (:class:`~tbps_teleop.core.stabilizers.base.Options`):
``E_Lc += ΔT_L·(f0_sat − f1)·v0``, ``E_Fc += ΔT_F·f3·(v2 − v3_sat)``.

The hooks are reached by index (:data:`OBSERVERS`, :data:`BUDGETS`,
:data:`DISSIPATIONS`): a compiled function that took another as an argument could not
be cached on disk, so each table below is matched by one ``if`` chain, and
``tests/test_stabilizer_ticks.py`` checks that the two agree.
"""

from __future__ import annotations

import math

import numpy as np

from tbps_teleop.core.compiler import Array, kernel
from tbps_teleop.core.stabilizers import tbps2, tdpa, tdpa_cf, tdpa_eng, tdpa_rad
from tbps_teleop.core.stabilizers.base import (
    DriftOptions,
    Law,
    Options,
    exact_dissipation,
    maximum,
    minimum,
    no_budget,
    no_observer,
)

#: Leader observers, by index.
OBSERVERS = (no_observer, tdpa.observe, tdpa_rad.observe, tbps2.observe)
#: Follower budgets, by index.
BUDGETS = (no_budget, tdpa.budget, tdpa_eng.budget, tbps2.budget)
#: Dissipation laws, by index.
DISSIPATIONS = (exact_dissipation, tdpa_cf.reference_following)


@kernel
def observe(i: int, e1_in: float, e1_out: float, e_hand: float, e_lc: float, e_ret_rx: float) -> float:
    """Observer ``OBSERVERS[i]``, J."""
    if i == 1:
        return tdpa.observe(e1_in, e1_out, e_hand, e_lc, e_ret_rx)
    if i == 2:
        return tdpa_rad.observe(e1_in, e1_out, e_hand, e_lc, e_ret_rx)
    if i == 3:
        return tbps2.observe(e1_in, e1_out, e_hand, e_lc, e_ret_rx)
    return no_observer(e1_in, e1_out, e_hand, e_lc, e_ret_rx)


@kernel
def budget(i: int, e_in: float, e_hand: float, e_lc: float) -> float:
    """Budget ``BUDGETS[i]``, J."""
    if i == 1:
        return tdpa.budget(e_in, e_hand, e_lc)
    if i == 2:
        return tdpa_eng.budget(e_in, e_hand, e_lc)
    if i == 3:
        return tbps2.budget(e_in, e_hand, e_lc)
    return no_budget(e_in, e_hand, e_lc)


@kernel
def dissipation(
    i: int, eta: float, y: float, outflow: float, dt: float, eps: float, p0: float, p1: float, p2: float
) -> float:
    """Dissipation law ``DISSIPATIONS[i]``, J."""
    if i == 1:
        return tdpa_cf.reference_following(eta, y, outflow, dt, eps, p0, p1, p2)
    return exact_dissipation(eta, y, outflow, dt, eps, p0, p1, p2)


# Leader constants, :func:`leader_params`.
L_OBSERVER, L_DISSIPATION, L_PC, L_DT, L_XI, L_EPS, L_FMAX, L_P0, L_P1, L_P2 = range(10)
# Follower constants, :func:`follower_params`.
F_BUDGET, F_DISSIPATION, F_PC, F_DRIFT, F_POSITION, F_DT, F_EPS, F_VMAX, F_GAIN, F_CAP, F_P0, F_P1, F_P2 = range(13)


def _index(table: tuple[object, ...], hook: object, what: str, law: Law) -> float:
    if hook not in table:
        raise ValueError(f"{law.name}: its {what} is not in tbps_teleop.core.stabilizers.kernels (add it to the table)")
    return float(table.index(hook))


def leader_params(law: Law, dt: float, xi: float, options: Options) -> Array:
    """The leader half's constants as the vector :func:`leader_element` reads.

    Args:
        law: The stabilizer.
        dt: Leader period ``ΔT_L``, s (> 0).
        xi: Lower bound of the operator's excess of passivity ``ξ``, Ns/m (≥ 0).
        options: The stabilizer's options.
    """
    if not dt > 0:
        raise ValueError(f"leader period must be > 0 s, got {dt!r}")
    if not xi >= 0:
        raise ValueError(f"xi must be >= 0 Ns/m, got {xi!r}")
    p = options.law_params("leader")
    return np.array(
        [
            _index(OBSERVERS, law.observe, "observer", law),
            _index(DISSIPATIONS, law.dissipation, "dissipation", law),
            float(law.leader_pc),
            dt,
            xi,
            options.eps_v,
            options.f_max,
            *p,
        ]
    )


def follower_params(law: Law, dt: float, options: Options) -> Array:
    """The follower half's constants as the vector :func:`follower_element` reads
    (``dt``: follower period ``ΔT_F``, s, > 0)."""
    if not dt > 0:
        raise ValueError(f"follower period must be > 0 s, got {dt!r}")
    gain = cap = 0.0
    position = False
    if law.drift:
        assert isinstance(options, DriftOptions), f"{law.name} compensates drift: it needs DriftOptions"
        gain = 1.0 if options.drift_tau <= dt else dt / options.drift_tau
        cap = options.drift_v_max * dt
        position = options.drift_ref == "position"
    p = options.law_params("follower")
    return np.array(
        [
            _index(BUDGETS, law.budget, "budget", law),
            _index(DISSIPATIONS, law.dissipation, "dissipation", law),
            float(law.follower_pc),
            float(law.drift),
            float(position),
            dt,
            options.eps_f,
            options.v_max,
            gain,
            cap,
            *p,
        ]
    )


@kernel
def leader_element(
    lp: Array, e1_in: float, e1_out: float, e_hand: float, e_lc: float, v0: float, f1: float, e_ret_rx: float
) -> tuple[float, float, float, float, float, float, float, float]:
    """One leader tick of one element (equations in the module docstring).

    Args:
        lp: Constants (:func:`leader_params`).
        e1_in, e1_out, e_hand, e_lc: The half's energies after the previous tick, J.
        v0: Operator velocity measured at this tick, m/s.
        f1: Held received force (after the node's gain), N.
        e_ret_rx: Held received ``E_ret`` (effective budget), J.

    Returns:
        ``(E1in, E1out, Ê_hand, E_Lc, f0, f_Lc, α, margin)`` after this tick (J, N,
        N, Ns/m, J; margin NaN without a PC).
    """
    dt = lp[L_DT]
    p1 = f1 * v0
    p_in = maximum(p1, 0.0)
    outflow = (p_in - p1) * dt  # ΔT_L·max(−p1, 0)
    vv = v0 * v0
    e1_in = e1_in + dt * p_in
    e1_out = e1_out + outflow
    e_hand = e_hand + (dt * lp[L_XI]) * vv
    f_max = lp[L_FMAX]
    if lp[L_PC] != 0.0:
        eta = observe(int(lp[L_OBSERVER]), e1_in, e1_out, e_hand, e_lc, e_ret_rx)
        d = dissipation(int(lp[L_DISSIPATION]), eta, v0, outflow, dt, lp[L_EPS], lp[L_P0], lp[L_P1], lp[L_P2])
        alpha = d / (dt * vv) if d > 0 else 0.0
        f_lc = alpha * v0
        f0 = f1 + f_lc
        if abs(f0) > f_max:  # device saturation: count what is rendered
            f0 = minimum(maximum(f0, -f_max), f_max)
            d = dt * (f0 - f1) * v0
            f_lc = f0 - f1
        margin = eta + d
        e_lc = e_lc + d
    else:
        alpha = f_lc = 0.0
        margin = math.nan
        f0 = minimum(maximum(f1, -f_max), f_max) if f_max < math.inf else f1
    return e1_in, e1_out, e_hand, e_lc, f0, f_lc, alpha, margin


@kernel
def follower_element(
    fp: Array,
    e2_out: float,
    e_fc: float,
    e_ret: float,
    x2: float,
    x3: float,
    f3: float,
    v2: float,
    e_in_rx: float,
    e_hand_rx: float,
    e_lc_rx: float,
    x_rx: float,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """One follower tick of one element (equations in the module docstring).

    Args:
        fp: Constants (:func:`follower_params`).
        e2_out, e_fc, e_ret: The half's energies after the previous tick, J.
        x2, x3: Desired and actual follower positions after the previous tick, m.
        f3: Environment force measured at this tick, N.
        v2: Held received velocity, m/s.
        e_in_rx, e_hand_rx, e_lc_rx: Held received energies (effective budgets), J.
        x_rx: Held received leader position, m.

    Returns:
        ``(E2out, E_Fc, E_ret, x2, x3, v3, v_Fc, β, margin)`` after this tick (J, m,
        m/s, m/(N·s), J; margin NaN without a PC).
    """
    dt = fp[F_DT]
    outflow = maximum(f3 * v2, 0.0) * dt  # ΔT_F·max(p2, 0)
    e2_out = e2_out + outflow
    v_max = fp[F_VMAX]
    ref = x_rx if fp[F_POSITION] != 0.0 else x2
    if fp[F_PC] != 0.0:
        b = budget(int(fp[F_BUDGET]), e_in_rx, e_hand_rx, e_lc_rx)
        eta = b - e2_out + e_fc
        d = dissipation(int(fp[F_DISSIPATION]), eta, f3, outflow, dt, fp[F_EPS], fp[F_P0], fp[F_P1], fp[F_P2])
        v_fc = d / (dt * f3) if d > 0 else 0.0
        e_fc = e_fc + d
        if fp[F_DRIFT] != 0.0:
            cap = fp[F_CAP]
            c = minimum(maximum((ref - x3) * fp[F_GAIN], -cap), cap)
            # |c| ≤ (η_F + d)/|f3| where the correction costs energy (f3·c > 0);
            # (η_F + d) ≥ 0 wherever the PC could act. Applied only where η_F ≥ 0.
            if eta >= 0:
                cost = f3 * c
                headroom = maximum(eta + d, 0.0)
                if cost > headroom:  # shrink the costly correction to what the margin pays
                    c = c * (headroom / cost)
                    cost = f3 * c
            else:
                c = cost = 0.0
            v_fc = v_fc - c / dt
            e_fc = e_fc - cost
        if abs(v2 - v_fc) > v_max:  # robot saturation: E_Fc counts the velocity removed
            v3_sat = minimum(maximum(v2 - v_fc, -v_max), v_max)
            e_fc = e_fc + dt * f3 * (v2 - v_fc - v3_sat)
            v_fc = v2 - v3_sat
        margin = b - e2_out + e_fc
    else:
        v_fc = v2 - minimum(maximum(v2, -v_max), v_max) if v_max < math.inf else 0.0
        margin = math.nan
    v3 = v2 - v_fc
    e_ret = e_ret - dt * minimum(f3 * v3, 0.0)
    x2 = ref + dt * v2
    x3 = x3 + dt * v3
    beta = v_fc / f3 if abs(f3) > fp[F_EPS] else 0.0
    return e2_out, e_fc, e_ret, x2, x3, v3, v_fc, beta, margin


@kernel
def leader_batch(
    lp: Array,
    e1_in: Array,
    e1_out: Array,
    e_hand: Array,
    e_lc: Array,
    v0: Array,
    f1: Array,
    e_ret_rx: Array,
    out: Array,
) -> None:
    """:func:`leader_element` over flat arrays; ``out`` is ``(8, n)``, rows in its return order."""
    for i in range(v0.shape[0]):
        r = leader_element(lp, e1_in[i], e1_out[i], e_hand[i], e_lc[i], v0[i], f1[i], e_ret_rx[i])
        for j in range(8):
            out[j, i] = r[j]


@kernel
def follower_batch(
    fp: Array,
    e2_out: Array,
    e_fc: Array,
    e_ret: Array,
    x2: Array,
    x3: Array,
    f3: Array,
    v2: Array,
    e_in_rx: Array,
    e_hand_rx: Array,
    e_lc_rx: Array,
    x_rx: Array,
    out: Array,
) -> None:
    """:func:`follower_element` over flat arrays; ``out`` is ``(9, n)``, rows in its return order."""
    for i in range(f3.shape[0]):
        r = follower_element(
            fp, e2_out[i], e_fc[i], e_ret[i], x2[i], x3[i], f3[i], v2[i], e_in_rx[i], e_hand_rx[i], e_lc_rx[i], x_rx[i]
        )
        for j in range(9):
            out[j, i] = r[j]


@kernel
def follower_margin(fp: Array, e2_out: float, e_fc: float, e_in_rx: float, e_hand_rx: float, e_lc_rx: float) -> float:
    """The follower invariant ``budget − E2out + E_Fc`` (J) of a half that did not tick
    (the safe state); NaN without a PC."""
    if fp[F_PC] == 0.0:
        return math.nan
    return budget(int(fp[F_BUDGET]), e_in_rx, e_hand_rx, e_lc_rx) - e2_out + e_fc
