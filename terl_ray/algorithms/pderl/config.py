"""PDERL's config section (``pderl``): the authors' settings, their per-task table and
the check."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from terl_ray.algorithms.erl.config import validate_actor
from terl_ray.core.config import fail, task_settings

if TYPE_CHECKING:  # pragma: no cover
    from terl_ray.algorithms.config import RunConfig


@dataclass(frozen=True)
class PDERLConfig:
    """PDERL (Bodnar, Day & Lio, AAAI 2020), TD3 variant (algo 'pderl'; ignored otherwise).

    Defaults are the authors' (``crisbodnar/pderl``): ``parameters.py`` class ``Parameters``
    for the population, the per-task values (:data:`PDERL_TASK_DEFAULTS`, its ``if
    cla.env == ...`` branches; every other task takes the ``else`` values), the
    probabilities, ``mutation_batch_size`` and the genetic memory ``individual_bs``;
    ``run_pderl.py``'s ``-mut_mag`` default for the mutation magnitude (the README runs
    ``-distil -proximal_mut``); ``core/mod_neuro_evo.py`` ``SSNE`` for the tournament size,
    the distillation's 12 epochs and batch of 128 and the sensitivity floor 0.01;
    ``core/ddpg.py`` ``GeneticAgent`` for the distillation's Adam rate.
    """

    pop_size: int = 10
    """EA actors k (parameters.py: pop_size = 10); the RL agent is one more individual."""
    elite_fraction: float | None = None
    """Fraction of k kept as elites, int(fraction * k) >= 1 (parameters.py: Reacher, Walker2d,
    Ant, Hopper 0.2; else 0.1). None = the task's value."""
    num_evals: int | None = None
    """Noise-free episodes per fitness evaluation (parameters.py: Hopper, Reacher 3;
    Walker2d 5; else 1). None = the task's value."""
    synch_period: int | None = None
    """The RL actor (with its genetic memory) replaces the worst member every this many
    generations (parameters.py rl_to_ea_synch_period: Hopper, Ant, Walker2d 1; else 10).
    None = the task's value."""
    tournament_size: int = 3
    """Entrants per selection tournament (mod_neuro_evo.py SSNE.epoch: tournament_size=3)."""
    crossover_prob: float = 0.0
    """Probability of distilling a selected member with another selected one (parameters.py:
    0.0). Only 0.0 is offered; the unselected slots always receive distillation children."""
    mutation_prob: float = 0.9
    """Probability that a member other than the new elites is proximally mutated (0.9)."""
    mutation_mag: float = 0.05
    """Std of the proximal mutation's Gaussian noise before its scaling (run_pderl.py
    -mut_mag, default 0.05)."""
    mutation_batch_size: int = 256
    """Recent states of the member on which the sensitivities are measured (parameters.py
    mutation_batch_size = 256)."""
    sensitivity_floor: float = 0.01
    """Sensitivities below this (but not 0, which counts as 1) count as this
    (mod_neuro_evo.py proximal_mutate: scaling[scaling < 0.01] = 0.01)."""
    genetic_memory: int = 8000
    """Transitions each member (and the RL agent) remembers, the latest ones (parameters.py
    individual_bs = 8000); a distillation child gets half of each parent's."""
    distil_epochs: int = 12
    """Passes over the child's memory in a distillation (distilation_crossover: 12)."""
    distil_batch_size: int = 128
    """States per imitation step, at most the memory's size (distilation_crossover: min(128, len))."""
    distil_lr: float = 1e-3
    """Adam rate of the child's imitation (ddpg.py GeneticAgent: Adam(lr=1e-3), fresh per child)."""
    rl_sigma: float = 0.1
    """Gaussian exploration noise of the RL agent's episode, fraction of max_action (TD3's;
    the authors' DDPG used OU noise)."""
    actor: str = "td3"
    """Architecture of every actor (members and the RL agent's): 'td3' (TD3's actor,
    td3.hidden_sizes ReLU, today's default) or 'authors' (their ddpg.py Actor: 128-128 tanh
    with their LayerNorm, ls = 128). The critic and the rest of the learner are TD3's."""


#: parameters.py ``Parameters``: the values that depend on the task (gymnasium id without
#: its version). Tasks not listed take ``PDERL_OTHER_TASKS``.
PDERL_TASK_DEFAULTS: dict[str, dict[str, Any]] = {
    "Hopper": {"elite_fraction": 0.2, "num_evals": 3, "synch_period": 1},
    "Ant": {"elite_fraction": 0.2, "num_evals": 1, "synch_period": 1},
    "Walker2d": {"elite_fraction": 0.2, "num_evals": 5, "synch_period": 1},
    "Reacher": {"elite_fraction": 0.2, "num_evals": 3, "synch_period": 10},
}
PDERL_OTHER_TASKS: dict[str, Any] = {"elite_fraction": 0.1, "num_evals": 1, "synch_period": 10}


def pderl_settings(cfg: "RunConfig") -> dict[str, Any]:
    """Every PDERL setting of a run, the per-task ones resolved (what the run uses)."""
    return task_settings(cfg.pderl, cfg.env, PDERL_TASK_DEFAULTS, PDERL_OTHER_TASKS)


def validate_pderl(p: PDERLConfig) -> None:
    if p.pop_size < 2:
        fail("pderl.pop_size", p.pop_size, "use at least 2 EA actors (authors: 10)")
    if p.elite_fraction is not None and not (0.0 < p.elite_fraction < 1.0 and int(p.elite_fraction * p.pop_size) < p.pop_size):
        fail("pderl.elite_fraction", p.elite_fraction, "use a fraction in (0, 1) that leaves a non-elite member, or null for the task's value")
    for name in ("num_evals", "synch_period"):
        v = getattr(p, name)
        if v is not None and v < 1:
            fail(f"pderl.{name}", v, "use a positive integer, or null for the task's value")
    if p.tournament_size < 1:
        fail("pderl.tournament_size", p.tournament_size, "use a positive tournament size (authors: 3)")
    if p.crossover_prob != 0.0:
        fail("pderl.crossover_prob", p.crossover_prob, "only 0.0 (the authors' value) is offered: selected members "
              "are not distilled among themselves")
    if not 0.0 <= p.mutation_prob <= 1.0:
        fail("pderl.mutation_prob", p.mutation_prob, "use a probability in [0, 1]")
    for name in ("mutation_mag", "sensitivity_floor", "distil_lr", "rl_sigma"):
        if not getattr(p, name) >= 0:
            fail(f"pderl.{name}", getattr(p, name), "use a non-negative number")
    for name in ("mutation_batch_size", "genetic_memory", "distil_epochs", "distil_batch_size"):
        if getattr(p, name) < 1:
            fail(f"pderl.{name}", getattr(p, name), "use a positive integer")
    if p.genetic_memory < 2:
        fail("pderl.genetic_memory", p.genetic_memory, "use at least 2 transitions (authors: 8000)")
    validate_actor("pderl", p.actor)



__all__ = ["PDERLConfig", "PDERL_OTHER_TASKS", "PDERL_TASK_DEFAULTS", "pderl_settings", "validate_pderl"]
