"""The repository keeps its promises: README commands, CI, docs."""

from __future__ import annotations

import re
from pathlib import Path

from .conftest import ROOT


def readme_commands() -> list[str]:
    """The README's two commands: the first ``sh`` block (run the demo) and the first
    that runs the tests."""
    blocks = re.findall(r"```sh\n(.+?)\n```", (ROOT / "README.md").read_text())
    return [blocks[0], next(b for b in blocks if "pytest" in b)]


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    run_cmd, test_cmd = readme_commands()
    assert "pytest" in test_cmd and "teleop" in run_cmd
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_cmd in ci


def test_every_stabilizer_is_documented() -> None:
    from tbps_teleop.core.stabilizers import REGISTRY

    algos = (ROOT / "docs" / "algorithms.md").read_text()
    readme = (ROOT / "README.md").read_text()
    for name in REGISTRY:
        assert f"`{name}`" in algos and f"`{name}`" in readme, name


def test_the_compile_cache_is_keyed_on_every_module_that_defines_kernels(tmp_path: Path) -> None:
    """A kernel inlines code from other files, and numba checks only its own: every file
    with a kernel is in the core or the runtime, whose every file the cache's digest
    covers (edited or added), or imports no compiled function (it inlines only its own,
    which numba's key covers)."""
    import ast
    import importlib
    import shutil

    from numba.core.registry import CPUDispatcher

    from tbps_teleop.core.compiler import cache_dir

    pkg = ROOT / "tbps_teleop"
    with_kernels = {p for p in pkg.rglob("*.py") if "\n@kernel" in p.read_text()}
    assert with_kernels
    for path in (p for p in with_kernels if not (p.is_relative_to(pkg / "core") or p.is_relative_to(pkg / "runtime"))):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("tbps_teleop"):
                module = importlib.import_module(str(node.module))
                compiled = [a.name for a in node.names if isinstance(getattr(module, a.name), CPUDispatcher)]
                assert not compiled, f"{path.relative_to(ROOT)} inlines {compiled} from {node.module}"
    ignore = shutil.ignore_patterns("__pycache__")
    core, runtime = (shutil.copytree(pkg / d, tmp_path / d, ignore=ignore) for d in ("core", "runtime"))
    before = cache_dir([core, runtime])
    assert cache_dir() == cache_dir([pkg / "core", pkg / "runtime"]) == before  # path and contents, not where
    (core / "stabilizers" / "tbps2.py").write_text((core / "stabilizers" / "tbps2.py").read_text() + "\n")
    edited = cache_dir([core, runtime])
    (runtime / "wire.py").write_text((runtime / "wire.py").read_text() + "\n")
    edited_runtime = cache_dir([core, runtime])
    (core / "new_kernels.py").write_text("")
    assert len({before, edited, edited_runtime, cache_dir([core, runtime])}) == 4


def test_the_readme_table_lists_every_module_in_its_folder() -> None:
    """Each package folder has a row of "What is here", and the row names each of its
    modules (``name.py``, or ``name/`` for a sub-package); no row names a missing one."""
    text = (ROOT / "README.md").read_text()
    table = text[text.index("## What is here") :].split("\n\n", 2)[1]
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| `([\w/]+/)`[^|]*\|[^|]*\|(.*)\|$", table, re.M)}
    layers = ("core", "core/stabilizers", "runtime", "studies", "tools", "commands")
    folders = [*(f"tbps_teleop/{f}/" for f in layers), "leader/", "follower/", "netem/", "dashboard/"]
    for folder in folders:
        assert folder in rows, f"README: no row for {folder}"
        here = {p.name for p in (ROOT / folder).glob("*.py") if p.name != "__init__.py"}
        here |= {f"{p.name}/" for p in (ROOT / folder).iterdir() if (p / "__init__.py").exists()}
        named = set(re.findall(r"`(\w+\.py|\w+/)`", rows[folder]))
        assert here - named == set(), f"README row {folder} leaves out {sorted(here - named)}"
        stale = {n for n in named - here if n.endswith(".py") and not (ROOT / "tbps_teleop" / n).exists()}
        assert not stale, f"README row {folder} names missing modules {sorted(stale)}"
