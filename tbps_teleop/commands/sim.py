"""``teleop sim``: one offline trial, its metrics and (``--out``) its time series (``docs/formats.md``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from tbps_teleop.commands.paths import check_out
from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.config import Config, ConfigError
from tbps_teleop.core.stabilizers import REGISTRY

#: ``--env`` presets: the environment's default damping and the allowed sign.
ENV_PRESETS = {"resistive": 12.0, "assistive": -100.0}


#: ``teleop sim --help``'s description.
DESCRIPTION = (
    "Run one offline trial of leader and follower halves through a simulated "
    "channel (paper Sec. IV benchmark by default) and print its metrics."
)


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop sim`` on ``p``."""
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
    p.add_argument("--config", metavar="FILE", help="YAML configuration, or a shipped name (teleop configs list)")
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


def save_series(path: str | Path, res: Any, trial: int = 0) -> Path:
    """Write one trial's time series to ``path`` as ``.npz`` (``docs/formats.md``).

    The file is written under a temporary name and renamed, so a reader never sees
    half a file.
    """
    from tbps_teleop.core.node import SCALAR_SERIES

    p = check_out(path)
    arrays: dict[str, np.ndarray] = {"leader.t": res.leader_t, "follower.t": res.follower_t}
    for side, series in (("leader", res.leader), ("follower", res.follower)):  # per-trial scalars: (n, 1)
        arrays.update(
            {f"{side}.{k}": v[:, trial, :1] if k in SCALAR_SERIES else v[:, trial] for k, v in series.items()}
        )
    arrays["config_json"] = np.array(json.dumps(cfgmod.to_dict(res.configs[trial])))
    tmp = p.with_name(p.name + ".part.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(p)
    return p


def cmd_sim(args: argparse.Namespace) -> int:
    """``teleop sim``: see the subcommand's ``--help``."""
    from tbps_teleop.core.sim import simulate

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
    preset = cfg.leader.device.preset
    if preset != "point":  # the device's ratings against what the run asked of it
        from tbps_teleop.core.devices import DEVICE_PRESETS
        from tbps_teleop.core.metrics import device_limits

        dev = DEVICE_PRESETS[preset]
        row["device"] = preset
        row.update(
            device_limits(res.leader["f0"], res.leader["v0"], cfg.leader.period, dev.continuous_force, dev.max_velocity)
        )
    if args.out is not None:
        row["out"] = str(save_series(args.out, res))
    if args.json:
        print(json.dumps(row))
    else:
        width = max(map(len, row))
        for k, v in row.items():
            print(f"{k:<{width}}  {v:.6g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return 0
