"""The distribution installs one import root, ``tbps_teleop``, and nothing else at the top
of site-packages: it can be installed beside any other project of the field."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from .conftest import ROOT

ROOT_PACKAGE = "tbps_teleop"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel built (``pip wheel``, no dependencies) from a copy of what the build
    reads, so no scratch ``build/`` of an earlier build can leak into it or into the tree."""
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("wheel")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for folder in (ROOT_PACKAGE, "leader", "follower", "netem", "dashboard", "configs"):
        shutil.copytree(ROOT / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__"))
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    (whl,) = out.glob("tbps_teleop-*.whl")
    return whl


def test_the_wheel_has_one_import_root(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/", 1)[0] for n in names}
    dist_info = {t for t in tops if t.endswith(".dist-info")}
    assert len(dist_info) == 1, dist_info
    assert tops - dist_info == {ROOT_PACKAGE}, sorted(tops - dist_info)


def test_the_wheel_holds_every_module_and_scenario(wheel: Path) -> None:
    """Every process folder installs beneath the root, and so do the shipped scenarios."""
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder in ("leader", "follower", "netem", "dashboard"):
        for f in (ROOT / folder).glob("*.py"):
            assert f"{ROOT_PACKAGE}/{folder}/{f.name}" in names, f
    for f in (ROOT / "configs").rglob("*"):
        if f.suffix in (".yaml", ".json5"):
            assert f"{ROOT_PACKAGE}/configs/{f.relative_to(ROOT / 'configs').as_posix()}" in names, f
    for f in (ROOT / ROOT_PACKAGE).rglob("*.py"):
        assert f.relative_to(ROOT).as_posix() in names, f
