"""The ``teleop`` command.

``teleop sim``: one offline trial of the paper's benchmark (or any configuration),
printing its metrics; ``--out`` saves the time series (see ``docs/formats.md``).

Exit codes: 0 success, 2 bad input (the message names the key, flag or file).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from teleop import config as cfgmod
from teleop.config import Config, ConfigError
from teleop.stabilizers import REGISTRY

#: ``--env`` presets: the environment's default damping and the allowed sign.
ENV_PRESETS = {"resistive": 12.0, "assistive": -100.0}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 as well; keep its format
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _add_sim(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim",
        help="run one offline trial and print its metrics",
        description="Run one offline trial of leader and follower halves through a simulated "
        "channel (paper Sec. IV benchmark by default) and print its metrics.",
    )
    p.add_argument("--stabilizer", choices=sorted(REGISTRY), help="stabilizer (default: tbps2)")
    p.add_argument("--delay", type=float, metavar="S", help="base one-way delay D each way, s")
    p.add_argument("--be", type=float, metavar="NS_PER_M", help="environment damping B_e, Ns/m")
    p.add_argument("--duration", type=float, metavar="S", help="simulated time, s (default 50)")
    p.add_argument(
        "--env",
        choices=sorted(ENV_PRESETS),
        help="resistive (B_e >= 0, default 12) or assistive (B_e <= 0, default -100)",
    )
    p.add_argument("--force", choices=("sines", "square", "impulse", "axes", "zero"), help="exogenous force profile")
    p.add_argument("--dof", type=int, help="degrees of freedom, 1..6")
    p.add_argument("--seed", type=int, help="seed of every random draw")
    p.add_argument("--config", metavar="FILE", help="YAML configuration (see configs/sim.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key (repeatable)")
    p.add_argument("--out", metavar="FILE", help="save the time series (.npz)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_sim)


def _sim_sets(args: argparse.Namespace) -> list[str]:
    """CLI flags as ``key=value`` overrides (applied before ``--set``)."""
    sets: list[str] = []
    if args.stabilizer is not None:
        sets.append(f"stabilizer.name={args.stabilizer}")
    if args.delay is not None:
        sets += [f"channel.l2f.delay.base={args.delay}", f"channel.f2l.delay.base={args.delay}"]
    if args.env is not None and args.be is None:
        sets.append(f"follower.environment.damping={ENV_PRESETS[args.env]}")
    if args.be is not None:
        sets.append(f"follower.environment.damping={args.be}")
    for flag, key in (
        ("duration", "duration"),
        ("dof", "dof"),
        ("seed", "seed"),
        ("force", "leader.force.kind"),
    ):
        if getattr(args, flag) is not None:
            sets.append(f"{key}={getattr(args, flag)}")
    return sets + list(args.set)


def _check_env(args: argparse.Namespace, cfg: Config) -> None:
    be = cfg.follower.environment.damping
    if args.env == "resistive" and be < 0:
        raise ConfigError(f"--env resistive needs B_e >= 0, got follower.environment.damping={be}")
    if args.env == "assistive" and be > 0:
        raise ConfigError(f"--env assistive needs B_e <= 0, got follower.environment.damping={be}")


def check_out(path: str | Path) -> Path:
    """``path`` as an ``--out`` target; :class:`ConfigError` if it cannot be written."""
    p = Path(path)
    if p.suffix != ".npz":
        raise ConfigError(f"--out {p}: the file must end in .npz")
    if not p.parent.is_dir():
        raise ConfigError(f"--out {p}: directory {p.parent} does not exist")
    return p


def save_series(path: str | Path, res: Any, trial: int = 0) -> Path:
    """Write one trial's time series to ``path`` as ``.npz`` (``docs/formats.md``).

    The file is written under a temporary name and renamed, so a reader never sees
    half a file.
    """
    from teleop.node import SCALAR_SERIES

    p = check_out(path)
    arrays: dict[str, np.ndarray] = {"leader_t": res.leader_t, "follower_t": res.follower_t}
    for side, series in (("leader", res.leader), ("follower", res.follower)):  # per-trial scalars: (n, 1)
        arrays.update(
            {f"{side}_{k}": v[:, trial, :1] if k in SCALAR_SERIES else v[:, trial] for k, v in series.items()}
        )
    arrays["config_json"] = np.array(json.dumps(cfgmod.to_dict(res.configs[trial])))
    tmp = p.with_name(p.name + ".part.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(p)
    return p


def cmd_sim(args: argparse.Namespace) -> int:
    """``teleop sim``: see the subcommand's ``--help``."""
    from teleop.sim import simulate

    cfg = cfgmod.load(args.config, _sim_sets(args))
    _check_env(args, cfg)
    if args.out is not None:  # validate before the (possibly long) run
        check_out(args.out)
    from tqdm import tqdm

    n_events = round(cfg.duration / cfg.leader.period) + round(cfg.duration / cfg.follower.period)
    with tqdm(total=n_events, desc="sim", unit="tick", unit_scale=True, disable=None, leave=False) as bar:
        res = simulate([cfg], progress=lambda i: bar.update(i - bar.n))
    row: dict[str, Any] = {
        "stabilizer": cfg.stabilizer.name,
        "delay_s": cfg.channel.l2f.delay.base,
        "be_ns_per_m": cfg.follower.environment.damping,
        "environment": cfg.follower.environment.kind,
        "force": cfg.leader.force.kind,
        "duration_s": cfg.duration,
        "dof": cfg.dof,
        "leader_period_s": cfg.leader.period,
        "follower_period_s": cfg.follower.period,
        "seed": cfg.seed,
    }
    row.update(res.metrics()[0])
    if args.out is not None:
        row["out"] = str(save_series(args.out, res))
    if args.json:
        print(json.dumps(row))
    else:
        width = max(map(len, row))
        for k, v in row.items():
            print(f"{k:<{width}}  {v:.6g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return 0


def _add_grid(sub: argparse._SubParsersAction) -> None:
    from teleop.grid import ENV_RANGES, STABILIZERS

    p = sub.add_parser(
        "grid",
        help="run the paper's delay × B_e grids: results, statistics, claims, figures",
        description="Run the paper's Sec. IV delay × B_e grids for each stabilizer (paper Table I settings "
        "by default) on all cores, then write results.json, arrays.npz, report.md (medians/IQR, "
        "Kolmogorov–Smirnov, Wilcoxon TBPS² vs each, the paper's claims) and figures/ (PNG and SVG).",
    )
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
    p.add_argument("--config", metavar="FILE", help="base YAML configuration (default: configs/sim.yaml values)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a base config key")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-showcases", action="store_true", help="skip the case and impulse trials")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.set_defaults(func=cmd_grid)


def _list(flag: str, text: str) -> tuple[str, ...]:
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    if not items:
        raise ConfigError(f"{flag}: give at least one name")
    return items


def out_dir(path: str) -> Path:
    """``--out DIR``, created now so that a long run cannot fail at the end."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"--out {p}: exists and is not a directory")
    if not p.parent.is_dir():
        raise ConfigError(f"--out {p}: directory {p.parent} does not exist")
    p.mkdir(exist_ok=True)
    return p


def cmd_grid(args: argparse.Namespace) -> int:
    """``teleop grid``: see the subcommand's ``--help``."""
    import os
    import platform
    import time

    from teleop import grid, report

    envs = _list("--env", args.env)
    stabs = _list("--stabilizers", args.stabilizers)
    if (args.be_min is not None or args.be_max is not None) and len(envs) != 1:
        raise ConfigError("--be-min/--be-max need exactly one --env")
    ranges = []
    for e in envs:
        lo, hi = grid.ENV_RANGES.get(e, (0.0, 0.0))
        ranges.append((args.be_min if args.be_min is not None else lo, args.be_max if args.be_max is not None else hi))
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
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
    out = out_dir(args.out)
    t0 = time.perf_counter()
    result = grid.run(spec, workers=args.workers, progress=False if args.no_progress else None)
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
    return 0


def _add_study(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "study",
        help="live fault/jitter study: real leader, follower and proxy through a scenario, per stabilizer",
        description="Run the real leader, follower and netem proxy headless through a study scenario "
        "(see teleop/study.py) once per stabilizer and repeat, then write results.json, arrays.npz, "
        "report.md and figures like teleop grid. Runs are sequential (live processes need the cores).",
    )
    p.add_argument("--scenario", required=True, metavar="FILE", help="study scenario YAML")
    p.add_argument("--stabilizers", default="tbps2,tdpa-cf", metavar="LIST", help="default: tbps2,tdpa-cf")
    p.add_argument("--repeat", type=int, default=1, metavar="N", help="runs per stabilizer (proxy seeds differ)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.set_defaults(func=cmd_study)


def cmd_study(args: argparse.Namespace) -> int:
    """``teleop study``: see the subcommand's ``--help``."""
    from teleop import figures, study
    from teleop.experiment import check_stabilizers

    stabs = _list("--stabilizers", args.stabilizers)
    check_stabilizers(stabs)
    if args.repeat < 1:
        raise ConfigError(f"--repeat must be >= 1, got {args.repeat}")
    scn = study.load_scenario(args.scenario)
    out = out_dir(args.out)
    try:
        result = study.run(scn, stabs, args.repeat, out, progress=False if args.no_progress else None)
    except study.StudyError as e:
        print(f"teleop study: error: {e}", file=sys.stderr)
        return 1
    tmp = out / "results.json.part"
    tmp.write_text(json.dumps(study.results_json(result), indent=1, sort_keys=True) + "\n")
    tmp.replace(out / "results.json")
    table = study.table(result)
    arrays = {f"{env}/{s}/{m}": v for env, by in table.values.items() for s, ms in by.items() for m, v in ms.items()}
    np.savez_compressed(out / "arrays.part.npz", **arrays)
    (out / "arrays.part.npz").replace(out / "arrays.npz")
    figs = write_report(table, out, figures_too=False)
    if not args.no_figures:
        figs = figures.box_plots(table, out / "figures") + study.tracking_figures(result, out / "figures")
    for s in stabs:
        m = result.runs[s][0]["metrics"]
        print(f"{s}: drift {m['drift_mean_m']:.3g} m, Spearman v {m['spearman_v']:.3f}, f {m['spearman_f']:.3f}")
    print(f"{len(stabs) * args.repeat} live runs in {result.wall_s:.1f} s; wrote {out / 'report.md'}, "
          f"{out / 'results.json'}, {len(figs)} figures")  # fmt: skip
    return 0


def _add_report(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="re-render report.md and figures of a finished teleop grid run",
        description="Rebuild DIR/report.md and DIR/figures from DIR/results.json, arrays.npz and "
        "showcases.npz (no simulation).",
    )
    p.add_argument("dir", metavar="DIR", help="the --out directory of teleop grid")
    p.add_argument("--no-figures", action="store_true", help="only report.md")
    p.set_defaults(func=cmd_report)


def write_report(table: Any, out: Path, figures_too: bool) -> list[Path]:
    """Write ``report.md`` (atomically) and, if asked, the figures; return the figure paths."""
    from teleop import figures, report

    tmp = out / "report.md.part"
    tmp.write_text(report.markdown(table) + "\n")
    tmp.replace(out / "report.md")
    return figures.all_figures(table, out / "figures") if figures_too else []


def cmd_report(args: argparse.Namespace) -> int:
    """``teleop report``: see the subcommand's ``--help``."""
    from teleop import grid, report

    out = Path(args.dir)
    table = grid.load_table(out)
    figs = write_report(table, out, not args.no_figures)
    for c in report.claims(table):
        print(f"claim {c.number}: {c.status}")
    print(f"wrote {out / 'report.md'} and {len(figs)} figures")
    return 0


def _add_experiment(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "experiment",
        help="the paper's Sec. V 6-DoF experiment, simulated (TBPS² vs TDPA-CF)",
        description="Simulate the paper's Sec. V experiment (configs/experiment.yaml): 6 DoF at 1 kHz, "
        "delay 100 + 20·sin(t) ms, ξ = 6.8 Ns/m, moves along X, Y, Z and rotations about X and Y, "
        "10 s each, a resisting second operator at the follower. Writes experiment.json, "
        "experiment.md and position-tracking and drift figures per axis.",
    )
    p.add_argument("--stabilizers", default="tbps2,tdpa-cf", metavar="LIST", help="default: tbps2,tdpa-cf")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: every core)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.set_defaults(func=cmd_experiment)


def cmd_experiment(args: argparse.Namespace) -> int:
    """``teleop experiment``: see the subcommand's ``--help``."""
    import time

    from teleop import experiment

    stabs = _list("--stabilizers", args.stabilizers)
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


def build_parser() -> argparse.ArgumentParser:
    """The ``teleop`` argument parser with all subcommands."""
    parser = _Parser(prog="teleop", description="TBPS² networked teleoperation: simulation and tools.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_sim(sub)
    _add_grid(sub)
    _add_experiment(sub)
    _add_report(sub)
    _add_study(sub)
    from follower.main import build_parser as follower_parser
    from leader.main import build_parser as leader_parser

    leader_parser(sub.add_parser("leader", help="run the leader process (operator + leader half)"))
    follower_parser(sub.add_parser("follower", help="run the follower process (robot + follower half)"))
    from netem.main import build_parser as netem_parser
    from teleop.status import add_args as status_args

    netem_parser(sub.add_parser("netem", help="run the impairment proxy (or: netem set / netem get)"))
    from dashboard.app import build_parser as dashboard_parser

    dashboard_parser(sub.add_parser("dashboard", help="run the live web dashboard (viser)"))
    from teleop.demo import add_args as demo_args

    demo_args(sub.add_parser("demo", help="leader + follower + netem + dashboard on this machine"))

    status_args(sub.add_parser("status", help="who is alive in a session, live (like ros2 topic echo)"))
    _add_keygen(sub)
    return parser


def _add_keygen(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "keygen",
        help="write a new session key file (hex, mode 0600)",
        description="Write a new random 32-byte session key to FILE (hex, readable by its owner only). Copy it to "
        "every machine of the session and give it to each process with --key-file FILE or TELEOP_KEY_FILE.",
    )
    p.add_argument("file", metavar="FILE", help="key file to create (refused if it exists)")
    p.set_defaults(func=_cmd_keygen)


def _cmd_keygen(args: argparse.Namespace) -> int:
    from teleop.auth import write_key_file

    path = write_key_file(args.file)
    print(f"teleop keygen: wrote {path}; give it to every process of the session with --key-file {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``teleop``; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as e:
        print(f"teleop {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # e.g. a file that cannot be read
        print(f"teleop {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
