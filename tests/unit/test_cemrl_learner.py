"""CEM-RL's gradient phase (terl_ray.algorithms.cemrl.learner) against a plain autograd
implementation of es_grad.py's CriticTD3.update and Actor.update on one batch."""

from __future__ import annotations

import numpy as np
import torch

from terl_ray.algorithms.cemrl.learner import train_members
from terl_ray.core.config import TD3Config
from terl_ray.core.td3 import TD3Learner

OBS, ACT = 3, 2
LOW, HIGH = np.array([-2.0, -1.0]), np.array([2.0, 1.0])


def plain_actor(layers, obs, scale, bias):
    h = obs
    for k, (w, b) in enumerate(layers):
        h = h @ w.T + b
        h = torch.relu(h) if k < len(layers) - 1 else torch.tanh(h)
    return h * scale + bias


def plain_q(ws, bs, obs, act, q):
    h = torch.cat([obs, act], 1)
    for k, (w, b) in enumerate(zip(ws, bs)):
        h = h @ w[q] + b[q, 0]
        if k < len(ws) - 1:
            h = torch.relu(h)
    return h


def test_one_critic_and_one_actor_step_match_autograd():
    cfg = TD3Config(hidden_sizes=(16, 16), batch_size=32, critic_lr=1e-3, actor_lr=1e-3)
    lr = TD3Learner(OBS, ACT, LOW, HIGH, cfg, seed=3)
    rng = np.random.default_rng(0)
    n = 32
    batch = {"obs": rng.normal(size=(1, n, OBS)), "act": rng.uniform(-1, 1, size=(1, n, ACT)),
             "rew": rng.normal(size=(1, n, 1)), "next_obs": rng.normal(size=(1, n, OBS)),
             "term": (rng.random((1, n, 1)) < 0.2).astype(np.float64)}
    batch = {k: v.astype(np.float32) for k, v in batch.items()}
    member = (lr.get_actor_flat() + rng.normal(0, 0.1, lr.actor_num_params())).astype(np.float32)

    # ---- the reference, float64, from the learner's starting state
    f64 = torch.float64
    ws = [w.detach().to(f64).clone().requires_grad_(True) for w in lr.critic.weights]
    bs = [b.detach().to(f64).clone().requires_grad_(True) for b in lr.critic.biases]
    wts = [w.detach().to(f64).clone() for w in lr.critic_target.weights]
    bts = [b.detach().to(f64).clone() for b in lr.critic_target.biases]
    shapes = [tuple(p.shape) for p in lr.actor.parameters()]
    vec = torch.tensor(member, dtype=f64)
    params, i = [], 0
    for s in shapes:
        k = int(np.prod(s))
        params.append(vec[i:i + k].view(s).clone().requires_grad_(True))
        i += k
    layers = list(zip(params[0::2], params[1::2]))
    scale = torch.tensor((HIGH - LOW) / 2, dtype=f64)
    bias = torch.tensor((HIGH + LOW) / 2, dtype=f64)
    t = {k: torch.tensor(v[0], dtype=f64) for k, v in batch.items()}
    g = torch.Generator()
    g.set_state(lr.gen.get_state())
    eps = torch.randn((n, ACT), generator=g).to(f64)
    with torch.no_grad():  # the member's *current* actor is the target policy (es_grad.py)
        noise = (eps * cfg.policy_noise).clamp(-cfg.noise_clip, cfg.noise_clip) * scale
        a2 = torch.max(torch.min(plain_actor(layers, t["next_obs"], scale, bias) + noise,
                                 torch.tensor(HIGH, dtype=f64)), torch.tensor(LOW, dtype=f64))
        q_t = torch.min(plain_q(wts, bts, t["next_obs"], a2, 0), plain_q(wts, bts, t["next_obs"], a2, 1))
        y = t["rew"] + cfg.discount * (1 - t["term"]) * q_t
    loss = sum(((plain_q(ws, bs, t["obs"], t["act"], q) - y) ** 2).mean() for q in (0, 1))
    copt = torch.optim.Adam(ws + bs, lr=cfg.critic_lr)
    copt.zero_grad()
    loss.backward()
    copt.step()
    aopt = torch.optim.Adam(params, lr=cfg.actor_lr)  # fresh, as es_grad.py makes it
    aloss = -plain_q([w.detach() for w in ws], [b.detach() for b in bs], t["obs"],
                     plain_actor(layers, t["obs"], scale, bias), 0).mean()
    aopt.zero_grad()
    aloss.backward()
    aopt.step()
    ref_actor = torch.cat([p.detach().reshape(-1) for p in params]).numpy()
    ref_target = [(1 - cfg.tau) * wt + cfg.tau * w.detach() for wt, w in zip(wts, ws)]

    # ---- ours
    (out,), updates = train_members(lr, lambda k: [batch] * (k > 0), [member], critic_steps=1, actor_steps=1)
    assert updates == 2
    np.testing.assert_allclose(out, ref_actor, rtol=1e-4, atol=1e-6)
    for w, r in zip(lr.critic.weights, ws):
        np.testing.assert_allclose(w.detach().numpy(), r.detach().numpy(), rtol=1e-4, atol=1e-6)
    for w, r in zip(lr.critic_target.weights, ref_target):
        np.testing.assert_allclose(w.detach().numpy(), r.numpy(), rtol=1e-4, atol=1e-6)


def test_each_member_gets_a_fresh_adam_and_the_critic_persists():
    cfg = TD3Config(hidden_sizes=(8, 8), batch_size=16)
    lr = TD3Learner(OBS, ACT, LOW, HIGH, cfg, seed=1)
    rng = np.random.default_rng(1)
    batch = {"obs": rng.normal(size=(1, 16, OBS)), "act": rng.uniform(-1, 1, (1, 16, ACT)),
             "rew": rng.normal(size=(1, 16, 1)), "next_obs": rng.normal(size=(1, 16, OBS)),
             "term": np.zeros((1, 16, 1))}
    batch = {k: v.astype(np.float32) for k, v in batch.items()}
    x = lr.get_actor_flat()
    critic0 = [w.detach().clone() for w in lr.critic.weights]
    outs, updates = train_members(lr, lambda k: [batch] * (k > 0), [x, x], critic_steps=1, actor_steps=1)
    assert updates == 4
    assert not np.array_equal(outs[0], x) and not np.array_equal(outs[0], outs[1])  # critic moved in between
    assert all(not torch.equal(a, b) for a, b in zip(critic0, lr.critic.weights))
    # A fresh Adam: its step count is that of the last member alone.
    steps = {int(s["step"]) for s in lr.actor_opt.state.values()}
    assert steps == {1}
