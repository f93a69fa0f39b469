"""Networks shared by more than one module, with no method in them.

- :class:`AuthorsLayerNorm`: ``gamma (x - mean) / (std + eps) + beta`` with the unbiased
  std, the layer norm of ``yeshenpy/ERL-Re2``'s ``core/ddpg.py`` (read, not copied), the
  same as ERL's and PDERL's authors' (``ShawK91/Evolutionary-Reinforcement-Learning`` and
  ``crisbodnar/pderl``, ``core/ddpg.py`` ``LayerNorm``);
- :class:`Encoder`: a state encoder, Linear -> LayerNorm -> tanh per layer (tanh alone
  without the norm): ERL-Re2's shared state embedding, and the encoder of a policy file
  of ``arch`` "encoder_head" (:mod:`terl_ray.core.policy`);
- :class:`AuthorsActor`: the actor ERL's and PDERL's authors tuned their operators on
  (``erl.actor`` / ``pderl.actor: authors``), 128-128 with that LayerNorm, tanh; with
  :func:`authors_layout`, :func:`authors_normalised` and :func:`authors_num_params`, its
  flat vector's shapes and its forward pass on those tensors. Its learner (TD3's critic
  and update with this actor) is :class:`terl_ray.algorithms.erl.actor.AuthorsActorLearner`;
  the policy files of ``arch`` "authors" load it from here.

Its users: ERL-Re2's learner (:mod:`terl_ray.algorithms.erl_re2.learner`), the authors'
actor's learner and the ERL family's operators, and the policy files; the parameter names
(``layers.<k>.weight``, ``net.<k>.weight``, ``gamma``, ``beta``) are what they store, so
they do not change.

The authors' actor (``ShawK91/Evolutionary-Reinforcement-Learning`` ``core/ddpg.py``
``Actor`` at ``6019399f``, and ``crisbodnar/pderl`` ``core/ddpg.py`` ``Actor``, ``ls`` =
128, read, not copied): ``Linear(obs, 128)``, their ``LayerNorm`` (the *unbiased* std over
the features, eps 1e-6), tanh; the same again at 128; ``Linear(128, act)``, tanh; the
output layer scaled by 0.1 at initialisation (``init=True``). Their operators (N(0, 1)
resets, x10 super mutation, proximal mutation's sensitivities) were tuned on it; ours
default to TD3's 256-256 ReLU actor (``td3``). Here, as for every actor of this package,
tanh's output is scaled to the action box (``* scale + bias``; the authors' tasks act in
[-1, 1] through a normalising wrapper). The parameters, in ``parameters()`` order (the
flat vector's), are per hidden layer the linear weight (out, in) and bias, then
LayerNorm's gamma and beta, and last the output layer's weight and bias
(:func:`authors_layout`); ERL's operators mutate only the weight matrices and cross the
1-D tensors (biases, gamma, beta) element-wise, as their ``mod_neuro_evo.py`` does with
every parameter of the torch module; PDERL's proximal mutation perturbs the weight
matrices only (its genome excludes LayerNorm).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch
from torch import nn

#: The authors' hidden widths (ERL: l1 = l2 = 128; PDERL: ls = 128).
AUTHORS_HIDDEN = (128, 128)
#: Their LayerNorm's eps, added to the std.
LN_EPS = 1e-6


class AuthorsLayerNorm(nn.Module):
    """``core/ddpg.py`` ``LayerNorm``: ``gamma (x - mean) / (std + eps) + beta`` over the
    last axis, ``std`` unbiased (torch's ``Tensor.std`` default), eps 1e-6. (It is not
    ``nn.LayerNorm``, which divides by sqrt(biased variance + eps).)"""

    def __init__(self, features: int, eps: float = LN_EPS):
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(features))
        self.beta = nn.Parameter(torch.zeros(features))
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mean = x.mean(-1, keepdim=True)
        std = x.std(-1, keepdim=True)
        return self.gamma * (x - mean) / (std + self.eps) + self.beta


class Encoder(nn.Module):
    """``shared_state_embedding``: Linear -> LN -> tanh, twice (400, ls)."""

    def __init__(self, obs_dim: int, sizes: Sequence[int], layer_norm: bool):
        super().__init__()
        self.layers = nn.ModuleList()
        dims = [obs_dim, *sizes]
        for a, b in zip(dims, dims[1:]):
            self.layers.append(nn.Linear(a, b))
            if layer_norm:
                self.layers.append(AuthorsLayerNorm(b))
        self.layer_norm = layer_norm

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        x = s
        for m in self.layers:
            x = m(x)
            if isinstance(m, AuthorsLayerNorm) or not self.layer_norm:
                x = torch.tanh(x)
        return x


def layer_norm(x: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor, eps: float = LN_EPS) -> torch.Tensor:
    """:class:`AuthorsLayerNorm`'s forward pass on given tensors (the same ops in the same order)."""
    mean = x.mean(-1, keepdim=True)
    std = x.std(-1, keepdim=True)
    return gamma * (x - mean) / (std + eps) + beta


class AuthorsActor(nn.Module):
    """128-128 tanh actor with the authors' LayerNorm; tanh output scaled to the box."""

    def __init__(self, obs_dim: int, act_dim: int, scale: np.ndarray, bias: np.ndarray,
                 hidden: Sequence[int] = AUTHORS_HIDDEN):
        super().__init__()
        dims = [int(obs_dim), *map(int, hidden)]
        layers: list[nn.Module] = []
        for a, b in zip(dims, dims[1:]):
            layers += [nn.Linear(a, b), AuthorsLayerNorm(b), nn.Tanh()]
        layers.append(nn.Linear(dims[-1], int(act_dim)))
        self.net = nn.Sequential(*layers)
        with torch.no_grad():  # ddpg.py Actor(init=True): the output layer scaled by 0.1
            self.net[-1].weight.mul_(0.1)
            self.net[-1].bias.mul_(0.1)
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))
        self.register_buffer("bias", torch.as_tensor(bias, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs)) * self.scale + self.bias


def authors_layout(obs_dim: int, act_dim: int, hidden: Sequence[int] = AUTHORS_HIDDEN) -> list[tuple[int, ...]]:
    """Shapes of :class:`AuthorsActor`'s tensors in flat order: per hidden layer W (out,
    in), b, gamma, beta; then the output layer's W and b."""
    dims = [int(obs_dim), *map(int, hidden)]
    out: list[tuple[int, ...]] = []
    for a, b in zip(dims, dims[1:]):
        out += [(b, a), (b,), (b,), (b,)]
    return out + [(int(act_dim), dims[-1]), (int(act_dim),)]


def authors_normalised(params: Sequence[torch.Tensor], obs: torch.Tensor) -> torch.Tensor:
    """``tanh`` output of :class:`AuthorsActor` before its scaling to the box, from its
    tensors in :func:`authors_layout` order (PDERL's operators work on it)."""
    n_hidden = (len(params) - 2) // 4
    if len(params) != 4 * n_hidden + 2:
        raise ValueError(f"{len(params)} tensors are not an authors actor's (4 per hidden layer + 2)")
    h = obs
    for i in range(n_hidden):
        w, b, g, be = params[4 * i: 4 * i + 4]
        h = torch.tanh(layer_norm(torch.nn.functional.linear(h, w, b), g, be))
    w, b = params[-2:]
    return torch.tanh(torch.nn.functional.linear(h, w, b))


def authors_num_params(obs_dim: int, act_dim: int, hidden: Sequence[int] = AUTHORS_HIDDEN) -> int:
    return sum(math.prod(s) for s in authors_layout(obs_dim, act_dim, hidden))


__all__ = ["AUTHORS_HIDDEN", "AuthorsActor", "AuthorsLayerNorm", "Encoder", "LN_EPS", "authors_layout",
           "authors_normalised", "authors_num_params", "layer_norm"]
