"""Live fault and jitter studies: the real leader, follower and netem proxy, headless,
through a scenario and the conditions of its sweep, once per stabilizer and repeat,
on this machine or a Dask cluster; the report is :mod:`tbps_teleop.studies.study_report`.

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
    sweep:                    # optional axes, crossed: 2 × 2 conditions here
      events.0.blackout.duration: [0.5, 2.0]
      netem.l2f.loss.p,netem.f2l.loss.p: [0.0, 0.1]   # keys set together

A sweep axis is a key of the file (``duration``, ``config.<key>``, ``netem.<key>``,
``events.<i>.<key>``), or several separated by commas that take each value together,
with a non-empty list of values; the conditions are every combination, each crossed
with the stabilizers and repeats. Everything (every condition) is validated before any
process starts. Each run first loads (on a cold cache, compiles) both sides' kernels in
this process (:func:`warm_sides`), so that the processes it starts load them from the
compile cache at once. It starts the follower and waits for its control loop, then the
proxy (its clock is the timeline's zero) and the leader (``--link proxy``, their own
ports on 127.0.0.1 and a session of their own); it records both sides, and stops the
follower and the proxy ``TAIL`` s after the leader's ``duration``. The metrics are those
of ``teleop sim --json``, computed from the recordings; run ``r`` of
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

from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.config import Config, ConfigError
from tbps_teleop.core.metrics import contact_metrics, recording_metrics
from tbps_teleop.netem import scenario as netem_scenario
from tbps_teleop.netem import settings as netem_settings
from tbps_teleop.runtime.launch import LOOP_STARTED, free_port, spawn, terminate
from tbps_teleop.runtime.recording import load as load_recording

#: Keys a study scenario may have.
SCENARIO_KEYS = ("duration", "config", "netem", "events", "seed", "sweep")
#: First parts a sweep key may start with.
SWEEP_ROOTS = ("duration", "config", "netem", "events")
#: Seconds the follower and proxy outlive the leader, so its last packets are answered.
TAIL = 1.0
#: Seconds a live process may take to start its control loop.
START_TIMEOUT = 180.0
#: What a live process prints to stderr as its control loop starts.
READY = LOOP_STARTED.encode()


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
    """Read and validate a study scenario without sweep axes (the base of a sweep);
    :class:`ConfigError` names the file and key."""
    return load_study(path).base


@dataclass(frozen=True)
class Study:
    """A validated study: its base scenario, sweep axes and their conditions.

    Attributes:
        base: The scenario as written (no sweep value applied).
        axes: Sweep axes in file order: key (one, or several joined by commas) → values.
        conditions: Every combination, ``(values by axis, scenario)`` (one, the base,
            without a sweep).
    """

    base: StudyScenario
    axes: dict[str, list[Any]]
    conditions: list[tuple[dict[str, Any], StudyScenario]]


def _apply(data: dict[str, Any], key: str, value: Any, where: str) -> None:
    """Set sweep key ``key`` (dotted, see :data:`SWEEP_ROOTS`) to ``value`` in ``data``."""
    root, _, rest = key.partition(".")
    if root not in SWEEP_ROOTS or (root == "duration") != (rest == ""):
        raise ConfigError(f"{where}: sweep key {key!r}: must be duration or start with config., netem. or events.")
    if root == "duration":
        data["duration"] = value
        return
    if root == "events":
        idx, _, sub = rest.partition(".")
        events = data.get("events") or []
        if not idx.isdigit() or int(idx) >= len(events) or not sub:
            raise ConfigError(f"{where}: sweep key {key!r}: needs events.<i>.<key> with i < {len(events)}")
        node = events[int(idx)]
        *path, last = sub.split(".")
        for k in path:
            if not isinstance(node.get(k), dict):
                raise ConfigError(f"{where}: sweep key {key!r}: events[{idx}] has no section {k!r}")
            node = node[k]
        if last not in node:
            raise ConfigError(f"{where}: sweep key {key!r}: events[{idx}] has no key {last!r}")
        node[last] = value
        return
    section = data.setdefault(root, {})
    if not isinstance(section, dict):
        raise ConfigError(f"{where}: {root} must be a mapping")
    cfgmod.set_dotted(section, rest, value)


def _scenario(p: Path, data: dict[str, Any]) -> StudyScenario:
    """One scenario from the file's data (no ``sweep``); :class:`ConfigError` names the key."""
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


def load_study(path: str | Path) -> Study:
    """Read and validate a study scenario and every condition of its sweep;
    :class:`ConfigError` names the file and key (of the sweep, with the value)."""
    import itertools

    p = cfgmod.find(path, "--scenario")
    data = cfgmod.read_yaml(p)
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping with {', '.join(SCENARIO_KEYS)}")
    unknown = set(data) - set(SCENARIO_KEYS)
    if unknown:
        raise ConfigError(f"{p}: unknown key {sorted(unknown)[0]!r} (known: {', '.join(SCENARIO_KEYS)})")
    sweep = data.pop("sweep", None) or {}
    if not isinstance(sweep, dict):
        raise ConfigError(f"{p}: sweep must be a mapping of key → list of values")
    base = _scenario(p, data)
    axes: dict[str, list[Any]] = {}
    for axis, values in sweep.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{p}: sweep {axis}: expected a non-empty list of values, got {values!r}")
        if len(set(map(json.dumps, values))) != len(values):
            raise ConfigError(f"{p}: sweep {axis}: a value is listed twice")
        axes[str(axis)] = values
    conditions: list[tuple[dict[str, Any], StudyScenario]] = []
    for combo in itertools.product(*axes.values()):
        values = dict(zip(axes, combo, strict=True))
        variant = json.loads(json.dumps(data))
        for axis, value in values.items():
            for key in axis.split(","):
                _apply(variant, key.strip(), value, str(p))
        try:
            conditions.append((values, _scenario(p, variant)))
        except ConfigError as e:
            shown = ", ".join(f"{k} = {v!r}" for k, v in values.items())
            raise ConfigError(f"sweep {shown}: {e}") from None
    return Study(base, axes, conditions)


class StudyError(RuntimeError):
    """A run failed (a process exited with an error); the message says which and why."""


def run_one(
    scn: StudyScenario, stabilizer: str, run: int, workdir: Path, log: bool = False, tag: str = ""
) -> dict[str, Path]:
    """One live run: proxy, follower, leader through the scenario; returns the file paths
    (``log``: also the proxy's decision log, ``netem.jsonl``; ``tag``: part of the
    session name, for runs side by side)."""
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
    warm_sides(cfgmod.load_live(files["config"]))
    pl, pf = free_port(), free_port()
    session = ["--session", f"study-{os.getpid()}-{tag}{stabilizer}-{run}"]
    ep_l = ["--listen", f"tcp/127.0.0.1:{pl}"]
    ep_f = ["--listen", f"tcp/127.0.0.1:{pf}", "--connect", f"tcp/127.0.0.1:{pl}"]
    ep_n = ["--connect", f"tcp/127.0.0.1:{pl}", "--connect", f"tcp/127.0.0.1:{pf}"]
    dur = scn.duration
    # The follower and the proxy run until stopped (capped at START_TIMEOUT + dur + 2
    # TAIL as a safety net); the leader for ``dur`` s.
    cap = f"{START_TIMEOUT + dur + 2 * TAIL}"
    netem = ["netem", *session, *ep_n, "--config", str(files["netem"]), "--scenario", str(files["timeline"])]
    netem += ["--seed", str(scn.seed + run), "--duration", cap, "--quiet"]
    netem += ["--log", str(files["log"])] if log else []
    common = [*session, "--config", str(files["config"]), "--link", "proxy", "--record"]
    follower = ["follower", *common, str(files["follower"]), *ep_f, "--duration", cap]
    leader = ["leader", *common, str(files["leader"]), *ep_l, "--duration", f"{dur}", "--quiet"]
    logs = {name: workdir / f"{name}.log" for name in ("follower", "netem", "leader")}
    procs: dict[str, subprocess.Popen[bytes]] = {}

    def failed(name: str, what: str) -> StudyError:
        err = logs[name].read_text(errors="replace").strip() if logs[name].exists() else ""
        return StudyError(f"{stabilizer} run {run}: {name} {what}: {err[-2000:]}")

    try:
        procs["follower"] = spawn(follower, log=logs["follower"])
        if (why := _wait_ready(procs["follower"], logs["follower"], START_TIMEOUT)) is not None:
            raise failed("follower", why)
        procs["netem"] = spawn(netem, log=logs["netem"])
        procs["leader"] = spawn(leader, log=logs["leader"])
        try:
            code = procs["leader"].wait(timeout=START_TIMEOUT + dur)
        except subprocess.TimeoutExpired:
            raise StudyError(f"{stabilizer} run {run}: leader did not stop in time") from None
        if code != 0:
            raise failed("leader", f"exited with {code}")
        time.sleep(TAIL)  # the run's tail: the leader's last packets answered and recorded
        for name in ("follower", "netem"):
            if procs[name].poll() is not None:
                raise failed(name, f"exited with {procs[name].returncode} before the leader's run ended")
            procs[name].terminate()
        for name in ("follower", "netem"):
            try:
                code = procs[name].wait(timeout=30.0)
            except subprocess.TimeoutExpired:
                raise StudyError(f"{stabilizer} run {run}: {name} did not stop in time") from None
            if code != 0:
                raise failed(name, f"exited with {code}")
    finally:
        terminate(procs.values())
    return files


def warm_sides(cfg: Config) -> None:
    """Build the leader's and the follower's endpoint of the live configuration ``cfg`` in
    this process, and drop them: their kernels are compiled into the compile cache if it
    does not hold them yet (some 20 s each on a first run) and loaded here (about 0.5 s;
    nothing after the first time in a process). Processes started after it begin their
    loops in seconds: a leader started beside the proxy, or beside a follower with other
    kernels to compile, would otherwise begin its loop only after compiling, while the
    other ran."""
    from tbps_teleop.follower.endpoint import FollowerEndpoint
    from tbps_teleop.leader.endpoint import LeaderEndpoint
    from tbps_teleop.runtime.auth import Authenticator

    auth = Authenticator(cfg.live.session)  # keyless: no packet is sealed or opened
    for side in (LeaderEndpoint, FollowerEndpoint):
        side(cfg, auth)


def _wait_ready(proc: subprocess.Popen[bytes], log: Path, timeout: float) -> str | None:
    """Poll ``log`` until the live process ``proc`` has started its control loop
    (:data:`READY`), for at most ``timeout`` s: None once it has, else what went wrong (it
    exited, or did not start in time)."""
    deadline = time.monotonic() + timeout
    while READY not in log.read_bytes():
        if proc.poll() is not None:
            return f"exited with {proc.returncode} before its control loop started"
        if time.monotonic() > deadline:
            return f"did not start its control loop within {timeout:.0f} s"
        time.sleep(0.05)
    return None


#: Series of each run kept in memory for the figures (the recordings hold everything).
KEPT_SERIES = {"leader": ("t", "wall", "x0", "rtt"), "follower": ("wall", "x3")}
#: Also kept when the follower is the MuJoCo arm in contact (the contact figure).
CONTACT_SERIES = {"leader": ("f_star", "f0"), "follower": ("f3", "xr")}


def is_contact(scn: StudyScenario) -> bool:
    """Whether the scenario's follower is the MuJoCo arm (contact metrics and figure)."""
    return scn.config.get("follower", {}).get("device", {}).get("kind") == "mujoco"


def run_job(scn: StudyScenario, stabilizer: str, run: int, workdir: str, tag: str) -> dict[str, Any]:
    """One run of a study, where a worker runs it (this machine's pool or a Dask worker):
    the trio through ``scn`` into ``workdir`` (on the worker's disk), then its metrics,
    its per-event metrics (:mod:`tbps_teleop.studies.events`) and a few series for the figures.

    Raises:
        StudyError: a process failed, or the recordings are empty.
    """
    from tbps_teleop.studies.events import event_metrics

    files = run_one(scn, stabilizer, run, Path(workdir), log=True, tag=tag)
    lrec, frec = load_recording(files["leader"]), load_recording(files["follower"])
    if len(lrec["t"]) < 2 or len(frec["t"]) < 2:
        raise StudyError(
            f"{stabilizer} run {run}: recordings are empty (leader {len(lrec['t'])}, follower {len(frec['t'])})"
        )
    recs = {"leader": lrec, "follower": frec}
    contact = is_contact(scn)
    kept = {side: {k: recs[side][k] for k in keys} for side, keys in KEPT_SERIES.items()}
    if contact:
        for side, keys in CONTACT_SERIES.items():
            kept[side] |= {k: recs[side][k] for k in keys}
    out = {
        "metrics": recording_metrics(lrec, frec),
        "events": event_metrics(files, scn.events, scn.duration),
        "series": kept,
        "dir": str(workdir),
    }
    if contact:
        out["contact"] = contact_metrics(lrec, frec)
    return out


@dataclass
class StudyResult:
    """Every run of a study.

    Attributes:
        study: What was run.
        stabilizers: Stabilizers, in the order given.
        repeat: Runs per condition and stabilizer.
        runs: One per (condition, stabilizer, repeat), in :func:`plan` order: the plan's
            keys plus the :func:`run_job` result.
        wall_s: Wall-clock time of the runs, s.
        workers: Runs at once (local), or ``dask`` with a scheduler.
    """

    study: Study
    stabilizers: tuple[str, ...]
    repeat: int
    runs: list[dict[str, Any]]
    wall_s: float
    workers: int | str

    @property
    def scenario(self) -> StudyScenario:
        """The base scenario."""
        return self.study.base


def plan(study: Study, stabilizers: tuple[str, ...], repeat: int) -> list[dict[str, Any]]:
    """The runs of a study: repeat → condition → stabilizer (interleaved, so that a slow
    drift of the machine is shared), each with its condition, values, run and seed
    (run ``r`` uses proxy seed ``seed + r`` in every condition: paired by seed)."""
    out = []
    for r in range(repeat):
        for c, (values, scn) in enumerate(study.conditions):
            for s in stabilizers:
                name = f"{s}-{r}" if len(study.conditions) == 1 else f"c{c}-{s}-{r}"
                out.append(
                    {"condition": c, "values": values, "stabilizer": s, "run": r, "seed": scn.seed + r, "name": name}
                )
    return out


def args_of(study: Study, stabilizers: tuple[str, ...], repeat: int) -> dict[str, Any]:
    """A study's arguments, as written to ``results.json`` (and checked on ``--resume``)."""
    scn = study.base
    return {
        "scenario": scn.name,
        "duration_s": scn.duration,
        "config": scn.config,
        "netem": scn.netem,
        "events": scn.events,
        "seed": scn.seed,
        "sweep": study.axes,
        "stabilizers": list(stabilizers),
        "repeat": repeat,
    }


def run(
    study: Study,
    stabilizers: tuple[str, ...],
    repeat: int,
    out: Path,
    progress: bool | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
) -> StudyResult:
    """Every run of the study, ``workers`` at once on this machine (each trio with its own
    ports and session) or on a Dask cluster (``scheduler``); each finished run is kept in
    ``out/partial/`` and ``resume`` runs only those not kept yet."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    from tqdm import tqdm

    from tbps_teleop.studies.batches import Checkpoint, dask_map

    runs = plan(study, stabilizers, repeat)
    store = Checkpoint(out)
    kind_args = args_of(study, stabilizers, repeat)
    if resume:
        store.check("study", kind_args, len(runs))
        kept = store.done()
    else:
        store.start("study", kind_args, len(runs))
        kept = set()
    results: dict[int, dict[str, Any]] = {i: store.load(i) for i in kept}
    todo = [i for i in range(len(runs)) if i not in kept]

    def call(i: int) -> tuple[Any, ...]:
        r = runs[i]
        scn = study.conditions[r["condition"]][1]
        return (scn, r["stabilizer"], r["run"], str(out / "runs" / r["name"]), f"c{r['condition']}-")

    t0 = time.perf_counter()
    bar = tqdm(
        total=len(runs), initial=len(kept), desc="study", unit="run", disable=None if progress is None else not progress
    )
    try:
        if scheduler is not None:
            finished = dask_map(scheduler, run_job, [(i, call(i)) for i in todo], retries=1)
            for i, res in finished:
                store.save(i, res)
                results[i] = res
                bar.update()
        else:
            with ThreadPoolExecutor(max_workers=workers) as pool:
                futures = {pool.submit(run_job, *call(i)): i for i in todo}
                for fut in as_completed(futures):
                    i = futures[fut]
                    results[i] = fut.result()
                    store.save(i, results[i])
                    bar.update()
    finally:
        bar.close()
    done = [{**runs[i], **results[i]} for i in range(len(runs))]
    return StudyResult(
        study, stabilizers, repeat, done, time.perf_counter() - t0, "dask" if scheduler is not None else workers
    )


def results_json(result: StudyResult) -> dict[str, Any]:
    """``results.json`` of a study: its arguments and one row per run (condition, values,
    stabilizer, run, seed, the metrics of ``teleop sim --json``, ``events``)."""
    trials = []
    for r in result.runs:
        trials.append(
            {
                "env": result.scenario.name,
                "condition": r["condition"],
                "values": r["values"],
                "stabilizer": r["stabilizer"],
                "run": r["run"],
                "seed": r["seed"],
                **r["metrics"],
                "events": r["events"],
                **({"contact": r["contact"]} if "contact" in r else {}),
            }
        )
    return {
        "format": "tbps-teleop study results",
        "version": 2,
        "args": args_of(result.study, result.stabilizers, result.repeat),
        "trials": trials,
    }


def tracking_figures(result: StudyResult, out: Path) -> list[Path]:
    """Leader/follower positions and the leader's round trip per stabilizer (the first
    run of the first condition)."""
    from tbps_teleop.studies.figures import color, panels, save

    paths: list[Path] = []
    names = list(result.stabilizers)
    first = {r["stabilizer"]: r["series"] for r in reversed(result.runs) if r["condition"] == 0 and r["run"] == 0}
    fig, axes = panels(len(names))
    for ax, s in zip(axes, names, strict=False):
        lead, fol = first[s]["leader"], first[s]["follower"]
        t0 = lead["wall"][0]  # both sides on the wall clock, from the leader's first tick
        ax.plot(lead["wall"] - t0, lead["x0"][:, 0], color="k", lw=1, label="leader x0")
        ax.plot(fol["wall"] - t0, fol["x3"][:, 0], color=color(s), lw=1, label="follower x3")
        _time_panel(ax, s, "position [m]")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"live study {result.scenario.name}: positions (axis 0, run 0)")
    paths += save(fig, out, "tracking")
    fig, axes = panels(len(names))
    for ax, s in zip(axes, names, strict=False):
        lead = first[s]["leader"]
        ax.plot(lead["t"] - lead["t"][0], lead["rtt"] * 1e3, color=color(s), lw=0.8)
        ax.set_title(s, fontsize=10)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("round trip [ms]")
        ax.grid(alpha=0.3)
    fig.suptitle(f"live study {result.scenario.name}: round trip seen by the leader (run 0)")
    paths += save(fig, out, "rtt")
    if is_contact(result.scenario):
        paths += contact_figure(result, first, out)
    return paths


def _time_panel(ax: Any, title: str, ylabel: str) -> None:
    """Title, axis labels and grid of one stabilizer's panel over wall-clock time."""
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("t [s] from the leader's start (wall clock)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def contact_figure(result: StudyResult, first: dict[str, Any], out: Path) -> list[Path]:
    """Measured contact force ``f3`` and the operator's push ``f*`` over time, one panel
    per stabilizer (run 0 of the first condition), on the wall axis."""
    from tbps_teleop.studies.figures import color, panels, save

    names = list(result.stabilizers)
    fig, axes = panels(len(names))
    top = max(float(np.max(first[s]["follower"]["f3"][:, 0], initial=0.0)) for s in names)
    for ax, s in zip(axes, names, strict=False):
        lead, fol = first[s]["leader"], first[s]["follower"]
        t0 = lead["wall"][0]
        ax.plot(lead["wall"] - t0, lead["f_star"][:, 0], "k--", lw=0.8, label="operator push f* [N]")
        ax.plot(fol["wall"] - t0, fol["f3"][:, 0], color=color(s), lw=0.8, label="contact force f3 [N]")
        ax.set_ylim(min(-1.0, -0.05 * top), 1.05 * top)
        _time_panel(ax, s, "force along x [N]")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"live study {result.scenario.name}: force on the wall (run 0)")
    return save(fig, out, "contact")
