"""The package layers run one way, and the simulator and live processes record the same series.

Layers, lowest first (a module imports only from its own layer or below; the process
packages not from each other):

0. core: stabilizers, models, channel, config, node, metrics, simulator, shipped configs;
1. runtime: wire, auth, Zenoh link, process runtime, recording, real-time, signals, launcher;
2. processes: ``leader``, ``follower``, ``netem``, ``dashboard``;
3. studies and tools: grid, experiment, report, figures, study, reliability, demo, status;
4. the command line (`teleop.cli`, one module per subcommand in `teleop.commands`).
"""

from __future__ import annotations

import ast
from pathlib import Path

from .conftest import ROOT

PACKAGES = ("teleop", "leader", "follower", "netem", "dashboard", "configs")
CORE = {"teleop", "teleop.stabilizers", "teleop.models", "teleop.devices", "teleop.channel", "teleop.config",
        "teleop.node", "teleop.metrics", "teleop.sim", "configs"}  # fmt: skip
RUNTIME = {"teleop.wire", "teleop.auth", "teleop.link", "teleop.process", "teleop.recording", "teleop.realtime",
           "teleop.signals", "teleop.launch", "teleop.args", "teleop.timesync",
           "teleop.device_link"}  # fmt: skip
STUDIES = {"teleop.grid", "teleop.experiment", "teleop.report", "teleop.figures", "teleop.study",
           "teleop.reliability", "teleop.demo", "teleop.status", "teleop.export",
           "teleop.batches", "teleop.events", "teleop.study_report"}  # fmt: skip
CLI = {"teleop.cli", "teleop.__main__"}


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            name = ".".join(f.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = f
    return out


def layer(mod: str) -> int:
    if mod.startswith("teleop.stabilizers") or mod in CORE or mod.startswith("configs"):
        return 0
    if mod in RUNTIME:
        return 1
    if mod.split(".")[0] in ("leader", "follower", "netem", "dashboard"):
        return 2
    if mod in STUDIES:
        return 3
    if mod in CLI or mod.startswith("teleop.commands"):
        return 4
    raise AssertionError(f"{mod}: not placed in a layer (add it to tests/test_layers.py)")


def imports(mods: dict[str, Path]) -> dict[str, set[tuple[str, str, int]]]:
    """Per module, (imported module, imported name or '', line) of every package import,
    at module level or inside functions."""
    out: dict[str, set[tuple[str, str, int]]] = {}
    for mod, path in mods.items():
        found: set[tuple[str, str, int]] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                if node.module.split(".")[0] in PACKAGES:
                    for a in node.names:
                        sub = f"{node.module}.{a.name}"
                        found.add((sub, "", node.lineno) if sub in mods else (node.module, a.name, node.lineno))
            elif isinstance(node, ast.ImportFrom) and node.level:
                raise AssertionError(f"{mod}:{node.lineno}: relative import")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] in PACKAGES:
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
            top, ttop = mod.split(".")[0], tgt.split(".")[0]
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

    from follower.endpoint import FIELDS as FOLLOWER_FIELDS
    from leader.endpoint import FIELDS as LEADER_FIELDS
    from teleop import config
    from teleop.node import FOLLOWER_SERIES, LEADER_SERIES
    from teleop.process import RUNTIME_FIELDS
    from teleop.sim import simulate

    res = simulate([config.from_dict({"duration": 0.05})])
    assert tuple(res.leader) == LEADER_SERIES and tuple(res.follower) == FOLLOWER_SERIES
    runtime = [n for n, _ in RUNTIME_FIELDS]
    assert [n for n, _ in LEADER_FIELDS] == [*runtime, "rtt", *LEADER_SERIES]
    assert [n for n, _ in FOLLOWER_FIELDS] == [*runtime, *FOLLOWER_SERIES]
    for name, arr in (*res.leader.items(), *res.follower.items()):
        assert arr.shape[1:] == (1, 1) and np.isfinite(arr[-1]).all(), name
