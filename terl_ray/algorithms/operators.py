"""The ERL family's shared evolutionary operators as pure functions on flat weight vectors:
actor layouts, digests, ERL's ranking, selection, crossover, mutation and SSNE epoch (ERL's
own, and the epoch ERL-Re2 and PDERL's plan build on). Each method's own operators live in
its package: CEM-RL's sepCEM in :mod:`terl_ray.algorithms.cemrl.operators`, PDERL's genetic
memory and epoch plan in :mod:`terl_ray.algorithms.pderl.plan` (its torch operators in
:mod:`terl_ray.algorithms.pderl.operators`), ERL-Re2's head operators in
:mod:`terl_ray.algorithms.erl_re2.operators`.

No Ray, no torch: every function takes numpy arrays and a ``numpy.random.Generator`` and
returns new arrays (inputs are never written to), so each rule can be tested on its own
against a hand computation or a re-implementation of the authors' formula.

An actor is one flat float32 vector, the concatenation of its parameter tensors in
``torch.nn.Module.parameters()`` order (what ``TD3Learner.get_actor_flat`` returns). The
GA operators of ERL act per tensor (rows of weight matrices, elements of biases), so they
take the actor's *layout*: the shape of every tensor in that order
(:func:`actor_layout`). For an ``nn.Linear`` the weight is (out, in), so a "row" is the
incoming weights of one output unit, exactly as in the authors' per-layer code.

Sources (read, not copied):

- ERL: ``ShawK91/Evolutionary-Reinforcement-Learning`` at commit ``6019399f``,
  ``core/mod_neuro_evo.py`` class ``SSNE`` (``selection_tournament``, ``crossover_inplace``,
  ``mutate_inplace``, ``list_argsort``, ``epoch``).
- CEM-RL: ``apourchot/CEM-RL``, ``ES.py`` class ``sepCEM`` (``__init__``, ``ask``, ``tell``).
- PDERL: ``crisbodnar/pderl``, ``core/mod_neuro_evo.py`` ``SSNE.epoch`` with ``-distil``
  (``sort_groups_by_fitness``, ``clone``), ``core/replay_memory.py`` ``ReplayMemory`` (the
  genetic memory: ``add``, ``get_latest``, ``add_latest_from``, ``shuffle``). Its two
  gradient-based operators need torch and live in
  :mod:`terl_ray.algorithms.pderl.operators`; the plan of the epoch is
  :mod:`terl_ray.algorithms.pderl.plan`.
- ERL-Re2: ``yeshenpy/ERL-Re2``, ``core/mod_neuro_evo.py`` ``SSNE.crossover_inplace`` and
  ``SSNE.mutate_inplace`` on linear policy heads (its epoch is ERL's).

Randomness: the authors draw from Python's ``random``, ``fastrand.pcg32bounded`` and
``np.random``; here every draw comes from the one generator passed in
(``fastrand.pcg32bounded(n)`` -> ``rng.integers(n)``, uniform on [0, n);
``random.random()`` -> ``rng.random()``; ``random.gauss(0, s)`` -> ``s * rng.standard_normal()``,
which is also what ``random.gauss`` computes for a negative ``s``). The distributions are
the authors'; the streams are not.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

Layout = Sequence[tuple[int, ...]]


def actor_layout(obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> list[tuple[int, ...]]:
    """Shapes of the actor's tensors in flat order: (out, in) weight then (out,) bias per
    layer, as ``terl_ray.core.td3.Actor`` (an ``nn.Sequential`` of ``nn.Linear``) holds them."""
    dims = [int(obs_dim), *map(int, hidden_sizes), int(act_dim)]
    out: list[tuple[int, ...]] = []
    for a, b in zip(dims, dims[1:]):
        out += [(b, a), (b,)]
    return out


def run_actor_layout(cfg: Any, obs_dim: int, act_dim: int) -> list[tuple[int, ...]]:
    """The layout of a run's actors: TD3's (:func:`actor_layout` on ``td3.hidden_sizes``),
    or for ``erl.actor`` / ``pderl.actor: authors`` the authors' 128-128 LayerNorm actor
    (:func:`terl_ray.core.nets.authors_layout`)."""
    from terl_ray.algorithms.config import actor_arch

    if actor_arch(cfg) == "authors":
        from terl_ray.core.nets import authors_layout

        return authors_layout(obs_dim, act_dim)
    return actor_layout(obs_dim, act_dim, cfg.td3.hidden_sizes)


def layer_views(x: np.ndarray, layout: Layout) -> list[np.ndarray]:
    """Views of the flat vector ``x`` shaped like the layout (writes go into ``x``)."""
    out, i = [], 0
    for shape in layout:
        n = math.prod(shape)
        out.append(x[i:i + n].reshape(shape))
        i += n
    if i != x.size:
        raise ValueError(f"layout holds {i} parameters, the vector {x.size}")
    return out


def digest(x: np.ndarray) -> str:
    """A short content hash of a weight vector (float32 bytes), for the event log: two
    members with equal digests hold the same weights."""
    return hashlib.blake2b(np.ascontiguousarray(x, np.float32).tobytes(), digest_size=8).hexdigest()


# --------------------------------------------------------------------------- ERL: ranking, selection


def rank_descending(fitness: Sequence[float]) -> list[int]:
    """Member indices from the best to the worst fitness.

    ``SSNE.epoch``: ``index_rank = list_argsort(fitness); index_rank.reverse()``, where
    ``list_argsort`` is Python's stable ``sorted(range(n), key=fitness.__getitem__)``; so
    among equal fitnesses the *higher* index ranks first.
    """
    asc = sorted(range(len(fitness)), key=lambda i: fitness[i])
    return asc[::-1]


def cut_champion(fitness: Sequence[float | None], partial: Sequence[float | None],
                 previous: int | None) -> tuple[int, str]:
    """The current champion of a generation the budget stopped during its evaluation
    (ERL, PDERL, ERL-Re2; ``docs/erl-family.md``, "The budget").

    Args:
        fitness: each member's fitness, None where its evaluation did not finish.
        partial: each member's mean return over the episodes it played (None: none).
        previous: the last complete generation's champion (its index then), or None.

    Returns:
        (index, source): with every member evaluated, the fittest (``fitness.index(max)``,
        as a generation chooses it; source "generation"); else the last generation's
        champion ("previous"): fitnesses are compared within one generation only, as the
        methods compare them, and a partial ranking would crown whichever members happen
        to come first in slot order; with no generation before (a budget shorter than one
        generation), the best mean over the episodes played ("partial"; member 0 if none
        played, as ERL-Re2's warm-up fitnesses of 0 would choose).
    """
    if fitness and all(f is not None for f in fitness):
        f = [float(x) for x in fitness]
        return f.index(max(f)), "generation"
    if previous is not None:
        return int(previous), "previous"
    played = [(float(v), i) for i, v in enumerate(partial) if v is not None]
    if not played:
        return 0, "partial"
    best = max(v for v, _ in played)
    return next(i for v, i in played if v == best), "partial"


def num_elites(pop_size: int, elite_fraction: float) -> int:
    """``SSNE.__init__``: ``int(elite_fraction * pop_size)``, at least 1."""
    return max(1, int(elite_fraction * pop_size))


def tournament_selection(index_rank: Sequence[int], num_offsprings: int, tournament_size: int,
                         rng: np.random.Generator) -> tuple[list[int], list[list[int]]]:
    """``SSNE.selection_tournament``: ``num_offsprings`` tournaments of ``tournament_size``
    rank positions drawn uniformly with replacement; each is won by the best-ranked
    (smallest position) entrant. The winners are made unique, and if their number is odd
    one of them (uniformly) is appended again, so that they pair up.

    Returns (offsprings, draws): the selected member indices, and each tournament's drawn
    rank positions (for the event log). The unique winners are in ascending index order
    (the authors take ``list(set(...))``, whose order CPython makes ascending for small
    ints in most, not all, cases).
    """
    total = len(index_rank)
    draws = [[int(v) for v in rng.integers(total, size=tournament_size)] for _ in range(num_offsprings)]
    winners = sorted({int(index_rank[min(d)]) for d in draws})
    if len(winners) % 2:
        winners.append(winners[int(rng.integers(len(winners)))])
    return winners, draws


@dataclass
class Selection:
    """The selection half of ``SSNE.epoch`` (:func:`ssne_selection`)."""

    rank: list[int]  # member indices, best first
    elites: list[int]  # the first ``num_elites`` of ``rank``
    selected: list[int]  # the tournaments' unique winners, paired up (the offsprings)
    draws: list[list[int]]  # each tournament's drawn rank positions
    unselected: list[int]  # neither elite nor selected, shuffled


def ssne_selection(fitness: Sequence[float], rng: np.random.Generator, elite_fraction: float,
                   tournament_size: int) -> Selection:
    """What every ``SSNE.epoch`` of the family (ERL's, ERL-Re2's, PDERL's) starts with: rank
    (:func:`rank_descending`), the elites, ``len(fitness) - num_elites`` tournaments
    (:func:`tournament_selection`), then the members neither elite nor selected, shuffled by
    ``rng`` (after the tournaments' draws, as the code does)."""
    n = len(fitness)
    ne = num_elites(n, elite_fraction)
    rank = rank_descending(fitness)
    elites = rank[:ne]
    offsprings, draws = tournament_selection(rank, n - ne, tournament_size, rng)
    unselects = [i for i in range(n) if i not in offsprings and i not in elites]
    rng.shuffle(unselects)
    return Selection(rank=rank, elites=elites, selected=offsprings, draws=draws, unselected=[int(i) for i in unselects])


# --------------------------------------------------------------------------- ERL: crossover, mutation


def erl_crossover(x1: np.ndarray, x2: np.ndarray, layout: Layout,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``SSNE.crossover_inplace`` on copies of two actors; returns the two children.

    Per tensor: a weight matrix with R rows gets ``pcg32bounded(2R)`` row copies, a bias of
    n elements ``pcg32bounded(n)`` element copies. Each copy picks a receiver (child 1 with
    probability 0.5, else child 2) and a uniform position k, and overwrites the receiver's
    row (element) k with the other child's current row (element) k.

    These are copies, not swaps: after the operator every child's row k is one of the
    parents' rows k, but the pair may hold the same row twice (the multiset of rows is not
    preserved, in the authors' code either).
    """
    c1 = np.array(x1, np.float32, copy=True)
    c2 = np.array(x2, np.float32, copy=True)
    for w1, w2 in zip(layer_views(c1, layout), layer_views(c2, layout)):
        if w1.ndim not in (1, 2):
            continue
        rows = w1.shape[0]
        count = int(rng.integers(2 * rows if w1.ndim == 2 else rows))
        for _ in range(count):
            to_first = rng.random() < 0.5
            k = int(rng.integers(rows))
            if to_first:
                w1[k] = w2[k]
            else:
                w2[k] = w1[k]
    return c1, c2


@dataclass(frozen=True)
class MutationParams:
    """``SSNE.mutate_inplace``'s constants (hard-coded there)."""

    strength: float = 0.05
    """``mut_strength``: a normal mutation adds N(0, (strength * w)^2) to weight w."""
    fraction: float = 0.1
    """``num_mutation_frac``: up to ceil(fraction * size) mutations per weight matrix."""
    super_strength: float = 10.0
    """``super_mut_strength``: a super mutation adds N(0, (super_strength * w)^2)."""
    super_prob: float = 0.05
    """``super_mut_prob``: probability that a mutation is a super mutation."""
    reset_prob: float = 0.05
    """``reset_prob - super_mut_prob``: probability that a mutation resets w to N(0, 1)."""
    clamp: float = 1_000_000.0
    """``regularize_weight(w, 1000000)``: every mutated weight is clipped to [-clamp, clamp]."""


def erl_mutate(x: np.ndarray, layout: Layout, rng: np.random.Generator,
               p: MutationParams = MutationParams()) -> tuple[np.ndarray, int]:
    """``SSNE.mutate_inplace`` on a copy of one actor; returns (mutant, mutations made).

    - One probability per tensor, ``ssne_prob = 2 U(0, 1)``; only weight matrices (2-D)
      are mutated (biases never, as in the code), each with probability ``ssne_prob``
      (certainly when it exceeds 1).
    - A mutated matrix of size n gets ``pcg32bounded(ceil(fraction * n))`` mutations, each
      at a uniform (row, column), drawn with replacement and applied in order; with
      u ~ U(0, 1): u < super_prob: ``w += N(0, (super_strength w)^2)``;
      u < super_prob + reset_prob: ``w = N(0, 1)``; else ``w += N(0, (strength w)^2)``;
      then ``w = clip(w, -clamp, clamp)``.
    """
    y = np.array(x, np.float32, copy=True)
    views = layer_views(y, layout)
    probs = rng.uniform(0.0, 1.0, len(views)) * 2.0
    reset_below = p.super_prob + p.reset_prob
    made = 0
    for w, prob in zip(views, probs):
        if w.ndim != 2:
            continue
        if not rng.random() < prob:
            continue
        bound = int(math.ceil(p.fraction * w.size))
        count = int(rng.integers(bound)) if bound > 0 else 0
        rows = rng.integers(w.shape[0], size=count)
        cols = rng.integers(w.shape[1], size=count)
        u = rng.random(count)
        z = rng.standard_normal(count)
        for r, c, ui, zi in zip(rows.tolist(), cols.tolist(), u.tolist(), z.tolist()):
            v = float(w[r, c])
            if ui < p.super_prob:
                v += zi * p.super_strength * v
            elif ui < reset_below:
                v = zi
            else:
                v += zi * p.strength * v
            w[r, c] = min(max(v, -p.clamp), p.clamp)
        made += count
    return y, made


# --------------------------------------------------------------------------- ERL: one epoch


@dataclass
class EpochRecord:
    """What :func:`ssne_epoch` did, in the order it did it (for the event log)."""

    rank: list[int]
    elites: list[int]
    draws: list[list[int]]
    selected: list[int]
    unselected: list[int]
    new_elites: list[int]
    clones: list[list[int]] = field(default_factory=list)  # [master, replacee], in order
    crossovers: list[list[int]] = field(default_factory=list)  # [i, j] crossed in place, in order
    mutated: list[int] = field(default_factory=list)
    mutations: list[int] = field(default_factory=list)  # count per mutated member
    op: list[str] = field(default_factory=list)  # final origin of each slot
    parents: list[list[int]] = field(default_factory=list)  # the members the slot came from


def ssne_epoch(pop: Sequence[np.ndarray], fitness: Sequence[float], layout: Layout, rng: np.random.Generator,
               elite_fraction: float, tournament_size: int = 3, crossover_prob: float = 0.0,
               mutation_prob: float = 0.9, mutation: MutationParams = MutationParams(),
               crossover_fn: Callable | None = None, mutate_fn: Callable | None = None,
               ) -> tuple[list[np.ndarray], EpochRecord]:
    """``SSNE.epoch``: the next generation from this one's actors and fitnesses.

    In order, on a copy of the population (slots are updated in place, so a later step
    sees the earlier ones' results, as in the code):

    1. rank by fitness (:func:`rank_descending`); the first ``num_elites`` are the elites;
    2. ``pop - num_elites`` tournaments select the offsprings (:func:`tournament_selection`);
       the members neither elite nor selected are the unselected, shuffled;
    3. elitism: each elite, best first, is cloned into the next unselected slot (or, when
       none is left, into the next selected one, which leaves the selected list); those
       slots are the *new elites*;
    4. the remaining unselected slots (one repeated if their number is odd) pair up; each
       pair (i, j) receives a clone of a random new elite (i) and of a random selected
       member (j), then the two are crossed (:func:`erl_crossover`);
    5. each consecutive pair of selected members is crossed with ``crossover_prob``;
    6. every member except the new elites is mutated with ``mutation_prob`` (:func:`erl_mutate`).

    ``crossover_fn(x1, x2, rng) -> (c1, c2)`` and ``mutate_fn(x, rng) -> (y, mutations)``
    replace ERL's operators (ERL-Re2 runs this epoch on its heads with its own,
    :func:`re2_crossover` and :func:`re2_mutate`); by default they are
    :func:`erl_crossover` and :func:`erl_mutate` on ``layout``.

    Returns the new population and the record of what happened. ``SSNE.epoch`` returns
    ``new_elitists[0]``, the slot of the best actor's copy: ``record.new_elites[0]``.
    """
    cross = crossover_fn or (lambda a, b, g: erl_crossover(a, b, layout, g))
    mut = mutate_fn or (lambda a, g: erl_mutate(a, layout, g, mutation))
    n = len(pop)
    if len(fitness) != n:
        raise ValueError(f"ssne_epoch: {len(fitness)} fitnesses for a population of {n}")
    new = [np.array(x, np.float32, copy=True) for x in pop]
    sel = ssne_selection(fitness, rng, elite_fraction, tournament_size)
    rank, elites, offsprings, unselects = sel.rank, sel.elites, sel.selected, sel.unselected
    rec = EpochRecord(rank=list(rank), elites=list(elites), draws=sel.draws, selected=list(offsprings),
                      unselected=list(unselects), new_elites=[])
    op = ["kept"] * n
    parents = [[i] for i in range(n)]

    def clone(master: int, replacee: int) -> None:
        new[replacee] = new[master].copy()
        rec.clones.append([master, replacee])

    for e in elites:  # 3. elitism
        replacee = unselects.pop(0) if unselects else offsprings.pop(0)
        rec.new_elites.append(replacee)
        clone(e, replacee)
        op[replacee], parents[replacee] = "elite", [e]
    if len(unselects) % 2:  # 4. crossover of the unselected, with 100% probability
        unselects.append(unselects[int(rng.integers(len(unselects)))])
    for i, j in zip(unselects[0::2], unselects[1::2]):
        off_i = rec.new_elites[int(rng.integers(len(rec.new_elites)))]
        off_j = offsprings[int(rng.integers(len(offsprings)))]
        clone(off_i, i)
        clone(off_j, j)
        new[i], new[j] = cross(new[i], new[j], rng)
        rec.crossovers.append([i, j])
        op[i], parents[i] = "crossover", [off_i, off_j]
        op[j], parents[j] = "crossover", [off_j, off_i]
    for i, j in zip(offsprings[0::2], offsprings[1::2]):  # 5. crossover of the selected
        if rng.random() < crossover_prob:
            new[i], new[j] = cross(new[i], new[j], rng)
            rec.crossovers.append([i, j])
            op[i], parents[i] = "crossover", [i, j]
            op[j], parents[j] = "crossover", [j, i]
    for i in range(n):  # 6. mutation of all but the new elites
        if i not in rec.new_elites and rng.random() < mutation_prob:
            new[i], made = mut(new[i], rng)
            rec.mutated.append(i)
            rec.mutations.append(made)
    for i in range(n):
        if op[i] == "kept" and i in offsprings:
            op[i] = "selected"
    rec.op, rec.parents = op, parents
    return new, rec


__all__ = [
    "EpochRecord",
    "MutationParams",
    "Selection",
    "actor_layout",
    "cut_champion",
    "digest",
    "erl_crossover",
    "erl_mutate",
    "layer_views",
    "num_elites",
    "rank_descending",
    "run_actor_layout",
    "ssne_epoch",
    "ssne_selection",
    "tournament_selection",
]
