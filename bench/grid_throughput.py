"""Throughput of ``teleop grid`` against plain loops of the same model.

Measures, on this machine, in one run:

1. the full default study (``teleop grid`` defaults: resistive + assistive, all seven
   stabilizers, 16 × 16, 50 s at 1 kHz: 3,584 trials) with ``--workers`` processes,
   in trial-steps per second (trials × leader ticks / grid seconds);
2. per core: the TBPS² grid of 512 trials (``--lockstep-duration`` s each) in one
   worker, its kernels loaded (timed apart, part of the start-up in item 3), against
   the same trials in a plain vectorised numpy lock-step loop of the same equations
   (:func:`numpy_lockstep`, checked against the simulator on two trials);
3. the start-up of ``teleop grid`` (a four-trial grid of 10 ms trials, command to exit);
4. the same shared code one trial at a time (``simulate`` with one configuration);
5. a plain scalar loop of the same model (TBPS², operator admittance, spring-damper
   environment, the paper's delay, one trial at a time with Python floats), checked
   to give the same metrics as :func:`tbps_teleop.core.sim.simulate` on a probe trial, and timed
   on a few trials.

    python bench/grid_throughput.py [--workers 2] [--scalar-trials 4] [--scalar-duration 10]

Prints a Markdown table for ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import deque

import numpy as np
from scipy.stats import spearmanr

from tbps_teleop.core import config
from tbps_teleop.core.metrics import spearman
from tbps_teleop.core.sim import METRIC_RECORD, simulate
from tbps_teleop.studies.grid import GridSpec, run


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


def numpy_lockstep(delays: np.ndarray, bes: np.ndarray, duration: float) -> dict[str, np.ndarray]:
    """The trials of :func:`scalar_trial` in one plain vectorised numpy loop, all trials
    in lock-step (one array operation per equation per tick, trials on the array axis).

    Returns ``drift_mean_m`` and the recorded ``v2, v3, f1, f0`` (``(n, trials)``) for
    the Spearman coefficients, which are left out of the timing.
    """
    dt, dt_ns = 1e-3, 1_000_000
    n, nb = round(duration / dt), len(delays)
    m, b, k, xi, ke, eps = 0.5, 50.0, 10.0, 25.0, 80.0, 1e-9
    gain, cap = dt / 0.01, 2.0 * dt
    t_all = np.arange(n) * dt_ns * 1e-9
    force = 100.0 * (np.sin(0.5 * t_all) + np.cos(5.0 * t_all))
    lag = np.round((delays[None] + 0.1 * delays[None] * np.cos(t_all)[:, None]) * 1e9).astype(np.int64)
    arrive = np.arange(n, dtype=np.int64)[:, None] * dt_ns + lag  # (n, trials), increasing in time
    ticks = np.arange(n)
    # Freshest message held at each tick: leader floor(a/ΔT)+1 ≤ i, follower ceil(a/ΔT) ≤ i.
    held_l = np.stack([np.searchsorted(arrive[:, j] // dt_ns + 1, ticks, side="right") - 1 for j in range(nb)], 1)
    held_f = np.stack([np.searchsorted(-(-arrive[:, j] // dt_ns), ticks, side="right") - 1 for j in range(nb)], 1)
    cols = np.arange(nb)
    f3_hist, v0_hist, ein_hist, ehand_hist = (np.zeros((n + 1, nb)) for _ in range(4))  # row n: "none held"
    held_l[held_l < 0] = n
    held_f[held_f < 0] = n
    z = np.zeros(nb)
    x0, v0, e1_in, e1_out, e_hand, e_lc = (z.copy() for _ in range(6))
    e2_out, e_fc, e_ret, x2, x3, xr, vr, drift = (z.copy() for _ in range(8))
    v2s, v3s, f1s, f0s = (np.empty((n, nb)) for _ in range(4))
    for i in range(n):
        f1 = f3_hist[held_l[i], cols]
        p1 = f1 * v0
        e1_in += dt * np.maximum(p1, 0.0)
        e1_out += dt * np.maximum(-p1, 0.0)
        e_hand += (dt * xi) * (v0 * v0)
        eta = e1_in - e1_out + e_lc + e_hand
        d = np.where((eta < 0) & (np.abs(v0) > eps), -eta, 0.0)
        alpha = np.divide(d, dt * v0 * v0, out=np.zeros(nb), where=d > 0)
        e_lc += d
        f0 = f1 + alpha * v0
        f1s[i], f0s[i] = f1, f0
        v0_hist[i], ein_hist[i], ehand_hist[i] = v0, e1_in, e_hand
        v0 = (v0 + dt * (force[i] - f0 - k * x0) / m) / (1.0 + dt * b / m)
        x0 += dt * v0
        h = held_f[i]
        v2, r_in, r_hand = v0_hist[h, cols], ein_hist[h, cols], ehand_hist[h, cols]
        f3 = ke * xr + bes * vr
        e2_out += dt * np.maximum(f3 * v2, 0.0)
        eta = r_in + r_hand - e2_out + e_fc
        d = np.where((eta < 0) & (np.abs(f3) > eps), -eta, 0.0)
        v_fc = np.divide(d, dt * f3, out=np.zeros(nb), where=d > 0)
        e_fc += d
        c = np.minimum(np.maximum((x2 - x3) * gain, -cap), cap)
        cost, headroom = f3 * c, np.maximum(eta + d, 0.0)
        over = cost > headroom
        c = np.where(over, c * np.divide(headroom, cost, out=np.ones(nb), where=over), c)
        c = np.where(eta >= 0, c, 0.0)
        v_fc -= c / dt
        e_fc -= f3 * c
        v3 = v2 - v_fc
        e_ret += dt * np.maximum(-f3 * v3, 0.0)
        x2 += dt * v2
        x3 += dt * v3
        xr += dt * v3
        vr = v3
        f3_hist[i] = f3
        v2s[i], v3s[i] = v2, v3
        drift += np.abs(x2 - x3)
    return {"drift_mean_m": drift / n, "v2": v2s, "v3": v3s, "f1": f1s, "f0": f0s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--scalar-trials", type=int, default=4)
    ap.add_argument("--scalar-duration", type=float, default=10.0, help="s per scalar trial")
    ap.add_argument("--lockstep-duration", type=float, default=20.0, help="s per trial of the per-core comparison")
    args = ap.parse_args()

    # Per core: the 512 TBPS² trials, grid (1 worker) vs numpy lock-step, both in a warm
    # process. The first kernel call of a process loads the compiled kernels from the cache
    # (numba's registries and scipy.linalg, which numba imports): timed apart, as start-up.
    t0 = time.perf_counter()
    run(GridSpec(stabilizers=("tbps2",), n=2, duration=0.01, showcases=False), workers=1, progress=False)
    load = time.perf_counter() - t0
    spec = GridSpec(stabilizers=("tbps2",), duration=args.lockstep_duration, showcases=False)
    one = run(spec, workers=1, progress=False)
    cfgs = [t.config for t in one.trials]
    delays = np.array([c.channel.l2f.delay.base for c in cfgs])
    bes = np.array([c.follower.environment.damping for c in cfgs])
    check = numpy_lockstep(delays[[5, 300]], bes[[5, 300]], 5.0)
    ref = simulate([dataclasses.replace(cfgs[i], duration=5.0) for i in (5, 300)], record=METRIC_RECORD).metrics()
    sv = spearman(check["v2"], check["v3"])
    for j in range(2):  # equal up to rounding (operation order, float32 ranks)
        assert abs(check["drift_mean_m"][j] - ref[j]["drift_mean_m"]) < 1e-6, (check["drift_mean_m"][j], ref[j])
        assert abs(sv[j] - ref[j]["spearman_v"]) < 1e-3, (sv[j], ref[j]["spearman_v"])
    t0 = time.perf_counter()
    numpy_lockstep(delays, bes, args.lockstep_duration)
    lock_wall = time.perf_counter() - t0
    steps = len(cfgs) * round(args.lockstep_duration / 1e-3)
    grid_rate, lock_rate = steps / one.wall_s, steps / lock_wall

    with tempfile.TemporaryDirectory() as tmp:  # start-up: a four-trial grid, command to exit
        t0 = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "tbps_teleop",
                "grid",
                "--env",
                "resistive",
                "--stabilizers",
                "tbps2",
                "--n",
                "2",
                "--duration",
                "0.01",
                "--no-figures",
                "--no-showcases",
                "--no-progress",
                "--workers",
                "1",
                "--out",
                tmp,
            ],
            check=True,
            capture_output=True,
        )
        startup = time.perf_counter() - t0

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
        f"| `tbps_teleop.core.sim.simulate`, one trial per call (1 process) | {args.scalar_trials} × "
        f"{args.scalar_duration:g} s | {single_wall:.1f} | {single_rate:,.0f} | {single_rate / scalar_rate:.2f}× |"
    )
    print(
        f"| `teleop grid` defaults, {res.workers} workers | {len(res.trials)} × 50 s (+14 showcase) | "
        f"{res.wall_s:.1f} | {rate:,.0f} | {rate / scalar_rate:.0f}× |"
    )
    print()
    print("| per core (1 process) | trials | wall, s | trial-steps/s | vs numpy lock-step |")
    print("|---|---:|---:|---:|---:|")
    print(
        f"| plain numpy lock-step loop (TBPS²) | {len(cfgs)} × {args.lockstep_duration:g} s | {lock_wall:.1f} | "
        f"{lock_rate:,.0f} | 1× |"
    )
    print(
        f"| `teleop grid` TBPS², 1 worker | {len(cfgs)} × {args.lockstep_duration:g} s | {one.wall_s:.1f} | "
        f"{grid_rate:,.0f} | {grid_rate / lock_rate:.1f}× |"
    )
    print()
    print(
        f"`teleop grid` start-up: a four-trial grid (10 ms of simulated time each), command to exit: "
        f"{startup:.2f} s; the kernels' first load in a process (in both): {load:.2f} s"
    )


if __name__ == "__main__":
    main()
