"""``teleop device``: a device driver process speaking the Zenoh device protocol.

The reference driver of ``docs/devices.md``: the simulated hand (``leader``) or robot
(``follower``) of the scenario, in its own process on its own clock, publishing its
state and applying the commands it receives. A driver for a real device (a haptic SDK
in C or C++) does the same with zenoh-c or zenoh-cpp.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from tbps_teleop.core.config import ConfigError

#: ``teleop device --help``'s description.
DESCRIPTION = (__doc__ or "").strip()


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop device`` on ``p``."""
    from tbps_teleop.runtime.auth import add_key_args
    from tbps_teleop.runtime.link import add_zenoh_args

    p.add_argument("role", choices=("leader", "follower"), help="whose device: the leader's hand or the robot")
    p.add_argument("--session", help="session name (live.session)")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="scenario YAML (the device model: leader.operator, leader.force, follower.environment)",
    )
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    add_zenoh_args(p, listen=False)
    add_key_args(p)
    p.add_argument("--record", metavar="FILE", help="record every tick: wall, x, v or f, the command received")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (0: until Ctrl-C)")
    p.set_defaults(func=cmd_device)


def _hand(cfg: Any) -> tuple[Any, float, Callable[[float], np.ndarray]]:
    """The scenario's simulated hand on its device, its period (s) and its operator's force (N)."""
    from tbps_teleop.core.devices import DEVICE_PRESETS, SimulatedHand

    reach = DEVICE_PRESETS[cfg.leader.device.preset].reach
    hand = SimulatedHand(cfg.leader.operator, (1, cfg.dof), cfg.leader.period, reach)
    return hand, cfg.leader.period, lambda t: cfg.leader.force(t, cfg.dof)[None]


def _robot(cfg: Any) -> tuple[Any, float, None]:
    """The scenario's simulated robot in its environment and its period (s)."""
    from tbps_teleop.core.devices import SimulatedRobot
    from tbps_teleop.core.models import Environment

    env = Environment.stack([cfg.follower.environment])
    return SimulatedRobot(env, (1, cfg.dof), cfg.follower.period), cfg.follower.period, None


#: The simulated device each role's driver drives: role → (device, period, force) of a scenario.
SIMULATED = {"leader": _hand, "follower": _robot}


def cmd_device(args: argparse.Namespace) -> int:
    from tbps_teleop.core import config as cfgmod
    from tbps_teleop.runtime.auth import session_auth
    from tbps_teleop.runtime.device_link import DEVICE_ROLES, run_driver
    from tbps_teleop.runtime.link import Keys, endpoints, open_session, session_config
    from tbps_teleop.runtime.recording import Recorder
    from tbps_teleop.runtime.signals import stop_on_signals

    sets = [f"live.session={args.session}"] if args.session else []
    cfg = cfgmod.load_live(args.config, [*sets, *args.set])
    role = args.role
    _, connect = endpoints("dashboard", args)  # like an observer: connects to the one-machine endpoints
    auth = session_auth(args, cfg.live.session, connect)
    conf = session_config(args, (), connect)
    device, period, force = SIMULATED[role](cfg)
    device.warm_up()  # its compiled model loaded before the driver's clock starts
    other = DEVICE_ROLES[role].state[1]
    recorder = None
    stop, restore = stop_on_signals()
    session = open_session(conf)
    try:
        if args.record:
            try:
                recorder = Recorder(
                    args.record,
                    [("wall", 0), ("x", cfg.dof), (other, cfg.dof), ("cmd", cfg.dof)],
                    {"role": f"{role}-device", "session": cfg.live.session},
                )
            except OSError as e:
                raise ConfigError(f"--record {args.record}: {e.strerror or e}") from None
        counts = run_driver(
            role,
            session,
            Keys(cfg.live.session),
            auth,
            device,
            period,
            stop,
            force=force,
            duration=args.duration,
            on_tick=recorder.append_row if recorder is not None else None,
        )
        print(f"teleop device {role}: stopped, {counts}", file=sys.stderr, flush=True)
    finally:
        if recorder is not None:
            recorder.close()
        session.close()
        restore()
    return 0
