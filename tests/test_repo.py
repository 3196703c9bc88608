"""The repository keeps its promises: README commands, CI, docs."""

from __future__ import annotations

import re

from .conftest import ROOT


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```sh\n(.+?)\n```", text)[:2]


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    run_cmd, test_cmd = readme_commands()
    assert "pytest" in test_cmd and "teleop" in run_cmd
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_cmd in ci


def test_every_stabilizer_is_documented() -> None:
    from teleop.stabilizers import REGISTRY

    algos = (ROOT / "docs" / "algorithms.md").read_text()
    readme = (ROOT / "README.md").read_text()
    for name in REGISTRY:
        assert f"`{name}`" in algos and f"`{name}`" in readme, name


def test_the_compile_cache_is_keyed_on_every_module_that_defines_kernels() -> None:
    """A kernel inlines code from other files, and numba checks only its own: every file
    with a kernel must be in the cache's digest, or an edit could run stale code."""
    from teleop.stabilizers.base import KERNEL_MODULES

    pkg = ROOT / "teleop"
    with_kernels = {p.relative_to(pkg).as_posix() for p in pkg.rglob("*.py") if "\n@kernel" in p.read_text()}
    covered = {f"stabilizers/{p.name}" for p in (pkg / "stabilizers").glob("*.py")} | set(KERNEL_MODULES)
    assert with_kernels and with_kernels <= covered, sorted(with_kernels - covered)
