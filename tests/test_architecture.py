"""The layer map of docs/architecture.md, checked on the source.

* The import graph of mechcal's modules has no cycle, counting every import:
  at module level and inside functions (a cycle hidden behind a late import is
  still a cycle).
* ``mechcal.core`` imports only numpy, scipy, the standard library, itself
  and ``mechcal.errors``.
* The layers point one way: nothing below a layer imports from above it.
* No module is longer than 400 lines.

The graph is built from the source with :mod:`ast` (no module is imported).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "mechcal"

#: Layers from the bottom up; a module may import its own layer and those below.
LAYERS = [
    ("mechcal.errors", "mechcal._version", "mechcal._threads", "mechcal.hookspecs", "mechcal.testing"),
    ("mechcal.core",),
    ("mechcal.io",),
    ("mechcal.mechanisms", "mechcal.simulation"),
    ("mechcal.stages", "mechcal.objectives", "mechcal.optimizers"),
    ("mechcal.plugins",),
    ("mechcal.dataset", "mechcal.report", "mechcal.pipeline", "mechcal.plugin", "mechcal.results"),
    ("mechcal.api", "mechcal.study"),
    ("mechcal.cli", "mechcal"),
]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in ROOT.rglob("*.py")}


def _resolve(current: str, is_package: bool, node) -> list[str]:
    """The mechcal modules an import statement loads (submodules where ``from X import sub``)."""
    out = []
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "mechcal"]
    base_parts = current.split(".") if is_package else current.split(".")[:-1]
    if node.level:
        base_parts = base_parts[:len(base_parts) - (node.level - 1)]
        base = ".".join(base_parts + ([node.module] if node.module else []))
    else:
        base = node.module or ""
    if base.split(".")[0] != "mechcal":
        return []
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        out.append(sub if sub in MODULES else base)
    return out


def imports_of(name: str) -> dict[str, set]:
    """``{"module": set of imported mechcal modules, "external": set of top-level packages}``."""
    path = MODULES[name]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    internal, external = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                    and node.module.split(".")[0] != "mechcal":
                external.add(node.module.split(".")[0])
            if isinstance(node, ast.Import):
                external |= {a.name.split(".")[0] for a in node.names if a.name.split(".")[0] != "mechcal"}
            internal |= set(_resolve(name, path.name == "__init__.py", node))
    internal.discard(name)
    return {"module": internal, "external": external}


GRAPH = {name: imports_of(name) for name in MODULES}


def _cycles():
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in sorted(GRAPH):
        if root in index:
            continue
        work = [(root, iter(sorted(GRAPH[root]["module"])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in GRAPH:
                    continue
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(GRAPH[w]["module"]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def layer_of(name: str) -> int:
    best = None
    for k, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if name == p or name.startswith(p + "."):
                if best is None or len(p) > best[1]:
                    best = (k, len(p))
    assert best is not None, f"{name} is in no layer of docs/architecture.md"
    return best[0]


def test_no_import_cycles():
    cycles = _cycles()
    assert not cycles, "import cycles (module-level or inside functions): " + "; ".join(
        " -> ".join(c) for c in cycles)


def test_core_imports_only_numpy_scipy_and_errors():
    stdlib = set(sys.stdlib_module_names)
    for name, deps in GRAPH.items():
        if not name.startswith("mechcal.core"):
            continue
        bad = {m for m in deps["module"] if not (m.startswith("mechcal.core") or m == "mechcal.errors")}
        assert not bad, f"{name} imports {sorted(bad)}"
        foreign = {m for m in deps["external"] if m not in stdlib and m not in ("numpy", "scipy")}
        assert not foreign, f"{name} imports {sorted(foreign)}"


def test_layers_point_one_way():
    wrong = []
    for name, deps in GRAPH.items():
        for dep in deps["module"]:
            if layer_of(dep) > layer_of(name):
                wrong.append(f"{name} -> {dep}")
    assert not wrong, "imports from a higher layer: " + "; ".join(sorted(wrong))


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_size(name):
    n = len(MODULES[name].read_text(encoding="utf-8").splitlines())
    assert n <= 400, f"{name}: {n} lines (at most 400: split it along its seams)"
