"""The learner of ``erl.actor`` / ``pderl.actor: authors``: TERL's TD3 learner with the actor
ERL's and PDERL's authors tuned their operators on (128-128, LayerNorm, tanh).

The network itself, :class:`~terl_ray.core.nets.AuthorsActor` (with its flat layout and
forward pass on given tensors, :func:`~terl_ray.core.nets.authors_layout` and
:func:`~terl_ray.core.nets.authors_normalised`), is a plain module in :mod:`terl_ray.core.nets`,
where a policy file of ``arch`` "authors" loads it without knowing any method; its module
docstring says what the authors built (``ShawK91/Evolutionary-Reinforcement-Learning`` and
``crisbodnar/pderl``, ``core/ddpg.py`` ``Actor``) and in which order the parameters lie.
Those names are re-exported here.

:class:`AuthorsActorLearner` is TERL's :class:`~terl_ray.core.td3.TD3Learner` with this
actor: the critic, its update and every TD3 setting are unchanged; the target policy's
action and the actor's step go through the module (autograd for the actor's gradient)
instead of the hand-written ReLU path, so it runs eagerly (no ``td3.cuda_graphs``). It
uses the TD3 learner's public surface only (its action box, critic layer views, Adam and
polyak steps, the overridable ``update_step``), no private attribute.
"""

from __future__ import annotations

from dataclasses import is_dataclass, replace
from typing import Sequence

import numpy as np
import torch

from terl_ray.core.nets import (AUTHORS_HIDDEN, LN_EPS, AuthorsActor, AuthorsLayerNorm, authors_layout,
                                authors_normalised, authors_num_params, layer_norm)
from terl_ray.core.td3 import TD3Learner, make_adam, clone_module, critic_grads, q_head


class AuthorsActorLearner(TD3Learner):
    """:class:`~terl_ray.core.td3.TD3Learner` with :class:`~terl_ray.core.nets.AuthorsActor`
    as actor (and actor target); the critic, the TD3 update rule and every setting are TD3's.

    The actor is initialised from its own stream (``seed`` + 1 after the TD3 networks'),
    the critic exactly as the TD3 learner of the same seed initialises it.
    """

    def __init__(self, obs_dim: int, act_dim: int, act_low: Sequence[float], act_high: Sequence[float], cfg,
                 seed: int, hidden: Sequence[int] = AUTHORS_HIDDEN):
        if bool(getattr(cfg, "cuda_graphs", False)):
            raise ValueError("the authors' actor (erl.actor / pderl.actor: authors) runs eagerly: "
                             "set td3.cuda_graphs: false")
        precision = getattr(cfg, "precision", "float32")
        if precision == "bf16":
            raise ValueError("the authors' actor (erl.actor / pderl.actor: authors) trains in float32 only: "
                             "set td3.precision: float32")
        if precision == "auto":  # its update has no bf16 path: 'auto' is float32 here
            cfg = replace(cfg, precision="float32") if is_dataclass(cfg) else cfg
        super().__init__(obs_dim, act_dim, act_low, act_high, cfg, seed)
        low, high = np.asarray(act_low, np.float32), np.asarray(act_high, np.float32)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed) + 1)
            self.actor = AuthorsActor(obs_dim, act_dim, (high - low) / 2.0, (high + low) / 2.0, hidden)
        self.actor.to(self.device)
        self.actor_target = clone_module(self.actor)
        self.actor_opt = make_adam(self.actor.parameters(), cfg.actor_lr, self.device, False)
        self.rebind()  # the views, Adam kernels and polyak lists follow the new actor

    def update_step(self, x, obs, rew, nd, next_obs, eps, dq, actor_step: bool):
        """TD3's update (the parent's ``update_step``) with the actor as a module: the target
        policy's smoothed action from the target actor; the critic step as TD3's; every
        ``policy_delay``-th update the actor's step on -Q1(s, pi(s)).mean() (autograd,
        gradient for the actor only) and polyak on both targets."""
        cfg = self.cfg
        noise = (eps * cfg.policy_noise).clamp_(-cfg.noise_clip, cfg.noise_clip).mul_(self.action_scale)
        a = torch.clamp_(self.actor_target(next_obs).add_(noise), self.action_low, self.action_high)
        h = torch.cat([next_obs, a], dim=1).expand(2, -1, -1)
        ct = self.critic_target_layers
        for w, b in ct[:-1]:
            h = torch.baddbmm(b, h, w).relu_()
        y = torch.addcmul(rew, nd, q_head(ct[-1][1], h, ct[-1][0]).amin(dim=0))
        grads, sq = critic_grads(self.critic_layers, self.critic_weights_t, x, y)
        self.critic_adam_step(grads)
        if not actor_step:
            return sq, None
        params = list(self.actor.parameters())
        with torch.enable_grad():
            q = self.critic.q1(obs, self.actor(obs))
            grads = torch.autograd.grad(-q.mean(), params)
        self.actor_adam_step(list(grads))
        self.polyak_update()
        return sq, q.detach().float().sum()


__all__ = ["AUTHORS_HIDDEN", "AuthorsActor", "AuthorsActorLearner", "AuthorsLayerNorm", "LN_EPS", "authors_layout",
           "authors_normalised", "authors_num_params", "layer_norm"]
