"""Settings of the netem proxy, and how partial updates are validated and merged.

The same schema is used by ``teleop netem --config FILE``, the live queryable
(``teleop/<session>/netem/config``), ``teleop netem set`` and scenario timelines::

    seed: 0
    l2f:                      # leader → follower
      delay: {kind: constant, base: 0.1, jitter: {dist: normal, scale: 0.005, corr: 0.5}}
      loss: {kind: gilbert_elliott, p: 0.01, r: 0.3, loss_bad: 1.0, loss_good: 0.0}
      duplicate: 0.0
      order: fifo             # fifo (never reorders) | timestamp (release by due time)
      outages: [[10.0, 0.5]]  # [start_s, duration_s] relative to the proxy start
      rate: 0.0               # bytes/s, 0 = unlimited
    f2l: {...}                # follower → leader
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.channel import DelayParams, LinkParams, LossParams
from tbps_teleop.core.config import ConfigError

DIRECTIONS = ("l2f", "f2l")


@dataclass(frozen=True)
class NetemLink(LinkParams):
    """A direction of the proxy: :class:`tbps_teleop.core.channel.LinkParams` plus a rate limit.

    Attributes:
        order: Defaults to ``fifo`` here (a real TCP link never reorders).
        rate: Rate limit, bytes/s (0: unlimited).
    """

    delay: DelayParams = DelayParams(kind="constant")
    loss: LossParams = LossParams()
    order: Literal["timestamp", "fifo"] = "fifo"
    rate: float = 0.0

    def link(self) -> LinkParams:
        """The shared channel parameters (without the rate)."""
        return LinkParams(self.delay, self.loss, self.duplicate, self.order, self.outages)


@dataclass(frozen=True)
class NetemSettings:
    """Both directions and the seed of every random decision."""

    seed: int = 0
    l2f: NetemLink = NetemLink()
    f2l: NetemLink = NetemLink()


def _ranges() -> dict[str, Any]:
    r: dict[str, Any] = {}
    for d in DIRECTIONS:
        r.update(cfgmod.link_ranges(d))
        r[f"{d}.rate"] = (lambda v: v >= 0, ">= 0 bytes/s")
    return r


def build(data: dict[str, Any]) -> NetemSettings:
    """Validated settings from a (partial) mapping; :class:`ConfigError` names the key."""
    s: NetemSettings = cfgmod.build(NetemSettings, data, "", _ranges())
    for d in DIRECTIONS:
        link = getattr(s, d)
        if link.delay.kind == "trace":
            try:
                link.delay.upper_bound()
            except (OSError, ValueError) as e:
                raise ConfigError(f"{d}.delay.path: {e}") from None
        for i, (start, dur) in enumerate(link.outages):
            if start < 0 or dur < 0:
                raise ConfigError(f"{d}.outages[{i}]: start and duration must be >= 0 s")
    return s


def merge(current: NetemSettings, update: dict[str, Any]) -> NetemSettings:
    """``current`` with a partial ``update`` applied; validated as a whole, atomically."""
    if not isinstance(update, dict):
        raise ConfigError("update: expected a mapping")
    tree = cfgmod.to_dict(current)
    cfgmod.merge(tree, update)
    return build(tree)


def load(path: str | None, sets: list[str]) -> NetemSettings:
    """Settings from a YAML file plus ``key=value`` overrides."""
    tree: dict[str, Any] = cfgmod.read_yaml(path) if path else {}
    for item in sets:
        cfgmod.set_dotted(tree, *cfgmod.parse_set(item))
    return build(tree)
