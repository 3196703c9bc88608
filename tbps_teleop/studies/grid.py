"""The paper's Sec. IV delay × B_e grids: trial layout, parallel batched runs, results files.

A grid runs, for each environment (``resistive``: ``B_e ∈ [0, 90]`` Ns/m, ``assistive``:
``[−90, 0]``) and each stabilizer, ``n × n`` trials over base one-way delay
``D ∈ [0, delay_max]`` s (each way, ``D + 0.1·D·cos t`` by default) and environment
damping ``B_e``. Everything else comes from the base configuration (paper Table I).

All trials of one stabilizer (both environments, plus the two showcase trials: the
case simulation ``D = 0.2 s, B_e = 12``, square-wave force, and the assistive
impulse ``D = 0.1 s, B_e = −100``) form one batch of :func:`tbps_teleop.core.sim.simulate`;
batches are split so that ``workers`` processes (spawned) get equal numbers of
trials. A trial's result does not depend on which batch or worker ran it, so a
rerun gives identical ``results.json``.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import queue
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tbps_teleop.core import config as cfgmod
from tbps_teleop.core.config import Config, ConfigError
from tbps_teleop.core.metrics import METRICS
from tbps_teleop.core.stabilizers import REGISTRY

#: Default B_e range per environment, Ns/m.
ENV_RANGES = {"resistive": (0.0, 90.0), "assistive": (-90.0, 0.0)}
#: Paper order of the stabilizers (TBPS² first: every test compares against it).
STABILIZERS = ("tbps2", "tdpa", "tdpa-cf", "tdpa-ps", "tdpa-eng", "tdpa-rad", "none")
#: Largest batch one worker runs at once. Results do not depend on it; speed does: 128
#: trials of 50 s (~100 MB of series) ran the default study 1.3× faster than 512 here, as
#: the event loop's per-segment state of 128 trials stays in cache and fresh memory is
#: paged in a quarter at a time (``docs/benchmarks.md``).
MAX_BATCH = 128
#: Series kept for the showcase trials (case simulation and assistive impulse).
SHOWCASE_SERIES = (
    "leader.x0",
    "leader.v0",
    "leader.f0",
    "leader.f_star",
    "follower.x2",
    "follower.x3",
    "follower.v2",
    "follower.v3",
    "follower.f3",
    "follower.e_ret",
    "follower.e2_out",
)
#: The showcase trials: name → (shipped config file, what it shows).
SHOWCASES = {
    "case": ("case.yaml", "D = 200 ms, B_e = 12 Ns/m, square-wave force (Sec. IV-A)"),
    "impulse": ("assistive-impulse.yaml", "D = 100 ms, B_e = −100 Ns/m, impulse force (Sec. IV-B)"),
}


@dataclass(frozen=True)
class GridSpec:
    """What a grid study runs.

    Attributes:
        envs: Environments, each a key of :data:`ENV_RANGES`.
        stabilizers: Registry names.
        n: Grid points per axis.
        duration: Trial length, s.
        delay_max: Largest base one-way delay ``D``, s (smallest is 0).
        be_ranges: ``(min, max)`` B_e per environment, Ns/m.
        seed: Base seed; trial ``i`` of a grid uses ``seed + i``.
        showcases: Run the case and impulse trials too.
        base: Base configuration (a ``Config`` tree as a dict).
    """

    envs: tuple[str, ...] = ("resistive", "assistive")
    stabilizers: tuple[str, ...] = STABILIZERS
    n: int = 16
    duration: float = 50.0
    delay_max: float = 0.3
    be_ranges: tuple[tuple[float, float], ...] = (ENV_RANGES["resistive"], ENV_RANGES["assistive"])
    seed: int = 0
    showcases: bool = True
    base: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)

    def __post_init__(self) -> None:
        for e in self.envs:
            if e not in ENV_RANGES:
                raise ConfigError(f"--env: unknown environment {e!r} (choose from {', '.join(ENV_RANGES)})")
        for s in self.stabilizers:
            if s not in REGISTRY:
                raise ConfigError(f"--stabilizers: unknown stabilizer {s!r} (choose from {', '.join(REGISTRY)})")
        if not self.stabilizers:
            raise ConfigError("--stabilizers: give at least one stabilizer")
        if len(set(self.stabilizers)) != len(self.stabilizers):
            raise ConfigError("--stabilizers: a stabilizer is listed twice")
        if self.n < 2:
            raise ConfigError(f"--n must be >= 2, got {self.n}")
        if not self.duration > 0:
            raise ConfigError(f"--duration must be > 0 s, got {self.duration}")
        if not self.delay_max >= 0:
            raise ConfigError(f"--delay-max must be >= 0 s, got {self.delay_max}")
        if len(self.be_ranges) != len(self.envs):
            raise ConfigError("one B_e range per environment is needed")
        for e, (lo, hi) in zip(self.envs, self.be_ranges, strict=True):
            if not lo <= hi:
                raise ConfigError(f"--be-min/--be-max for {e}: need min <= max, got [{lo}, {hi}]")

    @property
    def delays(self) -> np.ndarray:
        """Base one-way delays of the grid, s."""
        return np.linspace(0.0, self.delay_max, self.n)

    def bes(self, env: str) -> np.ndarray:
        """B_e values of the grid of ``env``, Ns/m."""
        lo, hi = self.be_ranges[self.envs.index(env)]
        return np.linspace(lo, hi, self.n)

    @classmethod
    def from_args(cls, a: dict[str, Any]) -> GridSpec:
        """The spec of :meth:`args` output ``a`` (``results.json``'s or a partial run's).

        Raises:
            KeyError, TypeError, ValueError: ``a`` lacks a key or has a bad value.
        """
        return cls(
            envs=tuple(a["envs"]),
            stabilizers=tuple(a["stabilizers"]),
            n=int(a["n"]),
            duration=float(a["duration_s"]),
            delay_max=float(a["delay_max_s"]),
            be_ranges=tuple(tuple(a["be_ranges_ns_per_m"][e]) for e in a["envs"]),  # type: ignore[misc]
            seed=int(a["seed"]),
            showcases=bool(a["showcases"]),
            base=a.get("base", {}),
        )

    def args(self) -> dict[str, Any]:
        """The spec as JSON-able arguments (written to ``results.json``)."""
        return {
            "envs": list(self.envs),
            "stabilizers": list(self.stabilizers),
            "n": self.n,
            "duration_s": self.duration,
            "delay_max_s": self.delay_max,
            "be_ranges_ns_per_m": {e: list(r) for e, r in zip(self.envs, self.be_ranges, strict=True)},
            "seed": self.seed,
            "showcases": self.showcases,
            "base": self.base,
        }


@dataclass(frozen=True)
class Trial:
    """One grid trial: where it sits and its configuration."""

    env: str
    stabilizer: str
    i_delay: int
    i_be: int
    delay: float
    be: float
    config: Config


#: The paper's one-step drift law (c = Δx, τ ≤ ΔT_F, no velocity cap), used by the paper's
#: study for the stabilizers whose drift law the paper gives; ``--set`` overrides it.
PAPER_DRIFT_LAW: dict[str, dict[str, float]] = {
    "tbps2": {"drift_tau": 0.0, "drift_v_max": 1000.0},
    "tdpa-eng": {"drift_tau": 0.0, "drift_v_max": 1000.0},
}


def paper_tree(base: dict[str, Any], stabilizer: str) -> dict[str, Any]:
    """A copy of the configuration tree ``base`` for ``stabilizer`` with the paper's drift
    law (:data:`PAPER_DRIFT_LAW`) where ``base`` does not set it."""
    tree = json.loads(json.dumps(base))
    law = PAPER_DRIFT_LAW.get(stabilizer, {})
    opts = tree.setdefault("stabilizer", {}).setdefault("options", {})
    for key, value in law.items():
        opts.setdefault(key, value)
    return tree


def _trial_config(base: dict[str, Any], stabilizer: str, delay: float, be: float, duration: float, seed: int) -> Config:
    tree = paper_tree(base, stabilizer)
    for key, value in (
        ("stabilizer.name", stabilizer),
        ("duration", duration),
        ("seed", seed),
        ("follower.environment.damping", be),
        ("channel.l2f.delay.base", delay),
        ("channel.f2l.delay.base", delay),
    ):
        cfgmod.set_dotted(tree, key, value)
    return cfgmod.from_dict(tree)


def trials(spec: GridSpec) -> list[Trial]:
    """Every grid trial, ordered env → stabilizer → delay → B_e."""
    out = []
    for env in spec.envs:
        for stab in spec.stabilizers:
            for i, d in enumerate(spec.delays):
                for j, be in enumerate(spec.bes(env)):
                    seed = spec.seed + i * spec.n + j
                    cfg = _trial_config(spec.base, stab, float(d), float(be), spec.duration, seed)
                    out.append(Trial(env, stab, i, j, float(d), float(be), cfg))
    return out


def showcase_config(name: str, stabilizer: str, base: dict[str, Any], duration: float) -> Config:
    """The showcase trial ``name`` (see :data:`SHOWCASES`) for ``stabilizer``."""
    tree = json.loads(json.dumps(base))
    cfgmod.merge(tree, cfgmod.read_yaml(cfgmod.shipped(SHOWCASES[name][0])))
    tree = paper_tree(tree, stabilizer)
    cfgmod.set_dotted(tree, "stabilizer.name", stabilizer)
    cfgmod.set_dotted(tree, "duration", duration)
    return cfgmod.from_dict(tree)


@dataclass
class Job:
    """One batch for one worker: trials of one stabilizer (and maybe its showcases)."""

    stabilizer: str
    trial_ids: list[int]
    showcases: list[str]
    configs: list[Config]


def plan(spec: GridSpec, all_trials: Sequence[Trial], workers: int) -> list[Job]:
    """Split the trials into batches so that ``workers`` processes get equal shares.

    Trials are laid out stabilizer by stabilizer, delay by delay (trials on one delay
    share their channel realisation within a batch, :func:`tbps_teleop.core.sim.simulate`), and cut
    into ``workers`` equal runs; each run is split at stabilizer boundaries and at
    :data:`MAX_BATCH`. Jobs are returned largest first (longest-processing-time order for
    the pool).
    """
    by_stab: dict[str, list[int]] = {s: [] for s in spec.stabilizers}
    for k in sorted(range(len(all_trials)), key=lambda k: all_trials[k].i_delay):  # stable: env, B_e order kept
        by_stab[all_trials[k].stabilizer].append(k)
    flat = [(s, k) for s in spec.stabilizers for k in by_stab[s]]
    share = math.ceil(len(flat) / max(1, workers))
    jobs: list[Job] = []
    for w in range(0, len(flat), share):
        part = flat[w : w + share]
        for s in dict.fromkeys(x[0] for x in part):
            ids = [k for x, k in part if x == s]
            for lo in range(0, len(ids), MAX_BATCH):
                chunk = ids[lo : lo + MAX_BATCH]
                jobs.append(Job(s, chunk, [], [all_trials[k].config for k in chunk]))
    if spec.showcases:  # the first job of each stabilizer carries its showcase trials
        seen: set[str] = set()
        for job in jobs:
            if job.stabilizer in seen:
                continue
            seen.add(job.stabilizer)
            for name in SHOWCASES:
                job.showcases.append(name)
                job.configs.append(showcase_config(name, job.stabilizer, spec.base, spec.duration))
    jobs.sort(key=lambda j: -len(j.configs))
    return jobs


_PROGRESS_Q: Any = None


def _init_worker(q: Any) -> None:
    """Pool initializer: keep the progress queue (queues pass only by inheritance)."""
    global _PROGRESS_Q
    _PROGRESS_Q = q


def _run_job(job: Job, job_id: int) -> tuple[int, list[dict[str, float | None]], dict[str, Any]]:
    """Worker body: simulate one batch, return metrics and the showcase series."""
    import warnings

    from tbps_teleop.core.sim import METRIC_RECORD, simulate

    np.seterr(all="ignore")  # diverging baselines overflow; reported as unbounded
    n_grid = len(job.trial_ids)
    first = job.configs[0]
    n_events = round(first.duration / first.leader.period) + round(first.duration / first.follower.period)

    def report(done: int) -> None:
        if _PROGRESS_Q is not None:
            _PROGRESS_Q.put((job_id, done, n_events))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate(
            job.configs,
            record=METRIC_RECORD,
            dtype=np.float32,
            progress=report,
            detail=list(range(n_grid, len(job.configs))),
            detail_record=SHOWCASE_SERIES,
        )
        rows = res.metrics()
    report(n_events)
    show: dict[str, Any] = {}
    for s, name in enumerate(job.showcases):
        show[name] = {
            "leader.t": res.leader_t,
            "follower.t": res.follower_t,
            **{key: arr[:, s] for key, arr in res.detail.items()},
            "metrics": rows[n_grid + s],
        }
    return job_id, rows[:n_grid], show


@dataclass
class GridResult:
    """What a grid run produced.

    Attributes:
        spec: The spec that was run.
        trials: Every trial, in :func:`trials` order.
        rows: Per trial, the metrics of ``teleop sim --json``.
        showcases: ``showcases[name][stabilizer]``: the showcase series and metrics.
        wall_s: Wall-clock time of the simulation, s.
        workers: Worker processes used.
    """

    spec: GridSpec
    trials: list[Trial]
    rows: list[dict[str, float | None]]
    showcases: dict[str, dict[str, dict[str, Any]]]
    wall_s: float
    workers: int

    def array(self, env: str, stabilizer: str, metric: str) -> np.ndarray:
        """A metric over the grid, shape ``(n_delay, n_be)``, NaN where undefined."""
        n = self.spec.n
        out = np.full((n, n), np.nan)
        for t, r in zip(self.trials, self.rows, strict=True):
            if t.env == env and t.stabilizer == stabilizer and r[metric] is not None:
                out[t.i_delay, t.i_be] = r[metric]
        return out

    @property
    def trial_steps(self) -> int:
        """Trials × leader ticks of the grid (showcases excluded)."""
        return sum(round(t.config.duration / t.config.leader.period) for t in self.trials)


def run(
    spec: GridSpec,
    workers: int | None = None,
    progress: bool | None = None,
    on_progress: Callable[[float], None] | None = None,
    scheduler: str | None = None,
    checkpoint: Path | None = None,
    resume: bool = False,
) -> GridResult:
    """Run a grid study.

    Args:
        spec: What to run.
        workers: Local processes (spawned); ``None`` uses every core, 1 runs in this
            process. Batches are planned for this many workers (with ``scheduler``: for
            twice the cluster's worker threads; when resuming: as the partial run was).
        progress: Show a progress bar on stderr (``None``: only on a terminal).
        on_progress: Called with the fraction done (0..1) now and then.
        scheduler: A Dask scheduler address (``tcp://HOST:PORT``): run the batches there
            (:func:`tbps_teleop.studies.batches.dask_map`) instead of a local pool.
        checkpoint: Keep each finished batch in ``checkpoint/partial/``
            (:class:`tbps_teleop.studies.batches.Checkpoint`).
        resume: Continue the partial run in ``checkpoint`` (same spec): only the batches
            not yet kept are run.
    """
    from tqdm import tqdm

    from tbps_teleop.studies.batches import Checkpoint, dask_map, layout_digest

    all_trials = trials(spec)
    store = Checkpoint(checkpoint) if checkpoint is not None else None
    if resume and store is None:
        raise ValueError("resume needs the checkpoint directory of the partial run")
    workers = workers or os.cpu_count() or 1
    planned = _planned_workers(workers, store if resume else None, scheduler)
    jobs = plan(spec, all_trials, planned)
    kind_args = {**spec.args(), "planned_workers": planned}
    layout = layout_digest([[*job.trial_ids, *job.showcases] for job in jobs])
    done_before: set[int] = set()
    if store is not None:
        if resume:
            store.check("grid", kind_args, len(jobs), layout)
            done_before = store.done()
        else:
            store.start("grid", kind_args, len(jobs), layout)
    weights = [len(j.configs) for j in jobs]
    done = [0.0] * len(jobs)
    rows: list[dict[str, float | None] | None] = [None] * len(all_trials)
    shows: dict[str, dict[str, dict[str, Any]]] = {}
    bar = tqdm(
        total=sum(weights),
        desc="grid",
        bar_format="{l_bar}{bar}| {n:.0f}/{total} trials [{elapsed}<{remaining}]",
        disable=None if progress is None else not progress,
    )

    def advance(job_id: int, frac: float) -> None:
        done[job_id] = frac
        bar.n = sum(d * w for d, w in zip(done, weights, strict=True))
        bar.refresh()
        if on_progress is not None:
            on_progress(bar.n / sum(weights))

    def collect(job_id: int, job_rows: list[dict[str, float | None]], show: dict[str, Any], keep: bool = True) -> None:
        job = jobs[job_id]
        if store is not None and keep:
            store.save(job_id, (job_id, job_rows, show))
        for k, r in zip(job.trial_ids, job_rows, strict=True):
            rows[k] = r
        for name, series in show.items():
            shows.setdefault(name, {})[job.stabilizer] = series
        advance(job_id, 1.0)

    for jid in sorted(done_before):
        collect(*store.load(jid), keep=False)  # type: ignore[union-attr]
    todo = [(jid, job) for jid, job in enumerate(jobs) if jid not in done_before]
    t0 = time.perf_counter()
    try:
        if scheduler is not None:
            for _, result in dask_map(scheduler, _run_job, [(jid, (job, jid)) for jid, job in todo]):
                collect(*result)
        elif workers == 1:
            for jid, job in todo:
                collect(*_run_job(job, jid))
        else:
            _run_pool(todo, workers, collect, advance)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    assert all(r is not None for r in rows)
    return GridResult(spec, all_trials, rows, shows, wall, workers)  # type: ignore[arg-type]


def _planned_workers(workers: int, partial: Any | None, scheduler: str | None) -> int:
    """How many workers the batches are planned for: as the ``partial`` run was (a
    :class:`~tbps_teleop.studies.batches.Checkpoint` being resumed), twice the Dask
    cluster's worker threads with a ``scheduler``, else ``workers``."""
    if partial is not None:  # the batches of the partial run, whatever runs them now
        return int(partial.plan()["args"].get("planned_workers", workers))
    if scheduler is None:
        return workers
    from tbps_teleop.studies.batches import connect

    client = connect(scheduler)
    try:
        return 2 * max(1, sum(client.nthreads().values()))
    finally:
        client.close()


def _run_pool(
    todo: list[tuple[int, Any]],
    workers: int,
    collect: Callable[..., None],
    advance: Callable[[int, float], None],
) -> None:
    """Run the ``todo`` jobs ``(id, job)`` on ``workers`` spawned processes, handing each
    result to ``collect`` as it finishes and the workers' progress to ``advance``."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(q,)) as pool:
        futures = {jid: pool.submit(_run_job, job, jid) for jid, job in todo}
        pending = set(futures)
        while pending:
            try:
                jid, d, tot = q.get(timeout=0.2)
                if jid in pending and tot:
                    advance(jid, min(d / tot, 0.999))
            except queue.Empty:
                pass
            for jid in list(pending):
                if futures[jid].done():
                    pending.discard(jid)
                    collect(*futures[jid].result())


def _json_value(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def results_json(result: GridResult) -> dict[str, Any]:
    """The content of ``results.json``: the arguments and one row per trial."""
    out = []
    for t, r in zip(result.trials, result.rows, strict=True):
        row: dict[str, Any] = {
            "env": t.env,
            "stabilizer": t.stabilizer,
            "delay_s": t.delay,
            "be_ns_per_m": t.be,
            "i_delay": t.i_delay,
            "i_be": t.i_be,
            "seed": t.config.seed,
        }
        row.update({k: _json_value(r[k]) for k in METRICS})
        out.append(row)
    shows = {
        name: {s: {k: _json_value(v) for k, v in series["metrics"].items()} for s, series in by_stab.items()}
        for name, by_stab in result.showcases.items()
    }
    return {
        "format": "tbps-teleop grid results",
        "version": 1,
        "args": result.spec.args(),
        "trials": out,
        "showcases": shows,
    }


def write(result: GridResult, out_dir: Path) -> dict[str, Path]:
    """Write ``results.json``, ``arrays.npz`` and ``showcases.npz`` into ``out_dir``.

    ``arrays.npz`` holds ``delays_s``, ``be_<env>_ns_per_m`` and, per environment,
    stabilizer and metric, ``<env>/<stabilizer>/<metric>`` shaped ``(n_delay, n_be)``
    (NaN where undefined). ``showcases.npz`` holds the showcase series,
    ``<name>/<stabilizer>/<series>`` (float32, uncompressed: tens of MB at 50 s).
    Files are written under temporary names and renamed; returns the paths.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "results": out_dir / "results.json",
        "arrays": out_dir / "arrays.npz",
        "showcases": out_dir / "showcases.npz",
    }
    tmp = paths["results"].with_suffix(".json.part")
    tmp.write_text(json.dumps(results_json(result), indent=1, sort_keys=True) + "\n")
    tmp.replace(paths["results"])
    arrays: dict[str, np.ndarray] = {"delays_s": result.spec.delays}
    for env in result.spec.envs:
        arrays[f"be_{env}_ns_per_m"] = result.spec.bes(env)
        for s in result.spec.stabilizers:
            for m in METRICS:
                arrays[f"{env}/{s}/{m}"] = result.array(env, s, m)
    tmpz = out_dir / "arrays.part.npz"
    np.savez_compressed(tmpz, **arrays)
    tmpz.replace(paths["arrays"])
    shows: dict[str, np.ndarray] = {}
    for name, by_stab in result.showcases.items():
        for s, series in by_stab.items():
            for key, arr in series.items():
                if key != "metrics":
                    with np.errstate(over="ignore"):  # diverged series beyond float32 become ±inf
                        shows[f"{name}/{s}/{key}"] = np.asarray(arr, np.float64 if key.endswith(".t") else np.float32)
    if shows:
        tmpz = out_dir / "showcases.part.npz"
        np.savez(tmpz, **shows)
        tmpz.replace(paths["showcases"])
    else:
        del paths["showcases"]
    return paths


def load_results(path: str | Path) -> dict[str, Any]:
    """Read a ``results.json``; :class:`ConfigError` naming the file if it is not one."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ConfigError(f"{p}: cannot read grid results: {e}") from e
    if not isinstance(data, dict) or data.get("format") != "tbps-teleop grid results" or "trials" not in data:
        raise ConfigError(f"{p}: not a tbps-teleop results.json (missing 'format'/'trials')")
    return data


def table(result: GridResult) -> Any:
    """The :class:`tbps_teleop.studies.report.Table` of a grid run."""
    spec = result.spec
    values = {env: {s: {m: result.array(env, s, m) for m in METRICS} for s in spec.stabilizers} for env in spec.envs}
    return _table(spec, values, result.showcases, len(result.trials))


def _table(spec: GridSpec, values: dict[str, Any], showcases: dict[str, Any], n_trials: int) -> Any:
    from tbps_teleop.studies.report import Table

    notes = [
        f"`teleop grid` with {spec.n} × {spec.n} trials per environment and stabilizer, {spec.duration:g} s each "
        f"at the base configuration's rates (paper Table I by default), seed {spec.seed}. "
        f"Trials: {n_trials} (+ {sum(len(v) for v in showcases.values())} showcase). "
        "Data: `results.json` (per trial), `arrays.npz` (grids), `showcases.npz` (case and impulse series), "
        "figures in `figures/`.",
        "Drift is the paper's Δx = x2 − x3 (x2: the integral of the received velocities); the true error is "
        "x0,rx − x3 (the leader position carried by the packet in use). Drift law: the paper's one step "
        f"(τ ≤ ΔT_F, no velocity cap) for {', '.join(f'`{s}`' for s in PAPER_DRIFT_LAW)} unless the base "
        "configuration sets one; the bounded live law and the `position` reference are compared in "
        "`docs/results/drift-reference.md`.",
    ]
    return Table(
        delays=spec.delays,
        bes={env: spec.bes(env) for env in spec.envs},
        values=values,
        showcases=showcases,
        title="Delay × B_e grid study",
        notes=notes,
    )


def load_table(out_dir: str | Path) -> Any:
    """The :class:`tbps_teleop.studies.report.Table` of a finished ``teleop grid --out DIR``.

    Reads ``results.json`` (arguments, showcase metrics), ``arrays.npz`` and, if
    present, ``showcases.npz``; :class:`ConfigError` names a missing or bad file.
    """
    d = Path(out_dir)
    data = load_results(d / "results.json")
    a = data["args"]
    try:
        spec = GridSpec.from_args(a)
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError(f"{d / 'results.json'}: bad 'args' ({e})") from e
    try:
        arr = np.load(d / "arrays.npz")
        values = {env: {s: {m: arr[f"{env}/{s}/{m}"] for m in METRICS} for s in spec.stabilizers} for env in spec.envs}
    except (OSError, KeyError, ValueError) as e:
        raise ConfigError(f"{d / 'arrays.npz'}: cannot read the grid arrays ({e})") from e
    shows: dict[str, dict[str, dict[str, Any]]] = {}
    for name, by_stab in data.get("showcases", {}).items():
        for s, m in by_stab.items():
            shows.setdefault(name, {})[s] = {"metrics": m}
    sp = d / "showcases.npz"
    if sp.exists():
        z = np.load(sp)
        for key in z.files:
            name, s, series = key.split("/", 2)
            shows.setdefault(name, {}).setdefault(s, {})[series] = z[key]
    return _table(spec, values, shows, len(data["trials"]))
