"""``teleop configs``: the shipped scenarios and templates, listed or copied to edit.

Every option that takes a scenario file (``--config``, ``--scenario``,
``--zenoh-config``) also takes a shipped one by name (``--config case``,
``--scenario study-faults``, ``--zenoh-config leader-tls``); a path that exists wins.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from tbps_teleop.core.config import ConfigError, shipped_files, shipped_name, unknown_name

#: ``teleop configs --help``'s description.
DESCRIPTION = (__doc__ or "").strip()


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop configs list`` and ``teleop configs copy`` on ``p``."""
    verbs = p.add_subparsers(dest="verb", required=True, metavar="VERB")
    verbs.add_parser("list", help="one line per shipped file: its name and what it is").set_defaults(func=cmd_list)
    c = verbs.add_parser("copy", help="write a copy of a shipped file to edit")
    c.add_argument("name", metavar="NAME", help="shipped name (teleop configs list)")
    c.add_argument("dest", metavar="DEST", nargs="?", help="file or directory to write (default: ./NAME's file name)")
    c.add_argument("--force", action="store_true", help="overwrite DEST if it exists")
    c.set_defaults(func=cmd_copy)


def summary(path: Path) -> str:
    """The first comment line of a shipped file (``#`` or ``//``), without the marker."""
    for line in path.read_text().splitlines():
        text = line.strip()
        if text.startswith(("#", "//")):
            return text.lstrip("#/").strip()
        if text:
            break
    return ""


def cmd_list(args: argparse.Namespace) -> int:
    files = shipped_files()
    width = max(map(len, files))
    for name, path in files.items():
        print(f"{name:<{width}}  {summary(path)}")
    return 0


def cmd_copy(args: argparse.Namespace) -> int:
    name = shipped_name(args.name)
    if name is None:
        raise unknown_name(args.name, "configs copy")
    src = shipped_files()[name]
    dest = Path(args.dest) if args.dest else Path(src.name)
    if dest.is_dir() or (args.dest or "").endswith("/"):
        dest = dest / src.name
    if dest.exists() and not args.force:
        raise ConfigError(f"configs copy: {dest} exists (--force overwrites it)")
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest)
    print(f"teleop configs: wrote {dest} ({name}; use it with --config {dest})")
    return 0
