"""PDERL's genetic memory and the plan of its epoch, as pure functions (numpy only).

Source (read, not copied): ``crisbodnar/pderl``, ``core/mod_neuro_evo.py`` ``SSNE.epoch``
with ``-distil`` (``sort_groups_by_fitness``, ``clone``), ``core/replay_memory.py``
``ReplayMemory`` (the genetic memory: ``add``, ``get_latest``, ``add_latest_from``,
``shuffle``). Ranking and tournaments are ERL's (:mod:`terl_ray.algorithms.operators`);
the two gradient-based operators that carry the plan out need torch and live in
:mod:`terl_ray.algorithms.pderl.operators`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from terl_ray.algorithms.operators import ssne_selection


def memory_add(memory: np.ndarray, rows: np.ndarray, capacity: int) -> np.ndarray:
    """``ReplayMemory.add`` of every row of ``rows`` in order, on a memory kept oldest first:
    the result holds the last ``capacity`` rows of ``memory`` followed by ``rows``.

    The authors' ``ReplayMemory`` is a ring (``position`` wraps); read oldest first, as its
    ``get_latest`` reads it, it is exactly this array.
    """
    rows = np.asarray(rows, np.float32)
    out = np.concatenate([memory, rows]) if len(memory) else rows
    return np.array(out[-capacity:], np.float32, copy=True) if len(out) > capacity else np.array(out, np.float32)


def memory_latest(memory: np.ndarray, n: int) -> np.ndarray:
    """``ReplayMemory.get_latest(n)``: the ``n`` most recent rows, oldest first (all of them
    when the memory holds fewer)."""
    return memory[len(memory) - min(int(n), len(memory)):]


def distillation_memory(first: np.ndarray, second: np.ndarray, capacity: int,
                        rng: np.random.Generator) -> np.ndarray:
    """``SSNE.distilation_crossover``'s new buffer: the latest ``capacity // 2`` rows of the
    first parent's memory, then the latest ``capacity // 2`` of the second's
    (``add_latest_from``), shuffled (``buffer.shuffle``: ``random.shuffle`` of the list, the
    ring position left where it was, so the shuffled order is the memory's new age order)."""
    half = int(capacity) // 2
    empty = np.zeros((0,) + first.shape[1:], np.float32)
    mem = memory_add(memory_add(empty, memory_latest(first, half), capacity), memory_latest(second, half), capacity)
    return mem[rng.permutation(len(mem))]


# --------------------------------------------------------------------------- PDERL: one epoch (the plan)


def fitness_groups(genomes: Sequence[int], fitness: Sequence[float]) -> list[tuple[int, int, float]]:
    """``SSNE.sort_groups_by_fitness``: every pair (genomes[i], genomes[j]), i < j, as
    (fitter, other, sum of their fitnesses) (``fitness[first] < fitness[second]`` puts the
    second first), sorted by the sum, highest first (a stable sort, as Python's)."""
    groups = []
    for i, first in enumerate(genomes):
        for second in genomes[i + 1:]:
            if fitness[first] < fitness[second]:
                groups.append((int(second), int(first), float(fitness[first] + fitness[second])))
            else:
                groups.append((int(first), int(second), float(fitness[first] + fitness[second])))
    return sorted(groups, key=lambda g: g[2], reverse=True)


@dataclass
class PDERLEpoch:
    """What :func:`pderl_epoch_plan` decided, in the order the code does it."""

    rank: list[int]
    elites: list[int]
    draws: list[list[int]]
    selected: list[int]
    unselected: list[int]
    new_elites: list[int]
    clones: list[list[int]]  # [master, replacee]: weights and genetic memory copied
    groups: list[list[float]]  # [first, second, sum]: sort_groups_by_fitness
    distillations: list[list[int]]  # [slot, better parent (imitated), other parent (the child's start)]
    mutated: list[int]
    op: list[str] = field(default_factory=list)
    parents: list[list[int]] = field(default_factory=list)


def pderl_epoch_plan(fitness: Sequence[float], rng: np.random.Generator, elite_fraction: float,
                     tournament_size: int = 3, mutation_prob: float = 0.9) -> PDERLEpoch:
    """``SSNE.epoch`` of ``crisbodnar/pderl`` (``core/mod_neuro_evo.py``) run with ``-distil``
    (``distil_type`` 'fitness') and ``-proximal_mut``, as indices: who is copied where, which
    slot receives which distillation child, who is mutated. The weights and memories are
    the caller's (:class:`~terl_ray.algorithms.pderl.PDERL`).

    1. rank, elites, tournaments and the shuffled unselected, as ERL's epoch
       (:func:`~terl_ray.algorithms.operators.ssne_selection`);
    2. each elite, best first, is copied (actor *and* genetic memory) into the next
       unselected slot, or the next selected one when none is left: the new elites;
    3. the pairs of ``new_elites + selected`` are sorted by their summed fitness
       (:func:`fitness_groups`); unselected slot i receives the distillation child of pair
       ``i mod len(pairs)``: the child starts from the less fit parent and imitates the
       parent the critic prefers (the fitter parent is passed first, as the code does);
    4. with ``crossover_prob`` 0 (the authors' value, the only one offered) no selected
       member is distilled;
    5. every slot but the new elites is proximally mutated with ``mutation_prob``.

    Fitnesses are looked up by slot, as in the code: a new elite's slot keeps the fitness of
    the member it replaced (``fitness_evals[slot]``), not the elite's.
    """
    n = len(fitness)
    sel = ssne_selection(fitness, rng, elite_fraction, tournament_size)
    rank, elites, offsprings, unselects = sel.rank, sel.elites, sel.selected, sel.unselected
    plan = PDERLEpoch(rank=list(rank), elites=list(elites), draws=sel.draws, selected=list(offsprings),
                      unselected=list(unselects), new_elites=[], clones=[], groups=[], distillations=[], mutated=[])
    op = ["kept"] * n
    parents = [[i] for i in range(n)]
    for e in elites:
        replacee = unselects.pop(0) if unselects else offsprings.pop(0)
        plan.new_elites.append(replacee)
        plan.clones.append([e, replacee])
        op[replacee], parents[replacee] = "elite", [e]
    groups = fitness_groups(plan.new_elites + offsprings, fitness)
    plan.groups = [[a, b, s] for a, b, s in groups]
    for i, slot in enumerate(unselects):
        first, second, _ = groups[i % len(groups)]
        if fitness[first] < fitness[second]:
            first, second = second, first
        plan.distillations.append([slot, first, second])
        op[slot], parents[slot] = "distillation", [first, second]
    for i in range(n):
        if i not in plan.new_elites and rng.random() < mutation_prob:
            plan.mutated.append(i)
    for i in range(n):
        if op[i] == "kept" and i in offsprings:
            op[i] = "selected"
    plan.op, plan.parents = op, parents
    return plan


def pderl_replace_index(fitness: Sequence[float], new_elite: int) -> int:
    """``Agent.train``'s injection slot: the worst member of the evaluation
    (``np.argmin``: the first of equal minima), or the next slot when that is where the
    best actor's copy went (``new_elitists[0]``)."""
    worst = int(np.argmin(np.asarray(fitness, np.float64)))
    return (worst + 1) % len(fitness) if worst == new_elite else worst


__all__ = ["PDERLEpoch", "distillation_memory", "fitness_groups", "memory_add", "memory_latest", "pderl_epoch_plan", "pderl_replace_index"]
