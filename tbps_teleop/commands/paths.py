"""Output paths and list flags shared by the subcommands."""

from __future__ import annotations

from pathlib import Path

from tbps_teleop.core.config import ConfigError
from tbps_teleop.runtime.args import output_dir, output_file


def check_out(path: str | Path) -> Path:
    """``path`` as an ``--out`` target; :class:`ConfigError` if it cannot be written."""
    p = Path(path)
    if p.suffix != ".npz":
        raise ConfigError(f"--out {p}: the file must end in .npz")
    return output_file("--out", p)


def parse_list(flag: str, text: str) -> tuple[str, ...]:
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    if not items:
        raise ConfigError(f"{flag}: give at least one name")
    return items


def out_dir(path: str) -> Path:
    """``--out DIR``, created now so that a long run cannot fail at the end."""
    return output_dir("--out", path)
