"""The allowed imports between the project's packages and rooms: a checked contract (docs/design.md, "Layers").

Oracle: the import statements themselves, read with ``ast`` from every module of the project --
module-level and function-level (lazy) imports alike, since a lazy import is still a dependency.
Two rules: each room imports only the rooms its row allows (nothing upward, controller/ only
buscontract/), and the module graph has no cycle at all.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from _import_graph import cycles_of

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("plant", "fmu_export", "buscontract", "controller", "reports", "cosim")

#: room -> the rooms it may import (itself always). The most specific room of a module wins.
ALLOWED: dict[str, set[str]] = {
    "plant": set(),
    "buscontract": set(),
    "controller": {"buscontract"},
    "fmu_export": {"plant"},
    "reports": {"plant"},
    "cosim.errors": {"plant"},
    "cosim.log": {"cosim.errors", "fmu_export.sample_layout"},  # the one per-sample layout
    "cosim.conformance": {"buscontract", "controller.law", "cosim.errors", "cosim.log"},  # the law it holds to
    "cosim.conformance.law_monitor": {"controller.law"},  # the online law check, standalone for the run loop
    "cosim.run": {"plant", "fmu_export", "buscontract", "controller", "cosim.errors", "cosim.log",
                  "cosim.conformance.law_monitor"},
    "cosim.sweep": {"plant", "fmu_export", "buscontract", "controller", "cosim.errors", "cosim.log", "cosim.run"},
    "cosim.replay": {"plant", "fmu_export", "buscontract", "controller", "cosim.errors", "cosim.log", "cosim.run"},
    "cosim.cli": {"plant", "fmu_export", "buscontract", "controller", "reports", "cosim"},
    "cosim": {"cosim"},
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            out[module_name(path)] = path
    return out


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """Every project module ``name`` imports (``from a import b`` counts a.b when that is a module)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:  # a name inside a module: the module itself
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def room_of(module: str) -> str:
    parts = module.split(".")
    for i in range(len(parts), 0, -1):
        candidate = ".".join(parts[:i])
        if candidate in ALLOWED:
            return candidate
    raise KeyError(module)


def in_room(module: str, room: str) -> bool:
    return module == room or module.startswith(room + ".")


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = project_modules()
    known = set(mods)
    return {name: imports_of(name, path, known) for name, path in mods.items()}


def test_every_module_has_a_room(graph):
    for name in graph:
        room_of(name)  # KeyError names a module outside the contract


def test_no_import_runs_against_the_contract(graph):
    bad = []
    for name, targets in graph.items():
        room = room_of(name)
        for t in sorted(targets):
            if in_room(t, room) and room_of(t) == room:
                continue
            if not any(in_room(t, allowed) for allowed in ALLOWED[room]):
                bad.append(f"{name} imports {t} (room {room} may import {sorted(ALLOWED[room]) or 'nothing'})")
    assert not bad, "\n".join(bad)


def test_controller_imports_only_the_bus_contract(graph):
    for name, targets in graph.items():
        if in_room(name, "controller"):
            assert all(in_room(t, "controller") or in_room(t, "buscontract") for t in targets), (name, targets)


def test_no_import_cycle(graph):
    # a package's __init__ importing its own modules is not a cycle of design; drop those edges
    pruned = {n: {t for t in ts if not (n and in_room(t, n) and t != n)} for n, ts in graph.items()}
    cycles = cycles_of(pruned)
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_the_checker_sees_lazy_imports(tmp_path):
    """The checker's own oracle: a function-level import is found like a module-level one."""
    f = tmp_path / "m.py"
    f.write_text("def g():\n    from plant.model import build_model\n    import cosim.log.reader\n")
    assert imports_of("x.m", f, {"plant.model", "cosim.log.reader", "cosim.log"}) == {"plant.model", "cosim.log.reader"}
