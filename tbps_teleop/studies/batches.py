"""Running a study's jobs where the user says, keeping each result as it finishes.

A study (``teleop grid``, ``teleop study``) is a list of independent jobs. They run on
this machine (the study's own pool) or on a Dask distributed cluster
(:func:`dask_map`, ``--scheduler tcp://HOST:8786``; the ``dask`` extra), and each
finished job is written at once to ``DIR/partial/`` (:class:`Checkpoint`), so a run
that is killed keeps what it did and ``--resume DIR`` runs only the rest. A job's result
does not depend on where or with what it ran, so a resumed or distributed run writes
the same ``results.json`` as one uninterrupted local run.
"""

from __future__ import annotations

import json
import pickle
import shutil
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from tbps_teleop.core.config import ConfigError

#: Version of the ``partial/`` layout (2: the plan stores a digest of the jobs' contents).
CHECKPOINT_VERSION = 2


def layout_digest(jobs: Sequence[Sequence[Any]]) -> str:
    """A short digest of which items (JSON values: trial indices, names) each job holds."""
    import hashlib

    return hashlib.blake2b(json.dumps([list(j) for j in jobs]).encode(), digest_size=8).hexdigest()


class Checkpoint:
    """``DIR/partial/``: ``plan.json`` (what the run is: its kind, arguments, number of
    jobs and a digest of what each job holds) and ``job-<i>.pkl`` per finished job
    (written under a temporary name and renamed, so a killed run leaves whole files
    only). The files are this run's own (pickle): resume only directories you wrote."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory) / "partial"

    @property
    def exists(self) -> bool:
        """Whether the directory holds a partial run."""
        return (self.dir / "plan.json").is_file()

    def plan(self) -> dict[str, Any]:
        """The stored plan.

        Raises:
            ConfigError: there is none, or it is unreadable (names the file).
        """
        p = self.dir / "plan.json"
        try:
            data = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ConfigError(f"--resume: {p}: no partial run to resume ({e})") from None
        if not isinstance(data, dict) or data.get("version") != CHECKPOINT_VERSION or "args" not in data:
            raise ConfigError(f"--resume: {p}: not a partial run of this version")
        return data

    def start(self, kind: str, args: dict[str, Any], n_jobs: int, layout: str = "") -> None:
        """Begin a new run: a fresh ``partial/`` with the plan (an old one is replaced);
        ``layout``: a digest of which items each job holds (:func:`layout_digest`)."""
        if self.dir.exists():
            shutil.rmtree(self.dir)
        self.dir.mkdir(parents=True)
        plan = {"version": CHECKPOINT_VERSION, "kind": kind, "args": args, "jobs": n_jobs, "layout": layout}
        tmp = self.dir / "plan.json.part"
        tmp.write_text(json.dumps(plan, indent=1, sort_keys=True) + "\n")
        tmp.replace(self.dir / "plan.json")

    def check(self, kind: str, args: dict[str, Any], n_jobs: int, layout: str = "") -> None:
        """Check that the stored plan is this run's (same kind, arguments, jobs, and the
        same items in each job: a kept job's results are placed by today's plan).

        Raises:
            ConfigError: naming the first argument that differs.
        """
        plan = self.plan()
        if plan.get("kind") != kind:
            raise ConfigError(f"--resume: {self.dir} holds a partial {plan.get('kind')} run, not a {kind} run")
        stored = json.loads(json.dumps(plan["args"]))
        now = json.loads(json.dumps(args))
        for key in sorted(set(stored) | set(now)):
            if stored.get(key) != now.get(key):
                raise ConfigError(f"--resume: argument {key!r} differs from the partial run's")
        if plan.get("jobs") != n_jobs:
            raise ConfigError(f"--resume: {plan.get('jobs')} jobs stored, {n_jobs} planned")
        if plan.get("layout", "") != layout:
            raise ConfigError(
                f"--resume: {self.dir}: its jobs hold other items than this version plans "
                "(written by another version of teleop); run it again without --resume"
            )

    def done(self) -> set[int]:
        """Indices of the jobs already finished."""
        return {int(p.stem.split("-")[1]) for p in self.dir.glob("job-*.pkl")}

    def save(self, job: int, result: Any) -> None:
        """Keep the result of job ``job``."""
        p = self.dir / f"job-{job:05d}.pkl"
        tmp = p.with_name(p.name + ".part")
        with open(tmp, "wb") as f:
            pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)
        tmp.replace(p)

    def load(self, job: int) -> Any:
        """The kept result of job ``job``."""
        with open(self.dir / f"job-{job:05d}.pkl", "rb") as f:
            return pickle.load(f)  # this run's own files (see the class text)

    def finish(self) -> None:
        """The run is complete and its outputs written: remove ``partial/``."""
        shutil.rmtree(self.dir, ignore_errors=True)


def connect(scheduler: str) -> Any:
    """A ``distributed.Client`` of ``scheduler`` (``tcp://HOST:PORT``).

    Raises:
        ConfigError: dask is not installed, or the scheduler does not answer in 30 s.
    """
    try:
        from distributed import Client
    except ImportError:  # an optional extra
        raise ConfigError("--scheduler needs dask: pip install 'tbps-teleop[dask]'") from None
    try:
        return Client(scheduler, timeout="30s")
    except (OSError, TimeoutError) as e:
        raise ConfigError(f"--scheduler {scheduler}: cannot connect ({e})") from None


def dask_map(
    scheduler: str, fn: Callable[..., Any], calls: Sequence[tuple[int, tuple[Any, ...]]], retries: int = 3
) -> Iterator[tuple[int, Any]]:
    """Run ``fn(*args)`` for each ``(job, args)`` of ``calls`` on the cluster and yield
    ``(job, result)`` as each finishes. A job whose worker dies is run again elsewhere
    (up to ``retries`` times; the scheduler's own ``allowed-failures`` applies too)."""
    from distributed import as_completed

    client = connect(scheduler)
    try:
        futures = {client.submit(fn, *args, pure=False, retries=retries): job for job, args in calls}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        client.close()


class LoopbackCluster:
    """A ``dask scheduler`` and ``workers`` ``dask worker`` processes (one thread each, no
    nanny) on 127.0.0.1, for trying ``--scheduler`` on one machine and for tests;
    ``address`` is the scheduler's. Use as a context manager, or :meth:`close`.

    Raises:
        ConfigError: dask is not installed, or the workers did not join in ``timeout`` s.
    """

    def __init__(self, workers: int = 2, timeout: float = 120.0, log_dir: Path | None = None) -> None:
        import subprocess
        import sys
        import time

        from tbps_teleop.runtime.launch import free_port

        try:
            from distributed import Client
        except ImportError:  # an optional extra
            raise ConfigError("a Dask cluster needs dask: pip install 'tbps-teleop[dask]'") from None
        port = free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self._logs = [
            open(log_dir / f"dask-{i}.log", "w") if log_dir else subprocess.DEVNULL  # noqa: SIM115
            for i in range(workers + 1)
        ]
        py = [sys.executable, "-m"]
        self.scheduler = subprocess.Popen(
            [*py, "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL,
            stderr=self._logs[0],
        )
        self.workers = [
            subprocess.Popen(
                [
                    *py,
                    "distributed.cli.dask_worker",
                    self.address,
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--no-nanny",
                    "--name",
                    f"w{i}",
                ],
                stdout=subprocess.DEVNULL,
                stderr=self._logs[1 + i],
            )
            for i in range(workers)
        ]
        deadline = time.monotonic() + timeout
        while True:
            try:
                with Client(self.address, timeout="5s") as c:
                    c.wait_for_workers(workers, timeout=max(1.0, deadline - time.monotonic()))
                return
            except Exception as e:  # the scheduler may still be starting
                if time.monotonic() > deadline:
                    self.close()
                    raise ConfigError(f"loopback Dask cluster: {workers} workers did not join in {timeout} s") from e
                time.sleep(0.5)

    def close(self) -> None:
        """Stop the workers, then the scheduler (a worker without one keeps retrying)."""
        import subprocess

        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.terminate()
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for f in self._logs:
            if f is not subprocess.DEVNULL:
                f.close()

    def __enter__(self) -> LoopbackCluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
