"""``teleop leader``: the leader process.

Simulated operator hand + haptic device and the leader half of the chosen stabilizer,
on its own clock ΔT_L, publishing over Zenoh::

    teleop leader                                   # one machine, embedded defaults
    teleop leader --listen tcp/0.0.0.0:7447         # two machines: the follower connects here
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from leader.node import FIELDS, LeaderNode
from teleop.config import ConfigError
from teleop.process import add_process_args, load_process_config, run_process


def build_parser(p: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = p or argparse.ArgumentParser(prog="teleop-leader", description=__doc__.splitlines()[0])
    add_process_args(p, "leader")
    p.set_defaults(func=cmd_leader)
    return p


def cmd_leader(args: argparse.Namespace) -> int:
    cfg = load_process_config(args)
    return run_process("leader", LeaderNode(cfg), cfg, args, FIELDS, rx_kind="f2l", tx_kind="l2f")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return cmd_leader(args)
    except ConfigError as e:
        print(f"teleop leader: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
