"""PDERL's two gradient-based operators as pure functions on flat actor vectors (torch).

``crisbodnar/pderl`` (read, not copied): ``core/mod_neuro_evo.py`` ``SSNE.distilation_crossover``
and ``SSNE.proximal_mutate``, ``core/ddpg.py`` ``GeneticAgent.update_parameters`` (the
imitation step). Everything here takes flat float32 vectors in ``terl_ray.core.td3.Actor``'s
layout (:func:`terl_ray.algorithms.operators.actor_layout`), or with ``arch`` 'authors' in
the authors' LayerNorm actor's (:class:`terl_ray.core.nets.AuthorsActor`; LayerNorm's gamma and beta
are 1-D, so the proximal mutation leaves them as it leaves the biases, as the authors'
genome excludes them), numpy arrays of states and a
``numpy.random.Generator`` (or a seed), and returns new arrays; no Ray, no learner. Each
runs where it is asked to (an EA member's worker; the targets on the RL agent, which holds
the critic).

The actor's output here is the *normalised* action ``tanh(net(s))`` in [-1, 1]: the
authors' actors end in tanh and act in a ``NormalizedActions`` environment, so both the
imitation loss and the sensitivities are measured on that output. Our actor then scales
it to the action box (``tanh(.) * scale + bias``); the critic is given the scaled action.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
import torch

Layout = Sequence[tuple[int, ...]]


def _tensors(x: np.ndarray, layout: Layout, grad: bool) -> list[torch.Tensor]:
    flat = torch.tensor(np.asarray(x, np.float32))
    out, i = [], 0
    for shape in layout:
        n = math.prod(shape)
        out.append(flat[i:i + n].reshape(shape).clone().requires_grad_(grad))
        i += n
    if i != flat.numel():
        raise ValueError(f"layout holds {i} parameters, the vector {flat.numel()}")
    return out


def _obs(x: np.ndarray) -> torch.Tensor:
    """A float32 tensor of its own (arrays from Ray's object store are read-only)."""
    return torch.tensor(np.asarray(x, np.float32))


def _flat(params: Sequence[torch.Tensor]) -> np.ndarray:
    return torch.cat([p.detach().reshape(-1) for p in params]).numpy().astype(np.float32)


def normalised_policy(params: Sequence[torch.Tensor], obs: torch.Tensor, arch: str = "td3") -> torch.Tensor:
    """``tanh`` of the actor's MLP (ReLU between layers), before scaling to the action box:
    ``terl_ray.core.td3.Actor`` without its last ``* scale + bias``. ``arch`` 'authors':
    the authors' LayerNorm tanh actor (:func:`terl_ray.core.nets.authors_normalised`)."""
    if arch == "authors":
        from terl_ray.core.nets import authors_normalised

        return authors_normalised(params, obs)
    h = obs
    pairs = list(zip(params[0::2], params[1::2]))
    for k, (w, b) in enumerate(pairs):
        h = torch.nn.functional.linear(h, w, b)
        if k < len(pairs) - 1:
            h = torch.relu(h)
    return torch.tanh(h)


def policy_actions(x: np.ndarray, layout: Layout, obs: np.ndarray, arch: str = "td3") -> np.ndarray:
    """Normalised actions of the flat actor ``x`` on ``obs`` (no gradients)."""
    with torch.no_grad():
        return normalised_policy(_tensors(x, layout, False), _obs(obs), arch).numpy()


# --------------------------------------------------------------------------- distillation crossover


def distillation_targets(a1: np.ndarray, a2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """``GeneticAgent.update_parameters``' imitation targets: on each state the first
    parent's action where the critic values it higher (``p1_q - p2_q > 0``), else the
    second's (``p2_q - p1_q >= 0``). The parents and the critic do not change during a
    distillation, so the choice per state is the same in every epoch and is made once."""
    better_first = (np.asarray(q1).reshape(-1) - np.asarray(q2).reshape(-1)) > 0.0
    return np.where(better_first[:, None], a1, a2).astype(np.float32)


def choose_targets(x1: np.ndarray, x2: np.ndarray, layout: Layout, obs: np.ndarray,
                   q1_of: Callable[[np.ndarray, np.ndarray], np.ndarray], arch: str = "td3") -> np.ndarray:
    """The targets of :func:`distillation_targets` with ``q1_of(obs, normalised actions)``
    the RL critic (our TD3's Q1; it scales the actions to the box itself)."""
    a1, a2 = policy_actions(x1, layout, obs, arch), policy_actions(x2, layout, obs, arch)
    return distillation_targets(a1, a2, q1_of(obs, a1), q1_of(obs, a2))


def imitation_loss(a: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``GeneticAgent.update_parameters``: ``sum((a - target)^2) + mean(a^2)`` over the
    batch (a sum, not a mean, of the squared errors, as the code has it)."""
    return torch.sum((a - target) ** 2) + torch.mean(a ** 2)


def distill(child: np.ndarray, layout: Layout, obs: np.ndarray, targets: np.ndarray, rng: np.random.Generator,
            epochs: int = 12, batch_size: int = 128, lr: float = 1e-3, arch: str = "td3") -> tuple[np.ndarray, dict]:
    """``SSNE.distilation_crossover``'s training of the child (a copy of the less fit parent,
    ``hard_update(new_agent.actor, gene2.actor)``) from a fresh ``Adam(lr=1e-3)``:
    ``epochs`` (12) passes of ``len(memory) // batch`` steps, ``batch = min(128, len)``,
    each on ``batch`` states drawn without replacement (``random.sample``) from the child's
    memory, minimising :func:`imitation_loss` against the per-state targets.

    Returns (child, {"steps", "mse_first", "mse_last"}: the mean squared error of the first and last step).
    """
    obs_t, tgt_t = _obs(obs), _obs(targets)
    params = _tensors(child, layout, True)
    opt = torch.optim.Adam(params, lr=lr)
    n = len(obs_t)
    bs = min(int(batch_size), n)
    iters = n // bs if bs else 0
    mses: list[float] = []
    for _ in range(int(epochs)):
        for _ in range(iters):
            idx = torch.as_tensor(rng.choice(n, size=bs, replace=False))
            a = normalised_policy(params, obs_t[idx], arch)
            loss = imitation_loss(a, tgt_t[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            if not mses:
                mses.append(float(torch.mean((a.detach() - tgt_t[idx]) ** 2)))
    last = (float(torch.mean((normalised_policy(params, obs_t[idx], arch).detach() - tgt_t[idx]) ** 2))
            if iters else None)
    return _flat(params), {"steps": int(epochs) * iters, "mse_first": mses[0] if mses else None, "mse_last": last}


# --------------------------------------------------------------------------- proximal mutation


def output_sensitivity(x: np.ndarray, layout: Layout, obs: np.ndarray, arch: str = "td3") -> np.ndarray:
    """``SSNE.proximal_mutate``'s ``scaling`` before its floors: for every weight-matrix entry
    w (biases excluded, as ``extract_parameters`` excludes every tensor that is not 2-D),
    ``sqrt(sum_k (sum_b d a_bk / d w)^2)``: one backward pass per action dimension k with
    ``grad_output[:, k] = 1`` over the batch (the summed-gradient variant of Lehman et
    al.'s safe mutations). Flat over the weight matrices in layout order."""
    params = _tensors(x, layout, True)
    weights = [p for p in params if p.dim() == 2]
    out = normalised_policy(params, _obs(obs), arch)
    rows = []
    for k in range(out.shape[1]):
        g = torch.autograd.grad(out[:, k].sum(), weights, retain_graph=True)
        rows.append(torch.cat([gi.reshape(-1) for gi in g]))
    jac = torch.stack(rows)
    return torch.sqrt((jac ** 2).sum(0)).numpy()


def proximal_mutation(x: np.ndarray, layout: Layout, obs: np.ndarray, mag: float, rng: np.random.Generator,
                      floor: float = 0.01, arch: str = "td3") -> tuple[np.ndarray, dict]:
    """``SSNE.proximal_mutate``: ``delta ~ N(0, mag^2)`` per weight-matrix entry, divided by
    the sensitivity :func:`output_sensitivity` on ``obs`` (the member's recent states, at
    most ``mutation_batch_size`` = 256 of them), where a sensitivity of exactly 0 counts as
    1 and any other below ``floor`` (0.01) as ``floor``; biases are left as they are.
    Returns (mutant, {"mean_abs_change", "scaling_min", "scaling_max"})."""
    scaling = output_sensitivity(x, layout, obs, arch).astype(np.float32)
    scaling[scaling == 0] = 1.0
    scaling[scaling < floor] = floor
    delta = (rng.standard_normal(scaling.size) * mag).astype(np.float32) / scaling
    y = np.array(x, np.float32, copy=True)
    i = j = 0
    for shape in layout:
        n = math.prod(shape)
        if len(shape) == 2:
            y[i:i + n] += delta[j:j + n]
            j += n
        i += n
    return y, {"mean_abs_change": float(np.mean(np.abs(delta))), "scaling_min": float(scaling.min()),
               "scaling_max": float(scaling.max())}


__all__ = ["choose_targets", "distill", "distillation_targets", "imitation_loss", "normalised_policy",
           "output_sensitivity", "policy_actions", "proximal_mutation"]
