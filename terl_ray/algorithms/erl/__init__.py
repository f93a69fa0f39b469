"""ERL (Khadka & Tumer, 2018), TD3 variant: :class:`~.method.ERL`, one generation as plain
Python. Its operators (SSNE's selection, crossover, mutation and epoch) are the ERL family's
shared ones, :mod:`terl_ray.algorithms.operators`; its learner is core's TD3 (or the
authors' actor, ``erl.actor: authors``, :mod:`terl_ray.algorithms.erl.actor`); its config
section is ``erl`` (``ERLConfig``, ``erl_settings``).
"""

from typing import Any

# Imported on first use: ``erl.config`` is read by ``terl_ray.algorithms.config`` without
# loading the method (whose module reads ``RunConfig`` back from there).
_LAZY = {"ERL": "method"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ERL"]
