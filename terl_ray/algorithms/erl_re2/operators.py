"""ERL-Re2's operators on linear policy heads, as pure functions (numpy only).

Source (read, not copied): ``yeshenpy/ERL-Re2``, ``core/mod_neuro_evo.py``
``SSNE.crossover_inplace`` and ``SSNE.mutate_inplace`` on linear policy heads (its epoch
is ERL's, :func:`terl_ray.algorithms.operators.ssne_epoch`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from terl_ray.algorithms.operators import layer_views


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
    (w1, b1), (w2, b2) = layer_views(c1, head_layout(embed_dim, act_dim)), layer_views(c2, head_layout(embed_dim, act_dim))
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
    w, _ = layer_views(y, head_layout(embed_dim, act_dim))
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


__all__ = ["HeadMutationParams", "head_layout", "linear_init", "re2_crossover", "re2_mutate"]
