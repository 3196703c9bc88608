"""The ``teleop`` command: every subcommand, one module each (:data:`COMMANDS`): the offline
ones in :mod:`tbps_teleop.commands`, the live processes (:mod:`tbps_teleop.leader.main`,
:mod:`tbps_teleop.follower.main`, :mod:`tbps_teleop.netem.main`, :mod:`tbps_teleop.dashboard.app`)
and the tools around them (:mod:`tbps_teleop.tools`).

Exit codes: 0 success, 2 bad input (the message names the key, flag or file).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from tbps_teleop.core.config import ConfigError
from tbps_teleop.runtime.args import Parser, add_version

#: Every subcommand, in ``teleop --help``'s order: name → (summary, module). Each module
#: has ``add_args(p)``, which adds the subcommand's options to its parser ``p`` and sets
#: ``func``; its ``--help`` description is the module's ``DESCRIPTION`` or docstring.
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("run one offline trial and print its metrics", "tbps_teleop.commands.sim"),
    "grid": (
        "run the paper's delay × B_e grids: results, statistics, claims, figures",
        "tbps_teleop.commands.grid",
    ),
    "experiment": (
        "the paper's Sec. V 6-DoF experiment, simulated (TBPS² vs TDPA-CF)",
        "tbps_teleop.commands.experiment",
    ),
    "report": ("re-render report.md and figures of a finished teleop grid run", "tbps_teleop.commands.report"),
    "compare": (
        "check a teleop grid run against another (e.g. the committed one) within a tolerance",
        "tbps_teleop.commands.compare",
    ),
    "study": (
        "live fault/jitter study: real leader, follower and proxy through a scenario and its sweep",
        "tbps_teleop.commands.study",
    ),
    "export": ("convert live recordings to MCAP or CSV", "tbps_teleop.commands.export"),
    "device": (
        "run a device driver (simulated hand or robot) over the Zenoh device protocol",
        "tbps_teleop.commands.device",
    ),
    "configs": ("list the shipped scenarios, or copy one to edit", "tbps_teleop.commands.configs"),
    "leader": ("run the leader process (operator + leader half)", "tbps_teleop.leader.main"),
    "follower": ("run the follower process (robot + follower half)", "tbps_teleop.follower.main"),
    "netem": ("run the impairment proxy (or: netem set / netem get)", "tbps_teleop.netem.main"),
    "dashboard": ("run the live web dashboard (viser)", "tbps_teleop.dashboard.app"),
    "demo": ("leader + follower + netem + dashboard on this machine", "tbps_teleop.tools.demo"),
    "status": ("who is alive in a session, live (like ros2 topic echo)", "tbps_teleop.tools.status"),
    "router": ("a zenoh router joining sites that cannot reach each other", "tbps_teleop.tools.router"),
    "keygen": ("write a new session key file (hex, mode 0600)", "tbps_teleop.commands.keygen"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``teleop`` argument parser with all subcommands.

    A subcommand's module is imported only when the subcommand is ``only`` or ``only``
    is None (the full parser, as ``teleop --help`` shows it); otherwise it is listed by
    name and summary. So ``teleop grid`` starts without importing the live processes
    (Zenoh, the dashboard's web stack), and a live process without the others.
    """
    import importlib

    parser = Parser(prog="teleop", description="TBPS² networked teleoperation: simulation and tools.")
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND")
    for name, (summary, module_name) in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=summary, add_help=False)
            continue
        module = importlib.import_module(module_name)
        description = getattr(module, "DESCRIPTION", None) or (module.__doc__ or summary).strip()
        module.add_args(sub.add_parser(name, help=summary, description=description))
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
