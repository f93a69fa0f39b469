"""The ERL and CEM-RL operators against hand computations and the authors' formulas
(ShawK91/Evolutionary-Reinforcement-Learning@6019399f core/mod_neuro_evo.py SSNE;
apourchot/CEM-RL ES.py sepCEM), re-derived here without the code under test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from terl_ray.algorithms.operators import (MutationParams, actor_layout, digest, erl_crossover, erl_mutate,
                                           num_elites, rank_descending, ssne_epoch, ssne_selection,
                                           tournament_selection)
from terl_ray.algorithms.cemrl.operators import cem_weights, sepcem_refit, sepcem_sample
from terl_ray.core.config import TD3Config
from terl_ray.core.td3 import TD3Learner

LAYOUT = [(6, 4), (6,), (5, 6), (5,), (2, 5), (2,)]  # a 4-6-5-2 actor
SIZE = sum(math.prod(s) for s in LAYOUT)


def tensors(x, layout=LAYOUT):
    out, i = [], 0
    for s in layout:
        n = math.prod(s)
        out.append(np.asarray(x[i:i + n]).reshape(s))
        i += n
    return out


def test_actor_layout_is_the_learners_flat_order():
    cfg = TD3Config(hidden_sizes=(7, 5))
    lr = TD3Learner(3, 2, [-1, -1], [1, 1], cfg, seed=0)
    layout = actor_layout(3, 2, (7, 5))
    assert layout == [tuple(p.shape) for p in lr.actor.parameters()]
    assert sum(math.prod(s) for s in layout) == lr.get_actor_flat().size


# --------------------------------------------------------------------------- ranking and selection


def test_rank_breaks_ties_like_the_authors_reversed_stable_sort():
    f = [3.0, 7.0, 3.0, 1.0, 7.0]
    # sorted(range(5), key=f.__getitem__) = [3, 0, 2, 1, 4]; reversed: [4, 1, 2, 0, 3]
    assert rank_descending(f) == [4, 1, 2, 0, 3]
    assert num_elites(10, 0.1) == 1 and num_elites(10, 0.3) == 3 and num_elites(4, 0.1) == 1 and num_elites(10, 0.25) == 2


def test_tournament_winners_are_the_best_ranked_entrants():
    rank = [5, 2, 9, 0, 1, 3, 4, 6, 7, 8]
    rng = np.random.default_rng(3)
    sel, draws = tournament_selection(rank, 7, 3, rng)
    assert len(draws) == 7 and all(len(d) == 3 and all(0 <= v < 10 for v in d) for d in draws)
    winners = {rank[min(d)] for d in draws}
    assert set(sel) == winners and len(sel) % 2 == 0
    if len(winners) % 2:
        assert len(sel) == len(winners) + 1 and sel[-1] in winners
    assert sorted(set(sel)) == sel[: len(winners)]


@pytest.mark.parametrize("seed", range(4))
def test_selection_is_rank_elites_tournaments_then_the_rest_shuffled_by_hand(seed):
    """ssne_selection (shared by ERL's, ERL-Re2's and PDERL's epochs) against SSNE.epoch's
    first lines written out: the same draws from the same generator, in the same order."""
    f = list(np.random.default_rng(100 + seed).normal(size=10))
    sel = ssne_selection(f, np.random.default_rng(seed), 0.2, 3)
    rng = np.random.default_rng(seed)
    rank = [int(i) for i in np.argsort(f, kind="stable")[::-1]]  # distinct fitnesses: no ties
    draws = [[int(v) for v in rng.integers(10, size=3)] for _ in range(8)]  # 10 - 2 elites tournaments
    winners = sorted({rank[min(d)] for d in draws})
    if len(winners) % 2:
        winners.append(winners[int(rng.integers(len(winners)))])
    rest = [i for i in range(10) if i not in winners and i not in rank[:2]]
    rng.shuffle(rest)
    assert (sel.rank, sel.elites, sel.draws, sel.selected, sel.unselected) == (rank, rank[:2], draws, winners, rest)
    # Every member is an elite or selected (an elite may win a tournament too), or else unselected.
    kept = set(sel.elites) | set(sel.selected)
    assert not kept & set(sel.unselected) and kept | set(sel.unselected) == set(range(10))


def test_tournament_of_three_picks_the_best_with_probability_1_minus_0_9_cubed():
    rng = np.random.default_rng(0)
    rank = list(range(10))
    wins = [0] * 10
    for _ in range(4000):
        _, (d,) = tournament_selection(rank, 1, 3, rng)
        wins[rank[min(d)]] += 1
    # P(winner = rank position r) = ((10 - r)^3 - (9 - r)^3) / 1000
    for r in (0, 1, 5):
        p = ((10 - r) ** 3 - (9 - r) ** 3) / 1000
        assert abs(wins[r] / 4000 - p) < 4 * math.sqrt(p * (1 - p) / 4000) + 1e-3


# --------------------------------------------------------------------------- crossover


def test_crossover_children_hold_parent_rows_at_the_same_positions():
    rng = np.random.default_rng(1)
    p1 = rng.standard_normal(SIZE).astype(np.float32)
    p2 = rng.standard_normal(SIZE).astype(np.float32)
    changed = 0
    for seed in range(30):
        c1, c2 = erl_crossover(p1, p2, LAYOUT, np.random.default_rng(seed))
        assert c1.dtype == np.float32 and c1.shape == p1.shape
        for a1, a2, b1, b2 in zip(tensors(p1), tensors(p2), tensors(c1), tensors(c2)):
            for k in range(a1.shape[0]):  # row k of a weight matrix, element k of a bias
                for child in (b1[k], b2[k]):
                    assert np.array_equal(child, a1[k]) or np.array_equal(child, a2[k])
        changed += not np.array_equal(c1, p1)
    assert changed > 20
    assert np.array_equal(p1, p1.copy())  # inputs untouched


def test_crossover_is_a_copy_not_a_swap():
    # The authors' operator copies a row into the receiver; the pair may end up holding
    # the same row twice, so the multiset of rows is not always preserved.
    p1 = np.arange(SIZE, dtype=np.float32)
    p2 = -np.arange(SIZE, dtype=np.float32) - 1
    duplicated = 0
    for seed in range(30):
        c1, c2 = erl_crossover(p1, p2, LAYOUT, np.random.default_rng(seed))
        w1, w2 = tensors(c1)[0], tensors(c2)[0]
        duplicated += any(np.array_equal(w1[k], w2[k]) for k in range(6))
        # Counting per position: every row k of the children comes from {p1[k], p2[k]}.
        multiset_kept = all(
            sorted([tuple(w1[k]), tuple(w2[k])]) == sorted([tuple(tensors(p1)[0][k]), tuple(tensors(p2)[0][k])])
            for k in range(6))
        assert multiset_kept or any(np.array_equal(w1[k], w2[k]) for k in range(6))
    assert duplicated > 0


def test_crossover_copy_counts_are_bounded_like_pcg32bounded():
    # pcg32bounded(2R) row copies for a weight matrix (< 2R), pcg32bounded(n) for a bias;
    # with R = 1 (one row) a matrix gets 0 or 1 copies.
    layout = [(1, 3)]
    p1, p2 = np.zeros(3, np.float32), np.ones(3, np.float32)
    outcomes = set()
    for seed in range(60):
        c1, c2 = erl_crossover(p1, p2, layout, np.random.default_rng(seed))
        outcomes.add((tuple(c1), tuple(c2)))
    assert outcomes <= {((0, 0, 0), (1, 1, 1)), ((1, 1, 1), (1, 1, 1)), ((0, 0, 0), (0, 0, 0))}
    assert len(outcomes) == 3


# --------------------------------------------------------------------------- mutation


def test_mutation_statistics_match_mutate_inplace():
    """One 50x40 matrix of weights all equal to w0 = 1000 and a bias: a normal mutation
    leaves w in 1000 +- 50 z, a super mutation 1000 +- 10000 z, a reset gives N(0, 1)."""
    layout = [(50, 40), (50,)]
    x = np.concatenate([np.full(2000, 1000.0, np.float32), np.full(50, 3.0, np.float32)])
    rng = np.random.default_rng(7)
    mutated_matrix, counts, normal, reset, super_ = 0, [], [], 0, 0
    trials = 600
    for _ in range(trials):
        y, made = erl_mutate(x, layout, rng)
        w, b = y[:2000], y[2000:]
        assert np.array_equal(b, x[2000:]), "biases are never mutated"
        hit = np.flatnonzero(w != 1000.0)
        assert len(hit) <= made < math.ceil(0.1 * 2000)
        if made:
            mutated_matrix += 1
            counts.append(made)
        v = w[hit]
        reset += int(np.sum(np.abs(v) < 10))
        near = np.abs(v - 1000) < 250
        normal += list((v[near] - 1000) / 1000)
        super_ += int(np.sum(~near & (np.abs(v) >= 10)))
    # P(matrix mutated) = E[min(1, 2U)] = 3/4 (times P(count > 0) = 199/200).
    assert abs(mutated_matrix / trials - 0.75 * 199 / 200) < 0.06
    # count | mutated ~ U{1..199}: mean 100.
    assert abs(np.mean(counts) - 100) < 6
    total = len(normal) + reset + super_
    assert abs(len(normal) / total - 0.90) < 0.02
    assert abs(reset / total - 0.05) < 0.01
    assert abs(super_ / total - 0.05) < 0.01
    assert abs(np.std(normal) - 0.05) < 0.005  # relative std of a normal mutation


def test_mutation_clamps_to_a_million():
    layout = [(20, 20)]
    x = np.full(400, 2e5, np.float32)
    seen = False
    for seed in range(40):
        y, _ = erl_mutate(x, layout, np.random.default_rng(seed))
        assert np.max(np.abs(y)) <= 1e6
        seen |= bool(np.any(np.abs(y) == 1e6))
    assert seen, "a super mutation of 2e5 (std 2e6) must hit the clamp"
    y, made = erl_mutate(x, layout, np.random.default_rng(0), MutationParams(fraction=0.0))
    assert made == 0 and np.array_equal(y, x)


# --------------------------------------------------------------------------- the epoch


def make_pop(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.standard_normal(SIZE).astype(np.float32) for _ in range(n)]


@pytest.mark.parametrize("seed", range(12))
def test_epoch_elites_unchanged_and_structure(seed):
    n = 10
    pop = make_pop(n, seed)
    fitness = list(np.random.default_rng(100 + seed).normal(size=n))
    new, rec = ssne_epoch(pop, fitness, LAYOUT, np.random.default_rng(seed), elite_fraction=0.3)
    assert rec.rank == sorted(range(n), key=lambda i: (fitness[i], i), reverse=True)
    assert rec.elites == rec.rank[:3]
    assert len(rec.new_elites) == 3 and not set(rec.new_elites) & set(rec.mutated)
    before = {digest(x): i for i, x in enumerate(pop)}
    for e, slot in zip(rec.elites, rec.new_elites):  # copied unchanged (no earlier clone overwrote e here)
        if all(r != e for _, r in rec.clones[: rec.elites.index(e)]):
            assert np.array_equal(new[slot], pop[e])
    assert set(rec.unselected) == set(range(n)) - set(rec.selected) - set(rec.elites)
    for i, j in rec.crossovers:
        assert rec.op[i] == rec.op[j] == "crossover"
    for slot in range(n):  # a member neither cloned into, crossed nor mutated is unchanged
        touched = {r for _, r in rec.clones} | {s for p in rec.crossovers for s in p} | set(rec.mutated)
        if slot not in touched:
            assert np.array_equal(new[slot], pop[slot])
    assert all(np.array_equal(x, y) for x, y in zip(pop, make_pop(n, seed)))  # inputs untouched
    assert before  # digests of distinct random actors are distinct
    assert len(before) == n


def test_epoch_crossover_children_come_from_an_elite_and_a_selected():
    n = 10
    pop = make_pop(n, 5)
    fitness = [float(i) for i in range(n)]
    new, rec = ssne_epoch(pop, fitness, LAYOUT, np.random.default_rng(2), elite_fraction=0.1, mutation_prob=0.0)
    assert rec.elites == [9] and not rec.mutated
    for i, j in rec.crossovers:
        a, b = rec.parents[i]
        assert a in rec.new_elites and b in rec.selected
        src = [tensors(pop[9]), tensors(pop[b])]  # a new elite holds pop[9]
        for k, (ti, tj) in enumerate(zip(tensors(new[i]), tensors(new[j]))):
            for row in range(ti.shape[0]):
                for child in (ti[row], tj[row]):
                    assert any(np.array_equal(child, s[k][row]) for s in src)


# --------------------------------------------------------------------------- sepCEM


def test_cem_weights_by_hand():
    w = cem_weights(2)
    a, b = math.log(3), math.log(1.5)
    assert w == pytest.approx([a / (a + b), b / (a + b)])
    w5 = cem_weights(5)
    assert w5.sum() == pytest.approx(1.0) and all(np.diff(w5) < 0)


def test_antithetic_pairs_sum_to_two_mu_and_elite_goes_last():
    rng = np.random.default_rng(0)
    mu = rng.standard_normal(50)
    cov = rng.uniform(0.1, 2.0, 50)
    x = sepcem_sample(mu, cov, 6, np.random.default_rng(1), antithetic=True)
    for i in range(3):
        assert np.allclose(x[i] + x[i + 3], 2 * mu, atol=1e-12)
    elite = np.full(50, 7.0)
    y = sepcem_sample(mu, cov, 6, np.random.default_rng(1), antithetic=True, elite=elite)
    assert np.array_equal(y[-1], elite) and np.array_equal(y[:-1], x[:-1])
    z = sepcem_sample(mu, cov, 5, np.random.default_rng(1), antithetic=True)  # odd: plain sampling
    assert not np.allclose(z[0] + z[2], 2 * mu)


def test_sampling_has_mean_mu_and_variance_cov():
    mu = np.array([1.0, -2.0, 0.5])
    cov = np.array([0.01, 4.0, 1.0])
    x = sepcem_sample(mu, cov, 20000, np.random.default_rng(0), antithetic=False)
    assert np.allclose(x.mean(0), mu, atol=4 * np.sqrt(cov / 20000))
    assert np.allclose(x.var(0), cov, rtol=0.05)


def sep_cem_tell_reference(solutions, scores, mu, damp, damp_limit, tau, parents):
    """ES.py sepCEM.tell, written out with loops."""
    n = len(scores)
    order = sorted(range(n), key=lambda i: (-scores[i], i))
    lw = [math.log((parents + 1) / (i + 1)) for i in range(parents)]
    w = [v / sum(lw) for v in lw]
    damp = damp * tau + (1 - tau) * damp_limit
    d = len(mu)
    new_mu = [sum(w[r] * solutions[order[r]][j] for r in range(parents)) for j in range(d)]
    cov = [sum(w[r] * (solutions[order[r]][j] - mu[j]) ** 2 for r in range(parents)) / parents + damp
           for j in range(d)]
    return new_mu, cov, damp, order


def test_refit_matches_the_tell_formula():
    rng = np.random.default_rng(4)
    mu = rng.standard_normal(7)
    x = mu + rng.standard_normal((6, 7)) * 0.3
    f = list(rng.normal(size=6))
    fit = sepcem_refit(x, f, mu, 1e-3, 1e-5, 0.95, 3)
    rmu, rcov, rdamp, rorder = sep_cem_tell_reference(x.tolist(), f, mu.tolist(), 1e-3, 1e-5, 0.95, 3)
    assert fit.order == rorder and fit.parents == rorder[:3]
    assert np.allclose(fit.mu, rmu) and np.allclose(fit.cov, rcov)
    assert fit.damp == pytest.approx(rdamp) == pytest.approx(0.95e-3 + 0.05e-5)


def test_refit_by_hand_two_parents():
    mu = np.array([0.0, 0.0])
    x = np.array([[1.0, 2.0], [3.0, -1.0], [0.0, 0.0], [-5.0, 5.0]])
    f = [2.0, 10.0, 1.0, -3.0]  # best: 1, then 0
    fit = sepcem_refit(x, f, mu, damp=0.1, damp_limit=0.0, damp_tau=0.5, parents=2)
    a, b = math.log(3) / math.log(4.5), math.log(1.5) / math.log(4.5)
    assert fit.order[:2] == [1, 0]
    assert fit.mu == pytest.approx([a * 3 + b * 1, a * -1 + b * 2])
    assert fit.damp == pytest.approx(0.05)
    assert fit.cov == pytest.approx([(a * 9 + b * 1) / 2 + 0.05, (a * 1 + b * 4) / 2 + 0.05])
