"""ERL's config section (``erl``): the authors' settings, their per-task table, the
injection period, and the check. PDERL's section reuses :data:`ERL_ACTORS` and
:func:`validate_actor`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from terl_ray.core.config import fail, task_settings

if TYPE_CHECKING:  # pragma: no cover
    from terl_ray.algorithms.config import RunConfig

#: Actor architectures of ERL and PDERL (``erl.actor``, ``pderl.actor``).
ERL_ACTORS = ("td3", "authors")


@dataclass(frozen=True)
class ERLConfig:
    """ERL (Khadka & Tumer, NeurIPS 2018), TD3 variant (algo 'erl'; ignored otherwise).

    Defaults are the authors' (``ShawK91/Evolutionary-Reinforcement-Learning`` at commit
    ``6019399f``): ``run_erl.py`` class ``Parameters`` for the population, the per-task
    values and the probabilities; ``core/mod_neuro_evo.py`` ``SSNE.mutate_inplace`` for the
    mutation constants (hard-coded there) and ``SSNE.epoch`` for the tournament size. A
    field left at None takes the per-task value of :data:`ERL_TASK_DEFAULTS` (the authors'
    ``if env_tag == ...`` table; every other task takes their ``else`` branch).
    """

    pop_size: int = 10
    """EA actors k (run_erl.py: pop_size = 10); the RL agent is one more individual."""
    elite_fraction: float | None = None
    """Fraction of k kept as elites, int(fraction * k) >= 1 (run_erl.py: Hopper, Ant 0.3;
    Reacher, Walker2d 0.2; else 0.1). None = the task's value."""
    num_evals: int | None = None
    """Noise-free episodes per fitness evaluation, their mean is the fitness (run_erl.py:
    Hopper, Reacher 5; Walker2d 3; else 1). None = the task's value."""
    synch_period: int | None = None
    """The RL actor replaces the worst EA actor (once it trains) when the episode count is a
    multiple of this (run_erl.py synch_period: Hopper, Ant 1; else 10). The count grows by
    k * num_evals + 1 a generation, so the injection comes every synch_period /
    gcd(synch_period, k * num_evals + 1) generations (erl_injection_period; 10 for the
    authors' k = 10 and any num_evals of their table, 1 on Hopper and Ant); the run's
    ``algorithm`` record logs it. None = the task's value."""
    tournament_size: int = 3
    """Entrants per selection tournament (mod_neuro_evo.py SSNE.epoch: tournament_size=3)."""
    crossover_prob: float = 0.0
    """Probability of crossing each pair of selected members (run_erl.py: 0.0; the
    unselected slots are always filled by crossover)."""
    mutation_prob: float = 0.9
    """Probability that a non-elite member is mutated (run_erl.py: 0.9)."""
    mut_strength: float = 0.05
    """Std of a normal mutation, relative to the weight (mutate_inplace: mut_strength)."""
    mut_fraction: float = 0.1
    """Mutations per weight matrix: uniform in [0, ceil(fraction * size)) (num_mutation_frac)."""
    super_mut_strength: float = 10.0
    """Std of a super mutation, relative to the weight (super_mut_strength)."""
    super_mut_prob: float = 0.05
    """Probability that a mutation is a super mutation (super_mut_prob)."""
    reset_prob: float = 0.05
    """Probability that a mutation resets the weight to N(0, 1) (reset_prob - super_mut_prob)."""
    weight_clamp: float = 1_000_000.0
    """Mutated weights are clipped to [-clamp, clamp] (regularize_weight(w, 1000000))."""
    rl_sigma: float = 0.1
    """Gaussian exploration noise of the RL agent's episode, fraction of max_action (TD3's;
    the authors' DDPG used OU noise, theta 0.15, sigma 0.2, scale 0.3)."""
    actor: str = "td3"
    """Architecture of every actor (EA members and the RL agent's): 'td3' (TD3's actor,
    td3.hidden_sizes ReLU, today's default) or 'authors' (the authors' ddpg.py Actor:
    128-128 tanh with their LayerNorm, the one their operators were tuned on). The critic
    and the rest of the learner are TD3's either way."""


#: run_erl.py ``Parameters``: the values that depend on the task (by gymnasium id without
#: its version). Tasks not listed (the authors' ``else`` branches) take ``ERL_OTHER_TASKS``.
ERL_TASK_DEFAULTS: dict[str, dict[str, Any]] = {
    "Hopper": {"elite_fraction": 0.3, "num_evals": 5, "synch_period": 1},
    "Ant": {"elite_fraction": 0.3, "num_evals": 1, "synch_period": 1},
    "Reacher": {"elite_fraction": 0.2, "num_evals": 5, "synch_period": 10},
    "Walker2d": {"elite_fraction": 0.2, "num_evals": 3, "synch_period": 10},
}
ERL_OTHER_TASKS: dict[str, Any] = {"elite_fraction": 0.1, "num_evals": 1, "synch_period": 10}



def erl_settings(cfg: "RunConfig") -> dict[str, Any]:
    """Every ERL setting of a run, the per-task ones resolved (what the run uses)."""
    return task_settings(cfg.erl, cfg.env, ERL_TASK_DEFAULTS, ERL_OTHER_TASKS)


def erl_injection_period(pop_size: int, num_evals: int, synch_period: int) -> int:
    """Generations between two injections of ERL's RL actor: ``run_erl.py`` injects when
    ``num_games % synch_period == 0``, and ``num_games`` grows by ``k * num_evals + 1`` a
    generation (every EA episode and the RL agent's), so after generation g (from 1) it is
    ``g * m`` with ``m = k * num_evals + 1``, a multiple of ``synch_period`` exactly when g is
    a multiple of ``synch_period / gcd(synch_period, m)``. (Only once the RL agent trains.)"""
    m = int(pop_size) * int(num_evals) + 1
    return int(synch_period) // math.gcd(int(synch_period), m)


def validate_erl(e: ERLConfig) -> None:
    if e.pop_size < 2:
        fail("erl.pop_size", e.pop_size, "use at least 2 EA actors (authors: 10)")
    if e.elite_fraction is not None and not (0.0 < e.elite_fraction < 1.0 and int(e.elite_fraction * e.pop_size) < e.pop_size):
        fail("erl.elite_fraction", e.elite_fraction, "use a fraction in (0, 1) that leaves a non-elite member, or null for the task's value")
    for name in ("num_evals", "synch_period"):
        v = getattr(e, name)
        if v is not None and v < 1:
            fail(f"erl.{name}", v, "use a positive integer, or null for the task's value")
    if e.tournament_size < 1:
        fail("erl.tournament_size", e.tournament_size, "use a positive tournament size (authors: 3)")
    for name in ("crossover_prob", "mutation_prob", "super_mut_prob", "reset_prob", "mut_fraction"):
        v = getattr(e, name)
        if not 0.0 <= v <= 1.0:
            fail(f"erl.{name}", v, "use a probability in [0, 1]")
    if e.super_mut_prob + e.reset_prob > 1.0:
        fail("erl.reset_prob", e.reset_prob, "make super_mut_prob + reset_prob at most 1")
    for name in ("mut_strength", "super_mut_strength", "rl_sigma"):
        if getattr(e, name) < 0:
            fail(f"erl.{name}", getattr(e, name), "use a non-negative strength")
    if not e.weight_clamp > 0:
        fail("erl.weight_clamp", e.weight_clamp, "use a positive bound (authors: 1000000)")
    validate_actor("erl", e.actor)


def validate_actor(section: str, actor: str) -> None:
    if actor not in ERL_ACTORS:
        fail(f"{section}.actor", actor, "choose 'td3' (TD3's 256-256 ReLU actor, the default) or 'authors' "
              "(the authors' 128-128 tanh actor with LayerNorm)")



__all__ = ["ERLConfig", "ERL_ACTORS", "ERL_OTHER_TASKS", "ERL_TASK_DEFAULTS", "erl_injection_period", "erl_settings",
           "validate_actor", "validate_erl"]
