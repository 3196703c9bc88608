"""Two runs of the same study compared metric by metric, within a relative tolerance.

A study is deterministic on one machine (a rerun gives the same bytes, whatever the
number of workers), but not to the last bit across machines: the kernels take ``sin``,
``cos`` and ``exp`` from the C math library, which picks its implementation for the
processor at load time. Between machines whose library takes the same paths (x86-64
with FMA, the same glibc) the default study differs by a relative 4.2e-15 at most; the
default tolerance, 1e-12, leaves room for that and still catches any change of the
model or its numbers. A library on other paths moves the sensitive trials far more
(``docs/install.md``).
"""

from __future__ import annotations

import contextlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tbps_teleop.core import config
from tbps_teleop.core.config import ConfigError

#: The default relative tolerance of :func:`compare`.
RTOL = 1e-12


@dataclass
class Comparison:
    """The outcome of :func:`compare`.

    Attributes:
        values: Metric values compared (trials × metrics).
        identical: Of them, equal bit for bit (NaN and None equal themselves).
        within: Different but within the tolerance.
        beyond: ``(trial index, metric, a, b)`` of each value beyond the tolerance.
        worst: The largest relative difference seen, and where: ``(rel, trial, metric)``.
    """

    values: int = 0
    identical: int = 0
    within: int = 0
    beyond: list[tuple[int, str, Any, Any]] = field(default_factory=list)
    worst: tuple[float, int, str] = (0.0, -1, "")


def _load(path: Path) -> dict[str, Any]:
    p = path / "results.json" if path.is_dir() else path
    try:
        return json.loads(p.read_text())
    except OSError as e:
        raise ConfigError(f"{p}: {e.strerror or e}") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"{p}: not a results.json ({e})") from None


def study_args(results: dict[str, Any]) -> dict[str, Any]:
    """A run's ``args`` with its base scenario filled in with this version's defaults: a run
    written before a configuration key existed is the same study as one holding that key
    at its default (a base this version cannot read is kept as written)."""
    args = dict(results.get("args") or {})
    base = args.get("base")
    if isinstance(base, dict) and base:
        with contextlib.suppress(ConfigError, TypeError, ValueError):
            args["base"] = config.to_dict(config.from_dict(base))
    return args


def compare(a: Path, b: Path, rtol: float = RTOL) -> Comparison:
    """Compare the trial metrics of two ``results.json`` (or their directories).

    Raises:
        ConfigError: a file is missing or unreadable, or the two are not the same study
            (arguments, trial count, or a trial's scenario differ).
    """
    ra, rb = _load(a), _load(b)
    if ra.get("format") != rb.get("format"):
        raise ConfigError(f"{a} and {b}: not the same study (format differ)")
    if study_args(ra) != study_args(rb):
        raise ConfigError(f"{a} and {b}: not the same study (args differ)")
    ta, tb = ra.get("trials", []), rb.get("trials", [])
    if len(ta) != len(tb):
        raise ConfigError(f"{a} and {b}: {len(ta)} against {len(tb)} trials")
    out = Comparison()
    for i, (x, y) in enumerate(zip(ta, tb, strict=True)):
        if set(x) != set(y):
            raise ConfigError(f"trial {i}: the two runs hold different fields")
        for name, u in x.items():
            v = y[name]
            if u == v and not (isinstance(u, float) and isinstance(v, float)):
                continue  # equal labels, counts or nulls: not metric values
            if not all(isinstance(w, int | float) for w in (u, v)):
                raise ConfigError(f"trial {i}: {name} is {u!r} in one run and {v!r} in the other")
            u, v = float(u), float(v)
            out.values += 1
            if u == v or (math.isnan(u) and math.isnan(v)):
                out.identical += 1
                continue
            rel = abs(u - v) / max(abs(u), abs(v)) if math.isfinite(u) and math.isfinite(v) else math.inf
            if rel > out.worst[0]:
                out.worst = (rel, i, name)
            if rel <= rtol:
                out.within += 1
            else:
                out.beyond.append((i, name, u, v))
    return out
