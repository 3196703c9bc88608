"""The paper's Sec. V experiment, simulated: 6-DoF teleoperation, TBPS² vs TDPA-CF.

Scenario (``configs/experiment.yaml``): 6 DoF at 1 kHz, one-way delay
``100 + 20·sin(t)`` ms each way, hand EoP bound ``ξ = 6.8`` Ns/m, the operator moves
along X, Y, Z, then rotates about X and Y, 10 s each (``axes`` force profile), and a
second operator at the follower resists (``operator`` environment). Axes 3..5 are
rotations, modelled like the translations (rad, rad/s, N·m per axis).

Per stabilizer and axis it reports the drift ``mean |x2 − x3|``, the largest drift,
Spearman(v2, v3) and Spearman(f1, f0) over the whole run, and draws
position tracking (leader ``x0``, follower ``x3``) and drift ``x2 − x3`` per axis, like
the paper's Figs. 17–20.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.config import Config, ConfigError

#: Axis names of the 6-DoF device.
AXES = ("X", "Y", "Z", "rot X", "rot Y", "rot Z")
#: Series each trial keeps.
RECORD = (
    "leader.x0",
    "leader.v0",
    "leader.f1",
    "leader.f0",
    "follower.x2",
    "follower.x3",
    "follower.v2",
    "follower.v3",
    "follower.f3",
    "follower.x0_rx",
    "follower.tracking_error",
)


def experiment_config(stabilizer: str, sets: Sequence[str] = (), path: str | Path | None = None) -> Config:
    """The Sec. V configuration for ``stabilizer`` with the paper's drift law
    (:data:`tbps_teleop.studies.grid.PAPER_DRIFT_LAW`; ``--set`` overrides applied last)."""
    from tbps_teleop.studies.grid import paper_tree

    path = path or cfgmod.shipped("experiment.yaml")
    return cfgmod.load(path, [f"stabilizer.name={stabilizer}", *sets], base=paper_tree({}, stabilizer))


def _run_one(cfg: Config) -> dict[str, Any]:
    from tbps_teleop.core.sim import simulate

    np.seterr(all="ignore")
    res = simulate([cfg], record=RECORD)
    out: dict[str, Any] = {"leader.t": res.leader_t, "follower.t": res.follower_t, "metrics": res.metrics()[0]}
    for side, d in (("leader", res.leader), ("follower", res.follower)):
        for k, v in d.items():
            out[f"{side}.{k}"] = np.asarray(v[:, 0], dtype=float)
    return out


def axis_metrics(series: dict[str, Any]) -> list[dict[str, float | None]]:
    """Per axis: drift mean and max (m), true tracking error mean, p95 and max (m),
    Spearman(v2, v3) and Spearman(f1, f0)."""
    from tbps_teleop.core.metrics import spearman, tracking_stats

    dx = series["follower.x2"] - series["follower.x3"]
    te_mean, te_p95, te_max = tracking_stats(np.abs(series["follower.tracking_error"]).T)
    sv = spearman(series["follower.v2"], series["follower.v3"])
    sf = spearman(series["leader.f1"], series["leader.f0"])
    rows = []
    for a in range(dx.shape[1]):

        def clean(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        rows.append(
            {
                "axis": AXES[a] if a < len(AXES) else str(a),
                "drift_mean_m": clean(float(np.abs(dx[:, a]).mean())),
                "drift_max_m": clean(float(np.abs(dx[:, a]).max())),
                "tracking_error_mean_m": clean(float(te_mean[a])),
                "tracking_error_p95_m": clean(float(te_p95[a])),
                "tracking_error_max_m": clean(float(te_max[a])),
                "spearman_v": clean(float(sv[a])),
                "spearman_f": clean(float(sf[a])),
                "max_abs_x3_m": clean(float(np.abs(series["follower.x3"][:, a]).max())),
            }
        )
    return rows


def run(
    stabilizers: Sequence[str] = ("tbps2", "tdpa-cf"), sets: Sequence[str] = (), workers: int | None = None
) -> dict[str, dict[str, Any]]:
    """Simulate the experiment for each stabilizer (in parallel processes)."""
    cfgs = [experiment_config(s, sets) for s in stabilizers]
    workers = min(len(cfgs), workers or os.cpu_count() or 1)
    if workers == 1:
        results = [_run_one(c) for c in cfgs]
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            results = list(pool.map(_run_one, cfgs))
    return dict(zip(stabilizers, results, strict=True))


def figures(results: dict[str, dict[str, Any]], out: Path) -> list[Path]:
    """Position tracking and drift per axis and stabilizer (PNG and SVG)."""
    from tbps_teleop.studies.figures import color, plt, save

    paths: list[Path] = []
    names = list(results)
    dof = next(iter(results.values()))["leader.x0"].shape[1]
    for kind in ("tracking", "drift"):
        fig, axes = plt.subplots(
            dof, len(names), figsize=(5.5 * len(names), 1.7 * dof), sharex=True, squeeze=False, layout="constrained"
        )
        for j, s in enumerate(names):
            r = results[s]
            tl, tf = r["leader.t"], r["follower.t"]
            step = max(1, len(tl) // 3000)
            for a in range(dof):
                ax = axes[a, j]
                if kind == "tracking":
                    ax.plot(tl[::step], r["leader.x0"][::step, a], color="k", lw=1, label="leader x0")
                    ax.plot(
                        tf[::step],
                        r["follower.x0_rx"][::step, a],
                        color="0.6",
                        lw=1,
                        ls="--",
                        label="leader x0 as received",
                    )
                    ax.plot(tf[::step], r["follower.x3"][::step, a], color=color(s), lw=1, label="follower x3")
                else:
                    dx = r["follower.x2"][:, a] - r["follower.x3"][:, a]
                    ax.plot(
                        tf[::step],
                        r["follower.tracking_error"][::step, a],
                        color="0.6",
                        lw=1,
                        label="true error x0,rx − x3",
                    )
                    ax.plot(tf[::step], dx[::step], color=color(s), lw=1, label="paper Δx = x2 − x3")
                ax.set_ylabel(AXES[a] if a < len(AXES) else str(a), fontsize=8)
                ax.grid(alpha=0.3)
                ax.tick_params(labelsize=7)
            axes[0, j].set_title(s)
            axes[-1, j].set_xlabel("t [s]")
        axes[0, 0].legend(fontsize=7, loc="upper right")
        title = "position tracking x0 / x3" if kind == "tracking" else "drift: paper Δx and true error"
        title += " [m, rad]"
        fig.suptitle(f"Sec. V experiment, simulated: {title} per axis")
        paths += save(fig, out, f"experiment_{kind}")
    return paths


def markdown(results: dict[str, dict[str, Any]], cfg: Config) -> str:
    """``experiment.md``: the scenario and the per-axis table."""
    d = cfg.channel.l2f.delay
    lines = [
        "# Sec. V experiment (simulated)",
        "",
        f"{cfg.dof} DoF, ΔT_L = {cfg.leader.period * 1e3:g} ms, ΔT_F = {cfg.follower.period * 1e3:g} ms, "
        f"{cfg.duration:g} s; delay {d.base * 1e3:g} + {d.amplitude * 1e3:g}·sin(t) ms each way; "
        f"ξ = {cfg.leader.xi:g} Ns/m; force `{cfg.leader.force.kind}` ({cfg.leader.force.amplitude:g} N, "
        f"{cfg.leader.force.segment:g} s per axis); environment `{cfg.follower.environment.kind}` "
        f"(K = {cfg.follower.environment.stiffness:g} N/m, B = {cfg.follower.environment.damping:g} Ns/m).",
        "",
        "Drift is the paper's Δx = x2 − x3; the true error is x0,rx − x3 (the leader position in the packet in "
        "use minus the follower's), in m or rad. Drift law: the paper's one step (τ ≤ ΔT_F, no cap).",
        "",
        "| stabilizer | axis | drift mean | drift max | true error mean | true error p95 | true error max "
        "| Spearman(v2, v3) | Spearman(f1, f0) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def f(x: float | None) -> str:
        return "–" if x is None else f"{x:.3g}"

    for s, r in results.items():
        for row in axis_metrics(r):
            lines.append(
                f"| `{s}` | {row['axis']} | {f(row['drift_mean_m'])} | {f(row['drift_max_m'])} | "
                f"{f(row['tracking_error_mean_m'])} | {f(row['tracking_error_p95_m'])} | "
                f"{f(row['tracking_error_max_m'])} | {f(row['spearman_v'])} | {f(row['spearman_f'])} |"
            )
    lines += ["", "Spearman is undefined (–) on an axis that never moves. Figures: `experiment_*.png`.", ""]
    return "\n".join(lines)


def write(results: dict[str, dict[str, Any]], cfg: Config, out: Path, draw: bool = True) -> list[Path]:
    """Write ``experiment.json``, ``experiment.md`` and the figures into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    data = {
        "format": "tbps-teleop experiment",
        "version": 1,
        "config": cfgmod.to_dict(cfg),
        "stabilizers": {s: {"metrics": r["metrics"], "axes": axis_metrics(r)} for s, r in results.items()},
    }
    paths = [out / "experiment.json", out / "experiment.md"]
    for p, text in zip(paths, (json.dumps(data, indent=1, sort_keys=True) + "\n", markdown(results, cfg)), strict=True):
        tmp = p.with_name(p.name + ".part")
        tmp.write_text(text)
        tmp.replace(p)
    if draw:
        paths += figures(results, out)
    return paths


def check_stabilizers(names: Sequence[str]) -> None:
    """:class:`ConfigError` naming an unknown stabilizer."""
    from tbps_teleop.core.stabilizers import REGISTRY

    for n in names:
        if n not in REGISTRY:
            raise ConfigError(f"--stabilizers: unknown stabilizer {n!r} (choose from {', '.join(REGISTRY)})")
