"""``teleop report``: re-render a study's report and figures from its files."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

#: ``teleop report --help``'s description.
DESCRIPTION = (
    "Rebuild DIR/report.md and DIR/figures from DIR/results.json, arrays.npz and showcases.npz (no simulation)."
)


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop report`` on ``p``."""
    p.add_argument("dir", metavar="DIR", help="the --out directory of teleop grid")
    p.add_argument("--no-figures", action="store_true", help="only report.md")
    p.set_defaults(func=cmd_report)


def write_report(table: Any, out: Path, figures_too: bool) -> list[Path]:
    """Write ``report.md`` (atomically) and, if asked, the figures; return the figure paths."""
    from tbps_teleop.studies import report

    tmp = out / "report.md.part"
    tmp.write_text(report.markdown(table) + "\n")
    tmp.replace(out / "report.md")
    if not figures_too:
        return []
    from tbps_teleop.studies import figures  # matplotlib: only when figures are drawn

    return figures.all_figures(table, out / "figures")


def cmd_report(args: argparse.Namespace) -> int:
    """``teleop report``: see the subcommand's ``--help``."""
    from tbps_teleop.studies import grid, report

    out = Path(args.dir)
    table = grid.load_table(out)
    figs = write_report(table, out, not args.no_figures)
    for c in report.claims(table):
        print(f"claim {c.number}: {c.status}")
    print(f"wrote {out / 'report.md'} and {len(figs)} figures")
    return 0
