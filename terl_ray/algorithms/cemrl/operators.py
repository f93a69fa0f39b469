"""CEM-RL's evolution strategy as pure functions on flat weight vectors: sepCEM's sample
and refit, and its weights.

Source (read, not copied): ``apourchot/CEM-RL``, ``ES.py`` class ``sepCEM`` (``__init__``,
``ask``, ``tell``). No Ray, no torch; every draw comes from the generator passed in (see
:mod:`terl_ray.algorithms.operators` for how the authors' draws map to it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np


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


__all__ = ["CEMRefit", "cem_weights", "sepcem_initial_elite", "sepcem_refit", "sepcem_sample"]
