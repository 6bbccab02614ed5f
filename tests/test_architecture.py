"""The import graph of ``src/ebus_mc``, read with ``ast`` (every import, also the ones inside functions): no
circles, and no import from a lower layer to a higher one. The layers are declared here, once."""

import ast
import functools
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "ebus_mc"

#: Lowest first. A module belongs to the layer of its first name below ``ebus_mc``; the package root
#: (``ebus_mc/__init__.py``) is the face, with ``api``. An import may go to its own layer or a lower one.
LAYERS = (
    ("_version", "_xla", "compile_cache", "registry", "params", "paper", "_axes", "_names", "_progress",
     "folders"),  # foundations
    ("physics",),
    ("model",),
    ("noise", "cycles"),
    ("runs",),
    ("measured", "sizing", "sensitivity", "bench", "networks"),
    ("report",),
    ("api", ""),
    ("cli",),
)
LAYER_OF = {name: i for i, names in enumerate(LAYERS) for name in names}


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in (SRC / PACKAGE).rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_package)
    return out


@functools.lru_cache(maxsize=1)
def import_edges() -> tuple[tuple[str, str, str], ...]:
    """(importing module, imported module, 'file:line') for every import of an ebus_mc module; ``from X import
    name`` counts as an import of ``X.name`` when that is a module, else of ``X``."""
    modules = _modules()

    def known(name):
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name

    edges = []
    for mod, (path, is_package) in modules.items():
        package = mod if is_package else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            where = f"{path.relative_to(SRC)}:{getattr(node, 'lineno', 0)}"
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names if a.name.split(".")[0] == PACKAGE]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    full = ".".join(base + ([node.module] if node.module else []))
                else:
                    full = node.module or ""
                if full.split(".")[0] != PACKAGE:
                    continue
                targets = [f"{full}.{a.name}" if f"{full}.{a.name}" in modules else full for a in node.names]
            else:
                continue
            edges += [(mod, known(t), where) for t in targets if known(t) != mod]
    return tuple(edges)


def layer(module: str) -> int:
    top = module.split(".")[1] if "." in module else ""
    if top not in LAYER_OF:
        pytest.fail(f"{module}: no layer declared for {top!r} in tests/test_architecture.py LAYERS")
    return LAYER_OF[top]


def circles(edges) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    graph: dict[str, set[str]] = {}
    for a, b, _ in edges:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read():
    edges = import_edges()
    pairs = {(a, b) for a, b, _ in edges}
    assert ("ebus_mc.runs.sweep", "ebus_mc.runs.engine") in pairs
    assert ("ebus_mc.model.simulation", "ebus_mc.model.integrators") in pairs
    assert ("ebus_mc.measured.roadload", "ebus_mc.model.instant") in pairs  # an import inside a function


def test_no_import_circles():
    found = circles(import_edges())
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def test_no_import_goes_up_a_layer():
    up = [f"{where}: {a} imports {b}" for a, b, where in import_edges() if layer(b) > layer(a)]
    assert not up, "imports from a lower layer to a higher one:\n" + "\n".join(up)


def test_the_checks_catch_a_circle_and_an_upward_import():
    edges = [("ebus_mc.model.a", "ebus_mc.model.b", "x"), ("ebus_mc.model.b", "ebus_mc.model.a", "y"),
             ("ebus_mc.model.b", "ebus_mc.runs.c", "z")]
    assert circles(edges) == [["ebus_mc.model.a", "ebus_mc.model.b"]]
    assert [e for e in edges if layer(e[1]) > layer(e[0])] == [edges[2]]


#: A module whose function-level imports all share one reason says so once, in a comment line at module level
#: starting with this text (e.g. ``# Lazy imports: start-up time, pandas loads only when a file is read``).
LAZY_DECLARATION = "# Lazy imports:"


def lazy_imports_without_reason() -> list[str]:
    """Imports inside a function with no comment on their line, on the line above, or a module declaration."""
    out = []
    for path in sorted((SRC / PACKAGE).rglob("*.py")):
        lines = path.read_text().splitlines()
        declared = any(line.startswith(LAZY_DECLARATION) and len(line) > len(LAZY_DECLARATION) + 3
                       for line in lines)
        for fn in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)) and not declared:
                    own = lines[node.lineno - 1:node.end_lineno]
                    above = lines[node.lineno - 2].strip() if node.lineno > 1 else ""
                    if not any("#" in line for line in own) and not above.startswith("#"):
                        out.append(f"{path.relative_to(SRC)}:{node.lineno}: {own[0].strip()}")
    return out


def test_every_lazy_import_says_why():
    missing = lazy_imports_without_reason()
    assert not missing, ("imports inside functions without their reason (a comment on the line or above it, "
                         f"or a '{LAZY_DECLARATION} <reason>' line in the module):\n" + "\n".join(missing))
