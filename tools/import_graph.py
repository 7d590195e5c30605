"""The import graph of iso_mj, from the source alone (`ast`, nothing is imported).

    python tools/import_graph.py            # subpackage graph, then any cycle
    python tools/import_graph.py --modules  # every module-to-module edge as well

Two kinds of import are told apart:

- module level: run when the module is imported (top-level statements, including those
  under `if`/`try` at top level). A cycle of these can break at import time, and it ties
  the modules together: `module_cycles` reports them, and tests/test_imports.py fails on any.
- function local: an `import` inside a function body runs only when the function is
  called. It breaks no import, but it is still a dependency: the subpackage graph counts
  it (marked `*` when every import behind an edge is local), so a layering cycle such as
  viz -> experiment -> viz shows whichever way it is written.

A node of the subpackage graph is `iso_mj.<sub>` for a subpackage and the module itself
for a top-level module (`iso_mj.config`, `iso_mj.cli`). The implicit import of a parent
package's `__init__` is not an edge.
"""

from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "iso_mj"


@dataclass(frozen=True)
class Edge:
    source: str  # importing module, e.g. iso_mj.experiment.runner
    target: str  # imported iso_mj module
    local: bool  # inside a function body
    line: int


def module_names(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    out = {}
    for path in sorted((root / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest known module that `name` (a module or a name inside one) falls in."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(tree: ast.Module, module: str, is_package: bool):
    """(dotted names imported, is function-local, line) for each import statement."""

    def walk(node: ast.AST, local: bool):
        for child in ast.iter_child_nodes(node):
            inner = local or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                yield [a.name for a in child.names], local, child.lineno
            elif isinstance(child, ast.ImportFrom):
                if child.level:  # relative: from the package this module sits in
                    base = module.split(".")
                    base = base[: len(base) - child.level + (1 if is_package else 0)]
                    stem = ".".join(base + ([child.module] if child.module else []))
                else:
                    stem = child.module or ""
                # `from a.b import c` names the submodule a.b.c or a name in a.b: _resolve tells
                yield [f"{stem}.{a.name}" for a in child.names], local, child.lineno
            else:
                yield from walk(child, inner)

    yield from walk(tree, False)


def edges(root: Path = ROOT) -> list[Edge]:
    """Every import of one iso_mj module by another."""
    modules = module_names(root)
    out: set[Edge] = set()
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        for names, local, line in _imports(tree, module, path.name == "__init__.py"):
            targets = {_resolve(n, modules) for n in names}
            for target in targets - {None, module}:
                if not module.startswith(target + "."):  # a package's own __init__: implicit
                    out.add(Edge(module, target, local, line))
    return sorted(out, key=lambda e: (e.source, e.target, e.local, e.line))


def subpackage(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2])


def package_graph(all_edges: list[Edge]) -> dict[tuple[str, str], bool]:
    """(source, target) subpackage edges -> True when every import behind it is function-local."""
    graph: dict[tuple[str, str], bool] = {}
    for e in all_edges:
        key = (subpackage(e.source), subpackage(e.target))
        if key[0] != key[1]:
            graph[key] = graph.get(key, True) and e.local
    return graph


def cycles(pairs: set[tuple[str, str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan), each sorted."""
    adj: dict[str, list[str]] = {}
    for a, b in pairs:
        adj.setdefault(a, []).append(b)
        adj.setdefault(b, [])
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in adj[v]:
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
                found.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(adj):
        if v not in index:
            visit(v)
    return sorted(found)


def module_cycles(all_edges: list[Edge], include_local: bool = False) -> list[list[str]]:
    """Cycles between modules through module-level imports (with `include_local`, all imports)."""
    return cycles({(e.source, e.target) for e in all_edges if include_local or not e.local})


def package_cycles(all_edges: list[Edge]) -> list[list[str]]:
    """Cycles between subpackages, counting function-local imports too."""
    return cycles(set(package_graph(all_edges)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", action="store_true", help="also print every module-to-module edge")
    args = parser.parse_args(argv)
    all_edges = edges()
    graph = package_graph(all_edges)
    print("subpackage graph (* = only function-local imports):")
    for source in sorted({a for a, _ in graph}):
        targets = sorted(b for a, b in graph if a == source)
        print(f"  {source} -> " + ", ".join(t + ("*" if graph[(source, t)] else "") for t in targets))
    if args.modules:
        print("module edges (local = inside a function):")
        for e in all_edges:
            print(f"  {e.source} -> {e.target}{'  (local)' if e.local else ''}  line {e.line}")
    found = {
        "module cycles, module-level imports": module_cycles(all_edges),
        "module cycles, function-local imports included": module_cycles(all_edges, include_local=True),
        "subpackage cycles, function-local imports included": package_cycles(all_edges),
    }
    for title, comps in found.items():
        print(f"{title}: " + ("none" if not comps else ""))
        for comp in comps:
            print("  " + " <-> ".join(comp))
    return 1 if found["module cycles, module-level imports"] else 0


if __name__ == "__main__":
    sys.exit(main())
