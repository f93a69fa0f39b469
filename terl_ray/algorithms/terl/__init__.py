"""TERL (Two-stage Evolutionary RL): Algorithm 1's two-stage controller and PSO
(:mod:`.controller`). Its loop is TERL's iteration loop,
:class:`terl_ray.loops.coordinator.Coordinator`; its learner is core's TD3
(:mod:`terl_ray.core.td3`); its config section is ``terl`` (``TERLConfig``, with ``pso``).
"""

from terl_ray.algorithms.lazy import lazy_getattr

# Imported on first use (terl_ray.algorithms.lazy): config.py is read without the method.
__getattr__ = lazy_getattr(__name__, {"Outcome": "controller", "TwoStageController": "controller", "outcome_event": "controller", "pso_population": "controller", "pso_step": "controller"})

__all__ = ["Outcome", "TwoStageController", "outcome_event", "pso_population", "pso_step"]
