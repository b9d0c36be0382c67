"""The design's import rules, read from the source: layers never import upwards, and no
module imports itself back through others (no cycle, at module level or inside functions).

Layers (DESIGN.md): the physics (``stewart``, folder ``stewart_model/``) imports nothing of
``stewart.control``, ``stewart.validation`` or ``stewart.hil``; ``stewart.control`` imports
only the physics; ``stewart.validation`` and ``stewart.hil`` import the physics and
``stewart.control``, never each other.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Folder -> the package it installs as (pyproject.toml's package-dir).
FOLDERS = {"stewart_model": "stewart", "control": "stewart.control",
           "validation": "stewart.validation", "hil": "stewart.hil"}
LAYERS = ("stewart.control", "stewart.validation", "stewart.hil")
#: What each layer may import of the project (besides itself and the physics).
ALLOWED = {"stewart": set(), "stewart.control": set(),
           "stewart.validation": {"stewart.control"},
           "stewart.hil": {"stewart.control"}}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([FOLDERS[parts[0]], *parts[1:]])


def _modules() -> dict[str, Path]:
    found = {}
    for folder in FOLDERS:
        for path in (REPO / folder).rglob("*.py"):
            if "firmware" not in path.parts:
                found[_module_name(path)] = path
    return found


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The project modules ``name`` imports anywhere in its source (functions included)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            assert node.level == 0, f"{name}: relative import (the project imports absolutely)"
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                if full in MODULES:
                    out.add(full)
                elif node.module in MODULES:
                    out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in MODULES)
    out.discard(name)
    return out


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(name: str) -> str:
    return next((layer for layer in LAYERS if name == layer or name.startswith(layer + ".")),
                "stewart")


def test_the_modules_are_found():
    assert {"stewart.params", "stewart.control.loop", "stewart.validation.validate",
            "stewart.hil.plant"} <= set(MODULES)


def test_no_layer_imports_upwards():
    bad = []
    for name, targets in GRAPH.items():
        layer = _layer(name)
        for target in targets:
            other = _layer(target)
            if other not in (layer, "stewart") and other not in ALLOWED[layer]:
                bad.append(f"{name} -> {target}")
    assert not bad, "\n".join(sorted(bad))


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(graph)))
    try:
        for v in sorted(graph):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


#: Cycles still being untangled; this list must end empty.
KNOWN_CYCLES: list[list[str]] = []


def test_no_import_cycle():
    cycles = [c for c in _cycles(GRAPH) if c not in KNOWN_CYCLES]
    assert not cycles, "\n".join(" <-> ".join(c) for c in cycles)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_every_module_has_a_docstring(module):
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    assert ast.get_docstring(tree), module
