"""TERL (Two-stage Evolutionary RL): Algorithm 1's two-stage controller and PSO
(:mod:`.controller`). Its loop is TERL's iteration loop,
:class:`terl_ray.loops.coordinator.Coordinator`; its learner is core's TD3
(:mod:`terl_ray.core.td3`); its config section is ``terl`` (``TERLConfig``, with ``pso``).
"""

from terl_ray.algorithms.terl.controller import Outcome, TwoStageController, outcome_event, pso_population, pso_step

__all__ = ["Outcome", "TwoStageController", "outcome_event", "pso_population", "pso_step"]
