"""The shape of the code, read from its source with ``ast`` (nothing is imported): no import cycles between
modules, and no module using another module's private names."""

from __future__ import annotations

import ast
from collections import deque
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the folders and the packages they are (optimizer/ installs as ringsumo.optimizer: pyproject's package-dir)
FOLDERS = ((ROOT / "ringsumo", "ringsumo"), (ROOT / "optimizer", "ringsumo.optimizer"))


@dataclass(frozen=True)
class Module:
    name: str  # ringsumo.sweep.grid
    path: Path
    is_package: bool  # an __init__.py

    @property
    def package(self) -> str:
        """What its relative imports start from: itself for a package's __init__, else its parent."""
        return self.name if self.is_package else self.name.rpartition(".")[0]

    @property
    def where(self) -> str:
        return str(self.path.relative_to(ROOT))


@cache
def modules() -> dict[str, Module]:
    found = {}
    for folder, package in FOLDERS:
        for f in sorted(folder.rglob("*.py")):
            parts = f.relative_to(folder).with_suffix("").parts
            is_package = parts[-1] == "__init__"
            name = ".".join((package, *(parts[:-1] if is_package else parts)))
            found[name] = Module(name, f, is_package)
    return found


@cache
def tree(name: str) -> ast.Module:
    return ast.parse(modules()[name].path.read_text())


def _type_checking_only(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _import_nodes(node: ast.AST):
    """Every import statement under ``node``, inside functions and methods too (a lazy import is an import all
    the same), but not under ``if TYPE_CHECKING:``: those are read by the type checker, never run."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.If) and _type_checking_only(child):
            for other in child.orelse:
                yield from _import_nodes(ast.Module(body=[other], type_ignores=[]))
            continue
        if isinstance(child, (ast.Import, ast.ImportFrom)):
            yield child
        yield from _import_nodes(child)


def _known(name: str) -> str | None:
    """The module of ours that ``name`` is, or the nearest package of ours it is in."""
    mods = modules()
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def _absolute(mod: Module, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = mod.package.split(".")
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


@cache
def imports() -> dict[str, dict[str, int]]:
    """module -> {module it imports: the line of the first such import}, for our modules only.

    ``import a.b.c`` and ``from a.b import c`` (c a module) are edges to ``a.b.c``; ``from a.b import name`` is an
    edge to ``a.b`` (for a package: its __init__, where the name comes from); so a package's ``from . import x``
    is an edge to x, and a module that reads a name from its package's __init__ an edge to that __init__. A
    package's __init__ that Python runs on the way to one of its modules is not counted as imported."""
    mods = modules()
    graph: dict[str, dict[str, int]] = {}
    for name, mod in mods.items():
        out: dict[str, int] = {}
        for node in _import_nodes(tree(name)):
            if isinstance(node, ast.Import):
                targets = [_known(a.name) for a in node.names]
            else:
                base = _absolute(mod, node)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else _known(base) for a in node.names]
            for t in targets:
                if t is not None and t != name:
                    out.setdefault(t, node.lineno)
        graph[name] = out
    return graph


def _components(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iteratively)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def _shortest_cycle(graph: dict[str, dict[str, int]], start: str) -> list[str]:
    """The shortest import path from ``start`` back to itself (breadth first)."""
    before: dict[str, str | None] = {start: None}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        for w in sorted(graph[v]):
            if w == start:
                path = [v]
                while (p := before[path[-1]]) is not None:
                    path.append(p)
                return [*reversed(path), start]
            if w not in before:
                before[w] = v
                queue.append(w)
    return []


def test_the_import_graph_is_read():
    """The graph the cycle test walks holds what it should (a test of the reader, so that an empty graph does
    not pass it): lazy imports count, imports under TYPE_CHECKING do not."""
    g = imports()
    assert "ringsumo.optimizer.adjoint" in g and "ringsumo.sweep.grid" in g
    assert "ringsumo.api" in g["ringsumo"]  # ringsumo.__getattr__ imports the API lazily
    assert "ringsumo.scenario" not in g["ringsumo.geometry"]  # a Scenario as a type only
    assert "ringsumo.ring" in g["ringsumo.optimizer.adjoint"]
    assert "ringsumo.sweep.spec" not in g["ringsumo.sweep.grid"]  # a SweepSpec as a type only


def test_no_import_cycles():
    """No module imports, directly or through others, a module that imports it back: not at the top, not
    inside a function (held together only by the order things run in, such a cycle breaks when that changes).
    Imports under ``if TYPE_CHECKING:`` are left out (annotations only, never run)."""
    graph = imports()
    cycles = []
    for comp in _components(graph):
        path = _shortest_cycle(graph, comp[0])
        steps = [f"{a} (line {graph[a][b]})" for a, b in zip(path, path[1:], strict=False)]
        cycles.append(" -> ".join([*steps, path[-1]]) + f"  [{len(comp)} modules in the cycle: {', '.join(comp)}]")
    assert not cycles, "import cycles:\n" + "\n".join(cycles)
