"""``teleop export``: recordings as MCAP (Foxglove, PlotJuggler) or CSV."""

from __future__ import annotations

import argparse
from pathlib import Path

from tbps_teleop.core.config import ConfigError

#: ``teleop export --help``'s description.
DESCRIPTION = (
    "Convert recordings of the live processes (--record files, or directories holding leader.rec / "
    "follower.rec as teleop demo --record and teleop study write them) to MCAP (one file per run; channels "
    "/leader/tick, /follower/tick, /leader/meta, /follower/meta; JSON schemas; log times in epoch ns) or CSV "
    "(leader.csv, follower.csv per run). See docs/formats.md."
)


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop export`` on ``p``."""
    p.add_argument("runs", nargs="+", metavar="RUN", help="a run directory, or recording files of one run")
    p.add_argument("--to", choices=("mcap", "csv"), required=True, help="output format")
    p.add_argument(
        "--out",
        required=True,
        metavar="PATH",
        help="one run: the .mcap file or the CSV directory; several: a directory",
    )
    p.add_argument(
        "--align",
        action="store_true",
        help="MCAP: put the follower's times on the leader's clock via the estimated clock offset "
        "(for two machines whose wall clocks disagree)",
    )
    p.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    from tbps_teleop.runtime.args import output_file
    from tbps_teleop.runtime.recording import sessions
    from tbps_teleop.studies.export import export

    out = Path(args.out)
    try:
        runs = sessions(args.runs, "RUN")
        if args.to == "mcap" and len(runs) == 1 and out.suffix != ".mcap" and not out.is_dir():
            raise ValueError(f"--out {out}: give FILE.mcap (or an existing directory) for one run")
        if out.suffix == ".mcap":
            output_file("--out", out)  # its directory, created when missing
        paths = export(runs, args.to, out, align=args.align)
    except (ValueError, ImportError) as e:
        raise ConfigError(str(e)) from None
    for p in paths:
        print(p)
    return 0
