"""The package tree's layering (docs/architecture.md): the methods, the shared machinery
and the analysis never import Ray, and no module imports one that imports it back."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "terl_ray"
RAY_FREE = ("algorithms", "core", "analysis")


def _imports(path: Path) -> set[str]:
    """Every module an absolute import in ``path`` names (at any depth of the file)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import (the package imports absolutely)"
            names.add(node.module or "")
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def _module(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_methods_core_and_analysis_never_import_ray():
    for sub in RAY_FREE:
        for path in sorted((PKG / sub).glob("*.py")):
            bad = {n for n in _imports(path) if n == "ray" or n.startswith("ray.")}
            assert not bad, f"{path.relative_to(PKG.parent)} imports {sorted(bad)}"
    # ... and importing them all does not load Ray indirectly.
    mods = [_module(p) for sub in RAY_FREE for p in sorted((PKG / sub).glob("*.py"))]
    code = "import sys\n" + "".join(f"import {m}\n" for m in mods) + "print('ray' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stdout


def test_no_import_cycle_between_modules():
    """Module-level graph of the package's own imports has no cycle (e.g. the old
    tune <-> baselines.rllib circle): imports run entry points -> service -> core."""
    modules = {_module(p): p for p in PKG.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for mod, path in modules.items():
        graph[mod] = {n for n in _imports(path) if n in modules and n != mod and not modules[n].name == "__init__.py"}
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
            if n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
