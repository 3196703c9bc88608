"""Throughput of ``teleop grid`` against a plain per-trial scalar Python loop.

Measures, on this machine, in one run:

1. the full default study (``teleop grid`` defaults: resistive + assistive, all seven
   stabilizers, 16 × 16, 50 s at 1 kHz: 3,584 trials) with ``--workers`` processes,
   in trial-steps per second (trials × leader ticks / wall seconds);
2. the same shared code one trial at a time (``simulate`` with one configuration);
3. a plain scalar loop of the same model (TBPS², operator admittance, spring-damper
   environment, the paper's delay, one trial at a time with Python floats), checked
   to give the same metrics as :func:`teleop.sim.simulate` on a probe trial, and timed
   on a few trials.

    python bench/grid_throughput.py [--workers 2] [--scalar-trials 4] [--scalar-duration 10]

Prints a Markdown table for ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections import deque

import numpy as np
from scipy.stats import spearmanr

from teleop import config
from teleop.grid import GridSpec, run
from teleop.sim import METRIC_RECORD, simulate


def scalar_trial(delay: float, be: float, duration: float) -> dict[str, float]:
    """One TBPS² trial of the paper's benchmark in plain Python floats (1 DoF, 1 kHz)."""
    dt, dt_ns = 1e-3, 1_000_000
    n = round(duration / dt)
    m, b, k = 0.5, 50.0, 10.0  # operator
    xi, ke = 25.0, 80.0
    gain, cap, eps = dt / 0.01, 2.0 * dt, 1e-9  # drift_tau 10 ms, v_max 2 m/s
    x0 = v0 = 0.0
    e1_in = e1_out = e_hand = e_lc = 0.0
    e2_out = e_fc = e_ret = x2 = x3 = xr = vr = 0.0
    f1 = 0.0  # held follower message (f)
    v2 = r_in = r_hand = 0.0  # held leader message (v, E1in, Ê_hand)
    to_f: deque[tuple[int, int, tuple[float, float, float]]] = deque()
    to_l: deque[tuple[int, int, float]] = deque()
    seq_f = seq_l = -1
    v2s, v3s, f1s, f0s, drift = [], [], [], [], 0.0
    # Exogenous force and delays from numpy's sin/cos (as the simulator), so that both
    # runs see bit-identical inputs; the loop itself is plain Python.
    t_all = np.arange(n) * dt_ns * 1e-9
    force = (100.0 * (np.sin(0.5 * t_all) + np.cos(5.0 * t_all))).tolist()
    lag_ns = np.round((delay + 0.1 * delay * np.cos(t_all)) * 1e9).astype(np.int64).tolist()
    for i in range(n):
        t_ns = i * dt_ns
        # Leader tick: freshest follower message with floor(a/ΔT)+1 ≤ i.
        while to_l and to_l[0][0] // dt_ns + 1 <= i:
            _, s, f = to_l.popleft()
            if s > seq_f:
                seq_f, f1 = s, f
        p1 = f1 * v0
        e1_in += dt * max(p1, 0.0)
        e1_out += dt * max(-p1, 0.0)
        e_hand += (dt * xi) * (v0 * v0)
        eta = e1_in - e1_out + e_lc + e_hand
        d = -eta if eta < 0 and abs(v0) > eps else 0.0
        alpha = d / (dt * v0 * v0) if d > 0 else 0.0
        e_lc += d
        f0 = f1 + alpha * v0
        f1s.append(f1)
        f0s.append(f0)
        to_f.append((t_ns + lag_ns[i], i, (v0, e1_in, e_hand)))
        fs = force[i]
        v0 = (v0 + dt * (fs - f0 - k * x0) / m) / (1.0 + dt * b / m)
        x0 += dt * v0
        # Follower tick: freshest leader message with ceil(a/ΔT) ≤ i.
        while to_f and -(-to_f[0][0] // dt_ns) <= i:
            _, s, msg = to_f.popleft()
            if s > seq_l:
                seq_l, (v2, r_in, r_hand) = s, msg
        f3 = ke * xr + be * vr
        e2_out += dt * max(f3 * v2, 0.0)
        eta = r_in + r_hand - e2_out + e_fc
        d = -eta if eta < 0 and abs(f3) > eps else 0.0
        v_fc = d / (dt * f3) if d > 0 else 0.0
        e_fc += d
        if eta >= 0:
            c = min(max((x2 - x3) * gain, -cap), cap)
            cost, headroom = f3 * c, max(eta + d, 0.0)
            if cost > headroom:
                c *= headroom / cost
                cost = f3 * c
            v_fc -= c / dt
            e_fc -= cost
        v3 = v2 - v_fc
        e_ret += dt * max(-f3 * v3, 0.0)
        x2 += dt * v2
        x3 += dt * v3
        xr += dt * v3
        vr = v3
        to_l.append((t_ns + lag_ns[i], i, f3))
        v2s.append(v2)
        v3s.append(v3)
        drift += abs(x2 - x3)
    return {
        "drift_mean_m": drift / n,
        "spearman_v": float(spearmanr(v2s, v3s).statistic),
        "spearman_f": float(spearmanr(f1s, f0s).statistic),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--scalar-trials", type=int, default=4)
    ap.add_argument("--scalar-duration", type=float, default=10.0, help="s per scalar trial")
    args = ap.parse_args()

    probe = config.from_dict(
        {
            "duration": 5.0,
            "follower": {"environment": {"damping": 60.0}},
            "channel": {"l2f": {"delay": {"base": 0.2}}, "f2l": {"delay": {"base": 0.2}}},
        }
    )
    want = simulate([probe], record=METRIC_RECORD).metrics()[0]
    got = scalar_trial(0.2, 60.0, 5.0)
    for key, v in got.items():  # equal up to rounding (operation order, float32 ranks)
        assert abs(v - want[key]) < 1e-3, (key, v, want[key])

    t0 = time.perf_counter()
    for i in range(args.scalar_trials):
        scalar_trial(0.3 * i / max(1, args.scalar_trials - 1), 45.0, args.scalar_duration)
    scalar_wall = time.perf_counter() - t0
    scalar_rate = args.scalar_trials * round(args.scalar_duration / 1e-3) / scalar_wall

    # The same shared stabilizer/model code, one trial per simulate() call.
    t0 = time.perf_counter()
    for i in range(args.scalar_trials):
        cfg = config.from_dict(
            {
                "duration": args.scalar_duration,
                "channel": {"l2f": {"delay": {"base": 0.1 * i}}, "f2l": {"delay": {"base": 0.1 * i}}},
            }
        )
        simulate([cfg], record=METRIC_RECORD).metrics()
    single_wall = time.perf_counter() - t0
    single_rate = args.scalar_trials * round(args.scalar_duration / 1e-3) / single_wall

    res = run(GridSpec(), workers=args.workers, progress=False)
    rate = res.trial_steps / res.wall_s
    cpu = platform.processor() or platform.machine()
    print(f"# {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}")
    print("| run | trials | wall, s | trial-steps/s | vs scalar loop |")
    print("|---|---:|---:|---:|---:|")
    print(
        f"| plain scalar loop (TBPS², 1 process) | {args.scalar_trials} × {args.scalar_duration:g} s | "
        f"{scalar_wall:.1f} | {scalar_rate:,.0f} | 1× |"
    )
    print(
        f"| `teleop.sim.simulate`, one trial per call (1 process) | {args.scalar_trials} × "
        f"{args.scalar_duration:g} s | {single_wall:.1f} | {single_rate:,.0f} | {single_rate / scalar_rate:.2f}× |"
    )
    print(
        f"| `teleop grid` defaults, {res.workers} workers | {len(res.trials)} × 50 s (+14 showcase) | "
        f"{res.wall_s:.1f} | {rate:,.0f} | {rate / scalar_rate:.0f}× |"
    )


if __name__ == "__main__":
    main()
