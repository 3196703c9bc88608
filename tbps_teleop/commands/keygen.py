"""``teleop keygen``: a new session key file."""

from __future__ import annotations

import argparse

#: ``teleop keygen --help``'s description.
DESCRIPTION = (
    "Write a new random 32-byte session key to FILE (hex, readable by its owner only). Copy it to "
    "every machine of the session and give it to each process with --key-file FILE or TELEOP_KEY_FILE."
)


def add_args(p: argparse.ArgumentParser) -> None:
    """The options of ``teleop keygen`` on ``p``."""
    p.add_argument("file", metavar="FILE", help="key file to create (refused if it exists)")
    p.set_defaults(func=cmd_keygen)


def cmd_keygen(args: argparse.Namespace) -> int:
    from tbps_teleop.runtime.auth import write_key_file

    path = write_key_file(args.file)
    print(f"teleop keygen: wrote {path}; give it to every process of the session with --key-file {path}")
    return 0
