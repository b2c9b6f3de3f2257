"""The import rules of the package, checked from the source (``ast``), never by importing it.

Layers, lowest first (``docs/architecture.md``): ``steer_sil.plant`` (physics:
the standard library, numpy and scipy), ``steer_sil.ecu`` (control software: the
same, plus tomli for the calibrations on Python 3.10), ``steer_sil.harness``
(everything that touches the bus, time, files and the user) and the package root
(``steer_sil``, ``steer_sil.extend``: the public surface). A module imports only from
its own layer or below. ``steer_sil.dbc`` holds data and its loader and imports no
layer above the plant.

Imports are read from every module of a tree (symbolic links followed, as the
src layout uses them): at module level, inside ``if TYPE_CHECKING:`` and inside
functions. The layer rule holds for all of them; the cycle rule looks at the
imports that run when the module is imported (module level, not type checking).
An import inside a function is allowed only for the optional heavy dependencies
in :data:`LAZY_OK`, each with a comment on its line or the line above.
"""

from __future__ import annotations

import ast
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

PACKAGE = "steer_sil"

LAYER: dict[str, int] = {"plant": 0, "dbc": 0, "ecu": 1, "harness": 2}
"""Layer of each subpackage; the package root and its own modules are above them all."""

ROOT_LAYER = 3

THIRD_PARTY: dict[str, frozenset[str]] = {
    "plant": frozenset({"numpy", "scipy"}),
    "dbc": frozenset(),
    "ecu": frozenset({"numpy", "scipy", "tomli"}),
}
"""Outside the standard library, what a layer may import (the harness: anything)."""

LAZY_OK = frozenset({"matplotlib", "dask", "distributed", "hypothesis", "pyarrow"})
"""Optional heavy dependencies that may be imported inside a function (with a comment)."""


@dataclass(frozen=True)
class Import:
    """One import statement's target module, where it is and how it runs."""

    source: str  # the importing module, dotted
    target: str  # the imported module, dotted (``from a import b``: ``a.b`` when that is a module)
    path: Path
    line: int
    in_function: bool
    type_checking: bool
    commented: bool  # a comment on its line or the line above


def modules(root: Path) -> dict[str, Path]:
    """Every module of the package under ``root`` (the folder holding ``steer_sil/``)."""
    found: dict[str, Path] = {}
    base = root / PACKAGE
    for dirpath, _dirs, files in os.walk(base, followlinks=True):
        rel = Path(dirpath).relative_to(root)
        for f in files:
            if not f.endswith(".py"):
                continue
            parts = list(rel.parts) + ([] if f == "__init__.py" else [f[:-3]])
            found[".".join(parts)] = Path(dirpath) / f
    return found


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYER else ""


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports(module: str, path: Path, known: dict[str, Path]) -> Iterator[Import]:
    """The imports of one module."""
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    tree = ast.parse(text, str(path))
    is_pkg = path.name == "__init__.py"
    package = module if is_pkg else module.rpartition(".")[0]

    def commented(line: int) -> bool:
        here = lines[line - 1]
        above = lines[line - 2].strip() if line >= 2 else ""
        return "#" in here or above.startswith("#")

    def walk(node: ast.AST, in_function: bool, type_checking: bool) -> Iterator[Import]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                yield from walk(child, True, type_checking)
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for n in child.body:
                    yield from walk(ast.Module(body=[n], type_ignores=[]), in_function, True)
                for n in child.orelse:
                    yield from walk(ast.Module(body=[n], type_ignores=[]), in_function,
                                    type_checking)
            elif isinstance(child, ast.Import):
                for a in child.names:
                    yield Import(module, a.name, path, child.lineno, in_function, type_checking,
                                 commented(child.lineno))
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")
                    base = base[: len(base) - (child.level - 1)]
                    target = ".".join(base + ([child.module] if child.module else []))
                else:
                    target = child.module or ""
                if target == "__future__":
                    continue
                subs = [f"{target}.{a.name}" for a in child.names
                        if f"{target}.{a.name}" in known]
                for t in subs or [target]:
                    yield Import(module, t, path, child.lineno, in_function, type_checking,
                                 commented(child.lineno))
            else:
                yield from walk(child, in_function, type_checking)

    yield from walk(tree, False, False)


def all_imports(root: Path) -> list[Import]:
    known = modules(root)
    return [i for m, p in sorted(known.items()) for i in imports(m, p, known)]


def layer_violations(found: list[Import]) -> list[str]:
    """Every import against the layer order, as ``path:line: source -> target (why)``."""
    bad: list[str] = []
    stdlib = sys.stdlib_module_names
    for i in found:
        src = _layer(i.source)
        src_level = LAYER[src] if src else ROOT_LAYER
        top = i.target.split(".")[0]
        where = f"{i.path}:{i.line}: {i.source} -> {i.target}"
        if top == PACKAGE:
            dst = _layer(i.target)
            dst_level = LAYER[dst] if dst else ROOT_LAYER
            if dst_level > src_level or (src and dst and dst != src and dst_level == src_level):
                bad.append(f"{where} (imports upward or sideways)")
        elif top not in stdlib and src in THIRD_PARTY and top not in THIRD_PARTY[src]:
            bad.append(f"{where} ({src} may import only the standard library and "
                       f"{', '.join(sorted(THIRD_PARTY[src])) or 'nothing else'})")
    return bad


def lazy_violations(found: list[Import]) -> list[str]:
    """Imports inside functions other than a commented optional heavy dependency."""
    return [f"{i.path}:{i.line}: {i.source} imports {i.target} inside a function"
            + ("" if i.target.split(".")[0] in LAZY_OK else " (not an optional heavy dependency)")
            + ("" if i.commented else " without a comment")
            for i in found
            if i.in_function and not (i.target.split(".")[0] in LAZY_OK and i.commented)]


def cycles(found: list[Import]) -> list[list[str]]:
    """The module-level import cycles inside the package (strongly connected components)."""
    graph: dict[str, set[str]] = {}
    for i in found:
        graph.setdefault(i.source, set())
        if not i.in_function and not i.type_checking and i.target.split(".")[0] == PACKAGE:
            graph[i.source].add(i.target)
    # Tarjan's algorithm, iterative
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph.get(start, ()))))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on.add(start)
        while work:
            node, it = work[-1]
            for nxt in it:
                if nxt not in graph:
                    continue
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                    break
                if nxt in on:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        m = stack.pop()
                        on.discard(m)
                        comp.append(m)
                        if m == node:
                            break
                    if len(comp) > 1 or node in graph[node]:
                        out.append(sorted(comp))
    return out
