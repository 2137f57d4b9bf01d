"""Fail when seamag's modules import each other in a cycle (``make check``).

Reads every module under ``src/seamag`` with :mod:`ast` (nothing is imported or run) and
builds the graph of imports between seamag's own modules: those at module level and those
inside functions (a lazy import is still a dependency; a cycle through one is a layering
knot, only hidden from the interpreter). A package's ``__init__`` is a node like any other
module; an import of a name from a package counts as an import of that package. Exit 1 with
every cycle found (as ``a -> b -> a``), 0 when there is none.

Layers are also checked: the library never imports ``seamag.cli`` (``python -m seamag``'s
``__main__`` excepted), and only ``seamag.cli`` imports click.

Usage: ``python tools/check_imports.py [SRC]`` (default ``src``).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGE = "seamag"


def module_name(path: Path, root: Path) -> str:
    """``src/seamag/io/_atomic.py`` → ``seamag.io._atomic``; ``…/__init__.py`` → the package."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def resolve(node: ast.ImportFrom, current: str, is_package: bool) -> str:
    """The absolute module an ``ImportFrom`` names."""
    if node.level == 0:
        return node.module or ""
    base = current.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(path: Path, current: str, modules: set[str]) -> dict[str, int]:
    """The seamag modules imported by ``path`` (target → first line), module level and lazy alike."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    found: dict[str, int] = {}

    def add(name: str, line: int) -> None:
        # The longest known module that the name starts with (a name imported from a module).
        while name and name not in modules:
            name = name.rpartition(".")[0]
        if name and name != current:
            found.setdefault(name, line)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == PACKAGE:
                    add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            target = resolve(node, current, is_package)
            if target.split(".")[0] != PACKAGE:
                continue
            for alias in node.names:
                full = f"{target}.{alias.name}"
                add(full if full in modules else target, node.lineno)
    return found


def third_party(path: Path) -> set[str]:
    """Top-level names of the non-seamag modules ``path`` imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out - {PACKAGE}


def find_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Every strongly connected component with more than one module (Tarjan), as one cycle each."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [_one_cycle(graph, comp) for comp in components]


def _one_cycle(graph: dict[str, dict[str, int]], comp: list[str]) -> list[str]:
    """A shortest cycle through the component's first module (breadth-first), to print."""
    members = set(comp)
    start = comp[0]
    paths = {start: [start]}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph.get(v, {})):
            if w == start:
                return paths[v] + [start]
            if w in members and w not in paths:
                paths[w] = paths[v] + [w]
                queue.append(w)
    return comp + [comp[0]]


def main(argv: list[str]) -> int:
    """Check ``src`` (``argv[0]``, default ``src``); print the problems; 1 when there are any."""
    root = Path(argv[0]) if argv else Path("src")
    files = sorted((root / PACKAGE).rglob("*.py"))
    names = {module_name(p, root): p for p in files}
    modules = set(names)
    graph = {name: imports_of(path, name, modules) for name, path in names.items()}
    problems = []
    for cycle in find_cycles(graph):
        steps = [f"{a} ({names[a].relative_to(root)}:{graph[a][b]})" for a, b in zip(cycle, cycle[1:])]
        problems.append("import cycle: " + " -> ".join(steps) + f" -> {cycle[-1]}")
    for name, targets in sorted(graph.items()):
        if name.startswith(f"{PACKAGE}.cli") or name == f"{PACKAGE}.__main__":  # the entry points
            continue
        for target, line in sorted(targets.items()):
            if target == f"{PACKAGE}.cli" or target.startswith(f"{PACKAGE}.cli."):
                problems.append(f"layering: {names[name].relative_to(root)}:{line}: the library imports {target}")
        if "click" in third_party(names[name]):
            problems.append(f"layering: {names[name].relative_to(root)}: imports click (only seamag.cli may)")
    for problem in problems:
        print(problem)
    if problems:
        print(f"{len(problems)} problem(s) in the import graph of {len(modules)} modules")
        return 1
    print(f"import graph: {len(modules)} modules, {sum(map(len, graph.values()))} imports, no cycle")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
