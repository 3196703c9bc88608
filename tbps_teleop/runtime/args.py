"""Command-line parsing shared by every ``teleop`` command and process entry point.

Every parser shows its defaults in ``--help``, keeps a description's line breaks, exits
2 on bad input (argparse's usage line and message), and answers ``--version``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import tbps_teleop as teleop
from tbps_teleop.core.config import ConfigError


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written; every option's default appended to its help, unless the
    help already names it or there is none (``None``, ``False``, an empty list)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default is None
            or default is False
            or default == []
            or default is argparse.SUPPRESS
            or not action.option_strings
        ):
            return text
        return f"{text} (default: %(default)s)" if text else "default: %(default)s"


class Parser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` with :class:`HelpFormatter` and exit code 2 on
    bad input (the message names the flag)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def version_string() -> str:
    """``tbps-teleop X.Y.Z``: the installed distribution's version (the package's if not installed)."""
    try:
        from importlib.metadata import version

        v = version("tbps-teleop")
    except Exception:  # running from a source tree that is not installed
        v = teleop.__version__
    return f"tbps-teleop {v}"


def add_version(p: argparse.ArgumentParser) -> None:
    """``--version``: print :func:`version_string` and exit 0."""
    p.add_argument("--version", action="version", version=version_string())


def entry_parser(prog: str, doc: str) -> Parser:
    """The parser of a stand-alone entry point (``teleop-leader`` …): ``doc`` as its
    description, ``--version``."""
    p = Parser(prog=prog, description=doc.strip())
    add_version(p)
    return p


def output_dir(flag: str, path: str | Path) -> Path:
    """The directory an output flag names, created (with its parents) when missing.

    Raises:
        ConfigError: it, or one of its parents, exists and is not a directory.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{flag} {p}: exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ConfigError(f"{flag} {p}: a parent of it is a file") from None
    return p


def output_file(flag: str, path: str | Path) -> Path:
    """The file an output flag names, its directory created (with its parents) when missing.

    Raises:
        ConfigError: it is a directory, or a parent of it is a file.
    """
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{flag} {p}: is a directory, expected a file")
    if p.parent != Path():
        output_dir(flag, p.parent)
    return p
