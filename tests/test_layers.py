"""The package layers run one way, and the simulator and live processes record the same series.

A module's layer is its folder (lowest first; a module imports only from its own layer
or below, the process packages not from each other):

0. ``tbps_teleop/core/`` and the shipped scenarios (``configs/``);
1. ``tbps_teleop/runtime/``;
2. the processes: ``leader/``, ``follower/``, ``netem/``, ``dashboard/``;
3. ``tbps_teleop/studies/`` and ``tbps_teleop/tools/``;
4. the command line: ``tbps_teleop/cli.py``, ``tbps_teleop/__main__.py`` and ``tbps_teleop/commands/``.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

from .conftest import ROOT

ROOT_PACKAGE = "tbps_teleop"
PROCESSES = ("leader", "follower", "netem", "dashboard")
#: Layer of each sub-package of the root (its first dotted part below ``tbps_teleop``).
LAYERS = {
    "core": 0,
    "configs": 0,
    "runtime": 1,
    **dict.fromkeys(PROCESSES, 2),
    "studies": 3,
    "tools": 3,
    "commands": 4,
    "cli": 4,
    "__main__": 4,
}


def package_dirs() -> dict[str, Path]:
    """Import name → folder of every installed package, from ``pyproject.toml``."""
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    mapped = tool.get("package-dir", {})
    return {pkg: ROOT / mapped.get(pkg, pkg.replace(".", "/")) for pkg in tool["packages"]}


def modules() -> dict[str, Path]:
    """Every module of the import root: dotted name → file."""
    out = {}
    for pkg, folder in package_dirs().items():
        for f in folder.glob("*.py"):
            out[pkg if f.stem == "__init__" else f"{pkg}.{f.stem}"] = f
    return out


def layer(mod: str) -> int:
    """The layer of ``mod``, from its folder; the root package itself is layer 0."""
    parts = mod.split(".")
    assert parts[0] == ROOT_PACKAGE, mod
    if len(parts) == 1:
        return 0
    if parts[1] not in LAYERS:
        raise AssertionError(f"{mod}: in no layer's folder (tbps_teleop/{parts[1]})")
    return LAYERS[parts[1]]


def test_every_package_folder_is_a_layer_and_every_module_is_installed() -> None:
    """No stray sub-package or module: each folder under the root is a layer, and every
    ``.py`` file in the repository's package folders belongs to a listed package."""
    dirs = package_dirs()
    for pkg in dirs:
        layer(pkg)
    listed = set(modules().values())
    for folder in {ROOT / "tbps_teleop", *(ROOT / p for p in PROCESSES), ROOT / "configs"}:
        for f in folder.rglob("*.py"):
            assert f in listed, f"{f.relative_to(ROOT)}: not in a package listed in pyproject.toml"


def imports(mods: dict[str, Path]) -> dict[str, set[tuple[str, str, int]]]:
    """Per module, (imported module, imported name or '', line) of every package import,
    at module level or inside functions."""
    out: dict[str, set[tuple[str, str, int]]] = {}
    for mod, path in mods.items():
        found: set[tuple[str, str, int]] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                if node.module.split(".")[0] == ROOT_PACKAGE:
                    for a in node.names:
                        sub = f"{node.module}.{a.name}"
                        found.add((sub, "", node.lineno) if sub in mods else (node.module, a.name, node.lineno))
            elif isinstance(node, ast.ImportFrom) and node.level:
                raise AssertionError(f"{mod}:{node.lineno}: relative import")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == ROOT_PACKAGE:
                        found.add((a.name, "", node.lineno))
        out[mod] = found
    return out


def test_every_import_goes_down_the_layers_and_no_process_imports_another() -> None:
    mods = modules()
    bad = []
    for mod, found in imports(mods).items():
        for tgt, _, line in found:
            if layer(tgt) > layer(mod):
                bad.append(f"{mod}:{line} imports {tgt} (layer {layer(tgt)} above {layer(mod)})")
            top, ttop = mod.split(".")[1:2], tgt.split(".")[1:2]
            if layer(mod) == layer(tgt) == 2 and top != ttop:
                bad.append(f"{mod}:{line} imports another process's module {tgt}")
    assert not bad, "\n".join(bad)


def test_no_import_cycles() -> None:
    mods = modules()
    graph = {m: {t for t, _, _ in found if t in mods and t != m} for m, found in imports(mods).items()}
    # A package imports its submodules by design (its __init__ re-exports them): not a cycle.
    for m in graph:
        graph[m] = {t for t in graph[m] if not t.startswith(m + ".")}
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append([*path[path.index(t) :], t] if t in path else [m, t])
            elif t not in state:
                visit(t, [*path, t])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, cycles


def test_no_private_name_is_imported_from_another_module() -> None:
    bad = [
        f"{mod}:{line} imports {name} from {tgt}"
        for mod, found in imports(modules()).items()
        for tgt, name, line in found
        if name.startswith("_") and tgt != mod
    ]
    assert not bad, "\n".join(bad)


def test_the_simulator_and_the_live_processes_record_the_same_series() -> None:
    """The simulator's series are the nodes' rows; a live recording holds the same names
    plus the runtime's clock and link columns (and the leader's round-trip time)."""
    import numpy as np

    from tbps_teleop.core import config
    from tbps_teleop.core.node import FOLLOWER_SERIES, LEADER_SERIES
    from tbps_teleop.core.sim import simulate
    from tbps_teleop.follower.endpoint import FIELDS as FOLLOWER_FIELDS
    from tbps_teleop.leader.endpoint import FIELDS as LEADER_FIELDS
    from tbps_teleop.runtime.process import RUNTIME_FIELDS

    res = simulate([config.from_dict({"duration": 0.05})])
    assert tuple(res.leader) == LEADER_SERIES and tuple(res.follower) == FOLLOWER_SERIES
    runtime = [n for n, _ in RUNTIME_FIELDS]
    assert [n for n, _ in LEADER_FIELDS] == [*runtime, "rtt", *LEADER_SERIES]
    assert [n for n, _ in FOLLOWER_FIELDS] == [*runtime, *FOLLOWER_SERIES]
    for name, arr in (*res.leader.items(), *res.follower.items()):
        assert arr.shape[1:] == (1, 1) and np.isfinite(arr[-1]).all(), name
