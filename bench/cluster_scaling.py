"""Scaling of grids and live studies: local pool against a Dask cluster on loopback,
1 against 2 workers, side by side in one run.

    python bench/cluster_scaling.py [--n 8] [--duration 20] [--study-seconds 5]

Grid: ``teleop grid --n N --duration D`` (both environments, all seven stabilizers, no
figures or showcases), wall time of the grid part (``run.json``). Study: a 2 × 2 sweep
of ``--study-seconds`` runs for two stabilizers with ``--workers 1`` and ``2`` (local)
and on 1 and 2 Dask workers, wall time and the leader's loop lateness p99 and max over
every run (from the recordings): what running trios side by side does to their timing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from tbps_teleop.runtime.launch import command
from tbps_teleop.runtime.recording import load
from tbps_teleop.studies.batches import LoopbackCluster

ROOT = Path(__file__).resolve().parents[1]
SWEEP = """
duration: {seconds}
netem:
  l2f: {{delay: {{kind: constant, base: 0.02}}}}
  f2l: {{delay: {{kind: constant, base: 0.02}}}}
events:
  - {{at: 1.0, blackout: {{duration: 0.3, direction: both}}}}
sweep:
  events.0.blackout.duration: [0.2, 0.6]
"""


def grid(out: Path, n: int, duration: float, extra: list[str]) -> float:
    subprocess.run(
        [
            *command(),
            "grid",
            "--n",
            str(n),
            "--duration",
            str(duration),
            "--no-figures",
            "--no-showcases",
            "--no-progress",
            "--out",
            str(out),
            *extra,
        ],
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    return float(json.loads((out / "run.json").read_text())["wall_grid_s"])


def study(out: Path, scenario: Path, extra: list[str]) -> tuple[float, float, float]:
    t0 = time.perf_counter()
    subprocess.run(
        [
            *command(),
            "study",
            "--scenario",
            str(scenario),
            "--stabilizers",
            "tbps2,tdpa-cf",
            "--no-figures",
            "--no-progress",
            "--out",
            str(out),
            *extra,
        ],
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    wall = time.perf_counter() - t0
    late = np.concatenate([load(p)["lateness"] for p in (out / "runs").glob("*/leader.rec")])
    return wall, float(np.percentile(late, 99)), float(late.max())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--study-seconds", type=float, default=5.0)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    scn = tmp / "sweep.yaml"
    scn.write_text(SWEEP.format(seconds=a.study_seconds))
    trials = 2 * 7 * a.n * a.n
    print(f"grid: {trials} trials × {a.duration:g} s; study: 4 conditions×stabilizers × {a.study_seconds:g} s")
    print("| where | workers | grid wall [s] | study wall [s] | leader lateness p99 / max [ms] |")
    print("|---|---:|---:|---:|---|")
    for where in ("local", "dask"):
        for w in (1, 2):
            c = LoopbackCluster(w) if where == "dask" else None
            extra = ["--scheduler", c.address] if c is not None else ["--workers", str(w)]
            try:
                g = grid(tmp / f"g-{where}-{w}", a.n, a.duration, extra)
                s, p99, mx = study(tmp / f"s-{where}-{w}", scn, extra)
            finally:
                if c is not None:
                    c.close()
            print(f"| {where} | {w} | {g:.1f} | {s:.1f} | {p99 * 1e3:.2f} / {mx * 1e3:.1f} |", flush=True)


if __name__ == "__main__":
    main()
