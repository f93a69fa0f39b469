"""TD3Learner checked against hand computations in float64 on a tiny network."""

from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn

from terl_ray.core.config import TD3Config
from terl_ray.core.td3 import Actor, TD3Learner, TwinCritic

OBS, ACT = 3, 2
LOW, HIGH = np.array([-1.0, 0.0], np.float32), np.array([1.0, 3.0], np.float32)  # scale (1, 1.5), bias (0, 1.5)
SCALE, BIAS = (HIGH - LOW) / 2, (HIGH + LOW) / 2
CFG = TD3Config(hidden_sizes=(5, 4), batch_size=8)
EPS = 1e-8  # torch Adam's default


def learner(cfg=CFG, seed=0) -> TD3Learner:
    return TD3Learner(OBS, ACT, LOW, HIGH, cfg, seed)


def batches(k=1, B=8, seed=0, term=None) -> dict[str, np.ndarray]:
    g = np.random.default_rng(seed)
    out = {
        "obs": g.normal(size=(k, B, OBS)),
        "act": g.uniform(LOW, HIGH, size=(k, B, ACT)),
        "rew": g.normal(size=(k, B, 1)),
        "next_obs": g.normal(size=(k, B, OBS)),
        "term": (g.random((k, B, 1)) < 0.5).astype(np.float64) if term is None else np.full((k, B, 1), term),
    }
    return {key: v.astype(np.float32) for key, v in out.items()}


# --------------------------------------------------------------------------- float64 reference


def actor_layers(actor: Actor) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(W, b) of each Linear, float64 copies with W shaped (out, in)."""
    return [(m.weight.detach().double().clone(), m.bias.detach().double().clone())
            for m in actor.net if isinstance(m, nn.Linear)]


def critic_layers(critic: TwinCritic, q: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(W, b) of critic q's layers, float64 copies with W shaped (out, in)."""
    return [(w[q].detach().double().t().clone(), b[q, 0].detach().double().clone())
            for w, b in zip(critic.weights, critic.biases)]


def mlp(layers, x):
    for k, (w, b) in enumerate(layers):
        x = x @ w.T + b
        if k < len(layers) - 1:
            x = torch.relu(x)
    return x


def pi(layers, obs):
    return torch.tanh(mlp(layers, obs)) * torch.tensor(SCALE, dtype=torch.float64) + torch.tensor(
        BIAS, dtype=torch.float64)


def hand_target(lrn: TD3Learner, batch: dict, gen_state: torch.Tensor, cfg=CFG, j=0):
    """y = r + gamma (1 - term) min_q Q'_q(s', clip(pi'(s') + clip(sigma eps, -c, c) max_a, low, high))."""
    d = {k: torch.tensor(v[j], dtype=torch.float64) for k, v in batch.items()}
    g = torch.Generator()
    g.set_state(gen_state)
    eps = torch.randn(d["act"].shape, generator=g).double()  # the learner's draw, in float32
    scale = torch.tensor(SCALE, dtype=torch.float64)
    noise = torch.clamp(eps * cfg.policy_noise, -cfg.noise_clip, cfg.noise_clip) * scale
    a_next = pi(actor_layers(lrn.actor_target), d["next_obs"]) + noise
    a_next = torch.minimum(torch.maximum(a_next, torch.tensor(LOW, dtype=torch.float64)),
                           torch.tensor(HIGH, dtype=torch.float64))
    x = torch.cat([d["next_obs"], a_next], dim=1)
    q1 = mlp(critic_layers(lrn.critic_target, 0), x)
    q2 = mlp(critic_layers(lrn.critic_target, 1), x)
    y = d["rew"] + cfg.discount * (1.0 - d["term"]) * torch.minimum(q1, q2)
    info = {"noise_clipped": bool((eps.abs() * cfg.policy_noise > cfg.noise_clip).any()),
            "action_clipped": bool(((a_next == torch.tensor(LOW).double()) | (a_next == torch.tensor(HIGH).double()))
                                   .any())}
    return y, d, info


def hand_critic_loss_and_grads(lrn: TD3Learner, batch: dict, gen_state, cfg=CFG):
    """MSE(Q1, y) + MSE(Q2, y) with the online critic, and its gradient per critic tensor."""
    y, d, info = hand_target(lrn, batch, gen_state, cfg)
    x = torch.cat([d["obs"], d["act"]], dim=1)
    params = [critic_layers(lrn.critic, q) for q in (0, 1)]
    flat = [t.requires_grad_() for layers in params for wb in layers for t in wb]
    loss = ((mlp(params[0], x) - y) ** 2).mean() + ((mlp(params[1], x) - y) ** 2).mean()
    grads = torch.autograd.grad(loss, flat)
    return loss.item(), params, grads, y, info


def adam_first_step(p: torch.Tensor, g: torch.Tensor, lr: float) -> torch.Tensor:
    """Adam's first step from zero moments: p - lr * g / (|g| + eps) (bias corrections cancel)."""
    return p - lr * g / (g.abs() + EPS)


def assert_first_adam_step(new: torch.Tensor, old: torch.Tensor, grad: torch.Tensor, lr: float):
    new, old, grad = new.double(), old.double(), grad.double()
    clear = grad.abs() > 1e-4  # where the sign of g is not at float32 rounding level
    assert clear.any()
    torch.testing.assert_close(new[clear], adam_first_step(old, grad, lr)[clear], rtol=0, atol=lr * 1e-3)
    assert ((new - old).abs() <= lr * (1 + 1e-3)).all()


# --------------------------------------------------------------------------- critic target / loss


@pytest.mark.parametrize("cfg", [CFG, replace(CFG, policy_noise=1.0, noise_clip=1.2, discount=0.9)])
def test_critic_target_and_loss_match_hand_computation(cfg):
    lrn = learner(cfg)
    b = batches(seed=1)
    gen_state = lrn.gen.get_state()
    loss, params, grads, y, info = hand_critic_loss_and_grads(lrn, b, gen_state, cfg)
    if cfg.policy_noise == 1.0:  # the clipping branches are exercised
        assert info["noise_clipped"] and info["action_clipped"]
    old_critic = [t.detach().clone() for layers in params for wb in layers for t in wb]
    assert lrn.updates(b) == 1
    assert lrn.last_losses["critic_loss"] == pytest.approx(loss, rel=1e-5, abs=1e-7)
    # The critic's first Adam step follows the gradient of that loss (so y is right too).
    new = critic_layers(lrn.critic, 0) + critic_layers(lrn.critic, 1)
    new_flat = [t for wb in new for t in wb]
    for n_, o, g in zip(new_flat, old_critic, grads):
        assert_first_adam_step(n_, o, g, cfg.critic_lr)


def test_terminated_stops_bootstrapping_truncation_bootstraps():
    b_term, b_trunc = batches(seed=2, term=1.0), batches(seed=2, term=0.0)
    l1, l0 = learner(), learner()
    s = l1.gen.get_state()
    y_term, _, _ = hand_target(l1, b_term, s)
    y_trunc, _, _ = hand_target(l0, b_trunc, s)
    rew = torch.tensor(b_term["rew"][0], dtype=torch.float64)
    torch.testing.assert_close(y_term, rew)  # term = 1: y = r exactly
    assert (y_trunc - rew).abs().min() > 1e-3  # term = 0 (truncation): the target bootstraps
    loss_term = hand_critic_loss_and_grads(l1, b_term, s)[0]
    loss_trunc = hand_critic_loss_and_grads(l0, b_trunc, s)[0]
    assert abs(loss_term - loss_trunc) > 1e-3
    l1.updates(b_term)
    l0.updates(b_trunc)
    assert l1.last_losses["critic_loss"] == pytest.approx(loss_term, rel=1e-5)
    assert l0.last_losses["critic_loss"] == pytest.approx(loss_trunc, rel=1e-5)


def test_critic_loss_is_sum_of_two_mses_in_float32():
    lrn = learner(seed=3)
    b = batches(seed=3)
    y, _, _ = hand_target(lrn, b, lrn.gen.get_state())
    obs, act = torch.tensor(b["obs"][0]), torch.tensor(b["act"][0])
    with torch.no_grad():
        q = lrn.critic(obs, act)
    want = nn.functional.mse_loss(q[0], y.float()) + nn.functional.mse_loss(q[1], y.float())
    lrn.updates(b)
    assert lrn.last_losses["critic_loss"] == pytest.approx(want.item(), rel=1e-5)


def test_updates_over_k_batches_consume_them_in_order():
    # updates() on k stacked batches equals k single updates on the same batches.
    a, c = learner(seed=4), learner(seed=4)
    b = batches(k=3, seed=4)
    assert a.updates(b) == 3
    for j in range(3):
        c.updates({k: v[j : j + 1] for k, v in b.items()})
    for p, q in zip(a.state_dict()["critic"].values(), c.state_dict()["critic"].values()):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    assert a.total_it == c.total_it == 3


# --------------------------------------------------------------------------- twin critic


def test_twin_critic_equals_two_separate_mlps():
    torch.manual_seed(0)
    crit = TwinCritic(OBS, ACT, (6, 5))
    mlps = []
    for q in range(2):
        layers = [nn.Linear(a, b) for a, b in zip([OBS + ACT, 6, 5], [6, 5, 1])]
        with torch.no_grad():
            for lin, w, b in zip(layers, crit.weights, crit.biases):
                lin.weight.copy_(w[q].t())
                lin.bias.copy_(b[q, 0])
        mlps.append(nn.Sequential(layers[0], nn.ReLU(), layers[1], nn.ReLU(), layers[2]))
    obs, act = torch.randn(7, OBS), torch.randn(7, ACT)
    out = crit(obs, act)
    assert out.shape == (2, 7, 1)
    x = torch.cat([obs, act], 1)
    torch.testing.assert_close(out[0], mlps[0](x))
    torch.testing.assert_close(out[1], mlps[1](x))
    torch.testing.assert_close(crit.q1(obs, act), mlps[0](x))
    assert not torch.allclose(out[0], out[1])  # two different critics


def test_twin_critic_init_is_nn_linear_like():
    torch.manual_seed(1)
    crit = TwinCritic(OBS, ACT, (64,))
    for w, b in zip(crit.weights, crit.biases):
        fan_in = w.shape[1]
        bound = 1 / np.sqrt(fan_in)
        assert w.abs().max() <= bound and b.abs().max() <= bound
        assert w.abs().max() > 0.8 * bound  # uniform over the whole range, not a narrower one
        assert not torch.equal(w[0], w[1])


# --------------------------------------------------------------------------- actor step, delay, polyak


def test_policy_delay_actor_and_targets_move_every_second_update():
    lrn = learner(seed=5)
    b1, b2 = batches(seed=5), batches(B=64, seed=6)
    with torch.no_grad():  # shift Q2 so that Q1 and Q2 cross on b2: the actor must follow Q1, not min(Q1, Q2)
        o2 = torch.tensor(b2["obs"][0])
        q = lrn.critic(o2, lrn.actor(o2))
        lrn.critic.biases[-1][1] += (q[0] - q[1]).median()
    actor0 = lrn.get_actor_flat()
    at0 = [p.clone() for p in lrn.actor_target.parameters()]
    ct0 = [p.clone() for p in lrn.critic_target.parameters()]
    c0 = [p.clone() for p in lrn.critic.parameters()]

    lrn.updates(b1)  # total_it 1: critic only
    assert lrn.total_it == 1 and "actor_loss" not in lrn.last_losses
    np.testing.assert_array_equal(lrn.get_actor_flat(), actor0)
    for p, q in zip(lrn.actor_target.parameters(), at0):
        assert torch.equal(p, q)
    for p, q in zip(lrn.critic_target.parameters(), ct0):
        assert torch.equal(p, q)
    assert any(not torch.equal(p, q) for p, q in zip(lrn.critic.parameters(), c0))

    # Actor's objective on b2 with the actor as it is and the critic *after* the 2nd critic step.
    obs = torch.tensor(b2["obs"][0], dtype=torch.float64)
    actor_old = actor_layers(lrn.actor)
    lrn.updates(b2)  # total_it 2: critic, actor, both targets
    assert lrn.total_it == 2 and "actor_loss" in lrn.last_losses
    q1 = critic_layers(lrn.critic, 0)
    flat = [t.requires_grad_() for wb in actor_old for t in wb]
    x = torch.cat([obs, pi(actor_old, obs)], 1)
    a_loss = -mlp(q1, x).mean()
    diff = (mlp(q1, x) - mlp(critic_layers(lrn.critic, 1), x)).detach()
    assert (diff > 0).any() and (diff < 0).any()  # so Q1 differs from min(Q1, Q2) on this batch
    assert lrn.last_losses["actor_loss"] == pytest.approx(a_loss.item(), rel=1e-5)
    grads = torch.autograd.grad(a_loss, flat)
    new = [t for wb in actor_layers(lrn.actor) for t in wb]
    for n_, o, g in zip(new, flat, grads):
        assert_first_adam_step(n_, o.detach(), g, CFG.actor_lr)
    # Polyak: target <- (1 - tau) target + tau online, for actor and critic.
    tau = CFG.tau
    for p, old, src in zip(lrn.actor_target.parameters(), at0, lrn.actor.parameters()):
        torch.testing.assert_close(p, (1 - tau) * old + tau * src, rtol=1e-6, atol=1e-7)
    for p, old, src in zip(lrn.critic_target.parameters(), ct0, lrn.critic.parameters()):
        torch.testing.assert_close(p, (1 - tau) * old + tau * src, rtol=1e-6, atol=1e-7)

    actor2 = lrn.get_actor_flat()
    lrn.updates(batches(seed=7))  # total_it 3: actor unchanged again
    np.testing.assert_array_equal(lrn.get_actor_flat(), actor2)
    lrn.updates(batches(seed=8))  # total_it 4: moves
    assert not np.array_equal(lrn.get_actor_flat(), actor2)


def test_policy_delay_counts_over_the_learners_life():
    # Two calls of one update each behave like one call of two updates.
    a, c = learner(seed=9), learner(seed=9)
    b = batches(k=2, seed=9)
    a.updates(b)
    c.updates({k: v[:1] for k, v in b.items()})
    c.updates({k: v[1:] for k, v in b.items()})
    np.testing.assert_array_equal(a.get_actor_flat(), c.get_actor_flat())
    assert not np.array_equal(a.get_actor_flat(), learner(seed=9).get_actor_flat())


# --------------------------------------------------------------------------- weights and state


def test_actor_flat_round_trip():
    lrn = learner(seed=10)
    n = sum(p.numel() for p in lrn.actor.parameters())
    assert lrn.actor_num_params() == n == (OBS * 5 + 5) + (5 * 4 + 4) + (4 * ACT + ACT)
    flat = lrn.get_actor_flat()
    assert flat.shape == (n,) and flat.dtype == np.float32
    # The vector is ordered like actor.parameters().
    np.testing.assert_array_equal(flat[: OBS * 5], lrn.actor.net[0].weight.detach().numpy().ravel())
    target_before = [p.clone() for p in lrn.actor_target.parameters()]
    obs = np.ones(OBS, np.float32)
    a_before = lrn.act(obs)
    new = np.random.default_rng(0).normal(size=n).astype(np.float32)
    lrn.set_actor_flat(new)
    np.testing.assert_array_equal(lrn.get_actor_flat(), new)
    assert not np.allclose(lrn.act(obs), a_before)
    for p, q in zip(lrn.actor_target.parameters(), target_before):  # spec: target left as it is
        assert torch.equal(p, q)
    other = learner(seed=11)
    other.set_actor_flat(new)
    np.testing.assert_array_equal(other.act(obs), lrn.act(obs))
    flat[:] = 0  # the returned vector is a copy
    assert not np.all(lrn.get_actor_flat() == 0)
    with pytest.raises(ValueError):
        lrn.set_actor_flat(new[:-1])


def _bytes_round_trip(s: dict) -> dict:
    bio = io.BytesIO()
    torch.save(s, bio)
    return torch.load(io.BytesIO(bio.getvalue()), weights_only=False)


def _all_tensors(lrn: TD3Learner) -> list[torch.Tensor]:
    mods = [lrn.actor, lrn.actor_target] + ([lrn.critic, lrn.critic_target] if lrn.critic is not None else [])
    return [p for m in mods for p in m.state_dict().values()]


@pytest.mark.parametrize("via_bytes", [True, False])
def test_state_dict_round_trip_gives_identical_subsequent_updates(via_bytes):
    a = learner(seed=12)
    a.updates(batches(k=3, seed=12))  # Adam moments, total_it = 3 (odd: the next step is an actor step)
    s = a.state_dict()
    if via_bytes:
        s = _bytes_round_trip(s)
    c = learner(seed=99)  # different init, different generator
    c.load_state_dict(s)
    assert c.total_it == 3
    for p, q in zip(_all_tensors(a), _all_tensors(c)):
        assert torch.equal(p, q)
    more = batches(k=4, seed=13)
    a.updates(more)
    c.updates(more)
    for p, q in zip(_all_tensors(a), _all_tensors(c)):
        assert torch.equal(p, q)
    assert a.last_losses == c.last_losses
    assert torch.equal(a.gen.get_state(), c.gen.get_state())


def test_same_seed_same_learner_and_global_rng_untouched():
    state = torch.get_rng_state()
    a, c = learner(seed=14), learner(seed=14)
    b = batches(k=2, seed=14)
    a.updates(b)
    c.updates(b)
    assert torch.equal(torch.get_rng_state(), state)
    for p, q in zip(_all_tensors(a), _all_tensors(c)):
        assert torch.equal(p, q)
    d = learner(seed=15)
    assert not np.array_equal(learner(seed=14).get_actor_flat(), d.get_actor_flat())


# --------------------------------------------------------------------------- acting


def test_act_within_bounds_and_noise_scaled_by_max_action():
    lrn = learner(seed=16)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(500, OBS)).astype(np.float32) * 5
    clean = np.stack([lrn.act(o) for o in obs])
    assert clean.shape == (500, ACT) and clean.dtype == np.float32
    assert (clean >= LOW).all() and (clean <= HIGH).all()
    noisy = np.stack([lrn.act(o, 3.0, rng) for o in obs])  # huge noise: clipping must hold
    assert (noisy >= LOW).all() and (noisy <= HIGH).all()
    assert (noisy == LOW).any() and (noisy == HIGH).any()
    # Small noise: N(0, sigma * max_action) per dimension, max_action = (1, 1.5).
    o = np.zeros(OBS, np.float32)
    lrn.set_actor_flat(np.zeros(lrn.actor_num_params(), np.float32))  # action = bias = (0, 1.5)
    np.testing.assert_allclose(lrn.act(o), BIAS)
    d = np.stack([lrn.act(o, 0.1, rng) for _ in range(4000)]) - BIAS
    np.testing.assert_allclose(d.std(axis=0), 0.1 * SCALE, rtol=0.06)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=0.01)
    # Same generator state, same noise.
    assert np.array_equal(lrn.act(o, 0.1, np.random.default_rng(5)), lrn.act(o, 0.1, np.random.default_rng(5)))
    with pytest.raises(ValueError):
        lrn.act(o, 0.1, None)


# --------------------------------------------------------------------------- stage 2


def test_release_critic():
    lrn = learner(seed=17)
    lrn.updates(batches(seed=17))
    actor = lrn.get_actor_flat()
    lrn.release_critic()
    assert lrn.critic is None and lrn.critic_target is None and lrn.critic_opt is None
    with pytest.raises(RuntimeError):
        lrn.updates(batches(seed=18))
    np.testing.assert_array_equal(lrn.get_actor_flat(), actor)  # the actor still acts and moves
    lrn.act(np.zeros(OBS, np.float32))
    lrn.set_actor_flat(actor * 2)
    s = _bytes_round_trip(lrn.state_dict())
    assert s["has_critic"] is False and "critic" not in s
    other = learner(seed=19)
    other.load_state_dict(s)
    assert other.critic is None
    np.testing.assert_array_equal(other.get_actor_flat(), actor * 2)
    with pytest.raises(RuntimeError):  # a released learner cannot take a critic back
        lrn.load_state_dict(_bytes_round_trip(learner(seed=20).state_dict()))
