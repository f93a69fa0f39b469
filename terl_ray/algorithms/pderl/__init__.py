"""PDERL (Bodnar et al., 2020), TD3 variant: :class:`~.method.PDERL` (one generation),
:mod:`.plan` (the genetic memory and the epoch's plan, numpy), :mod:`.operators` (the
distillation crossover and the proximal mutation, torch; run on the members' workers).
Config section ``pderl``.
"""

from typing import Any

# Imported on first use: ``pderl.config`` is read by ``terl_ray.algorithms.config`` without
# loading the method (whose module reads ``RunConfig`` back from there).
_LAZY = {"PDERL": "method"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["PDERL"]
