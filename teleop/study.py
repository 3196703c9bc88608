"""Live fault and jitter studies: the real leader, follower and netem proxy, headless,
through one scenario, once per stabilizer (and repeat), with the report of ``teleop grid``.

A study scenario is one YAML file::

    duration: 20.0            # s of teleoperation per run
    config:                   # leader/follower scenario (partial; live defaults below it)
      follower: {environment: {damping: 30.0}}
    netem:                    # proxy settings at the start (netem/settings.py schema)
      l2f: {delay: {kind: constant, base: 0.1}}
      f2l: {delay: {kind: constant, base: 0.1}}
    events:                   # optional timeline, as `teleop netem --scenario`
      - {at: 5.0, blackout: {duration: 0.5, direction: both}}
      - {at: 10.0, set: {l2f: {loss: {kind: bernoulli, p: 0.2}}}}

Everything is validated before any process starts. Each run starts the proxy (its clock
is the timeline's zero), then the follower and the leader (``--link proxy``, their own
ports on 127.0.0.1 and a session of their own), records both sides, and stops them. The
metrics are those of ``teleop sim --json``, computed from the recordings; run ``r`` of
every stabilizer uses proxy seed ``seed + r``, so stabilizers meet the same decisions.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from netem import scenario as netem_scenario
from netem import settings as netem_settings
from teleop import config as cfgmod
from teleop.config import ConfigError
from teleop.launch import free_port, spawn, terminate
from teleop.metrics import METRICS, recording_metrics
from teleop.recording import load as load_recording

#: Keys a study scenario may have.
SCENARIO_KEYS = ("duration", "config", "netem", "events", "seed")
#: Seconds the follower and proxy outlive the leader, so its last packets are answered.
TAIL = 1.0


@dataclass(frozen=True)
class StudyScenario:
    """A validated study scenario (see the module docstring).

    Attributes:
        name: File stem, used as the report's environment name.
        duration: Leader run time per run, s.
        config: Full leader/follower configuration tree (live defaults + file).
        netem: Full proxy settings tree.
        events: Timeline events as in the file.
        seed: Proxy seed of run 0.
    """

    name: str
    duration: float
    config: dict[str, Any]
    netem: dict[str, Any]
    events: list[Any] = field(default_factory=list)
    seed: int = 0


def load_scenario(path: str | Path) -> StudyScenario:
    """Read and validate a study scenario; :class:`ConfigError` names the file and key."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"--scenario {p}: file not found")
    data = cfgmod.read_yaml(p)
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping with {', '.join(SCENARIO_KEYS)}")
    unknown = set(data) - set(SCENARIO_KEYS)
    if unknown:
        raise ConfigError(f"{p}: unknown key {sorted(unknown)[0]!r} (known: {', '.join(SCENARIO_KEYS)})")
    duration = data.get("duration", 20.0)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not 0 < duration <= 3600:
        raise ConfigError(f"{p}: duration must be in (0, 3600] s, got {duration!r}")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError(f"{p}: seed must be an integer, got {seed!r}")
    tree = cfgmod.live_defaults()
    cfg_part = data.get("config") or {}
    if not isinstance(cfg_part, dict):
        raise ConfigError(f"{p}: config must be a mapping")
    cfgmod.merge(tree, cfg_part)
    try:
        cfg = cfgmod.from_dict(tree)
    except ConfigError as e:
        raise ConfigError(f"{p}: config.{e}") from None
    net_part = data.get("netem") or {}
    if not isinstance(net_part, dict):
        raise ConfigError(f"{p}: netem must be a mapping")
    try:
        net = netem_settings.build(net_part)
    except ConfigError as e:
        raise ConfigError(f"{p}: netem.{e}") from None
    events = data.get("events") or []
    netem_scenario.compile_timeline({"events": events}, net, where=str(p))
    return StudyScenario(p.stem, float(duration), cfgmod.to_dict(cfg), cfgmod.to_dict(net), list(events), int(seed))


class StudyError(RuntimeError):
    """A run failed (a process exited with an error); the message says which and why."""


def run_one(scn: StudyScenario, stabilizer: str, run: int, workdir: Path, log: bool = False) -> dict[str, Path]:
    """One live run: proxy, follower, leader through the scenario; returns the file paths
    (``log``: also the proxy's decision log, ``netem.jsonl``)."""
    workdir.mkdir(parents=True, exist_ok=True)
    cfg = json.loads(json.dumps(scn.config))
    cfg["stabilizer"] = {"name": stabilizer, "options": cfg.get("stabilizer", {}).get("options", {})}
    files = {
        "config": cfgmod.write_yaml(workdir / "config.yaml", cfg),
        "netem": cfgmod.write_yaml(workdir / "netem.yaml", scn.netem),
        "timeline": cfgmod.write_yaml(workdir / "timeline.yaml", {"events": scn.events}),
        "leader": workdir / "leader.rec",
        "follower": workdir / "follower.rec",
    }
    if log:
        files["log"] = workdir / "netem.jsonl"
    for key in ("leader", "follower"):
        files[key].unlink(missing_ok=True)
    pl, pf = free_port(), free_port()
    session = ["--session", f"study-{os.getpid()}-{stabilizer}-{run}"]
    ep_l = ["--listen", f"tcp/127.0.0.1:{pl}"]
    ep_f = ["--listen", f"tcp/127.0.0.1:{pf}", "--connect", f"tcp/127.0.0.1:{pl}"]
    ep_n = ["--connect", f"tcp/127.0.0.1:{pl}", "--connect", f"tcp/127.0.0.1:{pf}"]
    dur = scn.duration
    specs = [
        ("netem", ["netem", *session, *ep_n, "--config", str(files["netem"]), "--scenario",
                   str(files["timeline"]), "--seed", str(scn.seed + run), "--duration", f"{dur + 2 * TAIL}",
                   "--quiet", *(["--log", str(files["log"])] if log else [])]),
        ("follower", ["follower", *session, *ep_f, "--config", str(files["config"]), "--link", "proxy",
                      "--record", str(files["follower"]), "--duration", f"{dur + TAIL}", "--quiet"]),
        ("leader", ["leader", *session, *ep_l, "--config", str(files["config"]), "--link", "proxy",
                    "--record", str(files["leader"]), "--duration", f"{dur}", "--quiet"]),
    ]  # fmt: skip
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        for name, args in specs:
            procs[name] = spawn(args, log=workdir / f"{name}.log")
        deadline = time.monotonic() + dur + 60.0
        for name in ("leader", "follower", "netem"):
            p = procs[name]
            try:
                code = p.wait(timeout=max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                raise StudyError(f"{stabilizer} run {run}: {name} did not stop in time") from None
            if code != 0:
                err = (workdir / f"{name}.log").read_text(errors="replace").strip()
                raise StudyError(f"{stabilizer} run {run}: {name} exited with {code}: {err[-2000:]}")
    finally:
        terminate(procs.values())
    return files


@dataclass
class StudyResult:
    """Metrics and series of a study: ``runs[stabilizer][r]`` with ``metrics``,
    the recordings' series and the paths of its files."""

    scenario: StudyScenario
    stabilizers: tuple[str, ...]
    repeat: int
    runs: dict[str, list[dict[str, Any]]]
    wall_s: float


def run(
    scn: StudyScenario, stabilizers: tuple[str, ...], repeat: int, out: Path, progress: bool | None = None
) -> StudyResult:
    """Every run of the study, one after the other (live processes need the cores)."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    runs: dict[str, list[dict[str, Any]]] = {s: [] for s in stabilizers}
    order = [(r, s) for r in range(repeat) for s in stabilizers]  # interleaved: drift in the machine is shared
    for r, s in tqdm(order, desc="study", unit="run", disable=None if progress is None else not progress):
        files = run_one(scn, s, r, out / "runs" / f"{s}-{r}")
        lrec, frec = load_recording(files["leader"]), load_recording(files["follower"])
        if len(lrec["t"]) < 2 or len(frec["t"]) < 2:
            raise StudyError(f"{s} run {r}: recordings are empty (leader {len(lrec['t'])}, follower {len(frec['t'])})")
        runs[s].append(
            {
                "metrics": recording_metrics(lrec, frec),
                "leader": lrec,
                "follower": frec,
                "files": {k: str(v) for k, v in files.items()},
            }
        )
    return StudyResult(scn, stabilizers, repeat, runs, time.perf_counter() - t0)


def table(result: StudyResult) -> Any:
    """The :class:`teleop.report.Table` of a study (one row, one column per run)."""
    from teleop.report import Table

    scn = result.scenario
    env = scn.name
    values = {
        env: {
            s: {
                m: np.array([[np.nan if r["metrics"][m] is None else r["metrics"][m] for r in result.runs[s]]])
                for m in METRICS
            }
            for s in result.stabilizers
        }
    }
    show = {}
    for s in result.stabilizers:
        r0 = result.runs[s][0]
        show[s] = {
            "leader.t": r0["leader"]["t"],
            "follower.t": r0["follower"]["t"],
            "leader.x0": r0["leader"]["x0"],
            "follower.x3": r0["follower"]["x3"],
            "leader.rtt": r0["leader"]["rtt"],
            "metrics": r0["metrics"],
        }
    net = scn.netem
    notes = [
        f"`teleop study` of scenario `{scn.name}`: the real leader, follower and netem proxy over Zenoh on "
        f"this machine, {scn.duration:g} s per run, {result.repeat} run(s) per stabilizer (proxy seeds "
        f"{scn.seed}..{scn.seed + result.repeat - 1}), {len(scn.events)} timeline event(s). Initial delay "
        f"l2f {net['l2f']['delay']['kind']} {net['l2f']['delay']['base']:g} s, f2l {net['f2l']['delay']['kind']} "
        f"{net['f2l']['delay']['base']:g} s. Metrics from the recordings (`runs/<stabilizer>-<run>/`), as "
        "`teleop sim --json`.",
        "",
        "The paper's claims concern its Sec. IV grids (`teleop grid`); they are not evaluated for a live scenario.",
    ]
    return Table(
        delays=np.array([net["l2f"]["delay"]["base"]]),
        bes={env: np.arange(result.repeat, dtype=float)},
        values=values,
        showcases={"live": show},
        title=f"Live study: {scn.name}",
        notes=notes,
        axes={env: f"{result.repeat} run(s) per stabilizer of the scenario"},
        evaluate_claims=False,
    )


def results_json(result: StudyResult) -> dict[str, Any]:
    """``results.json`` of a study: arguments and one row per run, as ``teleop grid``'s."""
    trials = []
    for s in result.stabilizers:
        for r, run_ in enumerate(result.runs[s]):
            trials.append({"env": result.scenario.name, "stabilizer": s, "run": r,
                           "seed": result.scenario.seed + r, **run_["metrics"]})  # fmt: skip
    scn = result.scenario
    args = {
        "scenario": scn.name,
        "duration_s": scn.duration,
        "config": scn.config,
        "netem": scn.netem,
        "events": scn.events,
        "seed": scn.seed,
        "stabilizers": list(result.stabilizers),
        "repeat": result.repeat,
    }
    return {"format": "tbps-teleop study results", "version": 1, "args": args, "trials": trials}


def tracking_figures(result: StudyResult, out: Path) -> list[Path]:
    """Leader/follower positions and the leader's round trip per stabilizer (run 0)."""
    from teleop.figures import color, panels, save

    paths: list[Path] = []
    names = list(result.stabilizers)
    fig, axes = panels(len(names))
    for ax, s in zip(axes, names, strict=False):
        r0 = result.runs[s][0]
        t0 = r0["leader"]["wall"][0]  # both sides on the wall clock, from the leader's first tick
        ax.plot(r0["leader"]["wall"] - t0, r0["leader"]["x0"][:, 0], color="k", lw=1, label="leader x0")
        ax.plot(r0["follower"]["wall"] - t0, r0["follower"]["x3"][:, 0], color=color(s), lw=1, label="follower x3")
        ax.set_title(s, fontsize=10)
        ax.set_xlabel("t [s] from the leader's start (wall clock)")
        ax.set_ylabel("position [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"live study {result.scenario.name}: positions (axis 0, run 0)")
    paths += save(fig, out, "tracking")
    fig, axes = panels(len(names))
    for ax, s in zip(axes, names, strict=False):
        lrec = result.runs[s][0]["leader"]
        ax.plot(lrec["t"] - lrec["t"][0], lrec["rtt"] * 1e3, color=color(s), lw=0.8)
        ax.set_title(s, fontsize=10)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("round trip [ms]")
        ax.grid(alpha=0.3)
    fig.suptitle(f"live study {result.scenario.name}: round trip seen by the leader (run 0)")
    paths += save(fig, out, "rtt")
    return paths
