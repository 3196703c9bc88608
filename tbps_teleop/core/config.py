"""Configuration: typed dataclasses, YAML loading, ``--set key=value`` overrides.

A configuration is built in three layers: the defaults below, then a YAML file,
then ``--set`` overrides (dotted keys, values parsed as YAML). Every key is checked
against the dataclass it lands in; any problem raises :class:`ConfigError` naming
the key, and nothing is built from a half-valid configuration.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import importlib.resources
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from tbps_teleop.core.arm import ArmParams
from tbps_teleop.core.channel import LinkParams
from tbps_teleop.core.models import EnvironmentParams, ForceProfile, OperatorParams, load_trace
from tbps_teleop.core.stabilizers import REGISTRY
from tbps_teleop.core.stabilizers.base import DriftOptions, Options


class ConfigError(ValueError):
    """A configuration problem; ``str()`` names the key (and file) at fault."""


@dataclass(frozen=True)
class StabilizerConfig:
    """Which stabilizer runs, and its options (see each stabilizer's ``Options``)."""

    name: str = "tbps2"
    options: dict[str, Any] = field(default_factory=dict)

    def build_options(self) -> Options:
        """The stabilizer's options dataclass; raises :class:`ConfigError`."""
        stab = REGISTRY[self.name]
        known = {f.name for f in dataclasses.fields(stab.options)}
        for key in self.options:
            if key not in known:
                raise ConfigError(_unknown(f"stabilizer.options.{key}", key, known, f"for {self.name}"))
        kinds = {f.name: str if isinstance(f.default, str) else float for f in dataclasses.fields(stab.options)}
        try:
            return stab.options(**{k: _coerce(f"stabilizer.options.{k}", kinds[k], v) for k, v in self.options.items()})
        except ValueError as e:
            if isinstance(e, ConfigError):
                raise
            raise ConfigError(f"stabilizer.options: {e}") from None


@dataclass(frozen=True)
class DeviceConfig:
    """Where a side's device is (:mod:`tbps_teleop.core.devices`; live processes only).

    Attributes:
        kind: ``simulated`` (the model in this process: the operator's hand, or the
            point robot in its environment), ``zenoh`` (a driver process speaking the
            Zenoh device protocol, ``docs/devices.md``) or, for the follower only,
            ``mujoco`` (the MuJoCo arm of ``follower.arm`` in this process,
            :mod:`tbps_teleop.core.arm`).
        timeout: Seconds without a device state before it counts as lost (``zenoh``):
            the leader then reads zero velocity, the follower holds the last state.
        preset: The leader's haptic device and its limits
            (:data:`tbps_teleop.core.devices.DEVICE_PRESETS`: ``point``, no limits;
            ``touch``; ``sigma7``): its peak force caps the rendered force and its
            workspace stops the handle. The follower's is always ``point``.
    """

    kind: Literal["simulated", "zenoh", "mujoco"] = "simulated"
    timeout: float = 0.05
    preset: Literal["point", "touch", "sigma7"] = "point"


@dataclass(frozen=True)
class LeaderConfig:
    """Leader side: period, hand EoP bound, operator model and force profile.

    Attributes:
        period: ``ΔT_L``, s.
        xi: Lower bound of the operator's excess of passivity ``ξ``, Ns/m.
        device: The haptic device (default: the simulated hand, ``operator``).
    """

    period: float = 0.001
    xi: float = 25.0
    operator: OperatorParams = OperatorParams()
    force: ForceProfile = ForceProfile()
    device: DeviceConfig = DeviceConfig()


@dataclass(frozen=True)
class FollowerConfig:
    """Follower side: period (``ΔT_F``, s), the robot ``device`` (default: the point
    robot simulated in ``environment``) and, for ``device.kind: mujoco``, the ``arm``
    and its scene (``environment`` is then unused)."""

    period: float = 0.001
    environment: EnvironmentParams = EnvironmentParams()
    device: DeviceConfig = DeviceConfig()
    arm: ArmParams = ArmParams()


@dataclass(frozen=True)
class ChannelConfig:
    """The two directions of the network: leader→follower and follower→leader."""

    l2f: LinkParams = LinkParams()
    f2l: LinkParams = LinkParams()


@dataclass(frozen=True)
class LiveConfig:
    """Settings of the live processes (ignored by the offline simulator).

    Attributes:
        session: Session name: key expressions live under ``teleop/<session>/``.
        link: ``direct`` (leader and follower talk to each other) or ``proxy``
            (through ``teleop netem``).
        timeout: Seconds without a fresh packet before the safe state (follower: zero
            velocity; leader: feedback force ramps to zero).
        ramp: Leader feedback-force ramp time to zero (and back on resume), s.
        telemetry_rate: Telemetry samples per second.
        telemetry_batch: Samples per telemetry message.
        flush_interval: Recording flush interval, s (what SIGKILL can lose).
        max_catchup: Most ticks run back to back after a stall.
        rx_delay: Fixed delay added in-process to every received packet, s (to run a
            delayed scenario without the proxy; 0 in normal use).
        realtime: Scheduling of the control loop thread: ``auto`` asks the OS for
            ``SCHED_FIFO`` (priority ``rt_priority``) and runs normally if refused
            (needs root, ``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO`` limit ≥ the
            priority); ``on`` refuses to start without it; ``off`` never asks. Once
            granted, the threads that share the GIL with the loop (Zenoh's receive
            callbacks, the recorder's writer) run at ``rt_priority − 1``.
        rt_priority: ``SCHED_FIFO`` priority of the control loop, 1–98.
    """

    session: str = "default"
    link: Literal["direct", "proxy"] = "direct"
    timeout: float = 0.1
    ramp: float = 0.05
    telemetry_rate: float = 100.0
    telemetry_batch: int = 5
    flush_interval: float = 0.5
    max_catchup: int = 20
    rx_delay: float = 0.0
    realtime: Literal["auto", "on", "off"] = "auto"
    rt_priority: int = 50


@dataclass(frozen=True)
class Config:
    """A whole scenario.

    Attributes:
        dof: Degrees of freedom, 1 to 6.
        duration: Simulated time, s.
        seed: Seed of every random draw (channel, square wave uses ``force.seed``).
    """

    dof: int = 1
    duration: float = 50.0
    seed: int = 0
    stabilizer: StabilizerConfig = StabilizerConfig()
    leader: LeaderConfig = LeaderConfig()
    follower: FollowerConfig = FollowerConfig()
    channel: ChannelConfig = ChannelConfig()
    live: LiveConfig = LiveConfig()


# Range checks: key -> (predicate, description). Applied after types are checked.
_RANGES: dict[str, tuple[typing.Callable[[Any], bool], str]] = {
    "dof": (lambda v: 1 <= v <= 6, "between 1 and 6"),
    "duration": (lambda v: v > 0, "> 0 s"),
    "leader.period": (lambda v: v > 0, "> 0 s"),
    "follower.period": (lambda v: v > 0, "> 0 s"),
    "leader.xi": (lambda v: v >= 0, ">= 0 Ns/m"),
    "leader.operator.mass": (lambda v: v > 0, "> 0 kg"),
    "leader.operator.damping": (lambda v: v >= 0, ">= 0 Ns/m"),
    "leader.operator.stiffness": (lambda v: v >= 0, ">= 0 N/m"),
    "leader.force.hold_min": (lambda v: v > 0, "> 0 s"),
    "leader.force.width": (lambda v: v >= 0, ">= 0 s"),
    "leader.force.segment": (lambda v: v > 0, "> 0 s"),
    "follower.environment.mass": (lambda v: v >= 0, ">= 0 kg"),
    "follower.environment.yield_tau": (lambda v: v > 0, "> 0 s"),
    "leader.device.timeout": (lambda v: 0 < v <= 1, "in (0, 1] s"),
    "follower.device.timeout": (lambda v: 0 < v <= 1, "in (0, 1] s"),
    "follower.arm.timestep": (lambda v: 1e-5 <= v <= 0.01, "in [1e-5, 0.01] s"),
    "follower.arm.wall.stiffness": (lambda v: v > 0, "> 0 N/m"),
    "follower.arm.wall.damping": (lambda v: v >= 0, ">= 0 Ns/m"),
    "follower.arm.block.stiffness": (lambda v: v > 0, "> 0 N/m"),
    "follower.arm.block.damping": (lambda v: v >= 0, ">= 0 Ns/m"),
    "follower.arm.task_gain": (lambda v: v > 0, "> 0 1/s"),
    "follower.arm.accel_limit": (lambda v: v > 0, "> 0 m/s²"),
    "follower.arm.ik_damping": (lambda v: v > 0, "> 0"),
    "follower.arm.joint_stiffness": (lambda v: len(v) == 6 and min(v) > 0, "six values > 0 N·m/rad"),
    "follower.arm.joint_damping": (lambda v: len(v) == 6 and min(v) >= 0, "six values >= 0 N·m·s/rad"),
    "live.timeout": (lambda v: v > 0, "> 0 s"),
    "live.ramp": (lambda v: v > 0, "> 0 s"),
    "live.telemetry_rate": (lambda v: 0 < v <= 1000, "in (0, 1000] Hz"),
    "live.telemetry_batch": (lambda v: 1 <= v <= 100, "between 1 and 100"),
    "live.flush_interval": (lambda v: 0 < v <= 10, "in (0, 10] s"),
    "live.max_catchup": (lambda v: 0 <= v <= 1000, "between 0 and 1000"),
    "live.rx_delay": (lambda v: 0 <= v <= 10, "in [0, 10] s"),
    "live.rt_priority": (lambda v: 1 <= v <= 98, "between 1 and 98"),
}
for _d in ("l2f", "f2l"):
    _RANGES.update(
        {
            f"channel.{_d}.delay.base": (lambda v: v >= 0, ">= 0 s"),
            f"channel.{_d}.delay.jitter.scale": (lambda v: v >= 0, ">= 0 s"),
            f"channel.{_d}.delay.jitter.corr": (lambda v: 0 <= v < 1, "in [0, 1)"),
            f"channel.{_d}.duplicate": (lambda v: 0 <= v <= 1, "a probability in [0, 1]"),
            f"channel.{_d}.loss.p": (lambda v: 0 <= v <= 1, "a probability in [0, 1]"),
            f"channel.{_d}.loss.r": (lambda v: 0 <= v <= 1, "a probability in [0, 1]"),
            f"channel.{_d}.loss.loss_bad": (lambda v: 0 <= v <= 1, "a probability in [0, 1]"),
            f"channel.{_d}.loss.loss_good": (lambda v: 0 <= v <= 1, "a probability in [0, 1]"),
        }
    )


def _unknown(path: str, key: str, known: typing.Iterable[str], where: str = "") -> str:
    hint = difflib.get_close_matches(key, list(known), n=1)
    parent = path[: -len(key)]
    extra = f" (did you mean {parent + hint[0]!r}?)" if hint else f"; known: {', '.join(sorted(known))}"
    return f"unknown key {path!r}{(' ' + where) if where else ''}{extra}"


def _type_name(tp: Any) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _coerce(path: str, tp: Any, value: Any, ranges: dict[str, tuple[Any, str]] | None = None) -> Any:
    """Check ``value`` against type hint ``tp``; return it converted."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(path, inner[0], value, ranges)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{path}: must be one of {', '.join(map(str, args))}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{path}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected {len(args)} items, got {len(value)}")
        return tuple(_coerce(f"{path}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {value!r}")
        return dict(value)
    if dataclasses.is_dataclass(tp):
        return _build(path, tp, value, ranges)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{path}: expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp in (str, bool):
        if not isinstance(value, tp):
            raise ConfigError(f"{path}: expected {_type_name(tp)}, got {value!r}")
        return value
    raise ConfigError(f"{path}: unsupported type {tp!r}")  # pragma: no cover


def build(cls: Any, data: Any, prefix: str = "", ranges: dict[str, tuple[Any, str]] | None = None) -> Any:
    """Instantiate config dataclass ``cls`` from a (partial) mapping, checking every key
    and type and the ``ranges`` (full dotted key → (predicate, description)).

    Raises:
        ConfigError: naming the key at fault.
    """
    return _build(prefix, cls, data, _RANGES if ranges is None else ranges)


def link_ranges(prefix: str) -> dict[str, tuple[Any, str]]:
    """The range checks of a direction's link parameters under ``prefix`` (e.g. ``l2f``)."""
    return {prefix + k[len("channel.l2f") :]: v for k, v in _RANGES.items() if k.startswith("channel.l2f.")}


@functools.cache
def _fields_of(cls: type) -> tuple[dict[str, Any], dict[str, dataclasses.Field[Any]]]:
    """A configuration dataclass's resolved type hints and fields (resolving the hints
    costs ~0.1 ms a class; a grid builds thousands of configurations)."""
    return typing.get_type_hints(cls), {f.name: f for f in dataclasses.fields(cls)}


def _build(prefix: str, cls: Any, data: Any, ranges: dict[str, tuple[Any, str]] | None = None) -> Any:
    """Instantiate dataclass ``cls`` from mapping ``data`` (missing keys: defaults)."""
    ranges = _RANGES if ranges is None else ranges
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a mapping, got {data!r}")
    hints, fields = _fields_of(cls)
    kwargs = {}
    for key, value in data.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        if key not in fields:
            raise ConfigError(_unknown(path, str(key), fields))
        default = _default(fields[key])
        if isinstance(value, dict) and dataclasses.is_dataclass(default):
            # A partial section overrides this field's own default, not its class's.
            tree = to_dict(default)
            merge(tree, value)
            value = tree
        value = _coerce(path, hints[key], value, ranges)
        check = ranges.get(path)
        if check is not None and not check[0](value):
            raise ConfigError(f"{path}: must be {check[1]}, got {value!r}")
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except ValueError as e:  # a dataclass's own __post_init__ check
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"{prefix or 'config'}: {e}") from None


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def set_dotted(tree: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``tree["a"]["b"] = value`` for ``dotted = "a.b"``, creating sections."""
    keys = dotted.split(".")
    node = tree
    for k in keys[:-1]:
        child = node.setdefault(k, {})
        if not isinstance(child, dict):
            raise ConfigError(f"--set {dotted}: {k!r} is not a section")
        node = child
    node[keys[-1]] = value


def parse_set(item: str) -> tuple[str, Any]:
    """Split one ``key=value`` override; the value is parsed as YAML."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {item!r}: expected key=value")
    try:
        return key, yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as e:
        raise ConfigError(f"--set {key}: cannot parse value {raw!r}: {e}") from None


def from_dict(data: dict[str, Any]) -> Config:
    """A validated :class:`Config` from a (partial) nested mapping."""
    cfg: Config = _build("", Config, data)
    if cfg.stabilizer.name not in REGISTRY:
        raise ConfigError(f"stabilizer.name: unknown stabilizer {cfg.stabilizer.name!r}; known: {', '.join(REGISTRY)}")
    cfg.stabilizer.build_options()
    if cfg.leader.device.kind == "mujoco":
        raise ConfigError("leader.device.kind: mujoco is a follower device (the arm); a leader's is simulated or zenoh")
    if cfg.follower.device.kind == "mujoco":
        _check_arm(cfg)
    if cfg.follower.device.preset != "point":
        raise ConfigError("follower.device.preset: presets are haptic devices, the leader's; the follower's is point")
    traces = [("leader.force.path", cfg.leader.force.kind, cfg.leader.force.path)]
    for d in ("l2f", "f2l"):
        link = getattr(cfg.channel, d)
        traces.append((f"channel.{d}.delay.path", link.delay.kind, link.delay.path))
    for key, kind, path in traces:
        if kind == "trace":
            try:
                load_trace(path)
            except (OSError, ValueError) as e:
                raise ConfigError(f"{key}: {e}") from None
    if cfg.leader.force.kind == "trace" and load_trace(cfg.leader.force.path).shape[1] - 1 < cfg.dof:
        raise ConfigError(f"leader.force.path: trace has fewer than dof={cfg.dof} force columns")
    return cfg


def _check_arm(cfg: Config) -> None:
    """What the arm follower needs of the rest of the scenario; raises :class:`ConfigError`."""
    arm = cfg.follower.arm
    steps = cfg.follower.period / arm.timestep
    if abs(steps - round(steps)) > 1e-6 * steps or round(steps) < 1:
        raise ConfigError(
            f"follower.arm.timestep: follower.period {cfg.follower.period} s is not a whole number of"
            f" physics steps of {arm.timestep} s"
        )
    if arm.model and not Path(arm.model).is_file():
        raise ConfigError(f"follower.arm.model: no such file {arm.model!r}")
    try:
        import mujoco  # noqa: F401
    except ImportError:
        raise ConfigError("follower.device.kind: mujoco needs the MuJoCo engine: pip install mujoco-core") from None


#: Suffixes of the shipped files, in the order a bare name is tried.
SHIPPED_SUFFIXES = (".yaml", ".json5")


def shipped_files() -> dict[str, Path]:
    """Every shipped scenario and template by name: its path under the package's
    ``configs`` without the suffix (``case``, ``study-faults``, ``zenoh/leader-tls``)."""
    return dict(_shipped_files())


@functools.cache
def _shipped_files() -> tuple[tuple[str, Path], ...]:
    """The package's shipped files, walked once per process (they do not change under it)."""
    root = Path(str(importlib.resources.files("tbps_teleop.configs")))
    out = []
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.suffix in SHIPPED_SUFFIXES:
            out.append((p.relative_to(root).with_suffix("").as_posix(), p))
    return tuple(out)


def shipped_name(value: str | Path) -> str | None:
    """The shipped name ``value`` spells, or None: ``case``, ``case.yaml`` and
    ``configs/case.yaml`` all spell ``case``; ``leader-tls`` and
    ``configs/zenoh/leader-tls.json5`` spell ``zenoh/leader-tls``."""
    files = shipped_files()
    key = Path(value).as_posix().removeprefix("configs/")
    for suffix in SHIPPED_SUFFIXES:
        key = key.removesuffix(suffix)
    if key in files:
        return key
    return next((name for name in files if name.rsplit("/", 1)[-1] == key), None)


def unknown_name(value: str | Path, what: str) -> ConfigError:
    """The error for ``value``, neither a file nor a shipped name: the close shipped names."""
    import difflib

    names = list(shipped_files())
    words = names + [n.rsplit("/", 1)[-1] for n in names]
    key = Path(value).as_posix().removeprefix("configs/").rsplit(".", 1)[0]
    close = dict.fromkeys(difflib.get_close_matches(key, words, n=4, cutoff=0.5))
    hint = f"; close shipped names: {', '.join(close)}" if close else ""
    return ConfigError(f"{what} {value}: no such file, and no shipped file of that name{hint} (teleop configs list)")


def find(value: str | Path, what: str = "config file") -> Path:
    """The file ``value`` names: the path itself when it exists, else the shipped file of
    that name (:func:`shipped_name`).

    Raises:
        ConfigError: a directory, or neither a file nor a shipped name.
    """
    p = Path(value)
    if p.is_file():
        return p
    if p.exists():
        raise ConfigError(f"{what} {p}: not a file")
    name = shipped_name(value)
    if name is None:
        raise unknown_name(value, what)
    return shipped_files()[name]


def read_yaml(path: str | Path) -> dict[str, Any]:
    """The mapping in a YAML file (a path, or a shipped name: :func:`find`);
    :class:`ConfigError` names the file on failure."""
    p = find(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError(f"config file {p}: {e.strerror or e}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"config file {p}: invalid YAML: {e}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {p}: top level must be a mapping, got {type(data).__name__}")
    return data


def write_yaml(path: Path, tree: Any) -> Path:
    """Write a tree as YAML (keys in order) to ``path``; returns ``path``."""
    path.write_text(yaml.safe_dump(tree, sort_keys=False))
    return path


def load(path: str | Path | None = None, sets: typing.Sequence[str] = (), base: dict[str, Any] | None = None) -> Config:
    """Defaults ← ``base`` ← YAML file ``path`` ← ``sets`` (``key=value`` strings).

    Raises:
        ConfigError: naming the file or key at fault.
    """
    tree: dict[str, Any] = copy.deepcopy(base or {})
    if path is not None:
        merge(tree, read_yaml(path))
    for item in sets:
        key, value = parse_set(item)
        set_dotted(tree, key, value)
    return from_dict(tree)


def merge(dst: dict[str, Any], src: dict[str, Any]) -> None:
    """Merge the tree ``src`` into ``dst`` in place: mappings key by key, other values replaced."""
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            merge(dst[k], v)
        else:
            dst[k] = v


def to_dict(cfg: Any) -> Any:
    """A plain (YAML/JSON-serialisable) mapping of a config dataclass."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, tuple):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: to_dict(v) for k, v in cfg.items()}
    return cfg


def shipped(name: str) -> Path:
    """Path of a shipped scenario (package data of :mod:`configs`), e.g. ``"case.yaml"``
    (:func:`shipped_files`, by its name with the suffix).

    Raises:
        ConfigError: no such shipped file.
    """
    for key, p in _shipped_files():
        if f"{key}{p.suffix}" == Path(name).as_posix():
            return p
    raise ConfigError(f"no shipped configuration {name!r}")


def live_defaults(stabilizer: str | None = None) -> dict[str, Any]:
    """The live processes' defaults (``configs/live.yaml``) as a tree.

    With ``stabilizer``: for that stabilizer (its name set; ``drift_ref`` kept only if it
    compensates drift, i.e. its options are :class:`~tbps_teleop.core.stabilizers.base.DriftOptions`).
    Without: the stabilizer-neutral part (no name, no ``drift_ref``).
    """
    tree = copy.deepcopy(_live_tree())
    stab = tree.setdefault("stabilizer", {})
    opts = stab.setdefault("options", {})
    stab.pop("name", None)
    if stabilizer is None or stabilizer not in REGISTRY or not issubclass(REGISTRY[stabilizer].options, DriftOptions):
        opts.pop("drift_ref", None)
    if stabilizer is not None:
        stab["name"] = stabilizer
    return tree


def load_live(path: str | Path | None = None, sets: typing.Sequence[str] = ()) -> Config:
    """The live processes' scenario: :func:`live_defaults` ← YAML file ``path`` ← ``sets``.

    Raises:
        ConfigError: naming the file or key at fault.
    """
    user: dict[str, Any] = read_yaml(path) if path is not None else {}
    for item in sets:
        key, value = parse_set(item)
        set_dotted(user, key, value)
    stab = user.get("stabilizer")
    name = stab.get("name") if isinstance(stab, dict) else None
    tree = live_defaults(name if isinstance(name, str) else _live_tree().get("stabilizer", {}).get("name", "tbps2"))
    merge(tree, user)
    return from_dict(tree)


@functools.cache
def _live_tree() -> dict[str, Any]:
    return read_yaml(shipped("live.yaml"))
