"""The ``teleop`` command: every subcommand, one module each (:mod:`teleop.commands`),
the live processes' own parsers (:mod:`leader.main`, :mod:`follower.main`,
:mod:`netem.main`, :mod:`dashboard.app`), ``demo`` and ``status``.

Exit codes: 0 success, 2 bad input (the message names the key, flag or file).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from teleop.config import ConfigError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 as well; keep its format
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``teleop`` argument parser with all subcommands."""
    parser = _Parser(prog="teleop", description="TBPS² networked teleoperation: simulation and tools.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    from teleop.commands import experiment, grid, keygen, report, sim, study

    for command in (sim, grid, experiment, report, study):
        command.add(sub)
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
