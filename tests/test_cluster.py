"""Grids on a real Dask cluster (a scheduler and two workers on loopback), kept batch by
batch and resumed: the same ``results.json`` as one uninterrupted local run."""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from tbps_teleop.runtime.launch import command
from tbps_teleop.studies.batches import LoopbackCluster

from .conftest import ROOT
from .live import poll

SMALL = [
    "--env",
    "resistive",
    "--stabilizers",
    "tbps2,tdpa-cf,tdpa-ps,none",
    "--n",
    "6",
    "--duration",
    "10",
    "--no-figures",
    "--no-showcases",
    "--no-progress",
]


def grid(out: Path, *extra: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*command(), "grid", *SMALL, "--out", str(out), *extra],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def local_results(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    out = tmp_path_factory.mktemp("local")
    r = grid(out, "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert not (out / "partial").exists()  # a finished run leaves no partial state
    return (out / "results.json").read_bytes()


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[LoopbackCluster]:
    """A real ``dask scheduler`` and two ``dask worker`` processes on loopback."""
    with LoopbackCluster(2, log_dir=tmp_path) as c:
        yield c


@pytest.mark.live
def test_a_grid_on_two_dask_workers_writes_the_local_results(
    cluster: LoopbackCluster, tmp_path: Path, local_results: bytes
) -> None:
    out = tmp_path / "dask"
    r = grid(out, "--scheduler", cluster.address)
    assert r.returncode == 0, r.stderr
    assert (out / "results.json").read_bytes() == local_results


@pytest.mark.live
def test_a_worker_killed_mid_run_changes_nothing(
    cluster: LoopbackCluster, tmp_path: Path, local_results: bytes
) -> None:
    """Worker 0 is stopped (SIGSTOP) before the run, so the batches the scheduler gives it
    cannot finish whatever the machine's speed: the run is still in progress when worker
    1 has kept a batch, and then worker 0 is killed; its batches run again on worker 1."""
    out = tmp_path / "dask"
    victim = cluster.workers[0]
    os.kill(victim.pid, signal.SIGSTOP)
    run = subprocess.Popen(
        [*command(), "grid", *SMALL, "--out", str(out), "--scheduler", cluster.address],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        poll(lambda: run.poll() is None and list((out / "partial").glob("job-*.pkl")), 300, "a first batch kept")
        n_jobs = len(list((out / "partial").glob("job-*.pkl")))
    finally:
        victim.kill()  # a stopped process dies of SIGKILL too
    _, err = run.communicate(timeout=600)
    assert run.returncode == 0, err
    assert n_jobs < 4  # the stopped worker held at least one batch
    assert (out / "results.json").read_bytes() == local_results


@pytest.mark.live
def test_a_killed_grid_resumes_where_it_stopped(cluster: LoopbackCluster, tmp_path: Path, local_results: bytes) -> None:
    """The grid is killed (SIGKILL) once a batch was kept, then resumed locally. Worker 0
    is stopped (SIGSTOP) before the run, so the batches given to it cannot finish: the
    kill always comes mid-run, whatever the machine's speed."""
    out = tmp_path / "partial-run"
    victim = cluster.workers[0]
    os.kill(victim.pid, signal.SIGSTOP)
    run = subprocess.Popen(
        [*command(), "grid", *SMALL, "--out", str(out), "--scheduler", cluster.address],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        poll(lambda: run.poll() is None and list((out / "partial").glob("job-*.pkl")), 300, "a first batch kept")
        os.kill(run.pid, signal.SIGKILL)
        run.wait()
    finally:
        victim.kill()
    kept = sorted(p.name for p in (out / "partial").glob("job-*.pkl"))
    assert kept and not (out / "results.json").exists()
    r = subprocess.run(
        [*command(), "grid", "--resume", str(out), "--no-figures", "--no-progress", "--workers", "1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert (out / "results.json").read_bytes() == local_results
    bad = subprocess.run(
        [*command(), "grid", "--resume", str(tmp_path / "nothing")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert bad.returncode == 2 and "--resume" in bad.stderr and "Traceback" not in bad.stderr


def test_a_partial_run_laid_out_otherwise_is_refused(tmp_path: Path) -> None:
    """Kept jobs are placed by today's plan: a partial run whose jobs held other trials
    (another version's batch layout) must be refused, not resumed into wrong rows."""
    from tbps_teleop.core.config import ConfigError
    from tbps_teleop.studies.batches import Checkpoint, layout_digest

    store = Checkpoint(tmp_path)
    args = {"n": 6}
    store.start("grid", args, 2, layout_digest([[0, 1], [2, 3]]))
    store.check("grid", args, 2, layout_digest([[0, 1], [2, 3]]))  # the same plan resumes
    with pytest.raises(ConfigError, match="other items than this version plans"):
        store.check("grid", args, 2, layout_digest([[0, 2], [1, 3]]))
