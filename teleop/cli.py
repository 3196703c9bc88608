"""The ``teleop`` command: every subcommand, one module each (:mod:`teleop.commands`),
the live processes' own parsers (:mod:`leader.main`, :mod:`follower.main`,
:mod:`netem.main`, :mod:`dashboard.app`), ``demo`` and ``status``.

Exit codes: 0 success, 2 bad input (the message names the key, flag or file).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from teleop.args import Parser, add_version
from teleop.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    """The ``teleop`` argument parser with all subcommands."""
    parser = Parser(prog="teleop", description="TBPS² networked teleoperation: simulation and tools.")
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND")
    from teleop.commands import device, experiment, export, grid, keygen, report, sim, study

    for command in (sim, grid, experiment, report, study, export, device):
        command.add(sub)
    import dashboard.app
    import follower.main
    import leader.main
    import netem.main
    import teleop.demo
    import teleop.status

    processes = (
        ("leader", "run the leader process (operator + leader half)", leader.main),
        ("follower", "run the follower process (robot + follower half)", follower.main),
        ("netem", "run the impairment proxy (or: netem set / netem get)", netem.main),
        ("dashboard", "run the live web dashboard (viser)", dashboard.app),
    )
    for name, summary, module in processes:
        module.build_parser(sub.add_parser(name, help=summary, description=(module.__doc__ or summary).strip()))
    for name, summary, module in (
        ("demo", "leader + follower + netem + dashboard on this machine", teleop.demo),
        ("status", "who is alive in a session, live (like ros2 topic echo)", teleop.status),
    ):
        module.add_args(sub.add_parser(name, help=summary, description=(module.__doc__ or summary).strip()))
    keygen.add(sub)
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
