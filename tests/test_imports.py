"""The package's modules import one another without loops: every import
counted, module-level and inside functions alike (only ``if TYPE_CHECKING:``
blocks, which never run, are left out)."""

import ast
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

ROOT = Path(__file__).resolve().parents[1] / "sdf_fracture"


def _modules() -> dict[str, Path]:
    out = {}
    for f in ROOT.rglob("*.py"):
        parts = list(f.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _type_checking_only(node: ast.AST) -> bool:
    test = node.test if isinstance(node, ast.If) else None
    return (
        isinstance(test, ast.Name)
        and test.id == "TYPE_CHECKING"
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")
    )


def _imports(tree: ast.AST):
    """Import nodes anywhere in ``tree`` but under ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _type_checking_only(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (``from pkg import mod``
    counts as importing ``pkg.mod``, not ``pkg``'s ``__init__``)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        package = m if f.name == "__init__.py" else m.rsplit(".", 1)[0]
        for node in _imports(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in mods]
                targets = subs if len(subs) == len(node.names) else [target, *subs]
            graph[m].update(t for t in targets if t in mods and t != m)
    return graph


def loops(graph: dict[str, set[str]]) -> list[list[str]]:
    """Groups of modules that import one another in a cycle."""
    names = sorted(graph)
    index = {n: i for i, n in enumerate(names)}
    edges = np.array([(index[a], index[b]) for a in names for b in graph[a]], np.int64).reshape(-1, 2)
    m = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(names), len(names)))
    _, label = connected_components(m, directed=True, connection="strong")
    groups = [[names[i] for i in np.flatnonzero(label == k)] for k in np.unique(label)]
    return [g for g in groups if len(g) > 1]


def test_no_module_imports_itself_through_others():
    assert loops(import_graph()) == []


def test_the_loop_finder_finds_a_loop():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert loops(graph) == [["a", "b", "c"]]


def test_the_graph_layer_imports_no_evaluator():
    graph = import_graph()
    for m in graph:
        if m.startswith("sdf_fracture.sdf.") and m != "sdf_fracture.sdf":
            assert not any(t.startswith("sdf_fracture.backends") for t in graph[m]), m


def test_the_library_imports_no_app():
    graph = import_graph()
    for m, targets in graph.items():
        if m.startswith("sdf_fracture.apps") or m == "sdf_fracture.cli":
            continue
        assert not any(t.startswith("sdf_fracture.apps") for t in targets), m
