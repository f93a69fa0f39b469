"""TERL (Two-stage Evolutionary RL): Algorithm 1's two-stage controller and PSO
(:mod:`.controller`). Its loop is TERL's iteration loop,
:class:`terl_ray.loops.coordinator.Coordinator`; its learner is core's TD3
(:mod:`terl_ray.core.td3`); its config section is ``terl`` (``TERLConfig``, with ``pso``).
"""

from typing import Any

# Imported on first use: ``terl.config`` is read by ``terl_ray.algorithms.config`` without
# loading the method (whose module reads ``RunConfig`` back from there).
_LAZY = {"Outcome": "controller", "TwoStageController": "controller", "outcome_event": "controller", "pso_population": "controller", "pso_step": "controller"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Outcome", "TwoStageController", "outcome_event", "pso_population", "pso_step"]
