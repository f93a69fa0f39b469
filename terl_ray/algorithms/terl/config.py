"""TERL's config sections: the population and two-stage controller (``terl``) and PSO
(``pso``), with their checks. Defaults are the paper's (``TERL-SPEC.md``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from terl_ray.core.config import fail

#: terl.copy_rule: the two readings of the stage-2 copy into b (docs/algorithm.md).
COPY_RULES = ("population_best", "own_best")


@dataclass(frozen=True)
class PSOConfig:
    """Particle swarm update on flattened actor weights (paper: w = 0, c1 = c2 = 1)."""

    w: float = 0.0
    """Inertia weight applied to the previous velocity."""
    c1: float = 1.0
    """Cognitive coefficient (pBest is the particle itself, so this term is zero)."""
    c2: float = 1.0
    """Social coefficient: pull toward gBest, the best individual's actor."""
    interval_stage1: int = 10_000
    """Environment steps between PSO updates in the exploration stage."""
    interval_stage2: int = 1_000
    """Environment steps between PSO updates in the exploitation stage."""


@dataclass(frozen=True)
class TERLConfig:
    """Population and two-stage controller settings (Algorithm 1)."""

    pop_size: int = 5
    """Number of individuals n, each a full TD3 agent."""
    ratio: float = 0.25
    """Exploration ratio: stage 1 while t < ratio * total_steps. 1.0 = exploration only."""
    sigma: float = 0.1
    """Std of Gaussian exploration noise during evaluations, as a fraction of max_action."""
    test_every: int = 5_000
    """Total environment steps between tests of the best individual."""
    test_episodes: int = 5
    """Noise-free episodes per test; their mean is the reported return."""
    copy_rule: str = "population_best"
    """When a stage-2 episode of an individual i != b copies i's actor into b:
    'population_best' (Algorithm 1 line 17: i's new best beats max(B) = B[b]) or
    'own_best' (the exploitation-stage prose: the episode beats i's own previous best
    B[i]; then B[b] = max(B[b], B[i])). docs/algorithm.md has both readings."""


def validate_terl(p: PSOConfig, g: TERLConfig) -> None:
    """Check the ``pso`` and ``terl`` sections."""
    if p.w < 0 or not math.isfinite(p.w):
        fail("pso.w", p.w, "use a finite non-negative inertia weight (paper: 0)")
    for name in ("c1", "c2"):
        if getattr(p, name) < 0:
            fail(f"pso.{name}", getattr(p, name), "use a non-negative coefficient (paper: 1)")
    for name in ("interval_stage1", "interval_stage2"):
        if getattr(p, name) < 1:
            fail(f"pso.{name}", getattr(p, name), "use a positive step count")
    if g.pop_size < 1:
        fail("terl.pop_size", g.pop_size, "use a population of at least 1 (paper: 5)")
    if not (isinstance(g.ratio, (int, float)) and 0.0 <= g.ratio <= 1.0):
        fail("terl.ratio", g.ratio, "use a ratio in [0, 1] (1.0 = exploration only, 0.0 = exploitation only)")
    if g.copy_rule not in COPY_RULES:
        fail("terl.copy_rule", g.copy_rule, f"choose one of {', '.join(COPY_RULES)}")
    if g.sigma < 0:
        fail("terl.sigma", g.sigma, "use a non-negative noise fraction (paper: 0.1)")
    if g.test_every < 1:
        fail("terl.test_every", g.test_every, "use a positive step count (paper: 5000)")
    if g.test_episodes < 1:
        fail("terl.test_episodes", g.test_episodes, "run at least 1 test episode (paper: 5)")


__all__ = ["COPY_RULES", "PSOConfig", "TERLConfig", "validate_terl"]
