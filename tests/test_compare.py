"""``teleop compare``: two runs of a study within a relative tolerance."""

from __future__ import annotations

import json
from pathlib import Path

from .conftest import run_teleop


def results(path: Path, drift: float, args: dict[str, object] | None = None) -> Path:
    path.mkdir()
    trials = [
        {"env": "resistive", "stabilizer": "tbps2", "seed": 1, "drift_mean_m": drift, "spearman_v": None},
        {"env": "resistive", "stabilizer": "tdpa", "seed": 2, "drift_mean_m": 0.5, "spearman_v": 0.9},
    ]
    doc = {"format": "tbps-teleop grid results", "version": 1, "args": args or {"n": 2}, "trials": trials}
    (path / "results.json").write_text(json.dumps(doc))
    return path


def test_identical_within_and_beyond_the_tolerance(tmp_path: Path) -> None:
    ref = results(tmp_path / "ref", 0.005008871876612396)
    same = run_teleop("compare", str(results(tmp_path / "same", 0.005008871876612396)), str(ref))
    assert same.returncode == 0 and "3 values, 3 identical, 0 within" in same.stdout, same.stdout
    ulps = run_teleop("compare", str(results(tmp_path / "ulps", 0.005008871876612399)), str(ref / "results.json"))
    assert ulps.returncode == 0 and "2 identical, 1 within rtol 1e-12, 0 beyond" in ulps.stdout, ulps.stdout
    moved = run_teleop("compare", str(results(tmp_path / "moved", 0.0050088719)), str(ref))
    assert moved.returncode == 1 and "1 beyond" in moved.stdout and "trial 0 drift_mean_m" in moved.stdout
    strict = run_teleop("compare", str(tmp_path / "ulps"), str(ref), "--rtol", "0")
    assert strict.returncode == 1


def test_not_the_same_study_exits_2_naming_it(tmp_path: Path) -> None:
    ref = results(tmp_path / "ref", 0.1)
    other = run_teleop("compare", str(results(tmp_path / "other", 0.1, {"n": 3})), str(ref))
    assert other.returncode == 2 and "args differ" in other.stderr
    missing = run_teleop("compare", str(tmp_path / "missing"), str(ref))
    assert missing.returncode == 2 and "missing" in missing.stderr and "Traceback" not in missing.stderr
