"""Evolutionary operators of ERL, CEM-RL, PDERL and ERL-Re2 as pure functions on flat weight vectors.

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
  :mod:`terl_ray.algorithms.pderl_operators`; the plan of the epoch is here.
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
    (:func:`terl_ray.core.erl_actor.authors_layout`)."""
    from terl_ray.core.config import actor_arch

    if actor_arch(cfg) == "authors":
        from terl_ray.core.erl_actor import authors_layout

        return authors_layout(obs_dim, act_dim)
    return actor_layout(obs_dim, act_dim, cfg.td3.hidden_sizes)


def _views(x: np.ndarray, layout: Layout) -> list[np.ndarray]:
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
    for w1, w2 in zip(_views(c1, layout), _views(c2, layout)):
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
    views = _views(y, layout)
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
    new = [np.array(x, np.float32, copy=True) for x in pop]
    ne = num_elites(n, elite_fraction)
    rank = rank_descending(fitness)
    elites = rank[:ne]
    offsprings, draws = tournament_selection(rank, n - ne, tournament_size, rng)
    unselects = [i for i in range(n) if i not in offsprings and i not in elites]
    rng.shuffle(unselects)
    unselects = [int(i) for i in unselects]
    rec = EpochRecord(rank=list(rank), elites=list(elites), draws=draws, selected=list(offsprings),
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


# --------------------------------------------------------------------------- CEM-RL: sepCEM


def cem_weights(parents: int) -> np.ndarray:
    """``sepCEM.__init__``: log-rank weights ``w_i = log((parents + 1) / i)``, i = 1..parents,
    normalised to sum to 1 (best first)."""
    w = np.log((parents + 1) / np.arange(1, parents + 1, dtype=np.float64))
    return w / w.sum()


def sepcem_initial_elite(num_params: int, sigma_init: float, rng: np.random.Generator) -> np.ndarray:
    """``sepCEM.__init__``: ``elite = sqrt(sigma_init) * U(0, 1)^d``, the member that replaces
    the last sample of the first generation when elitism is on (as the code has it)."""
    return math.sqrt(sigma_init) * rng.random(num_params)


def sepcem_sample(mu: np.ndarray, cov: np.ndarray, pop_size: int, rng: np.random.Generator,
                  antithetic: bool, elite: np.ndarray | None = None) -> np.ndarray:
    """``sepCEM.ask``: ``pop_size`` samples ``mu + eps * sqrt(cov)``, eps ~ N(0, I).

    Antithetic (and ``pop_size`` even): the first half draws eps, the second half is -eps,
    so sample i and sample i + pop_size / 2 sum to 2 mu. With ``elite`` (elitism), the last
    sample is replaced by it. Returns an array (pop_size, d), float64.
    """
    d = mu.shape[0]
    if antithetic and not pop_size % 2:
        half = rng.standard_normal((pop_size // 2, d))
        eps = np.concatenate([half, -half])
    else:
        eps = rng.standard_normal((pop_size, d))
    inds = mu[None, :] + eps * np.sqrt(cov)[None, :]
    if elite is not None:
        inds[-1] = elite
    return inds


@dataclass
class CEMRefit:
    """The result of :func:`sepcem_refit`."""

    mu: np.ndarray
    cov: np.ndarray
    damp: float
    order: list[int]  # member indices from the best fitness to the worst
    parents: list[int]  # order[:parents]


def sepcem_refit(solutions: np.ndarray, fitness: Sequence[float], mu: np.ndarray, damp: float,
                 damp_limit: float, damp_tau: float, parents: int) -> CEMRefit:
    """``sepCEM.tell``: refit mean and diagonal variance on the best ``parents`` members.

    - ``damp' = damp_tau * damp + (1 - damp_tau) * damp_limit`` (updated first, then used);
    - ``order = argsort(-fitness)``; ``mu' = sum_i w_i x_(i)`` over the parents;
    - ``z_(i) = x_(i) - mu`` (the *old* mean); ``cov' = (1 / parents) sum_i w_i z_(i)^2 + damp'``.

    The ``1 / parents`` factor is in the code (the weights already sum to 1), so is kept.
    Ties in fitness keep index order (a stable sort; the code's ``np.argsort`` default is
    not guaranteed stable).
    """
    x = np.asarray(solutions, np.float64)
    scores = -np.asarray(fitness, np.float64)
    order = [int(i) for i in np.argsort(scores, kind="stable")]
    top = order[:parents]
    w = cem_weights(parents)
    damp = damp * damp_tau + (1.0 - damp_tau) * damp_limit
    new_mu = w @ x[top]
    z = x[top] - mu[None, :]
    cov = 1.0 / parents * (w @ (z * z)) + damp
    return CEMRefit(mu=new_mu, cov=cov, damp=float(damp), order=order, parents=top)


# --------------------------------------------------------------------------- PDERL: genetic memory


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
       (:func:`rank_descending`, :func:`tournament_selection`);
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
    ne = num_elites(n, elite_fraction)
    rank = rank_descending(fitness)
    elites = rank[:ne]
    offsprings, draws = tournament_selection(rank, n - ne, tournament_size, rng)
    unselects = [i for i in range(n) if i not in offsprings and i not in elites]
    rng.shuffle(unselects)
    unselects = [int(i) for i in unselects]
    plan = PDERLEpoch(rank=list(rank), elites=list(elites), draws=draws, selected=list(offsprings),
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


# --------------------------------------------------------------------------- ERL-Re2: operators on linear heads


def head_layout(embed_dim: int, act_dim: int) -> list[tuple[int, ...]]:
    """A linear policy head ``w_out``: weight (act, embed) then bias (act), flat in that order."""
    return [(int(act_dim), int(embed_dim)), (int(act_dim),)]


def re2_crossover(h1: np.ndarray, h2: np.ndarray, act_dim: int, embed_dim: int,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``SSNE.crossover_inplace`` of ``yeshenpy/ERL-Re2`` on copies of two heads.

    ``pcg32bounded(2 * act)`` row copies; each picks a receiver (child 1 with probability
    0.5) and a uniform row k, and copies the other child's weight row k *together with its
    bias element k* (the code keeps the bias beside its row). Biases get no copies of their
    own (unlike ERL's operator).
    """
    c1, c2 = np.array(h1, np.float32, copy=True), np.array(h2, np.float32, copy=True)
    (w1, b1), (w2, b2) = _views(c1, head_layout(embed_dim, act_dim)), _views(c2, head_layout(embed_dim, act_dim))
    for _ in range(int(rng.integers(2 * act_dim))):
        to_first = rng.random() < 0.5
        k = int(rng.integers(act_dim))
        if to_first:
            w1[k], b1[k] = w2[k], b2[k]
        else:
            w2[k], b2[k] = w1[k], b1[k]
    return c1, c2


@dataclass(frozen=True)
class HeadMutationParams:
    """``SSNE.mutate_inplace`` of ERL-Re2 (``core/mod_neuro_evo.py``) with ``run.sh``'s flags."""

    strength: float = 0.1
    """``mut_strength`` (hard-coded): a normal mutation adds N(0, (strength * w)^2)."""
    frac: float = 0.7
    """``-frac`` (run.sh 0.7): each mutated row changes int(frac * embed) of its weights."""
    super_strength: float = 10.0
    """``super_mut_strength`` (hard-coded)."""
    prob_reset_and_sup: float = 0.05
    """``-prob_reset_and_sup`` (run.sh 0.05): probability of a super mutation of the row, and
    again of a reset of the row's chosen weights to N(0, 1)."""
    clamp: float = 1_000_000.0
    """Each row is clipped to [-clamp, clamp] (``np.clip(W[index, :], -1000000, 1000000)``)."""


def re2_mutate(h: np.ndarray, act_dim: int, embed_dim: int, rng: np.random.Generator,
               p: HeadMutationParams = HeadMutationParams()) -> tuple[np.ndarray, int]:
    """ERL-Re2's ``SSNE.mutate_inplace`` on a copy of one head; returns (mutant, weights changed).

    ``ssne_prob = 2 U(0, 1)`` per tensor; the weight matrix (the only 2-D tensor; the bias
    is never mutated) is mutated with probability ``ssne_prob``. Then *every row* draws
    ``int(frac * embed)`` distinct columns (``random.sample``) and one u ~ U(0, 1) for the
    whole row: u < p: super mutation ``w += N(0, (super_strength w)^2)``; u < 2p: reset
    ``w = N(0, 1)``; else ``w += N(0, (strength w)^2)``; then the row is clipped.
    """
    y = np.array(h, np.float32, copy=True)
    w, _ = _views(y, head_layout(embed_dim, act_dim))
    probs = rng.uniform(0.0, 1.0, 2) * 2.0
    if not rng.random() < probs[0]:
        return y, 0
    m = int(embed_dim * p.frac)
    made = 0
    for row in range(act_dim):
        cols = rng.choice(embed_dim, size=m, replace=False)
        u = rng.random()
        z = rng.standard_normal(m)
        v = w[row, cols].astype(np.float64)
        if u < p.prob_reset_and_sup:
            v = v + z * p.super_strength * v
        elif u < 2 * p.prob_reset_and_sup:
            v = z
        else:
            v = v + z * p.strength * v
        w[row, cols] = v
        w[row] = np.clip(w[row], -p.clamp, p.clamp)
        made += m
    return y, made


def linear_init(embed_dim: int, act_dim: int, rng: np.random.Generator) -> np.ndarray:
    """A fresh head as ``nn.Linear(embed, act)``'s default initialisation draws it: weight and
    bias uniform on +-1/sqrt(embed) (an EA member's ``Actor(args)``, ``init=False``)."""
    bound = 1.0 / math.sqrt(embed_dim)
    return rng.uniform(-bound, bound, embed_dim * act_dim + act_dim).astype(np.float32)


__all__ = [
    "CEMRefit",
    "EpochRecord",
    "HeadMutationParams",
    "MutationParams",
    "PDERLEpoch",
    "actor_layout",
    "run_actor_layout",
    "cem_weights",
    "cut_champion",
    "digest",
    "distillation_memory",
    "erl_crossover",
    "erl_mutate",
    "fitness_groups",
    "head_layout",
    "linear_init",
    "memory_add",
    "memory_latest",
    "num_elites",
    "pderl_epoch_plan",
    "pderl_replace_index",
    "rank_descending",
    "re2_crossover",
    "re2_mutate",
    "sepcem_initial_elite",
    "sepcem_refit",
    "sepcem_sample",
    "ssne_epoch",
    "tournament_selection",
]
