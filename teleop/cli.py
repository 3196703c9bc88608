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
    p = check_out(path)
    arrays: dict[str, np.ndarray] = {"leader_t": res.leader_t, "follower_t": res.follower_t}
    arrays.update({f"leader_{k}": v[:, trial] for k, v in res.leader.items()})
    arrays.update({f"follower_{k}": v[:, trial] for k, v in res.follower.items()})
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
    res = simulate([cfg])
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


def build_parser() -> argparse.ArgumentParser:
    """The ``teleop`` argument parser with all subcommands."""
    parser = _Parser(prog="teleop", description="TBPS² networked teleoperation: simulation and tools.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_sim(sub)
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
    return parser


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
