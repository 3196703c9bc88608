"""The distribution installs one import root, ``tbps_teleop``, and nothing else at the top
of site-packages: it can be installed beside any other project of the field."""

from __future__ import annotations

import zipfile
from pathlib import Path

from .conftest import ROOT, ROOT_PACKAGE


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
