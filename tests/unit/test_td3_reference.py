"""The fast TD3 update against a plain float64 TD3, on every device present.

The reference and the comparison live in ``tests/unit/td3_reference.py`` (shared with
``benchmarks/gpu_check.py``; its docstring explains what is compared and the
tolerances). Every case runs on the CPU, on CUDA when a CUDA device is visible, and on
CUDA with ``td3.cuda_graphs`` (skipped cleanly without one).

(One ``updates`` call with k batches equals k calls of one, bit for bit:
``test_td3.py::test_updates_over_k_batches_consume_them_in_order``.)
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from terl_ray.core.config import TD3Config
from tests.unit.td3_reference import (
    CPU,
    FLIP_LIMIT_HOPPER,
    FLIP_LIMIT_SMALL,
    D,
    HOPPER,
    SMALL,
    RefState,
    adam_state,
    actor_to_ref,
    all_state_tensors,
    critic_to_ref,
    learner_noise,
    make_batch,
    policy,
    reference_update,
    run_two_updates,
    small_cases,
)


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    # As the learners run (td3.torch_threads = 1): OpenMP threads on a busy shared
    # machine make these small products tens of times slower.
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


CFG = TD3Config(hidden_sizes=(32, 24), batch_size=SMALL.batch)
_NO_CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
# (td3.device, td3.cuda_graphs): the CPU always; CUDA eager and CUDA graphs where present.
DEVICES = [
    pytest.param(("cpu", False), id="cpu"),
    pytest.param(("cuda", False), id="cuda", marks=_NO_CUDA),
    pytest.param(("cuda", True), id="cuda-graphs", marks=_NO_CUDA),
]


def on(cfg: TD3Config, device) -> TD3Config:
    dev, graphs = device
    return replace(cfg, device=dev, cuda_graphs=graphs)


# --------------------------------------------------------------------------- tests

CASES = [pytest.param(cfg, seed, id=name) for name, cfg, seed in small_cases(TD3Config())]
assert CASES[0].values[0] == CFG


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("cfg,seed", CASES)
def test_two_updates_match_float64_reference(cfg, seed, device):
    _, differ = run_two_updates(on(cfg, device), seed)
    assert differ <= FLIP_LIMIT_SMALL  # entries where Adam's step is ill-conditioned stay rare


@pytest.mark.parametrize("device", DEVICES[:2])
def test_reference_sees_noise_and_action_clipping(device):
    # The 'clipping' case really exercises both clips (so the comparison covers them),
    # with the noise each device's generator draws.
    cfg, seed = CASES[1].values
    cfg = on(cfg, device)
    lrn = SMALL.learner(cfg, seed)
    s = RefState(lrn)
    eps = learner_noise(s, SMALL)
    assert (eps.abs() * cfg.policy_noise > cfg.noise_clip).any()
    t = {k: torch.tensor(v[0], dtype=D) for k, v in make_batch(SMALL, 100 * seed).items()}
    low, high, scale, bias = SMALL.bounds()
    raw = policy(s.actor_t, t["next_obs"], scale, bias) + torch.clamp(eps * cfg.policy_noise, -cfg.noise_clip,
                                                                       cfg.noise_clip) * scale
    assert ((raw < low) | (raw > high)).any()


@pytest.mark.parametrize("device", DEVICES)
def test_hopper_sizes_match_float64_reference(device):
    # The benchmark's sizes: 256-256 networks, batch 256, Hopper's 11 obs / 3 actions.
    _, differ = run_two_updates(on(TD3Config(), device), 4, HOPPER)
    assert differ <= FLIP_LIMIT_HOPPER


# --------------------------------------------------------------------------- bf16


def rel_err(got, want):
    got, want = got.to(CPU, D), want.to(CPU, D)
    return float((got - want).norm() / want.norm().clamp_min(1e-30))


def _cat(ts):
    return torch.cat([t.reshape(-1).to(CPU, D) for t in ts])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("sp,cfg,seed", [pytest.param(SMALL, CFG, 5, id="32-24"),
                                         pytest.param(HOPPER, TD3Config(), 6, id="hopper")])
def test_bf16_stays_close_and_keeps_float32_state(sp, cfg, seed, device, monkeypatch):
    """precision='bf16': the matrix products read bfloat16 operands (8 significant bits:
    u = 2^-8 = 0.4% per rounding, more where a sum cancels or a ReLU mask flips), except
    the critics' float32 output layer; the master weights, gradients and Adam state stay
    float32 (derived bounds on Q and the action: ``test_td3_bf16.py``). Against the same float64 reference, at bf16 tolerance (observed values
    in brackets, seeds 5-8, both sizes): losses within 1% [0.15%]; all critic (actor)
    gradients together within 10% relative norm [7%]; the Adam step of all weights
    together within 35% [25%: Adam's first steps are ~lr * sign(g), and the sign of the
    smallest gradients flips with bf16 rounding; a random direction would be ~140%]; no
    weight further than 2 lr from the reference's (a flipped step). Then 50 more
    updates: every state tensor is float32 and finite. (On CUDA the bounds are the
    CPU's: both accumulate bf16 products in float32.)"""
    monkeypatch.setenv("TERL_BF16_ANY_CPU", "1")  # the numerics, on any CPU
    cfg = on(replace(cfg, precision="bf16"), device)
    lrn = sp.learner(cfg, seed)
    for j in range(2):
        batch = make_batch(sp, 100 * seed + j)
        before = RefState(lrn)
        ref = reference_update(before, batch, cfg, sp)
        lrn.updates(batch)
        assert lrn.last_losses["critic_loss"] == pytest.approx(ref["critic_loss"], rel=1e-2)
        m, _, _ = adam_state(lrn.critic_opt, lrn.critic.parameters(), critic_to_ref)
        grads = _cat((a - 0.9 * b) / 0.1 for q in range(2) for la, lb in zip(m[q], before.critic_adam[0][q])
                     for a, b in zip(la, lb))
        assert rel_err(grads, _cat(t for key in ("critic_grads", "critic_grads2") for wb in ref[key] for t in wb)) < 0.1
        got = _cat(t for q in critic_to_ref(list(lrn.critic.parameters())) for wb in q for t in wb)
        want = _cat(t for q in ref["q"] for wb in q for t in wb)
        old = _cat(t for q in before.q for wb in q for t in wb)
        assert rel_err(got - old, want - old) < 0.35
        assert (got - want).abs().max() <= 2.01 * cfg.critic_lr
        if ref["actor_step"]:
            assert lrn.last_losses["actor_loss"] == pytest.approx(ref["actor_loss"], rel=1e-2, abs=1e-3)
            am, _, _ = adam_state(lrn.actor_opt, lrn.actor.parameters(), actor_to_ref)
            grads = _cat((a - 0.9 * b) / 0.1 for la, lb in zip(am, before.actor_adam[0]) for a, b in zip(la, lb))
            assert rel_err(grads, _cat(t for wb in ref["actor_grads"] for t in wb)) < 0.1
            got = _cat(t for wb in actor_to_ref(lrn.actor.parameters()) for t in wb)
            want, old = _cat(t for wb in ref["actor"] for t in wb), _cat(t for wb in before.actor for t in wb)
            assert rel_err(got - old, want - old) < 0.35
            assert (got - want).abs().max() <= 2.01 * cfg.actor_lr
    for j in range(5):
        lrn.updates({k: np.repeat(v, 10, axis=0) for k, v in make_batch(sp, 7 + j).items()})
    assert lrn.total_it == 52
    for t in all_state_tensors(lrn):
        assert t.dtype == torch.float32 and torch.isfinite(t).all()


@pytest.mark.parametrize("device", DEVICES)
def test_bf16_keeps_q_and_the_td_error_in_float32(device, monkeypatch):
    """Large returns: Q near 1000 (a bfloat16 Q would be a multiple of 4 there) while the
    TD error is O(1). The critics' output layer runs in float32, so the loss (the mean
    squared TD error) still matches the float64 reference to 1%."""
    monkeypatch.setenv("TERL_BF16_ANY_CPU", "1")
    cfg = on(replace(CFG, precision="bf16"), device)
    lrn = SMALL.learner(cfg, 9)
    with torch.no_grad():
        for c in (lrn.critic, lrn.critic_target):
            c.biases[-1].add_(1000.0)
    batch = make_batch(SMALL, 900)
    # r = 1000 - gamma (1 - term) 1000 + N(0, 1): y - Q = O(1).
    batch["rew"] = (1000.0 - cfg.discount * 1000.0 * (1 - batch["term"]) + batch["rew"]).astype(np.float32)
    before = RefState(lrn)
    ref = reference_update(before, batch, cfg, SMALL)
    assert 0.1 < ref["critic_loss"] < 100
    lrn.updates(batch)
    assert lrn.last_losses["critic_loss"] == pytest.approx(ref["critic_loss"], rel=1e-2)


def test_precision_is_validated():
    from terl_ray.algorithms.config import run_config
    from terl_ray.core.config import ConfigError

    with pytest.raises(ConfigError, match="td3.precision"):
        run_config({"td3": {"precision": "fp16"}})
    assert run_config({"td3": {"precision": "bf16"}}).td3.precision == "bf16"
    assert run_config({"td3": {"precision": "auto"}}).td3.precision == "auto"
    with pytest.raises(ValueError, match="precision"):
        SMALL.learner(replace(CFG, precision="float16"), 0)
