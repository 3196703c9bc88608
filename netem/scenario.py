"""Scenario timelines for the netem proxy (YAML)::

    events:
      - {at: 10.0, set: {l2f: {delay: {base: 0.2}}, f2l: {delay: {base: 0.2}}}}
      - {at: 20.0, blackout: {duration: 0.5, direction: both}}
      - {at: 25.0, ramp: {key: l2f.delay.jitter.scale, to: 0.02, duration: 5.0}}

``at`` is seconds after the proxy starts (a blackout starts exactly then, even if the
timeline thread wakes a little later). ``set`` takes any partial settings;
``blackout`` drops everything due for ``duration`` s; ``ramp`` moves one numeric key
linearly to ``to`` over ``duration`` s (applied at 20 Hz). The whole timeline is
validated when loaded: a bad event is refused with its index, before anything runs.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.config import ConfigError
from tbps_teleop.netem import settings as st
from tbps_teleop.netem.settings import NetemSettings

RAMP_RATE = 20.0  # Hz


@dataclass(frozen=True)
class Step:
    """One update at ``at`` s: a partial settings mapping (or a blackout)."""

    at: float
    update: dict[str, Any]


def _get(tree: dict[str, Any], dotted: str) -> Any:
    node: Any = tree
    for k in dotted.split("."):
        if not isinstance(node, dict) or k not in node:
            raise KeyError(dotted)
        node = node[k]
    return node


def _nested(dotted: str, value: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    node = out
    keys = dotted.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return out


def compile_timeline(data: Any, base: NetemSettings, where: str = "scenario") -> list[Step]:
    """Validate a timeline against ``base`` settings and expand ramps into steps."""
    if not isinstance(data, dict) or not isinstance(data.get("events"), list):
        raise ConfigError(f"{where}: expected a mapping with an 'events' list")
    current = base
    steps: list[Step] = []
    last_at = 0.0
    for i, ev in enumerate(data["events"]):
        tag = f"{where}: events[{i}]"
        if not isinstance(ev, dict):
            raise ConfigError(f"{tag}: expected a mapping")
        at = ev.get("at")
        if isinstance(at, bool) or not isinstance(at, (int, float)) or at < 0:
            raise ConfigError(f"{tag}.at: expected a time >= 0 s, got {at!r}")
        if at < last_at:
            raise ConfigError(f"{tag}.at: events must be in time order ({at} < {last_at})")
        last_at = float(at)
        kinds = [k for k in ("set", "blackout", "ramp") if k in ev]
        extra = set(ev) - {"at", "set", "blackout", "ramp"}
        if len(kinds) != 1 or extra:
            raise ConfigError(f"{tag}: needs exactly one of set, blackout, ramp (got {sorted(set(ev) - {'at'})})")
        try:
            if "set" in ev:
                current = st.merge(current, ev["set"])
                steps.append(Step(float(at), ev["set"]))
            elif "blackout" in ev:
                from tbps_teleop.netem.proxy import blackout_args

                blackout_args(ev["blackout"])
                steps.append(Step(float(at), {"blackout": {**ev["blackout"], "start": float(at)}}))
            else:
                r = ev["ramp"]
                if not isinstance(r, dict) or {"key", "to", "duration"} - set(r):
                    raise ConfigError("ramp: needs key, to, duration")
                tree = cfgmod.to_dict(current)
                try:
                    start = _get(tree, str(r["key"]))
                except KeyError:
                    raise ConfigError(f"ramp.key: unknown key {r['key']!r}") from None
                dur = r["duration"]
                if isinstance(dur, bool) or not isinstance(dur, (int, float)) or dur <= 0:
                    raise ConfigError(f"ramp.duration: must be > 0 s, got {dur!r}")
                if isinstance(start, bool) or not isinstance(start, (int, float)):
                    raise ConfigError(f"ramp.key: {r['key']!r} is not numeric")
                n = max(1, round(dur * RAMP_RATE))
                for j in range(1, n + 1):
                    value = start + (r["to"] - start) * j / n
                    upd = _nested(str(r["key"]), value)
                    current = st.merge(current, upd)
                    steps.append(Step(float(at) + dur * j / n, upd))
        except ConfigError as e:
            raise ConfigError(f"{tag}: {e}") from None
    return steps


def load(path: str, base: NetemSettings) -> list[Step]:
    """Read and validate a timeline file."""
    return compile_timeline(cfgmod.read_yaml(path), base, where=str(path))


def run(steps: list[Step], apply: Any, start: float, clock: Any, stop: threading.Event) -> None:
    """Apply ``steps`` at ``start + step.at`` until done or ``stop`` is set.

    Blackouts carry their own start time, so they are registered at once: a message
    decided just before the blackout begins is still dropped if it is due inside it.
    """
    for s in steps:
        if "blackout" in s.update:
            apply(s.update)
    for s in (s for s in steps if "blackout" not in s.update):
        while not stop.is_set():
            wait = start + s.at - clock()
            if wait <= 0:
                break
            stop.wait(min(wait, 0.05))
        if stop.is_set():
            return
        apply(s.update)
