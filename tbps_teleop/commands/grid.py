"""``teleop grid``: the paper's Sec. IV study, offline."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from tbps_teleop.commands.paths import out_dir, parse_list
from tbps_teleop.commands.report import write_report
from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.config import ConfigError

#: ``teleop grid --help``'s description.
DESCRIPTION = (
    "Run the paper's Sec. IV delay × B_e grids for each stabilizer (paper Table I settings "
    "by default) on all cores, then write results.json, arrays.npz, report.md (medians/IQR, "
    "Lilliefors normality, Wilcoxon TBPS² vs each with Holm-adjusted p, the paper's claims) and figures/ "
    "(PNG and SVG)."
)


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop grid`` on ``p``."""
    from tbps_teleop.studies.grid import ENV_RANGES, STABILIZERS

    p.add_argument(
        "--env",
        default="resistive,assistive",
        metavar="LIST",
        help=f"comma-separated environments from {', '.join(ENV_RANGES)} (default: both)",
    )
    p.add_argument(
        "--stabilizers", default=",".join(STABILIZERS), metavar="LIST", help="comma-separated (default: all seven)"
    )
    p.add_argument("--n", type=int, default=16, help="grid points per axis (default 16)")
    p.add_argument("--duration", type=float, default=50.0, metavar="S", help="trial length, s (default 50)")
    p.add_argument("--delay-max", type=float, default=0.3, metavar="S", help="largest base delay D, s (default 0.3)")
    p.add_argument("--be-min", type=float, metavar="NS_PER_M", help="smallest B_e (one --env only)")
    p.add_argument("--be-max", type=float, metavar="NS_PER_M", help="largest B_e (one --env only)")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: every core)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--config", metavar="FILE", help="base YAML configuration, or a shipped name (default: sim)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a base config key")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-showcases", action="store_true", help="skip the case and impulse trials")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the batches on a Dask cluster, e.g. tcp://10.0.0.5:8786 (pip install "
        "'tbps-teleop[dask]'; default: a local process pool)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output directory (created if missing); each batch is kept in DIR/partial/ as it finishes",
    )
    p.add_argument(
        "--resume",
        metavar="DIR",
        help="finish the partial run in DIR (its arguments; only the batches not yet kept run)",
    )
    p.set_defaults(func=cmd_grid)


def cmd_grid(args: argparse.Namespace) -> int:
    """``teleop grid``: see the subcommand's ``--help``."""
    from tbps_teleop.studies import grid
    from tbps_teleop.studies.batches import Checkpoint

    if (args.out is None) == (args.resume is None):
        raise ConfigError("give --out DIR for a new run or --resume DIR to finish a partial one")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.resume is not None:
        store = Checkpoint(args.resume)
        stored = dict(store.plan()["args"])
        stored.pop("planned_workers", None)
        try:
            spec = grid.GridSpec.from_args(stored)
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"--resume {args.resume}: bad stored arguments ({e})") from None
        return _run(args, spec, out_dir(args.resume), resume=True)
    envs = parse_list("--env", args.env)
    stabs = parse_list("--stabilizers", args.stabilizers)
    if (args.be_min is not None or args.be_max is not None) and len(envs) != 1:
        raise ConfigError("--be-min/--be-max need exactly one --env")
    ranges = []
    for e in envs:
        lo, hi = grid.ENV_RANGES.get(e, (0.0, 0.0))
        ranges.append((args.be_min if args.be_min is not None else lo, args.be_max if args.be_max is not None else hi))
    base = cfgmod.to_dict(cfgmod.load(args.config, args.set))  # validates the base now
    spec = grid.GridSpec(
        envs=envs,
        stabilizers=stabs,
        n=args.n,
        duration=args.duration,
        delay_max=args.delay_max,
        be_ranges=tuple(ranges),
        seed=args.seed,
        showcases=not args.no_showcases,
        base=base,
    )
    return _run(args, spec, out_dir(args.out), resume=False)


def _run(args: argparse.Namespace, spec: Any, out: Path, resume: bool) -> int:
    """Run (or finish) the grid ``spec`` into ``out`` and write every output."""
    import os
    import platform
    import time

    from tbps_teleop.studies import grid, report
    from tbps_teleop.studies.batches import Checkpoint

    t0 = time.perf_counter()
    result = grid.run(
        spec,
        workers=args.workers,
        progress=False if args.no_progress else None,
        scheduler=args.scheduler,
        checkpoint=out,
        resume=resume,
    )
    paths = grid.write(result, out)
    table = grid.table(result)
    t_fig = time.perf_counter()
    figs = write_report(table, out, not args.no_figures)
    t_end = time.perf_counter()
    run = {
        "wall_grid_s": round(result.wall_s, 3),
        "wall_figures_s": round(t_end - t_fig, 3),
        "wall_total_s": round(t_end - t0, 3),
        "workers": result.workers,
        "trials": len(result.trials),
        "trial_steps": result.trial_steps,
        "trial_steps_per_s": round(result.trial_steps / result.wall_s),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
    }
    (out / "run.json").write_text(json.dumps(run, indent=1) + "\n")
    for c in report.claims(table):
        print(f"claim {c.number}: {c.status}")
    print(
        f"{len(result.trials)} trials in {result.wall_s:.1f} s on {result.workers} workers "
        f"({run['trial_steps_per_s']:,} trial-steps/s); figures {t_end - t_fig:.1f} s"
    )
    files = ", ".join(str(p) for p in paths.values())
    print(f"wrote {files}, {out / 'report.md'}, {len(figs)} figures in {out / 'figures'}")
    Checkpoint(out).finish()
    return 0
