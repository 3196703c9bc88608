"""``teleop follower``: the follower process.

Simulated velocity-controlled robot + environment and the follower half of the chosen
stabilizer (velocity PC, drift compensation), on its own clock ΔT_F, over Zenoh::

    teleop follower                                        # one machine, embedded defaults
    teleop follower --connect tcp/192.168.1.10:7447        # two machines: connect to the leader
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from follower.node import FIELDS, FollowerNode
from teleop.config import ConfigError
from teleop.process import add_process_args, load_process_config, run_process


def build_parser(p: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = p or argparse.ArgumentParser(prog="teleop-follower", description=__doc__.splitlines()[0])
    add_process_args(p, "follower")
    p.set_defaults(func=cmd_follower)
    return p


def cmd_follower(args: argparse.Namespace) -> int:
    cfg = load_process_config(args)
    return run_process("follower", FollowerNode(cfg), cfg, args, FIELDS, rx_kind="l2f", tx_kind="f2l")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return cmd_follower(args)
    except ConfigError as e:
        print(f"teleop follower: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
