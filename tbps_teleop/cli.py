"""The ``teleop`` command: every subcommand, one module each (:mod:`tbps_teleop.commands`),
the live processes' own parsers (:mod:`tbps_teleop.leader.main`, :mod:`tbps_teleop.follower.main`,
:mod:`tbps_teleop.netem.main`, :mod:`tbps_teleop.dashboard.app`), ``demo`` and ``status``.

Exit codes: 0 success, 2 bad input (the message names the key, flag or file).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from tbps_teleop.core.config import ConfigError
from tbps_teleop.runtime.args import Parser, add_version

#: The live processes and tools with parsers of their own: name → (summary, module,
#: the module's function that adds its options to a subparser).
PROCESSES: dict[str, tuple[str, str, str]] = {
    "leader": ("run the leader process (operator + leader half)", "tbps_teleop.leader.main", "build_parser"),
    "follower": ("run the follower process (robot + follower half)", "tbps_teleop.follower.main", "build_parser"),
    "netem": ("run the impairment proxy (or: netem set / netem get)", "tbps_teleop.netem.main", "build_parser"),
    "dashboard": ("run the live web dashboard (viser)", "tbps_teleop.dashboard.app", "build_parser"),
    "demo": ("leader + follower + netem + dashboard on this machine", "tbps_teleop.tools.demo", "add_args"),
    "status": ("who is alive in a session, live (like ros2 topic echo)", "tbps_teleop.tools.status", "add_args"),
    "router": ("a zenoh router joining sites that cannot reach each other", "tbps_teleop.tools.router", "add_args"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``teleop`` argument parser with all subcommands.

    A live process's module (Zenoh, the dashboard's web stack) is imported only when
    its subcommand is ``only`` or ``only`` is None (the full parser, as ``teleop
    --help`` shows it); otherwise it is listed by name and summary. So ``teleop grid``
    starts without importing the live processes, and a live process without the others.
    """
    import importlib

    parser = Parser(prog="teleop", description="TBPS² networked teleoperation: simulation and tools.")
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND")
    from tbps_teleop.commands import compare, configs, device, experiment, export, grid, keygen, report, sim, study

    for command in (sim, grid, experiment, report, compare, study, export, device, configs):
        command.add(sub)
    for name, (summary, module_name, adder) in PROCESSES.items():
        if only is not None and name != only:
            sub.add_parser(name, help=summary, add_help=False)
            continue
        module = importlib.import_module(module_name)
        getattr(module, adder)(sub.add_parser(name, help=summary, description=(module.__doc__ or summary).strip()))
    keygen.add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``teleop``; returns the exit code."""
    words = list(sys.argv[1:] if argv is None else argv)
    first = next((w for w in words if not w.startswith("-")), None)  # the subcommand, if given
    parser = build_parser(first)
    args = parser.parse_args(words)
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
