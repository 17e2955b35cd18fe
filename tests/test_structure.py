"""The shape of the code, read from its source (nothing is imported): no import cycles between modules, no module
using another module's private names, no benchmark figures in comments."""

from __future__ import annotations

import ast
import io
import re
import tokenize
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


# -- private names --------------------------------------------------------------------------------------------
def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


# Uses of another module's private names still to be moved to public ones: each entry must still occur (the
# list only shrinks; it is empty now).
PENDING: set[tuple[str, str]] = set()


def _defined(t: ast.Module) -> frozenset[str]:
    """The private names a module defines: functions, classes, names and attributes it assigns, arguments."""
    out = set()
    for node in ast.walk(t):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            out.add(node.attr)
        elif isinstance(node, ast.arg):
            out.add(node.arg)
        elif isinstance(node, ast.alias):
            out.add((node.asname or node.name).split(".")[0])
    return frozenset(n for n in out if _private(n))


def _module_aliases(mod: Module, t: ast.Module) -> dict[str, str]:
    """Local name -> the module of ours it is bound to, by any import in the module."""
    mods = modules()
    bound = {}
    for node in ast.walk(t):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _known(a.name):
                    # import a.b.c binds a (whose attribute chain the checker follows); as x binds x to a.b.c
                    bound[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(mod, node)
            for a in node.names:
                if f"{base}.{a.name}" in mods:
                    bound[a.asname or a.name] = f"{base}.{a.name}"
    return bound


def _dotted(node: ast.AST) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        head = _dotted(node.value)
        return None if head is None else f"{head}.{node.attr}"
    return None


def private_uses(trees: dict[str, ast.Module]) -> list[tuple[str, str, int]]:
    """(module, what it reaches into, line) for each use of another module's private name, in ``trees`` (module
    name -> its source's tree): ``from m import _x``; ``m._x`` on a module m of ours; and ``obj._x`` where
    ``_x`` is defined in another module of ours and not in this one (an object of that module's, as
    ``system._av``). A module whose own name is private (ringsumo._jit, models._piecewise, envs._kernels) is
    the package's internals, importable inside it: what is held here are the names a module defines."""
    mods = modules()
    defined = {n: _defined(t) for n, t in trees.items()}
    ours_private = set().union(*defined.values())
    found = []
    for name, t in trees.items():
        mod = mods[name]
        aliases = _module_aliases(mod, t)
        for node in ast.walk(t):
            if isinstance(node, ast.ImportFrom):
                base = _absolute(mod, node)
                target = _known(base)
                for a in node.names:
                    if target and target != name and _private(a.name) and f"{base}.{a.name}" not in mods:
                        found.append((name, f"{target}.{a.name}", node.lineno))
            elif isinstance(node, ast.Attribute) and _private(node.attr):
                base = node.value
                if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                    continue
                dotted = _dotted(base)
                head = dotted.split(".")[0] if dotted else ""
                if dotted and head in aliases:  # m._x, or a.b._x, on a module of ours
                    target = aliases[head] + dotted[len(head) :]
                    if f"{target}.{node.attr}" not in mods and target != name:
                        found.append((name, f"{target}.{node.attr}", node.lineno))
                elif node.attr in ours_private and node.attr not in defined[name]:
                    owners = sorted(n for n, d in defined.items() if node.attr in d)
                    found.append((name, f"{ast.unparse(node)} (defined in {', '.join(owners)})", node.lineno))
    return found


def test_private_names_are_found():
    """The checker finds each form (a test of the checker, on code written for it beside the real modules)."""
    fake = "ringsumo.cli.fake"
    modules()[fake] = Module(fake, ROOT / "ringsumo" / "cli" / "fake.py", False)
    src = """
from ringsumo.kernels import _gap
from .. import kernels
import ringsumo.ring as r
import ringsumo.lanes
from .. import _jit  # a private module: the package's internals, not a name
kernels._x
r._array
ringsumo.lanes._y
system._one_ring
self._own
rings._replace(P=None)  # a NamedTuple's public method: defined in no module of ours
"""
    try:
        trees = {n: tree(n) for n in modules() if n != fake} | {fake: ast.parse(src)}
        hits = {what.split(" ")[0] for n, what, _ in private_uses(trees) if n == fake}
    finally:
        del modules()[fake]
    expected = {"ringsumo.kernels._gap", "ringsumo.kernels._x", "ringsumo.ring._array", "ringsumo.lanes._y"}
    assert hits == expected | {"system._one_ring"}


def test_no_module_uses_another_modules_private_names():
    """What a module needs of another is public (named without a leading underscore); its private names it
    may change without reading anyone else's code."""
    uses = private_uses({n: tree(n) for n in modules()})
    pending = {(n, what) for n, what, _ in uses if (n, what) in PENDING}
    bad = [f"{modules()[n].where}:{line}: {what}" for n, what, line in uses if (n, what) not in PENDING]
    assert not bad, "private names used from another module:\n" + "\n".join(bad)
    assert pending == PENDING, f"no longer used, remove from PENDING: {sorted(PENDING - pending)}"


# -- comments say why, not how fast ----------------------------------------------------------------------------
# a figure of a benchmark as a comment or a docstring states it: a time in us or ns, "13 % slower", "50x faster",
# "measured: 50 s a command". They went stale as the code changed; docs/benchmarks.md has them, with their runs.
TIMING = re.compile(
    r"\d+(?:[.,]\d+)?\s?(?:us|µs|ns)\b"
    r"|\d+(?:[.,]\d+)?\s?(?:%|x|times)\s(?:slower|faster)"
    r"|measured[^.;)]*?\d+(?:[.,]\d+)?\s?(?:ms|s|min|minutes|seconds)\b"
)
# (module, figure) left to move out: none
TIMING_PENDING: set[tuple[str, str]] = set()


def _comments_and_strings(path: Path):
    """(line, text) of every string and of every run of comment lines (joined: a figure may span a break)."""
    run: list[str] = []
    start = last = 0
    for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
        if tok.type == tokenize.COMMENT:
            if run and tok.start[0] != last + 1:
                yield start, " ".join(run)
                run = []
            if not run:
                start = tok.start[0]
            run.append(tok.string.lstrip("# "))
            last = tok.start[0]
        elif tok.type == tokenize.STRING:
            yield tok.start[0], tok.string
    if run:
        yield start, " ".join(run)


def test_comments_carry_no_benchmark_figures():
    found = set()
    bad = []
    for mod in modules().values():
        for line, text in _comments_and_strings(mod.path):
            for m in TIMING.finditer(text):
                if (mod.where, m.group(0)) in TIMING_PENDING:
                    found.add((mod.where, m.group(0)))
                else:
                    bad.append(f"{mod.where}:{line}: {m.group(0)!r}")
    assert not bad, "benchmark figures in comments (say why; the figure goes to docs/benchmarks.md):\n" + "\n".join(bad)
    assert found == TIMING_PENDING, f"no longer there, remove from TIMING_PENDING: {sorted(TIMING_PENDING - found)}"


# -- function length -------------------------------------------------------------------------------------------
LONGEST = 80  # lines, its def to its last line
# Functions longer than LONGEST still to be split: none (the list only shrinks; issue 32, part 4 emptied it).
LONG_PENDING: set[tuple[str, str]] = set()


def long_functions() -> list[tuple[str, str, int, str]]:
    """(file, function, lines, docstring) of every function longer than LONGEST lines."""
    found = []
    for mod in modules().values():
        for node in ast.walk(tree(mod.name)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = (node.end_lineno or node.lineno) - node.lineno + 1
                if lines > LONGEST:
                    found.append((mod.where, node.name, lines, ast.get_docstring(node) or ""))
    return found


def test_no_function_is_longer_than_80_lines_unless_it_says_why_it_is_better_whole():
    """A function longer than LONGEST lines says in its docstring why it is better whole ("better whole: ..."),
    a compiled kernel for instance, whose loops share a dozen buffers; the others are split, or pending."""
    found = long_functions()
    assert found, "the function lengths were not read"
    bad = [
        f"{where}: {name} ({lines} lines)"
        for where, name, lines, doc in found
        if (where, name) not in LONG_PENDING and "better whole" not in doc.lower()
    ]
    assert not bad, "longer than 80 lines without saying why it is better whole: " + "; ".join(bad)
    still = {(where, name) for where, name, _, _ in found}
    assert LONG_PENDING <= still, f"no longer too long, remove from LONG_PENDING: {sorted(LONG_PENDING - still)}"
