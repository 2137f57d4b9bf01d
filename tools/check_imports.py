"""The import contract of seamag, checked from the source (``make check``, ``make test``).

Reads every module under ``src/seamag`` with :mod:`ast` (nothing is imported or run) and
checks, for every ``import`` statement, module level and inside functions alike:

1. **No cycle** between seamag's modules (a lazy import is still a dependency; a cycle
   through one is a layering knot, only hidden from the interpreter). A package's
   ``__init__`` is a node like any other module; a name imported from a package counts as
   an import of that package.
2. **Layers point down**: every module belongs to one layer of :data:`LAYERS` (bottom
   first) and imports only from its own layer or below. A module missing from the map is
   an error (add it to its layer). The library never imports ``seamag.cli`` and only
   ``seamag.cli`` imports click.
3. **Imports at module level**: inside a function, only the heavy or optional third-party
   dependencies of :data:`LAZY` may be imported; never a seamag module.
4. **Private names stay in their package**: ``from seamag.x._m import _name`` only from a
   module of the same package (``seamag.io._reading`` may take ``seamag.io._cells._Parsed``;
   ``seamag.io.logs._tables`` may not take ``seamag.io._columns._split_unit``).

5. **Tests reach inside through one seam**: a test file (under ``tests``, outside
   ``tests/support``) uses the public API; a private module (``seamag._lag``,
   ``seamag.estimators._objective``) or a private name of seamag is taken only from
   ``tests/support/internals.py`` (``from support.internals import …``), never imported,
   reached as an attribute (``seamag._tables.x``) or named as a ``monkeypatch``/``mock.patch``
   target string. A refactor that moves a private name then edits that one file.

Rules 2–4 were broken in many places when they were introduced (issue 21). Those
violations are listed in ``tools/import_baseline.txt``, one a line without its line number
(``file: what``), so that unrelated edits do not disturb it. The check fails on a violation
that is not in the baseline and on a baseline line that no longer occurs, so the list can
only shrink; after a fix, ``--write-baseline`` rewrites it. Rules 1 and 2's unmapped
modules and the CLI rules have no baseline. Rule 5's baseline is
``tools/test_import_baseline.txt`` (the test files that could not be moved to the seam yet),
with the same rule: it only shrinks (``--write-baseline`` rewrites both lists).

Usage: ``python tools/check_imports.py [SRC] [--baseline FILE] [--tests DIR] [--write-baseline]``
(default ``src``; the baseline defaults to ``tools/import_baseline.txt`` when SRC is this
repository's ``src``, else to none; the tests checked by rule 5 are ``DIR``, by default this
repository's ``tests`` when SRC is its ``src``, with their baseline). Exit 1 with one line per
problem, ``file:line: what; the rule``, and the counts; 0 when the tree keeps the contract.
"""

from __future__ import annotations

import ast
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

PACKAGE = "seamag"

#: The layers, bottom first: ``name: modules`` (relative to ``seamag``; a name covers its
#: submodules; ``__init__`` is the package itself, the flat public API). A module imports
#: only from its own layer or a lower one. docs/architecture.md draws the same map.
LAYERS = """
foundations: errors _version _lazy _startup _declared _distributions _units _attitude _sync _model _moving_terms _results _region _residuals _rotations _per_motor report._format
io:          io
reference:   _igrf
artefact:    _frozen _calibration _calibration_schema _piecewise _calibration_load
fit:         estimators diagnostics _identifiability _uncertainty _checks _coverage
calibrate:   _calibrate _per_motor_fit _lag _lag_profile _state_lag _dives _holdout _holdout_result _holdout_vector _bootstrap survey
trust:       _trust
export:      export
acquisition: acquisition
workflow:    workflow _simulate _scenarios _sensor_model compensation
report:      report _tables
commands:    _demo
api:         __init__
cli:         cli __main__
"""  # noqa: E501 (one line per layer; the foundations are many)

#: Third-party packages that may be imported inside a function (a name covers its
#: submodules), because they are optional extras or slow to import. Measured with
#: ``python -X importtime -c "import numpy; import X"`` (numpy itself: 0.1 s): every scipy
#: subpackage costs 0.25-1.9 s more (``import seamag``, ``seamag.io`` and the CLI's start
#: load none); matplotlib 0.3-0.5 s; ppigrf 0.37 s; dask.distributed 0.42 s; the others are
#: optional (the ``logs``, ``serial``, ``dask`` and ``map`` extras) and absent from a plain install; rich
#: (50 ms, 54 modules) draws progress only on a terminal.
#: Everything else, the standard library and seamag's own modules included, is imported at
#: module level.
LAZY = (
    "rich",
    "scipy",
    "matplotlib",
    "ppigrf",
    "dask",
    "h5py",
    "pyarrow",
    "pyulog",
    "pymavlink",
    "rosbags",
    "serial",
    "verde",
    "xarray",
)

BASELINE = Path(__file__).resolve().parent / "import_baseline.txt"
TESTS_BASELINE = Path(__file__).resolve().parent / "test_import_baseline.txt"
#: The folder of test helpers that may import private modules (the seam is its ``internals.py``).
SUPPORT = "support"

RULES = {
    "upward": "a module imports only from its own layer or below (LAYERS, tools/check_imports.py)",
    "local": "seamag's own modules are imported at module level",
    "lazy": "only a heavy or optional dependency listed in LAZY (tools/check_imports.py) is imported in a function",
    "private": "a private name stays in its package: make it public or move its user",
    "test": "a test uses the public API, or takes a private name from tests/support/internals.py (its SEAM)",
}


def parse_layers(text: str = LAYERS) -> dict[str, tuple[int, str]]:
    """``{module prefix: (rank, layer name)}`` from the ``name: modules`` lines of ``text``."""
    table: dict[str, tuple[int, str]] = {}
    lines = [line for line in text.splitlines() if line.strip()]
    for rank, line in enumerate(lines):
        name, _, members = line.partition(":")
        for member in members.split():
            table[PACKAGE if member == "__init__" else f"{PACKAGE}.{member}"] = (rank, name.strip())
    return table


def layer_of(module: str, table: dict[str, tuple[int, str]]) -> tuple[int, str] | None:
    """The layer of ``module``: its longest prefix in ``table`` (the package root only itself)."""
    name = module
    while name and name != PACKAGE:
        if name in table:
            return table[name]
        name = name.rpartition(".")[0]
    return table.get(module) if module == PACKAGE else None


@dataclass(frozen=True)
class Import:
    """One imported module (or name) of one statement."""

    line: int
    scope: str  # the enclosing function ("Class.method"), "" at module level
    target: str  # the seamag module (the longest known one) or the third-party module
    internal: bool
    name: str | None  # the name taken by ``from … import name``, None for ``import x``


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


def imports_in(path: Path, current: str, modules: set[str]) -> list[Import]:
    """Every module imported by ``path``, with its line and enclosing function."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    found: list[Import] = []

    def known(name: str) -> str:
        # The longest known module that the name starts with (a name imported from a module).
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name

    def visit(node: ast.AST, stack: list[str], in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            scope = ".".join(stack) if in_function else ""
            if isinstance(child, ast.Import):
                for alias in child.names:
                    internal = alias.name.split(".")[0] == PACKAGE
                    target = known(alias.name) if internal else alias.name
                    found.append(Import(child.lineno, scope, target, internal, None))
            elif isinstance(child, ast.ImportFrom):
                module = resolve(child, current, is_package)
                internal = module.split(".")[0] == PACKAGE
                for alias in child.names:
                    full = f"{module}.{alias.name}"
                    target = known(full if full in modules else module) if internal else module
                    found.append(Import(child.lineno, scope, target, internal, alias.name))
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                visit(child, [*stack, child.name], True)
            elif isinstance(child, ast.ClassDef):
                visit(child, [*stack, child.name], in_function)
            else:
                visit(child, stack, in_function)

    visit(tree, [], False)
    return found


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


@dataclass(frozen=True)
class Violation:
    """One broken rule: ``key`` (``file: what``, the baseline's line) and where it is."""

    kind: str  # a key of RULES
    file: str  # relative to SRC, as in the baseline
    line: int
    what: str

    @property
    def key(self) -> str:
        """The baseline's line: ``file: what`` (no line number, so that edits elsewhere keep it)."""
        return f"{self.file}: {self.what}"

    def message(self, root: Path) -> str:
        """The printed line: ``file:line: what; the rule``."""
        return f"{root / self.file}:{self.line}: {self.what}; {RULES[self.kind]}"


def _lazy_allowed(module: str) -> bool:
    return any(module == name or module.startswith(name + ".") for name in LAZY)


def contract_violations(
    found: dict[str, list[Import]],
    files: dict[str, str],
    packages: set[str],
    table: dict[str, tuple[int, str]],
) -> list[Violation]:
    """Rules 2-4 (upward, function-local, private) for every module of ``found``."""
    out: list[Violation] = []
    for current, imports in sorted(found.items()):
        out += _module_violations(current, imports, files[current], set(found), packages, table)
    return out


def _module_violations(
    current: str,
    imports: list[Import],
    file: str,
    modules: set[str],
    packages: set[str],
    table: dict[str, tuple[int, str]],
) -> list[Violation]:
    """Rules 2-4 for one module (one violation per statement, rule and target)."""
    mine = layer_of(current, table)
    own_package = current if current in packages else current.rpartition(".")[0]
    out: dict[tuple[str, int, str], Violation] = {}

    def add(kind: str, imp: Import, what: str) -> None:
        where = f", in {imp.scope}()" if imp.scope else ""
        out.setdefault((kind, imp.line, what), Violation(kind, file, imp.line, what + where))

    for imp in imports:
        if imp.internal and imp.target == current:
            continue
        if not imp.internal:
            if imp.scope and imp.target != "__future__" and not _lazy_allowed(imp.target):
                add("lazy", imp, f"function-local import of {imp.target}")
            continue
        theirs = layer_of(imp.target, table)
        if mine and theirs and theirs[0] > mine[0]:
            add("upward", imp, f"upward import of {imp.target} ({theirs[1]}) from {mine[1]}")
        if imp.scope:
            add("local", imp, f"function-local import of {imp.target}")
        name = imp.name or ""
        if name.startswith("_") and not name.startswith("__") and f"{imp.target}.{name}" not in modules:
            package = imp.target if imp.target in packages else imp.target.rpartition(".")[0]
            if package != own_package:
                add("private", imp, f"private name {name} from {imp.target} (package {package})")
    return list(out.values())


def _private_path(dotted: str) -> bool:
    """``seamag.x._y`` (a private module or name below seamag); ``seamag.__version__`` is not."""
    parts = dotted.split(".")
    return parts[0] == PACKAGE and any(p.startswith("_") and not p.startswith("__") for p in parts[1:])


def _dotted(node: ast.AST) -> str | None:
    """``seamag.a._b`` for an attribute chain on a name, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    return ".".join([node.id, *reversed(parts)]) if isinstance(node, ast.Name) else None


def test_file_violations(path: Path, file: str) -> list[Violation]:
    """Rule 5 for one test file: each private seamag module or name it imports, reaches or patches."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: dict[tuple[int, str], Violation] = {}

    def add(node: ast.AST, what: str) -> None:
        out.setdefault((node.lineno, what), Violation("test", file, node.lineno, what))

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if _private_path(alias.name):
                    add(node, f"imports {alias.name}")
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == PACKAGE:
            for alias in node.names:
                if _private_path(f"{node.module}.{alias.name}"):
                    add(node, f"imports {alias.name} from {node.module}")
        elif isinstance(node, ast.Attribute):
            dotted = _dotted(node)
            if dotted and _private_path(dotted) and not _private_path(dotted.rpartition(".")[0]):
                add(node, f"reaches {dotted}")
        elif isinstance(node, ast.Call) and node.args:
            name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
            first = node.args[0]
            if name in {"setattr", "delattr", "patch"} and isinstance(first, ast.Constant):
                if isinstance(first.value, str) and _private_path(first.value):
                    add(node, f"patches {first.value!r}")
    return list(out.values())


def test_violations(tests: Path, root: Path) -> list[Violation]:
    """Rule 5 for every ``*.py`` under ``tests`` outside its ``support`` folder (files relative to ``root``)."""
    out: list[Violation] = []
    for path in sorted(tests.rglob("*.py")):
        if SUPPORT in path.relative_to(tests).parts[:-1]:
            continue
        out += test_file_violations(path, path.relative_to(root).as_posix())
    return out


def compare(violations: list[Violation], known: Counter[str], root: Path, baseline: Path | None) -> list[str]:
    """The problems: each violation beyond ``known``, and each line of ``known`` that no longer occurs."""
    problems = []
    left = Counter(known)
    for v in sorted(violations, key=lambda v: (v.file, v.line, v.what)):
        if left[v.key] > 0:
            left[v.key] -= 1
        else:
            problems.append(v.message(root) + " (new: not in the baseline)")
    current = Counter(v.key for v in violations)
    for key, count in sorted((known - current).items()):
        problems.append(f"{baseline}: {key!r} no longer occurs ({count}x): remove it (--write-baseline)")
    return problems


def read_baseline(path: Path | None) -> Counter[str]:
    """The baseline's lines (``#`` comments and blank lines skipped), counted."""
    if path is None or not path.exists():
        return Counter()
    lines = path.read_text(encoding="utf-8").splitlines()
    return Counter(line.strip() for line in lines if line.strip() and not line.startswith("#"))


def write_baseline(path: Path, violations: list[Violation]) -> None:
    """Write the violations' keys, sorted, under a two-line header."""
    header = (
        "# Known violations of the import contract (tools/check_imports.py), one a line, sorted.\n"
        "# The list may only shrink: fix one, then run `python tools/check_imports.py --write-baseline`.\n"
    )
    path.write_text(header + "".join(f"{key}\n" for key in sorted(v.key for v in violations)), encoding="utf-8")


def _option(args: list[str], flag: str) -> Path | None:
    if flag not in args:
        return None
    at = args.index(flag)
    if at + 1 >= len(args):
        raise SystemExit(f"check_imports: {flag} needs a path")
    value = Path(args.pop(at + 1))
    args.pop(at)
    return value


def _parse_args(argv: list[str]) -> tuple[Path, Path | None, bool, Path | None, Path | None]:
    """``(src, baseline, write, tests, tests' baseline)``."""
    args = list(argv)
    write = "--write-baseline" in args
    if write:
        args.remove("--write-baseline")
    baseline = _option(args, "--baseline")
    tests = _option(args, "--tests")
    tests_baseline = None
    root = Path(args[0]) if args else Path("src")
    if root.resolve() == BASELINE.parent.parent / "src":
        baseline = baseline or BASELINE
        if tests is None:
            tests, tests_baseline = BASELINE.parent.parent / "tests", TESTS_BASELINE
    return root, baseline, write, tests, tests_baseline


def main(argv: list[str]) -> int:
    """Check SRC (``argv``, see the module's usage); print the problems; 1 when there are any."""
    root, baseline_path, write, tests, tests_baseline = _parse_args(argv)
    paths = sorted((root / PACKAGE).rglob("*.py"))
    names = {module_name(p, root): p for p in paths}
    modules = set(names)
    packages = {name for name, p in names.items() if p.name == "__init__.py"}
    files = {name: p.relative_to(root).as_posix() for name, p in names.items()}
    table = parse_layers()
    found = {name: imports_in(path, name, modules) for name, path in names.items()}
    graph: dict[str, dict[str, int]] = {}
    eager: set[tuple[str, str]] = set()
    for name, imports in found.items():
        graph[name] = {}
        for imp in imports:
            if imp.internal and imp.target != name:
                graph[name].setdefault(imp.target, imp.line)
                if not imp.scope:
                    eager.add((name, imp.target))

    problems = []
    for cycle in find_cycles(graph):
        steps = [f"{a} ({files[a]}:{graph[a][b]})" for a, b in zip(cycle, cycle[1:])]
        problems.append("import cycle: " + " -> ".join(steps) + f" -> {cycle[-1]}")
    for name in sorted(modules):
        if layer_of(name, table) is None:
            problems.append(
                f"{root / files[name]}:1: {name} is in no layer; add it to LAYERS in tools/check_imports.py"
            )
    for name, targets in sorted(graph.items()):
        if name.startswith(f"{PACKAGE}.cli") or name == f"{PACKAGE}.__main__":  # the entry points
            continue
        for target, line in sorted(targets.items()):
            if target == f"{PACKAGE}.cli" or target.startswith(f"{PACKAGE}.cli."):
                problems.append(
                    f"{root / files[name]}:{line}: imports {target}; layering: the library never imports the CLI"
                )
        for imp in found[name]:
            if not imp.internal and imp.target.split(".")[0] == "click":
                problems.append(f"{root / files[name]}:{imp.line}: imports click; layering: only seamag.cli may")

    violations = contract_violations(found, files, packages, table)
    in_tests = test_violations(tests, tests.parent) if tests is not None else []
    if write:
        target = baseline_path or BASELINE
        write_baseline(target, violations)
        print(f"wrote {len(violations)} violation(s) to {target}")
        if tests_baseline is not None:
            write_baseline(tests_baseline, in_tests)
            print(f"wrote {len(in_tests)} test violation(s) to {tests_baseline}")
    known = read_baseline(baseline_path)
    problems += compare(violations, known, root, baseline_path)
    known_in_tests = read_baseline(tests_baseline)
    if tests is not None:
        problems += compare(in_tests, known_in_tests, tests.parent, tests_baseline)

    for problem in problems:
        print(problem)
    edges = sum(map(len, graph.values()))
    lazy_only = edges - len(eager)
    kinds = Counter(v.kind for v in violations)
    print(
        f"import graph: {len(modules)} modules, {edges} internal import edges, {lazy_only} of them "
        f"({100 * lazy_only / max(edges, 1):.0f} %) only inside functions"
    )
    print(
        "contract: "
        + ", ".join(f"{kinds[k]} {k}" for k in RULES if k != "test")
        + f" ({len(violations)} violation(s), {sum(known.values())} in the baseline)"
    )
    if tests is not None:
        print(
            f"tests: {len(in_tests)} private reach(es) outside tests/support/internals.py "
            f"({sum(known_in_tests.values())} in the baseline)"
        )
    if problems:
        print(f"{len(problems)} problem(s) in the import graph")
        return 1
    print("the import contract holds (no cycle, no violation outside the baseline)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
