"""PDERL's and ERL-Re2's operators against hand computations and the authors' formulas.

PDERL (``crisbodnar/pderl``): the genetic memory (``ReplayMemory``), the epoch's plan
(``SSNE.epoch`` with ``-distil``), the distillation's targets, loss and first Adam step,
the proximal mutation's sensitivities and scaling. ERL-Re2 (``yeshenpy/ERL-Re2``): the row
crossover and the head mutation.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
import torch

from terl_ray.algorithms.erl_re2.operators import (HeadMutationParams, head_layout, linear_init, re2_crossover,
                                                   re2_mutate)
from terl_ray.algorithms.pderl.plan import (distillation_memory, fitness_groups, memory_add, memory_latest,
                                            pderl_epoch_plan, pderl_replace_index)
from terl_ray.algorithms.pderl.operators import (distill, distillation_targets, imitation_loss, output_sensitivity,
                                                 proximal_mutation)


class AuthorsMemory:
    """``core/replay_memory.py`` ``ReplayMemory`` (list + ring position), re-read from the code."""

    def __init__(self, capacity):
        self.capacity, self.memory, self.position = capacity, [], 0

    def add(self, x):
        if len(self.memory) < self.capacity:
            self.memory.append(None)
        self.memory[self.position] = x
        self.position = (self.position + 1) % self.capacity

    def get_latest(self, latest):
        if self.capacity < latest:
            return self.memory[self.position:] + self.memory[:self.position]
        if len(self.memory) < self.capacity:
            return self.memory[-latest:]
        if self.position >= latest:
            return self.memory[:self.position][-latest:]
        return self.memory[-latest + self.position:] + self.memory[:self.position]


# --------------------------------------------------------------------------- genetic memory


@pytest.mark.parametrize("capacity,chunks", [(7, [3, 2, 4, 9, 1]), (5, [5, 5, 2]), (10, [1, 2, 3])])
def test_memory_is_the_authors_ring_read_oldest_first(capacity, chunks):
    ours = np.zeros((0, 1), np.float32)
    theirs = AuthorsMemory(capacity)
    v = 0
    for c in chunks:
        rows = np.arange(v, v + c, dtype=np.float32)[:, None]
        v += c
        ours = memory_add(ours, rows, capacity)
        for r in rows:
            theirs.add(float(r[0]))
        assert ours[:, 0].tolist() == theirs.get_latest(capacity)
        for n in (1, 3, capacity):
            if n <= len(theirs.memory):
                assert memory_latest(ours, n)[:, 0].tolist() == theirs.get_latest(n)


def test_distillation_memory_takes_half_of_each_parent_then_shuffles():
    a = np.arange(0, 10, dtype=np.float32)[:, None]
    b = np.arange(100, 103, dtype=np.float32)[:, None]  # fewer than half: all of it
    m = distillation_memory(a, b, 8, np.random.default_rng(0))
    assert sorted(m[:, 0].tolist()) == [6, 7, 8, 9, 100, 101, 102]  # latest 4 of a, all 3 of b
    assert m[:, 0].tolist() != sorted(m[:, 0].tolist())  # shuffled (this seed)


# --------------------------------------------------------------------------- PDERL's epoch


def test_fitness_groups_by_hand():
    f = {0: 5.0, 2: 1.0, 3: 2.0}
    fit = [f.get(i, 0.0) for i in range(4)]
    # (3, 0): 2 < 5 -> (0, 3, 7); (3, 2): 2 >= 1 -> (3, 2, 3); (0, 2) -> (0, 2, 6); by sum
    assert fitness_groups([3, 0, 2], fit) == [(0, 3, 7.0), (0, 2, 6.0), (3, 2, 3.0)]
    # equal sums keep the pairs' order (a stable sort)
    assert fitness_groups([1, 2, 3], [0.0, 1.0, 1.0, 1.0]) == [(1, 2, 2.0), (1, 3, 2.0), (2, 3, 2.0)]


@pytest.mark.parametrize("seed", range(6))
def test_epoch_plan_rules(seed):
    rng = np.random.default_rng(seed)
    fit = list(rng.normal(size=10))
    plan = pderl_epoch_plan(fit, np.random.default_rng(100 + seed), 0.2, 3, 0.9)
    rank = sorted(range(10), key=lambda i: (fit[i], i), reverse=True)
    assert plan.rank == rank and plan.elites == rank[:2]
    assert [c[0] for c in plan.clones] == plan.elites and [c[1] for c in plan.clones] == plan.new_elites
    remaining = [u for u in plan.unselected if u not in plan.new_elites]
    assert [d[0] for d in plan.distillations] == remaining  # every other unselected slot gets a child
    offs = [s for s in plan.selected if s not in plan.new_elites]
    groups = fitness_groups(plan.new_elites + offs, fit)
    assert plan.groups == [[a, b, s] for a, b, s in groups]
    for i, (slot, first, second) in enumerate(plan.distillations):
        g = groups[i % len(groups)]
        assert (first, second) == (g[0], g[1]) and fit[first] >= fit[second]
        assert plan.op[slot] == "distillation" and plan.parents[slot] == [first, second]
    assert not set(plan.mutated) & set(plan.new_elites)
    again = pderl_epoch_plan(fit, np.random.default_rng(100 + seed), 0.2, 3, 0.9)
    assert again == plan


def test_new_elite_slots_keep_the_replaced_members_fitness_in_the_pairing():
    # As the code: sort_groups_by_fitness(new_elitists + offsprings, fitness_evals) reads
    # fitness_evals[slot]; a new elite's slot holds the elite's copy but the old fitness.
    fit = [10.0, -5.0, -6.0, -7.0]
    for seed in range(20):
        plan = pderl_epoch_plan(fit, np.random.default_rng(seed), 0.25, 3, 0.9)
        ne = plan.new_elites[0]
        if ne != 0:
            first_pairs = [g for g in plan.groups if ne in g[:2]]
            assert all(g[2] == fit[g[0]] + fit[g[1]] for g in first_pairs)
            assert fit[ne] < 0  # the slot's own (old) fitness, not the elite's 10
            return
    pytest.fail("no seed put the elite's copy into another slot")


def test_replace_index():
    assert pderl_replace_index([3.0, -1.0, 2.0], new_elite=0) == 1
    assert pderl_replace_index([3.0, -1.0, 2.0], new_elite=1) == 2  # the best's copy went there: next slot
    assert pderl_replace_index([3.0, 2.0, -1.0], new_elite=2) == 0  # wraps
    assert pderl_replace_index([1.0, 1.0], new_elite=1) == 0  # argmin takes the first


# --------------------------------------------------------------------------- distillation


def test_targets_take_the_action_the_critic_prefers():
    a1, a2 = np.array([[0.1], [0.2], [0.3]]), np.array([[-0.1], [-0.2], [-0.3]])
    q1, q2 = np.array([[1.0], [0.0], [2.0]]), np.array([[0.5], [0.0], [3.0]])
    # q1 - q2 > 0 -> a1; q2 - q1 >= 0 -> a2 (a tie goes to the second parent)
    assert distillation_targets(a1, a2, q1, q2)[:, 0].tolist() == pytest.approx([0.1, -0.2, -0.3])


def test_imitation_loss_by_hand():
    a = torch.tensor([[0.5, -0.5], [0.0, 1.0]])
    t = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    # sum of squared errors 0.25 + 0.25 + 0 + 1 = 1.5, plus mean(a^2) = 1.5 / 4
    assert float(imitation_loss(a, t)) == pytest.approx(1.5 + 0.375)


def test_one_distillation_step_is_adams_first_step_on_the_hand_gradient():
    obs_dim, act_dim = 3, 2
    layout = [(act_dim, obs_dim), (act_dim,)]  # a linear actor: tanh(W s + b)
    rng = np.random.default_rng(0)
    W, b = rng.normal(0, 0.5, (act_dim, obs_dim)), rng.normal(0, 0.1, act_dim)
    x = np.concatenate([W.ravel(), b]).astype(np.float32)
    S = rng.normal(size=(4, obs_dim)).astype(np.float32)
    T = rng.uniform(-1, 1, (4, act_dim)).astype(np.float32)
    y, info = distill(x, layout, S, T, np.random.default_rng(1), epochs=1, batch_size=128, lr=1e-3)
    assert info["steps"] == 1  # batch = min(128, 4) = 4, 4 // 4 iterations, one epoch
    a = np.tanh(S @ W.T + b)
    dpre = (2 * (a - T) + 2 * a / a.size) * (1 - a ** 2)  # d/dpre of sum((a-t)^2) + mean(a^2)
    g = np.concatenate([(dpre.T @ S).ravel(), dpre.sum(0)])
    want = x - 1e-3 * g / (np.abs(g) + 1e-8)  # Adam's first step: lr * m_hat / (sqrt(v_hat) + eps)
    assert y == pytest.approx(want, abs=2e-6)


def test_distillation_moves_the_child_towards_its_targets():
    layout = [(4, 3), (4,), (2, 4), (2,)]
    rng = np.random.default_rng(2)
    x = rng.normal(0, 0.5, sum(math.prod(s) for s in layout)).astype(np.float32)
    S = rng.normal(size=(300, 3)).astype(np.float32)
    T = np.tanh(S[:, :2] * 0.5).astype(np.float32)
    y, info = distill(x, layout, S, T, np.random.default_rng(3), epochs=12, batch_size=128, lr=1e-3)
    assert info["steps"] == 12 * 2 and info["mse_last"] < info["mse_first"]


# --------------------------------------------------------------------------- proximal mutation


def test_sensitivity_of_a_linear_actor_by_hand():
    obs_dim, act_dim = 3, 2
    layout = [(act_dim, obs_dim), (act_dim,)]
    rng = np.random.default_rng(4)
    W, b = rng.normal(0, 0.5, (act_dim, obs_dim)), rng.normal(0, 0.1, act_dim)
    x = np.concatenate([W.ravel(), b]).astype(np.float32)
    S = rng.normal(size=(5, obs_dim)).astype(np.float32)
    a = np.tanh(S @ W.T + b)
    # d(sum_b a_bk)/dW_kj = sum_b (1 - a_bk^2) s_bj, and 0 for W_k'j, k' != k: one nonzero row per entry
    want = np.abs(((1 - a ** 2).T @ S)).ravel()
    assert output_sensitivity(x, layout, S) == pytest.approx(want, rel=1e-5)


def test_sensitivity_equals_the_summed_jacobian_of_a_deeper_actor():
    layout = [(4, 3), (4,), (2, 4), (2,)]
    rng = np.random.default_rng(5)
    x = rng.normal(0, 0.5, sum(math.prod(s) for s in layout)).astype(np.float32)
    S = rng.normal(size=(6, 3)).astype(np.float32)

    def out(w1, b1, w2, b2):
        return torch.tanh(torch.relu(torch.as_tensor(S) @ w1.T + b1) @ w2.T + b2).sum(0)  # (act,)

    ps = [torch.tensor(v) for v in np.split(x, np.cumsum([math.prod(s) for s in layout])[:-1])]
    ps = [p.reshape(s) for p, s in zip(ps, layout)]
    jac = torch.autograd.functional.jacobian(out, tuple(ps))
    rows = torch.cat([jac[0].reshape(2, -1), jac[2].reshape(2, -1)], 1)  # weight matrices only
    want = torch.sqrt((rows ** 2).sum(0)).numpy()
    assert output_sensitivity(x, layout, S) == pytest.approx(want, rel=1e-5, abs=1e-7)


def test_proximal_mutation_scales_noise_and_spares_biases():
    layout = [(4, 3), (4,), (2, 4), (2,)]
    rng = np.random.default_rng(6)
    x = rng.normal(0, 0.5, sum(math.prod(s) for s in layout)).astype(np.float32)
    x[4:8] = 0.0  # hidden biases 0 ...
    x[0:3] = 0.0  # ... and unit 0's weights: relu(0) = 0, so unit 0's input weights have sensitivity 0
    S = np.abs(rng.normal(size=(8, 3))).astype(np.float32)
    mag = 0.05
    y, info = proximal_mutation(x, layout, S, mag, np.random.default_rng(7), floor=0.01)
    sens = output_sensitivity(x, layout, S)
    scaling = sens.copy()
    scaling[scaling == 0] = 1.0
    scaling[scaling < 0.01] = 0.01
    z = np.random.default_rng(7).standard_normal(scaling.size) * mag
    weights = np.r_[0:12, 16:24]  # layout offsets of the two weight matrices
    assert (y - x)[weights] == pytest.approx((z / scaling).astype(np.float32), rel=1e-5, abs=1e-8)
    assert np.array_equal(y[12:16], x[12:16]) and np.array_equal(y[24:26], x[24:26])  # biases untouched
    assert (sens[0:3] == 0).all() and (y - x)[0:3] == pytest.approx(z[0:3].astype(np.float32), rel=1e-6)


# --------------------------------------------------------------------------- ERL-Re2's head operators


def test_re2_crossover_moves_rows_with_their_bias():
    act, ls = 4, 6
    rng = np.random.default_rng(8)
    h1, h2 = rng.normal(size=act * ls + act).astype(np.float32), rng.normal(size=act * ls + act).astype(np.float32)
    lay = head_layout(ls, act)
    w1, b1 = h1[:act * ls].reshape(act, ls), h1[act * ls:]
    w2, b2 = h2[:act * ls].reshape(act, ls), h2[act * ls:]
    changed = 0
    for s in range(50):
        c1, c2 = re2_crossover(h1, h2, act, ls, np.random.default_rng(s))
        for c in (c1, c2):
            cw, cb = c[:act * ls].reshape(act, ls), c[act * ls:]
            for k in range(act):  # row k and bias k come together from one parent
                assert (np.array_equal(cw[k], w1[k]) and cb[k] == b1[k]) or (np.array_equal(cw[k], w2[k]) and cb[k] == b2[k])
        changed += int(not np.array_equal(c1, h1))
    assert changed > 10 and lay == [(act, ls), (act,)]


def test_re2_mutation_changes_frac_of_each_row_and_never_the_bias():
    act, ls = 3, 20
    p = HeadMutationParams(frac=0.7, prob_reset_and_sup=0.05)
    h = np.random.default_rng(9).normal(size=act * ls + act).astype(np.float32)
    seen = rows = 0
    rel = []
    for s in range(200):
        y, made = re2_mutate(h, act, ls, np.random.default_rng(s), p)
        assert np.array_equal(y[act * ls:], h[act * ls:])
        if made:
            seen += 1
            d = (y[:act * ls] != h[:act * ls]).reshape(act, ls).sum(1)
            assert made == act * int(0.7 * ls) and (d == int(0.7 * ls)).all()
            w, w0 = y[:act * ls].reshape(act, ls), h[:act * ls].reshape(act, ls)
            for k in range(act):  # one kind per row; a normal row's changes are all small
                m = w[k] != w0[k]
                r = (w[k] - w0[k])[m] / w0[k][m]
                rows += 1
                if np.abs(r).max() < 0.6:
                    rel += list(r)
    # the weight matrix is mutated with probability E[min(1, 2U)] = 0.75
    assert 0.65 < seen / 200 < 0.85
    # 90% of the rows are normal mutations: N(0, 0.1^2) relative to the weight
    assert len(rel) / (rows * int(0.7 * ls)) == pytest.approx(0.9, abs=0.05)
    assert np.std(rel) == pytest.approx(0.1, rel=0.1)


def test_fresh_heads_follow_nn_linear_bounds():
    h = linear_init(300, 3, np.random.default_rng(0))
    assert h.size == 903 and np.abs(h).max() <= 1 / math.sqrt(300) and np.abs(h).max() > 0.9 / math.sqrt(300)


def test_python_random_gauss_with_negative_sigma_is_scaled_normal():
    # The authors' mutation draws random.gauss(0, s * w) with w < 0 possible: it is s w N(0, 1).
    r1, r2 = random.Random(3), random.Random(3)
    assert r1.gauss(0, -2.0) == pytest.approx(-2.0 * r2.gauss(0, 1.0))
