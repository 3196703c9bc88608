"""The paper's Sec. IV delay × B_e grids with this project's reading; prints medians.

Until ``teleop grid`` (issue 3) exists, this reproduces the tables quoted in
``docs/algorithms.md``:

    python bench/paper_grid.py [--n 16] [--duration 50] > docs/results/grid-medians.md
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from teleop import config
from teleop.sim import METRIC_RECORD as RECORD
from teleop.sim import simulate

GROUPS = {
    "resistive": ((0.0, 90.0), ("tbps2", "tdpa", "tdpa-cf", "tdpa-ps", "tdpa-eng", "tdpa-rad", "none")),
    "assistive": ((-90.0, 0.0), ("tbps2", "tdpa-rad")),
}


def grid(name: str, be_range: tuple[float, float], n: int, duration: float) -> list[dict]:
    cfgs = [
        config.from_dict(
            {
                "duration": duration,
                "stabilizer": {"name": name},
                "follower": {"environment": {"damping": float(be)}},
                "channel": {"l2f": {"delay": {"base": float(d)}}, "f2l": {"delay": {"base": float(d)}}},
            }
        )
        for d in np.linspace(0.0, 0.3, n)
        for be in np.linspace(*be_range, n)
    ]
    return simulate(cfgs, record=RECORD).metrics()


def stat(rows: list[dict], key: str) -> str:
    v = np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)
    ok = np.isfinite(v)
    if not ok.any():
        return "diverged"
    q1, q2, q3 = np.percentile(v[ok], [25, 50, 75])
    bad = "" if ok.all() else f" ({(~ok).sum()} diverged)"
    return f"{q2:.3g} [{q1:.3g}, {q3:.3g}]{bad}"


def unbounded(rows: list[dict]) -> int:
    """Trials whose follower left ±100 m (or overflowed): diverged."""
    return sum(1 for r in rows if r["max_abs_x3_m"] is None or r["max_abs_x3_m"] > 100.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16, help="grid points per axis")
    ap.add_argument("--duration", type=float, default=50.0, help="trial length, s")
    args = ap.parse_args()
    np.seterr(over="ignore", invalid="ignore")  # diverging baselines overflow; counted as unbounded
    print(f"Grid {args.n} × {args.n}, {args.duration:g} s trials at 1 kHz, D ∈ [0, 0.3] s; "
          "median [IQR] over the grid.\n")  # fmt: skip
    for env, (be_range, names) in GROUPS.items():
        print(f"### {env} (B_e ∈ [{be_range[0]:g}, {be_range[1]:g}] Ns/m)\n")
        print("| stabilizer | drift_mean_m | spearman_v | spearman_f | unbounded trials |")
        print("|---|---|---|---|---:|")
        for name in names:
            t0 = time.perf_counter()
            rows = grid(name, be_range, args.n, args.duration)
            print(f"| `{name}` | {stat(rows, 'drift_mean_m')} | {stat(rows, 'spearman_v')} | "
                  f"{stat(rows, 'spearman_f')} | {unbounded(rows)} |", flush=True)  # fmt: skip
            print(f"{env}/{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        print()


if __name__ == "__main__":
    main()
