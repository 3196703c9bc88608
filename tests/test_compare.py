"""``teleop compare``: two runs of a study within a relative tolerance."""

from __future__ import annotations

import copy
import json
from pathlib import Path

from tbps_teleop.core import config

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


def test_a_run_from_before_a_key_existed_is_the_same_study(tmp_path: Path) -> None:
    """A base scenario written without a key this version has (at its default) names the
    same study; one that sets a value differently does not."""
    tree = config.to_dict(config.from_dict({}))
    older = copy.deepcopy(tree)
    del older["follower"]["arm"], older["leader"]["device"]["preset"]
    changed = copy.deepcopy(tree)
    changed["leader"]["xi"] = 3.0
    ref = results(tmp_path / "ref", 0.1, {"n": 2, "base": tree})
    same = run_teleop("compare", str(results(tmp_path / "older", 0.1, {"n": 2, "base": older})), str(ref))
    assert same.returncode == 0 and "0 beyond" in same.stdout, same.stderr
    other = run_teleop("compare", str(results(tmp_path / "changed", 0.1, {"n": 2, "base": changed})), str(ref))
    assert other.returncode == 2 and "args differ" in other.stderr
