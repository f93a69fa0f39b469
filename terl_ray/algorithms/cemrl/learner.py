"""CEM-RL's gradient phase, run inside the individual that holds the shared critic.

``apourchot/CEM-RL`` ``es_grad.py`` (main loop, ``--use_td3``), for each of the first
``n_grad`` members of a generation, in order:

1. the shared actor is set to the member (``actor.set_params(es_params[i])``) and gets a
   fresh Adam (``actor.optimizer = torch.optim.Adam(...)``);
2. ``actor_steps // n_grad`` critic updates (``CriticTD3.update(memory, batch_size, actor,
   critic_t)``): TD3's clipped double-Q target with target-policy smoothing, where the
   *target policy is the member's current actor* (``es_grad.py`` passes ``actor``, not
   ``actor_t``), then a polyak step of the critic target; the critic and its Adam persist
   over members and generations;
3. ``actor_steps`` actor updates (``Actor.update``): -Q1(s, pi(s)).mean(), one Adam step
   each, no policy delay (``--policy_freq`` is parsed but not used there);
4. the trained weights go back into the population (``es_params[i] = actor.get_params()``).

``actor_steps`` is the number of environment steps of the previous generation.

Here the learner is our :class:`~terl_ray.core.td3.TD3Learner` (the house's batched twin
critic and hand-written backward, reused through its module-level functions), so each
update is TD3's term for term as in ``td3.py`` (target noise scaled by max_action, as in
sfujim/TD3). The code also polyak-updates an actor target in ``Actor.update``; that
target is reset to each member and never read (the critic's target uses ``actor``), so
it is left out.

Why the critic lives on one individual: the phase is sequential by construction (member
i's critic steps use member i's actor and change the critic member i + 1 trains
against), so it runs as one remote call on the individual that holds the critic, with the
members' flat weights sent in that call and returned by it. Batches come from the shared
buffer ``td3.sample_chunk`` updates at a time. Nothing per step crosses Ray.
"""

from __future__ import annotations

from typing import Callable, Iterable

import numpy as np
import torch

from terl_ray.core.td3 import TD3Learner, actor_grads, make_adam, critic_grads, td3_target


def critic_updates(learner: TD3Learner, chunks: Iterable[dict[str, np.ndarray]]) -> int:
    """``CriticTD3.update`` once per batch, the learner's current actor as target policy,
    then polyak on the critic target only. Returns the number of updates.

    In ``td3.precision`` bf16 the products read the learner's bfloat16 shadows, refreshed
    after each step as in ``TD3Learner.update_step``."""
    cfg = learner.cfg
    tgt = [p.detach() for p in learner.critic_target.parameters()]
    src = [p.detach() for p in learner.critic.parameters()]
    done = 0
    with torch.no_grad():
        learner.refresh_shadows("critic", "actor", "targets")
        for batches in chunks:
            tb = {k: learner.to_tensor(v) for k, v in batches.items()}
            x = learner.to_product_dtype(torch.cat([tb["obs"], tb["act"]], dim=-1))
            nd = torch.rsub(tb["term"], 1.0).mul_(cfg.discount)
            n = x.shape[1]
            next_obs_all = learner.to_product_dtype(tb["next_obs"])
            for xj, rew, ndj, next_obs in zip(x.unbind(0), tb["rew"].unbind(0), nd.unbind(0), next_obs_all.unbind(0)):
                eps = torch.randn((n, learner.act_dim), generator=learner.gen, device=learner.device)
                y = td3_target(learner.actor_layers, learner.critic_target_layers, next_obs, rew, ndj, eps,
                               cfg.policy_noise, cfg.noise_clip, learner.action_scale, learner.action_bias,
                               learner.action_low, learner.action_high)
                grads, _ = critic_grads(learner.critic_layers, learner.critic_weights_t, xj, y)
                learner.critic_adam_step(grads)
                torch._foreach_lerp_(tgt, src, cfg.tau)
                learner.refresh_shadows("critic", "targets")
                done += 1
    return done


def actor_updates(learner: TD3Learner, chunks: Iterable[dict[str, np.ndarray]]) -> int:
    """``Actor.update`` once per batch: an Adam step on -Q1(s, pi(s)).mean()."""
    done = 0
    with torch.no_grad():
        learner.refresh_shadows("critic", "actor")
        for batches in chunks:
            obs_all = learner.to_product_dtype(learner.to_tensor(batches["obs"]))
            n = obs_all.shape[1]
            dq = torch.full((n, 1), -1.0 / n, device=learner.device)
            for obs in obs_all.unbind(0):
                grads, _ = actor_grads(learner.actor_layers, learner.actor_weights, learner.q1_layers,
                                       learner.q1_weights_t, learner.q1_action_weights_t, obs, dq,
                                       learner.action_scale, learner.action_bias)
                learner.actor_adam_step(grads)
                learner.refresh_shadows("actor")
                done += 1
    return done


def train_members(learner: TD3Learner, sample: Callable[[int], Iterable[dict[str, np.ndarray]]],
                  members: list[np.ndarray], critic_steps: int, actor_steps: int) -> tuple[list[np.ndarray], int]:
    """The gradient phase of one generation (module docstring). ``sample(k)`` yields the
    batches of k updates in chunks. Returns (trained members, updates made)."""
    if learner.critic is None:
        raise RuntimeError("this individual released its critic: only the critic holder trains CEM-RL members")
    out, updates = [], 0
    for x in members:
        learner.set_actor_flat(x)
        learner.actor_opt = make_adam(learner.actor.parameters(), learner.cfg.actor_lr, learner.device)  # fresh Adam
        learner.rebind()  # the layer views and Adam kernel follow the new optimiser
        updates += critic_updates(learner, sample(int(critic_steps)))
        updates += actor_updates(learner, sample(int(actor_steps)))
        out.append(learner.get_actor_flat())
    return out, updates
