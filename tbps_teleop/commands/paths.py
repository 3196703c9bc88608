"""Output paths and list flags shared by the subcommands."""

from __future__ import annotations

from pathlib import Path

from tbps_teleop.core.config import ConfigError


def check_out(path: str | Path) -> Path:
    """``path`` as an ``--out`` target; :class:`ConfigError` if it cannot be written."""
    p = Path(path)
    if p.suffix != ".npz":
        raise ConfigError(f"--out {p}: the file must end in .npz")
    if not p.parent.is_dir():
        raise ConfigError(f"--out {p}: directory {p.parent} does not exist")
    return p


def parse_list(flag: str, text: str) -> tuple[str, ...]:
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    if not items:
        raise ConfigError(f"{flag}: give at least one name")
    return items


def out_dir(path: str) -> Path:
    """``--out DIR``, created now so that a long run cannot fail at the end."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"--out {p}: exists and is not a directory")
    if not p.parent.is_dir():
        raise ConfigError(f"--out {p}: directory {p.parent} does not exist")
    p.mkdir(exist_ok=True)
    return p
