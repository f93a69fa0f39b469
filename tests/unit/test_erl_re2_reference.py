"""ERL-Re2's learner against a plain float64 reading of the authors' update, one batch.

The reference and its tolerances are in ``tests/unit/erl_re2_reference.py``. Two
consecutive updates of one ``TD3.train`` call: iteration 0 (PeVFA, critic, RL head,
encoder with the PeVFA term, polyak) and iteration 1 (PeVFA and critic only); both the
RL head and an EA head are drawn, so every branch of the update runs.
"""

from __future__ import annotations


import numpy as np
import pytest
import torch

from terl_ray.algorithms.config import ERLRe2Config
from terl_ray.algorithms.erl_re2.learner import ERLRe2Learner
from tests.unit.erl_re2_reference import (RefState, assert_close, assert_weights_close, learner_grads,
                                          reference_update)

OBS, ACT, K_EA, BATCH = 5, 2, 3, 32
LOW, HIGH = (-1.0, 0.0), (1.0, 3.0)  # max_action (1, 1.5), bias (0, 1.5): not symmetric
CFG = ERLRe2Config(encoder_sizes=(16, 12), critic_sizes=(16, 12), pevfa_sizes=(16, 10), pr=8, batch_size=BATCH, K=2)


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _setup(seed: int, cfg=CFG):
    lrn = ERLRe2Learner(OBS, ACT, LOW, HIGH, cfg, "cpu", seed)
    rng = np.random.default_rng(seed)
    heads = rng.uniform(-0.3, 0.3, (K_EA, lrn.head_size)).astype(np.float32)
    batch = {"obs": rng.normal(size=(BATCH, OBS)), "act": rng.uniform(LOW, HIGH, (BATCH, ACT)),
             "rew": rng.normal(size=(BATCH, 1)), "next_obs": rng.normal(size=(BATCH, OBS)),
             "term": (rng.random((BATCH, 1)) < 0.2).astype(np.float64)}
    return lrn, heads, {k: np.asarray(v, np.float32) for k, v in batch.items()}


def _dims(lrn):
    low, high = torch.tensor(LOW, dtype=torch.float64), torch.tensor(HIGH, dtype=torch.float64)
    return OBS, ACT, lrn.embed_dim, (high - low) / 2, (high + low) / 2


def _compare(lrn, R, before: RefState, out: dict, actor_step: bool) -> int:
    flips = 0
    pairs = [("pevfa", lrn.pevfa_opt, lrn.pevfa, before.m_pevfa, R.pevfa, "g_pevfa"),
             ("critic", lrn.critic_opt, lrn.critic, before.m_critic, R.critic, "g_critic")]
    if actor_step:
        pairs += [("head", lrn.head_opt, lrn.head, before.m_head, R.head, "g_head"),
                  ("encoder", lrn.encoder_opt, lrn.encoder, before.m_enc, R.enc, "g_encoder")]
    for name, opt, mod, m_before, want, gkey in pairs:
        g = learner_grads(opt, mod, m_before)
        assert_close(f"grad {name}", g, out[gkey])
        flips += assert_weights_close(name, dict(mod.named_parameters()), want, out[gkey], CFG.lr)
    for name, mod, want in (("encoder_target", lrn.encoder_target, R.enc_t), ("head_target", lrn.head_target, R.head_t),
                            ("critic_target", lrn.critic_target, R.critic_t), ("pevfa_target", lrn.pevfa_target, R.pevfa_t)):
        assert_weights_close(name, dict(mod.named_parameters()), want, None, CFG.lr)
    return flips


@pytest.mark.parametrize("seed,evo_active,pv,enc", [
    (0, True, K_EA, [K_EA, 1]),  # PeVFA on the RL head; encoder's PeVFA term on the RL head and EA head 1
    (1, True, 0, [2, 0]),
    (2, False, 1, [0, K_EA]),  # before the EA's first evaluation: no PeVFA term in the encoder's loss
])
def test_two_updates_match_float64_reference(seed, evo_active, pv, enc):
    lrn, heads, batch = _setup(seed)
    tb = {k: torch.as_tensor(v) for k, v in batch.items()}
    th = torch.as_tensor(heads)
    flips = 0
    for it in (0, 1):
        eps = torch.randn((BATCH, ACT), generator=torch.Generator().manual_seed(10 * seed + it))
        if it == 0:  # make the smoothing-noise clip bite on some entries
            eps[0, 0], eps[1, 1] = 4.0, -4.0
        before = RefState(lrn)
        R = RefState(lrn)
        want = reference_update(R, CFG, _dims(lrn), batch, it, eps, pv, enc, heads, evo_active)
        got = lrn.update(tb, it, eps, pv, enc, th, evo_active)
        for key in ("pevfa_loss", "critic_loss") + (("actor_loss",) if it == 0 else ()):
            assert got[key] == pytest.approx(want[key], rel=1e-4, abs=1e-6), key
        assert ("actor_loss" in got) == (it == 0)
        flips += _compare(lrn, R, before, want, actor_step=it == 0)
    assert flips <= 3


def test_encoder_gradient_goes_through_the_stepped_head():
    # The authors' order: the head steps, then the encoder's loss is back-propagated through
    # a graph whose saved head weight that step changed in place. The reference forms that
    # term by hand; here, the same update with the head's step made void (lr 0 for the head
    # only would change nothing else) must give a different encoder gradient.
    lrn, heads, batch = _setup(3)
    tb, th = {k: torch.as_tensor(v) for k, v in batch.items()}, torch.as_tensor(heads)
    eps = torch.zeros((BATCH, ACT))
    other = ERLRe2Learner(OBS, ACT, LOW, HIGH, CFG, "cpu", 3)
    for g in other.head_opt.param_groups:
        g["lr"] = 0.0
    b1, b2 = RefState(lrn), RefState(other)
    lrn.update(tb, 0, eps, 0, [0], th, False)
    other.update(tb, 0, eps, 0, [0], th, False)
    g1 = learner_grads(lrn.encoder_opt, lrn.encoder, b1.m_enc)
    g2 = learner_grads(other.encoder_opt, other.encoder, b2.m_enc)
    assert any(not torch.allclose(g1[n], g2[n], rtol=1e-6, atol=0) for n in g1)
    # ... by a small amount (one Adam step of the head, lr 1e-3, on weights of ~0.02)
    diff = sum(float(((g1[n] - g2[n]) ** 2).sum()) for n in g1) ** 0.5
    norm = sum(float((g1[n] ** 2).sum()) for n in g1) ** 0.5
    assert 0 < diff < 0.25 * norm


def test_pevfa_reads_the_head_in_chunks_of_ls_plus_one():
    # param.reshape([-1, ls + 1]) cuts (weight row-major, bias) into act runs of ls + 1
    # numbers: moving only the *last* weight of row 0 changes chunk 0, and moving the bias
    # of action 0 (in the last chunk) changes the embedding like any other entry.
    lrn, heads, _ = _setup(4)
    h = torch.as_tensor(heads[0])
    e0 = lrn.pevfa.embed(lrn.pevfa.emb1, h)
    ls = lrn.embed_dim
    chunks = h.reshape(-1, ls + 1)
    assert chunks.shape == (ACT, ls + 1)
    assert torch.equal(chunks[0, :ls], h[:ls]) and chunks[0, ls] == h[ls]  # row 1's first weight ends chunk 0
    h2 = h.clone()
    h2[-ACT] += 1.0  # bias of action 0
    assert not torch.allclose(lrn.pevfa.embed(lrn.pevfa.emb1, h2), e0)


def test_updates_count_the_iterations_of_one_call_and_keep_state():
    lrn, heads, batch = _setup(5)
    k = 3
    batches = {key: np.stack([v] * k) for key, v in batch.items()}
    assert lrn.updates(batches, 0, heads, True) == k
    assert set(lrn.last_losses) == {"pevfa_loss", "critic_loss", "actor_loss", "encoder_loss"}
    # checkpoint round trip: the next chunk continues identically
    other = ERLRe2Learner(OBS, ACT, LOW, HIGH, CFG, "cpu", 99)
    other.load_state_dict(lrn.state_dict())
    lrn.updates(batches, k, heads, True)
    other.updates(batches, k, heads, True)
    assert np.array_equal(lrn.get_actor_flat(), other.get_actor_flat())
    assert all(torch.equal(a, b) for a, b in zip(lrn.pevfa.parameters(), other.pevfa.parameters()))


def test_policy_vector_round_trip_and_release():
    lrn, heads, _ = _setup(6)
    flat = lrn.get_actor_flat()
    assert flat.size == lrn.encoder_size + lrn.head_size
    other = ERLRe2Learner(OBS, ACT, LOW, HIGH, CFG, "cpu", 7)
    other.set_actor_flat(flat)
    obs = np.ones(OBS, np.float32)
    assert np.array_equal(other.act(obs), lrn.act(obs))
    other.release_critic()
    assert other.critic is None and other.pevfa is None
    st = other.state_dict()
    third = ERLRe2Learner(OBS, ACT, LOW, HIGH, CFG, "cpu", 8)
    third.load_state_dict(st)
    assert third.critic is None and np.array_equal(third.get_actor_flat(), flat)
    a = lrn.act(obs)
    assert np.all(a >= np.array(LOW)) and np.all(a <= np.array(HIGH))


def test_noisy_act_is_the_clean_action_plus_scaled_gaussian_noise_clipped():
    lrn, _, _ = _setup(9)
    obs = np.linspace(-1, 1, OBS).astype(np.float32)
    clean = lrn.act(obs)
    low, high = np.array(LOW, np.float32), np.array(HIGH, np.float32)
    scale = (high - low) / 2  # max_action (1, 1.5), float32 as the learner keeps it
    for sigma in (0.1, 5.0):  # small noise, and noise that the bounds must clip (draws 2.04, -2.56)
        by_hand = np.clip(clean + np.random.default_rng(3).normal(0.0, 1.0, ACT).astype(np.float32) * sigma * scale,
                          low, high)
        noisy = lrn.act(obs, sigma, np.random.default_rng(3))
        assert noisy.dtype == np.float32
        np.testing.assert_array_equal(noisy, by_hand)
    assert np.array_equal(lrn.act(obs, 0.0, None), clean)
    with pytest.raises(ValueError, match="Generator"):
        lrn.act(obs, 0.1, None)


def test_rl_head_starts_small_and_pevfa_bootstrap_is_the_min():
    lrn, heads, batch = _setup(8)
    fresh = torch.nn.Linear(lrn.embed_dim, ACT)
    assert float(lrn.head.weight.detach().abs().max()) <= 0.1 / np.sqrt(lrn.embed_dim) + 1e-7
    assert float(fresh.weight.detach().abs().max()) > 0.1 / np.sqrt(lrn.embed_dim)
    vals = lrn.pevfa_values(batch["obs"][:2], heads[:2])
    for i in range(2):
        s = torch.as_tensor(batch["obs"][i:i + 1])
        th = torch.as_tensor(heads[i])
        w, b = lrn._head_wb(th)
        with torch.no_grad():
            a = torch.tanh(torch.nn.functional.linear(lrn.encoder(s), w, b)) * lrn._scale + lrn._bias
            q1, q2 = lrn.pevfa(s, a, th)
        assert vals[i] == pytest.approx(float(torch.min(q1, q2)), rel=1e-6)
