"""Module attributes imported on first use (PEP 562), for the method packages: a package's
``config`` module is read by :mod:`terl_ray.algorithms.config` without loading the method,
whose module reads ``RunConfig`` back from there."""

from __future__ import annotations

import importlib
from typing import Any, Callable, Mapping


def lazy_getattr(package: str, names: Mapping[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``package`` that imports ``names[name]`` (a submodule)
    the first time ``name`` is asked for, and caches the attribute in the package."""

    def __getattr__(name: str) -> Any:
        if name in names:
            module = importlib.import_module(f".{names[name]}", package)
            value = getattr(module, name)
            setattr(importlib.import_module(package), name, value)
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
