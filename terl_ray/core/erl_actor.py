"""The actor ERL's and PDERL's authors tuned their operators on, for ``erl.actor`` /
``pderl.actor: authors``: 128-128, LayerNorm, tanh.

``ShawK91/Evolutionary-Reinforcement-Learning`` (``core/ddpg.py`` ``Actor``, at ``6019399f``)
and ``crisbodnar/pderl`` (``core/ddpg.py`` ``Actor``, ``ls`` = 128) build the same actor
(read, not copied): ``Linear(obs, 128)``, their own ``LayerNorm`` (``gamma * (x - mean) /
(std + 1e-6) + beta`` with the *unbiased* std over the features), tanh; the same again at
128; ``Linear(128, act)``, tanh; the RL agent's output layer scaled by 0.1 at
initialisation (``init=True``). Their operators (N(0, 1) resets, x10 super mutation,
proximal mutation's sensitivities) were tuned on it; ours default to TD3's 256-256 ReLU
actor (``td3``).

Here, as for every actor of this package, tanh's output is scaled to the action box
(``* scale + bias``; the authors' tasks act in [-1, 1] through a normalising wrapper). The
parameters, in ``parameters()`` order (the flat vector's), are per hidden layer the
linear weight (out, in) and bias, then LayerNorm's gamma and beta, and last the output
layer's weight and bias (:func:`authors_layout`); ERL's operators mutate only the weight
matrices and cross the 1-D tensors (biases, gamma, beta) element-wise, as their
``mod_neuro_evo.py`` does with every parameter of the torch module; PDERL's proximal
mutation perturbs the weight matrices only (its genome excludes LayerNorm).

:class:`AuthorsActorLearner` is TERL's :class:`~terl_ray.core.td3.TD3Learner` with this
actor: the critic, its update and every TD3 setting are unchanged; the target policy's
action and the actor's step go through the module (autograd for the actor's gradient)
instead of the hand-written ReLU path, so it runs eagerly (no ``td3.cuda_graphs``).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch
from torch import nn

from terl_ray.core.td3 import TD3Learner, make_adam, clone_module, critic_grads, q_head

#: The authors' hidden widths (ERL: l1 = l2 = 128; PDERL: ls = 128).
AUTHORS_HIDDEN = (128, 128)
#: Their LayerNorm's eps, added to the std.
LN_EPS = 1e-6


class AuthorsLayerNorm(nn.Module):
    """The authors' layer normalisation: ``gamma * (x - mean) / (std + eps) + beta`` over
    the last axis, ``std`` unbiased (torch's ``Tensor.std`` default), eps 1e-6. (It is not
    ``nn.LayerNorm``, which divides by sqrt(biased variance + eps).)"""

    def __init__(self, features: int, eps: float = LN_EPS):
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(features))
        self.beta = nn.Parameter(torch.zeros(features))
        self.eps = float(eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return layer_norm(x, self.gamma, self.beta, self.eps)


def layer_norm(x: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor, eps: float = LN_EPS) -> torch.Tensor:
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


class AuthorsActorLearner(TD3Learner):
    """:class:`~terl_ray.core.td3.TD3Learner` with :class:`AuthorsActor` as actor (and
    actor target); the critic, the TD3 update rule and every setting are TD3's.

    The actor is initialised from its own stream (``seed`` + 1 after the TD3 networks'),
    the critic exactly as the TD3 learner of the same seed initialises it.
    """

    def __init__(self, obs_dim: int, act_dim: int, act_low: Sequence[float], act_high: Sequence[float], cfg,
                 seed: int, hidden: Sequence[int] = AUTHORS_HIDDEN):
        if bool(getattr(cfg, "cuda_graphs", False)):
            raise ValueError("the authors' actor (erl.actor / pderl.actor: authors) runs eagerly: "
                             "set td3.cuda_graphs: false")
        super().__init__(obs_dim, act_dim, act_low, act_high, cfg, seed)
        low, high = np.asarray(act_low, np.float32), np.asarray(act_high, np.float32)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed) + 1)
            self.actor = AuthorsActor(obs_dim, act_dim, (high - low) / 2.0, (high + low) / 2.0, hidden)
        self.actor.to(self.device)
        self.actor_target = clone_module(self.actor)
        self.actor_opt = make_adam(self.actor.parameters(), cfg.actor_lr, self.device, False)
        self._bind()

    def _step(self, x, obs, rew, nd, next_obs, eps, dq, actor_step: bool):
        """TD3's update (the parent's ``_step``) with the actor as a module: the target
        policy's smoothed action from the target actor; the critic step as TD3's; every
        ``policy_delay``-th update the actor's step on -Q1(s, pi(s)).mean() (autograd,
        gradient for the actor only) and polyak on both targets."""
        cfg = self.cfg
        noise = (eps * cfg.policy_noise).clamp_(-cfg.noise_clip, cfg.noise_clip).mul_(self._scale)
        a = torch.clamp_(self.actor_target(next_obs).add_(noise), self._low, self._high)
        h = torch.cat([next_obs, a], dim=1).expand(2, -1, -1)
        for w, b in self._ct[:-1]:
            h = torch.baddbmm(b, h, w).relu_()
        y = torch.addcmul(rew, nd, q_head(self._ct[-1][1], h, self._ct[-1][0]).amin(dim=0))
        grads, sq = critic_grads(self._c, self._c_wt, x, y)
        self._critic_adam.step(self._f32(grads))
        if not actor_step:
            return sq, None
        params = list(self.actor.parameters())
        with torch.enable_grad():
            q = self.critic.q1(obs, self.actor(obs))
            grads = torch.autograd.grad(-q.mean(), params)
        self._actor_adam.step(self._f32(list(grads)))
        torch._foreach_lerp_(self._tgt, self._src, cfg.tau)
        return sq, q.detach().float().sum()


__all__ = ["AUTHORS_HIDDEN", "AuthorsActor", "AuthorsActorLearner", "AuthorsLayerNorm", "authors_layout",
           "authors_normalised", "authors_num_params", "layer_norm"]
