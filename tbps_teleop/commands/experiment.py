"""``teleop experiment``: the paper's Sec. V experiment, simulated."""

from __future__ import annotations

import argparse

from tbps_teleop.commands.paths import out_dir, parse_list
from tbps_teleop.core.config import ConfigError

#: ``teleop experiment --help``'s description.
DESCRIPTION = (
    "Simulate the paper's Sec. V experiment (configs/experiment.yaml): 6 DoF at 1 kHz, "
    "delay 100 + 20·sin(t) ms, ξ = 6.8 Ns/m, moves along X, Y, Z and rotations about X and Y, "
    "10 s each, a resisting second operator at the follower. Writes experiment.json, "
    "experiment.md and position-tracking and drift figures per axis."
)


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop experiment`` on ``p``."""
    p.add_argument("--stabilizers", default="tbps2,tdpa-cf", metavar="LIST", help="default: tbps2,tdpa-cf")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: every core)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.set_defaults(func=cmd_experiment)


def cmd_experiment(args: argparse.Namespace) -> int:
    """``teleop experiment``: see the subcommand's ``--help``."""
    import time

    from tbps_teleop.studies import experiment

    stabs = parse_list("--stabilizers", args.stabilizers)
    experiment.check_stabilizers(stabs)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    cfg = experiment.experiment_config(stabs[0], args.set)  # validates the overrides before the run
    out = out_dir(args.out)
    t0 = time.perf_counter()
    results = experiment.run(stabs, args.set, args.workers)
    wall = time.perf_counter() - t0
    paths = experiment.write(results, cfg, out, draw=not args.no_figures)
    for s, r in results.items():
        m = r["metrics"]
        print(f"{s}: drift {m['drift_mean_m']:.3g} m, Spearman v {m['spearman_v']:.3f}, f {m['spearman_f']:.3f}")
    print(f"simulated in {wall:.1f} s; wrote {', '.join(str(p) for p in paths)}")
    return 0
