"""plant/ in layers (issue 24): every import goes down (or sideways) the layers, and none closes a circle.

Oracle: the import statements themselves, read with ``ast`` from every module of plant/ -- at module
level and inside functions (lazy imports) alike, since a lazy import is still a dependency. The layer
of each module is :data:`LAYERS` (plant/__init__.py says the same in words); the sub-package
plant/continuation/ is one node.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import pytest
from _import_graph import cycles_of

ROOT = Path(__file__).resolve().parent.parent
PLANT = ROOT / "plant"
PACKAGES = ("plant.continuation",)  # sub-packages counted as one node each

#: the layers, lowest first: a module may import modules of its own layer or below, never above
LAYER_NAMES = ("jets", "reduction core", "actuator", "model", "rotor reduction", "adaptive order", "studies")

#: module -> layer (index into LAYER_NAMES)
LAYERS: dict[str, int] = {
    "plant.jets": 0,
    "plant.units": 0,  # rad/s and rpm, defined once
    "plant.continuation": 0,  # generic continuation numerics: imports nothing of plant
    "plant.cmr": 1,
    "plant.lyapunov": 1,
    "plant.sampled_control": 2,
    "plant.scenario_check": 3,
    "plant.layout": 3,
    "plant.scenario": 3,
    "plant.fem": 3,
    "plant.bearing": 3,
    "plant.model": 3,
    "plant.equilibrium": 3,
    "plant.linear": 3,
    "plant.stability": 3,
    "plant.actuated_rotor": 3,  # the vector field with the saturated, possibly delayed actuator
    "plant.rotor_cmr": 4,
    "plant.operating_point": 4,
    "plant.cmr_convergence": 5,
    "plant.fold": 6,
    "plant.cmr_study": 6,
    "plant.gamma_design": 6,
    "plant.design": 6,
    "plant.transient": 6,
    "plant.outcome": 6,  # the verdict of a record from the evidence
    "plant.exact_cycle": 6,  # the full model's cycles at one speed (collocation)
    "plant.rotor_continuation": 6,
    "plant.paper_cases": 6,
}


@dataclass(frozen=True)
class Import:
    source: str  # the importing node
    target: str  # the imported node
    line: int
    function: str | None  # the enclosing function of a lazy import (None: module level)

    def __str__(self) -> str:
        where = "at module level" if self.function is None else f"inside {self.function}()"
        return f"{self.source} imports {self.target} (line {self.line}, {where})"


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def node_of(module: str, packages: Iterable[str] = PACKAGES) -> str | None:
    """The graph node of a dotted name inside plant (None: outside plant, or plant's own __init__)."""
    for pkg in packages:
        if module == pkg or module.startswith(pkg + "."):
            return pkg
    parts = module.split(".")
    if parts[0] != "plant" or len(parts) < 2:
        return None
    return ".".join(parts[:2])  # plant.x.name -> plant.x (a name inside a module)


def _functions(tree: ast.AST) -> dict[ast.AST, str]:
    """Every node inside a function -> the function's name (the innermost)."""
    owner: dict[ast.AST, str] = {}

    def visit(node: ast.AST, fn: str | None) -> None:
        for child in ast.iter_child_nodes(node):
            inner = child.name if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef) else fn
            if inner is not None:
                owner[child] = inner
            visit(child, inner)

    visit(tree, None)
    return owner


def imports_of(path: Path, root: Path, packages: Iterable[str] = PACKAGES) -> list[Import]:
    """The plant imports of one file: ``import a.b``, ``from a import b`` (b counts when it is a module),
    relative imports resolved, anywhere in the file."""
    name = module_name(path, root)
    source = node_of(name, packages)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    owner = _functions(tree)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            names = [base, *(f"{base}.{a.name}" for a in node.names)]
        else:
            continue
        for target in {node_of(n, packages) for n in names} - {None, source}:
            out.append(Import(source, target, node.lineno, owner.get(node)))
    return out


def plant_graph(root: Path = ROOT, packages: Iterable[str] = PACKAGES) -> tuple[set[str], list[Import]]:
    """The nodes of plant/ and every import between them."""
    nodes, edges = set(), []
    for path in sorted((root / "plant").rglob("*.py")):
        node = node_of(module_name(path, root), packages)
        if node is None:
            continue
        nodes.add(node)
        edges += imports_of(path, root, packages)
    return nodes, edges


def upward_imports(edges: list[Import], layers: dict[str, int]) -> list[Import]:
    return [e for e in edges if layers[e.target] > layers[e.source]]


def cycles(nodes: set[str], edges: list[Import]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    succ: dict[str, set[str]] = {n: set() for n in nodes}
    for e in edges:
        succ[e.source].add(e.target)
    return cycles_of(succ)


@pytest.fixture(scope="module")
def graph() -> tuple[set[str], list[Import]]:
    return plant_graph()


def test_every_plant_module_has_a_layer(graph):
    nodes, edges = graph
    assert nodes - set(LAYERS) == set(), "a new plant module: give it a layer in LAYERS (and in its docstring)"
    assert set(LAYERS) - nodes == set(), "LAYERS names modules that do not exist"
    unknown = [str(e) for e in edges if e.target not in nodes]
    assert not unknown, unknown


def test_no_plant_module_imports_a_higher_layer(graph):
    _, edges = graph
    bad = [f"{e} -- layer {LAYERS[e.source]} ({LAYER_NAMES[LAYERS[e.source]]}) may not import layer "
           f"{LAYERS[e.target]} ({LAYER_NAMES[LAYERS[e.target]]})"
           for e in upward_imports([e for e in edges if e.target in LAYERS and e.source in LAYERS], LAYERS)]
    assert not bad, "\n".join(bad)


def test_plant_has_no_import_cycle(graph):
    nodes, edges = graph
    found = cycles(nodes, edges)
    detail = [str(e) for comp in found for e in edges if e.source in comp and e.target in comp]
    assert not found, f"import cycles {found}:\n" + "\n".join(detail)


def test_each_module_docstring_names_its_layer():
    missing = []
    for path in sorted(PLANT.glob("*.py")):
        name = module_name(path, ROOT)
        if path.name == "__init__.py" or name not in LAYERS:
            continue
        n = LAYERS[name]
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
        if f"Layer {n} ({LAYER_NAMES[n]})" not in " ".join(doc.split()):
            missing.append(f"{name}: its docstring should say 'Layer {n} ({LAYER_NAMES[n]})'")
    assert not missing, "\n".join(missing)


def test_the_package_docstring_lists_the_layers():
    doc = " ".join((ast.get_docstring(ast.parse((PLANT / "__init__.py").read_text(encoding="utf-8"))) or "").split())
    for n, layer in enumerate(LAYER_NAMES):
        assert f"- {n} {layer}:" in doc, f"plant/__init__.py should list layer '{n} {layer}'"
    for name, n in LAYERS.items():
        listed = doc.split(f"- {n} {LAYER_NAMES[n]}:")[1].split(f"- {n + 1} ")[0]
        assert f"``{name.removeprefix('plant.')}``" in listed, f"plant/__init__.py should list {name} in layer {n}"


def test_the_checks_see_lazy_and_relative_imports_and_cycles(tmp_path):
    """Oracle: a hand-made package whose imports are known: a lazy import upward closes a circle."""
    pkg = tmp_path / "plant"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text('"""p."""\n')
    (pkg / "low.py").write_text("import numpy as np\n\n\ndef f():\n    from plant.high import g\n    return g\n")
    (pkg / "high.py").write_text("from plant import low\nfrom .mid import h\n")
    (pkg / "mid.py").write_text("import plant.sub.x\n")
    (pkg / "sub" / "__init__.py").write_text("from . import x\n")
    (pkg / "sub" / "x.py").write_text("from ..low import f\n")
    nodes, edges = plant_graph(tmp_path, ("plant.sub",))
    assert nodes == {"plant.low", "plant.high", "plant.mid", "plant.sub"}
    assert {(e.source, e.target, e.function) for e in edges} == {
        ("plant.low", "plant.high", "f"), ("plant.high", "plant.low", None), ("plant.high", "plant.mid", None),
        ("plant.mid", "plant.sub", None), ("plant.sub", "plant.low", None)}
    layers = {"plant.low": 0, "plant.sub": 1, "plant.mid": 1, "plant.high": 2}
    assert [(e.source, e.target) for e in upward_imports(edges, layers)] == [("plant.low", "plant.high")]
    assert cycles(nodes, edges) == [["plant.high", "plant.low", "plant.mid", "plant.sub"]]
    acyclic = [e for e in edges if e.function is None]
    assert cycles(nodes, acyclic) == [] and upward_imports(acyclic, layers) == []
