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
    # ... and starting Ray stays apart from the library it starts.
    api.write_text((PKG / "api.py").read_text())
    raystart = tmp_path / "terl_ray" / "raystart.py"
    raystart.write_text(raystart.read_text() + "\n\ndef _lib():\n    from terl_ray.core import config  # noqa: F401\n")
    out = _lint_imports(tmp_path, tmp_path / "pyproject.toml")
    assert out.returncode != 0 and "terl_ray.raystart -> terl_ray.core.config" in out.stdout, out.stdout
    text = " ".join(out.stdout.split())
    assert text.count("BROKEN") == 1 and "raystart imports only ray and the standard library BROKEN" in text, out.stdout


# --------------------------------------------------------------------- the TD3 learner's privates
# Outside core/td3.py nothing reads a private attribute of a TD3 learner: the learners built
# on it (CEM-RL's gradient phase, the authors' actor of ERL / PDERL) use its public surface.
TD3 = PKG / "core" / "td3.py"
LEARNER_NAMES = {"learner", "lrn", "td3", "rl", "agent"}  # names a learner goes by in the package


def _is_dunder(name: str) -> bool:
    return name.startswith("__") and name.endswith("__")


def _td3_privates() -> set[str]:
    """TD3Learner's private names: its ``_`` methods and every ``self._x`` it assigns."""
    tree = ast.parse(TD3.read_text())
    (cls,) = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "TD3Learner"]
    names = {f.name for f in cls.body if isinstance(f, ast.FunctionDef) and f.name.startswith("_")}
    for node in ast.walk(cls):
        if (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
                and isinstance(node.value, ast.Name) and node.value.id == "self" and node.attr.startswith("_")):
            names.add(node.attr)
    return {n for n in names if not _is_dunder(n)}


def _learnerish(node: ast.expr) -> bool:
    """``learner``, ``lrn``, ... or ``<anything>.learner``: an expression that holds a learner."""
    if isinstance(node, ast.Name):
        return node.id in LEARNER_NAMES
    return isinstance(node, ast.Attribute) and node.attr in LEARNER_NAMES


def _private_learner_reads(source: str, privates: set[str]) -> list[str]:
    """Where ``source`` touches a TD3 learner's private attribute: ``learner._x`` (or
    ``lrn._x``, ``self.learner._x``, ``getattr(learner, "_x")``) for any private ``_x``; in a
    subclass of TD3Learner, ``self._x`` or a method ``def _x`` for a private of TD3Learner's."""
    out: list[str] = []
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not _is_dunder(node.attr) \
                and _learnerish(node.value):
            out.append(f"line {node.lineno}: {ast.unparse(node)}")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
              and node.func.id in ("getattr", "setattr", "hasattr", "delattr") and len(node.args) >= 2
              and _learnerish(node.args[0]) and isinstance(node.args[1], ast.Constant)
              and str(node.args[1].value).startswith("_")):
            out.append(f"line {node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, ast.ClassDef) and any(
                (isinstance(b, ast.Name) and b.id == "TD3Learner") or (isinstance(b, ast.Attribute) and b.attr == "TD3Learner")
                for b in node.bases):
            for sub in ast.walk(node):
                if (isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Name) and sub.value.id == "self"
                        and sub.attr in privates):
                    out.append(f"line {sub.lineno}: {ast.unparse(sub)} (TD3Learner's private, in {node.name})")
                elif isinstance(sub, ast.FunctionDef) and sub.name in privates:
                    out.append(f"line {sub.lineno}: def {sub.name} overrides TD3Learner's private (in {node.name})")
    return out


def test_nothing_outside_td3_reads_a_td3_learners_private_attribute():
    privates = _td3_privates()
    assert {"_a", "_ct", "_critic_adam", "_refresh", "_bind", "_step", "_scale"} <= privates  # the scan sees them
    found = {}
    for path in sorted(PKG.rglob("*.py")):
        if path == TD3:
            continue
        hits = _private_learner_reads(path.read_text(), privates)
        if hits:
            found[str(path.relative_to(ROOT))] = hits
    assert not found, ("private attributes of a TD3 learner read outside core/td3.py (use its public surface: "
                       f"actor_layers, critic_adam_step, refresh_shadows, rebind, update_step, ...): {found}")


def test_the_private_scan_sees_each_kind_of_violation():
    """Each way of reaching into a TD3 learner is reported, and the public surface is not."""
    privates = _td3_privates()
    planted = {
        "learner._a": "def f(learner):\n    return learner._a\n",
        "lrn._refresh": "def f(lrn):\n    lrn._refresh('actor')\n",
        "self.learner._bind": "class I:\n    def f(self):\n        self.learner._bind()\n",
        "getattr": "def f(learner):\n    return getattr(learner, '_critic_adam')\n",
        "subclass self._scale": ("from terl_ray.core.td3 import TD3Learner\nclass L(TD3Learner):\n"
                                 "    def f(self):\n        return self._scale\n"),
        "subclass def _step": ("from terl_ray.core import td3\nclass L(td3.TD3Learner):\n"
                               "    def _step(self, *a):\n        return None\n"),
    }
    for what, src in planted.items():
        assert _private_learner_reads(src, privates), what
    clean = ("from terl_ray.core.td3 import TD3Learner\nclass L(TD3Learner):\n"
             "    def __init__(self):\n        super().__init__()\n        self._mine = 1\n"
             "    def update_step(self, *a):\n        return self.action_scale, self.critic_layers, self._mine\n"
             "def f(learner):\n    learner.rebind()\n    learner.refresh_shadows('actor')\n    return learner.actor_layers\n")
    assert _private_learner_reads(clean, privates) == []
