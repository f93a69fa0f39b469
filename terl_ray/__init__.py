"""TERL (Two-stage Evolutionary RL) as a Ray population service.

``terl_ray.train(...)`` runs one run and returns its result; ``terl_ray.load_policy(run_dir)``
gives a run's trained policy as a callable ``obs -> action``. Both are imported on first
use, so ``import terl_ray`` stays cheap (no Ray, no torch).
"""

from __future__ import annotations

from typing import Any

__all__ = ["Policy", "TrainResult", "load_policy", "train"]

_LAZY = {"train": "api", "TrainResult": "api", "load_policy": "algorithms.policies", "Policy": "core.policy"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value  # later look-ups skip this function
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
