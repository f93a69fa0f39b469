"""The package tree's layering (docs/architecture.md).

The import contracts in pyproject.toml (``[tool.importlinter]``: the layers, "core knows
no method", "no library module imports a CLI module", "no Ray below the Ray edge") hold,
checked by import-linter over every import, those inside functions included; a back-import
planted in a copy of the package breaks them (so the check is not vacuous); and importing
the Ray-free packages does not load Ray at run time either."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "terl_ray"
ROOT = PKG.parent
RAY_FREE = ("algorithms", "core", "loops", "analysis")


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
        for path in sorted((PKG / sub).rglob("*.py")):
            bad = {n for n in _imports(path) if n == "ray" or n.startswith("ray.")}
            assert not bad, f"{path.relative_to(PKG.parent)} imports {sorted(bad)}"
    # ... and importing them all does not load Ray indirectly.
    mods = [_module(p) for sub in RAY_FREE for p in sorted((PKG / sub).rglob("*.py"))]
    code = "import sys\n" + "".join(f"import {m}\n" for m in mods) + "print('ray' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stdout


def _lint_imports(root: Path, config: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on the ``terl_ray`` found under ``root`` (nothing cached)."""
    code = ("import sys; from importlinter.cli import lint_imports; "
            f"sys.exit(lint_imports(config_filename={str(config)!r}, no_cache=True, no_logo=True))")
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True)


def test_import_contracts_hold():
    out = _lint_imports(ROOT, ROOT / "pyproject.toml")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 broken" in out.stdout and "BROKEN" not in out.stdout, out.stdout


def test_a_back_import_breaks_the_contracts(tmp_path):
    """A copy of the package with one import that runs back up, core -> algorithms, inside
    a function (lazy imports count): the layers and "core knows no method" both break,
    and the report names the line."""
    shutil.copytree(PKG, tmp_path / "terl_ray", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    buffer = tmp_path / "terl_ray" / "core" / "buffer.py"
    buffer.write_text(buffer.read_text() + "\n\ndef _back():\n    from terl_ray.algorithms import terl  # noqa: F401\n")
    out = _lint_imports(tmp_path, tmp_path / "pyproject.toml")
    assert out.returncode != 0, out.stdout
    assert "terl_ray.core.buffer -> terl_ray.algorithms" in out.stdout, out.stdout
    broken = [line for line in out.stdout.splitlines() if line.rstrip().endswith("BROKEN")]
    assert len(broken) == 2, out.stdout  # the layers and "core imports no method"
    # ... and a library module that imports a CLI module breaks its own contract.
    buffer.write_text((PKG / "core" / "buffer.py").read_text())
    api = tmp_path / "terl_ray" / "api.py"
    api.write_text(api.read_text() + "\n\ndef _cli():\n    from terl_ray.run import main  # noqa: F401\n")
    out = _lint_imports(tmp_path, tmp_path / "pyproject.toml")
    assert out.returncode != 0 and "terl_ray.api -> terl_ray.run" in out.stdout, out.stdout
    assert "no library module imports a CLI module BROKEN" in " ".join(out.stdout.split()), out.stdout
