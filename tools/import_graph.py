"""The package's import graph: which module imports which, by reading the import statements.

Every ``import`` / ``from ... import`` counts, also those inside functions (a lazy import is
still a dependency). Run as a script to print the levels, any cycle or upward import, and
the wings' sizes (``wc -l``, split into code, docstrings, comments and blank lines) with the
depth of the graph inside each wing::

    python tools/import_graph.py
"""

from __future__ import annotations

import ast
import functools
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "supercav"

#: Wing of each top-level name; modules directly in supercav/ are the base.
WINGS = ("vehicle", "ilc", "report", "studies", "runner")
#: What each wing may import (besides itself and the base).
ALLOWED = {
    "base": set(),
    "ilc": set(),
    "report": set(),
    "vehicle": {"ilc"},
    "studies": {"vehicle", "ilc", "report"},
    "runner": {"vehicle", "ilc", "report", "studies"},
}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def wing(module: str) -> str:
    if module == "supercav.__main__":  # ``python -m supercav``: the runner's entry point
        return "runner"
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in WINGS else "base"


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _is_type_checking(node: ast.AST) -> bool:
    """``if TYPE_CHECKING:`` -- imports for annotations only, never run."""
    return isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"


def imports(known: dict[str, Path] | None = None) -> dict[str, set[str]]:
    """module -> the package modules it imports (``from a import b`` counts b if b is a module)."""
    known = known or modules()
    graph: dict[str, set[str]] = {}
    for name, path in known.items():
        tree = ast.parse(path.read_text(), str(path))
        found: set[str] = set()
        type_only = {id(n) for block in ast.walk(tree) if _is_type_checking(block)
                     for n in ast.walk(block)}
        for node in ast.walk(tree):
            if id(node) in type_only:
                continue
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(name, path.name == "__init__.py", node)
                # `from pkg import mod` depends on pkg.mod; `from pkg import name` on pkg itself
                targets = [f"{target}.{a.name}" if f"{target}.{a.name}" in known else target
                           for a in node.names]
            for t in targets:
                # the longest known prefix: `from supercav.ilc import lifted` -> supercav.ilc.lifted
                while t and t not in known:
                    t = t.rpartition(".")[0]
                if t and t != name and t.startswith("supercav"):
                    found.add(t)
        graph[name] = found
    return graph


def upward(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """Imports against the direction runner -> studies -> (vehicle -> ilc, report) -> base."""
    bad = []
    for a, targets in graph.items():
        for b in targets:
            wa, wb = wing(a), wing(b)
            if b == "supercav" or wa == wb or wb == "base":
                continue
            if wb not in ALLOWED[wa]:
                bad.append((a, b))
    return sorted(bad)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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

    sys.setrecursionlimit(10_000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def levels(graph: dict[str, set[str]]) -> dict[str, int]:
    """Level of each module: 1 for one that imports no package module, else 1 + the highest
    level it imports (the graph must be acyclic). Package ``__init__`` files that only
    describe their wing import nothing and do not add a level."""

    @functools.lru_cache(maxsize=None)
    def level(v: str) -> int:
        return 1 + max((level(w) for w in graph.get(v, ())), default=0)

    return {v: level(v) for v in graph}


#: The kinds of line :func:`line_kinds` counts.
KINDS = ("code", "docstring", "comment", "blank")


def line_kinds(path: Path) -> dict[str, int]:
    """Lines of one file by kind: ``docstring`` (module, class and function docstrings),
    ``comment`` (lines that hold only a comment), ``blank`` and ``code`` (the rest); they add
    up to ``wc -l``."""
    src = path.read_text()
    lines = src.splitlines()
    doc_lines: set[int] = set()
    for node in ast.walk(ast.parse(src, str(path))):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.body[0] if node.body else None
            if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)):
                doc_lines.update(range(first.lineno, first.end_lineno + 1))
    kinds = dict.fromkeys(KINDS, 0)
    for number, line in enumerate(lines, start=1):
        kind = ("docstring" if number in doc_lines else "blank" if not line.strip()
                else "comment" if line.strip().startswith("#") else "code")
        kinds[kind] += 1
    return kinds


def wing_line_kinds(known: dict[str, Path] | None = None) -> dict[str, dict[str, int]]:
    """:func:`line_kinds` summed over each wing (base modules under "base")."""
    known = known or modules()
    sums: dict[str, dict[str, int]] = {}
    for name, path in known.items():
        wing_sum = sums.setdefault(wing(name), dict.fromkeys(KINDS, 0))
        for kind, n in line_kinds(path).items():
            wing_sum[kind] += n
    return sums


def wing_levels(graph: dict[str, set[str]], name: str) -> int:
    """Depth of the import graph inside one wing (its own modules only, ``__init__`` aside)."""
    inner = {m: {t for t in targets if wing(t) == name and t != f"supercav.{name}"}
             for m, targets in graph.items() if wing(m) == name and m != f"supercav.{name}"}
    return max(levels(inner).values(), default=0)


def main() -> int:
    graph = imports()
    found_cycles = cycles(graph)
    print("cycles:", found_cycles or "none")
    print("upward imports:", upward(graph) or "none")
    if not found_cycles:
        lv = levels(graph)
        print("levels:", max(lv.values()))
        chain, v = [], max(lv, key=lambda m: (lv[m], m))
        while v:
            chain.append(v)
            v = max(graph[v], key=lambda m: (lv[m], m), default=None)
        print("longest chain:", " -> ".join(chain))
    kinds = wing_line_kinds()
    total = {k: sum(kinds[w][k] for w in kinds) for k in KINDS}
    print(f"{'':8s} {'lines':>6s} {'code':>6s} {'docs':>6s} {'comm':>6s} {'blank':>6s}  levels inside")
    for w in ("base", *WINGS):
        k = kinds.get(w, dict.fromkeys(KINDS, 0))
        depth = "?" if found_cycles else wing_levels(graph, w)
        print(f"{w:8s} {sum(k.values()):6d} {k['code']:6d} {k['docstring']:6d} "
              f"{k['comment']:6d} {k['blank']:6d}  {depth}")
    print(f"{'package':8s} {sum(total.values()):6d} {total['code']:6d} {total['docstring']:6d} "
          f"{total['comment']:6d} {total['blank']:6d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
