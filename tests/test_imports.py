"""The import graph of the project's packages, read from the source (every ``import`` and
``from … import`` statement, those inside functions included; ``if TYPE_CHECKING:`` blocks
excluded, since they never run): no cycle, and ``network`` and ``fmus`` import nothing of
``cosim``."""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cosim", "network", "fmus")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_only(tree: ast.AST) -> set[int]:
    """ids of the import nodes under ``if TYPE_CHECKING:``."""
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            for inner in node.body:
                skip.update(id(n) for n in ast.walk(inner))
    return skip


def import_graph() -> nx.DiGraph:
    files = {module_name(f): f for pkg in PACKAGES for f in (ROOT / pkg).rglob("*.py")}
    graph = nx.DiGraph()
    graph.add_nodes_from(files)
    for mod, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        skip = _type_checking_only(tree)
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                # `from pkg import sub` imports the submodule pkg.sub when there is one
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names]
            for target in targets:
                while target and target not in files:  # `import a.b.c` of a name inside a module
                    target = target.rpartition(".")[0]
                if target and target != mod and target.split(".")[0] in PACKAGES:
                    graph.add_edge(mod, target)
    return graph


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    assert graph.number_of_edges() > 100  # the reader sees the imports at all
    cycles = [sorted(c) for c in nx.strongly_connected_components(graph) if len(c) > 1]
    assert not cycles, f"import cycles: {cycles}"


def test_network_and_fmus_import_nothing_of_cosim():
    graph = import_graph()
    for mod, target in graph.edges:
        if mod.split(".")[0] in ("network", "fmus"):
            assert target.split(".")[0] != "cosim", f"{mod} imports {target}"
    assert not any(t.split(".")[0] == "cosim" or t.split(".")[0] == "network"
                   for m, t in graph.edges if m.split(".")[0] == "fmus")


# cosim's layers, lowest first; a module may import its own layer and the ones below
LAYERS = [["errors"], ["scenario"], ["control"], ["fmu"], ["federates"], ["analysis"], ["adaptation", "output"],
          ["run"], ["sweep"], ["cli"]]


def layer_of(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "cosim" or len(parts) == 1:
        return None
    return next(i for i, names in enumerate(LAYERS) if parts[1] in names)


def test_every_module_belongs_to_a_layer_and_imports_only_downward():
    graph = import_graph()
    for mod in graph:
        if mod.startswith("cosim."):
            assert layer_of(mod) is not None, mod
    upward = [(a, b) for a, b in graph.edges
              if layer_of(a) is not None and layer_of(b) is not None and layer_of(b) > layer_of(a)]
    sideways = [(a, b) for a, b in graph.edges if layer_of(a) is not None and layer_of(a) == layer_of(b)
                and a.split(".")[1] != b.split(".")[1]]  # adaptation and output do not import each other
    assert not upward and not sideways, f"upward: {upward}; sideways: {sideways}"
