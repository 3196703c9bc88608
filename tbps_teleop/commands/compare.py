"""``teleop compare``: two runs of a study, metric by metric, within a tolerance."""

from __future__ import annotations

import argparse
from pathlib import Path

#: ``teleop compare --help``'s description.
DESCRIPTION = (
    "Compare every trial metric of two teleop grid runs (their directories or results.json). "
    "Exit 0 when each value is equal or within the relative tolerance, 1 when one is beyond it, 2 when "
    "the two are not the same study. Runs on one machine are identical; across machines the math "
    "library's dispatch moves the last digit (docs/install.md)."
)


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop compare`` on ``p``."""
    from tbps_teleop.studies.compare import RTOL

    p.add_argument("a", metavar="RUN", help="a teleop grid --out directory or its results.json")
    p.add_argument("b", metavar="REFERENCE", help="the run to compare with, e.g. docs/results")
    p.add_argument("--rtol", type=float, default=RTOL, help="relative tolerance")
    p.set_defaults(func=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    """``teleop compare``: see the subcommand's ``--help``."""
    from tbps_teleop.studies.compare import compare

    c = compare(Path(args.a), Path(args.b), args.rtol)
    rel, trial, metric = c.worst
    worst = f"; largest relative difference {rel:.2g} (trial {trial}, {metric})" if trial >= 0 else ""
    print(
        f"teleop compare: {c.values} values, {c.identical} identical, {c.within} within rtol {args.rtol:g}, "
        f"{len(c.beyond)} beyond{worst}"
    )
    for i, name, u, v in c.beyond[:10]:
        print(f"  trial {i} {name}: {u!r} against {v!r}")
    return 1 if c.beyond else 0
