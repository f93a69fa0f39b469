"""The fast TD3 update against a plain float64 TD3 written out here.

The learner writes forward and backward by hand on plain tensors, batches the twin
critics and calls Adam's fused kernel directly (``terl_ray/td3.py``). This file checks it
against the most direct reading of TD3 (Fujimoto et al. 2018) there is: separate Q1 and
Q2, ``x @ W.T + b`` layers, autograd for the gradients, Adam written as its formula, all
in float64, for two consecutive updates so that both paths run: update 1 is a critic
step only, update 2 (``policy_delay`` = 2) a critic step, an actor step with the critic
after that critic step, and the polyak step of both targets.

(One ``updates`` call with k batches equals k calls of one, bit for bit:
``test_td3.py::test_updates_over_k_batches_consume_them_in_order``.)

Each reference update starts from the learner's own state just before the update
(weights, targets, Adam moments and step counts, and the state of its noise generator,
so the target smoothing noise is the same draw) and the learner is compared after it:
losses, gradients (read back from Adam's first moment, m = b1 m_old + (1 - b1) g),
Adam moments, and every weight.

Tolerances. The learner computes in float32 (unit roundoff u = 6e-8). A dot product of
length K accumulates a relative error of about sqrt(K) u (K u at worst: 256 * 6e-8 =
1.5e-5), and an update chains six layers forward and back, so the float32 result is
within ~1e-5 relative of the exact one; rtol = 1e-4 leaves a margin of ten. Entries that
cancel to near zero (a gradient summed over the batch) carry an absolute error of u
times the size of the terms summed, hence an absolute tolerance tied to each tensor's
scale (1e-5 of its largest entry). Weights move by at most ~lr = 3e-4 per Adam step, so
after an update they agree to float32 rounding of the weights themselves (atol 1e-6).
One exception is allowed: where Adam divides by sqrt(v) + 1e-8 with |g| itself at
float32 rounding level (first step: m / sqrt(v) = g / |g|), the rounding of g may flip
the step; such entries must still equal Adam's formula applied to the learner's own
moments (as every entry must), and they are counted, to stay rare. (At the seeds used
none occurs, and at the small sizes the comparison also passes with rtol = 1e-6.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
import torch

from terl_ray.config import TD3Config
from terl_ray.td3 import TD3Learner

D = torch.float64


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    # As the learners run (td3.torch_threads = 1): OpenMP threads on a busy shared
    # machine make these small products tens of times slower.
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@dataclass(frozen=True)
class Spec:
    obs: int = 5
    act: int = 2
    low: tuple = (-1.0, 0.0)
    high: tuple = (1.0, 3.0)  # max_action (1, 1.5), bias (0, 1.5): not symmetric
    batch: int = 64

    def bounds(self):
        low, high = torch.tensor(self.low, dtype=D), torch.tensor(self.high, dtype=D)
        return low, high, (high - low) / 2, (high + low) / 2

    def learner(self, cfg: TD3Config, seed: int) -> TD3Learner:
        return TD3Learner(self.obs, self.act, self.low, self.high, cfg, seed)


SMALL = Spec()
HOPPER = Spec(obs=11, act=3, low=(-1.0,) * 3, high=(1.0,) * 3, batch=256)  # the benchmark's sizes
CFG = TD3Config(hidden_sizes=(32, 24), batch_size=SMALL.batch)


def make_batch(sp: Spec, seed: int) -> dict[str, np.ndarray]:
    g = np.random.default_rng(seed)
    n = (1, sp.batch)
    return {
        "obs": g.normal(size=(*n, sp.obs)).astype(np.float32),
        "act": g.uniform(sp.low, sp.high, size=(*n, sp.act)).astype(np.float32),
        "rew": g.normal(size=(*n, 1)).astype(np.float32),
        "next_obs": g.normal(size=(*n, sp.obs)).astype(np.float32),
        "term": (g.random((*n, 1)) < 0.3).astype(np.float32),
    }


# --------------------------------------------------------------------------- the reference


class RefState:
    """The learner's state as float64 tensors in the plainest layout: per network a list
    of (W (out, in), b (out,)) layers; Q1 and Q2 separate; Adam moments per tensor."""

    def __init__(self, lrn: TD3Learner):
        d = lambda t: t.detach().to(D).clone()  # noqa: E731
        lin = lambda net: [(d(m.weight), d(m.bias)) for m in net.net if hasattr(m, "weight")]  # noqa: E731

        def twin(c, q):
            return [(d(w[q].t()), d(b[q, 0])) for w, b in zip(c.weights, c.biases)]

        self.actor, self.actor_t = lin(lrn.actor), lin(lrn.actor_target)
        self.q = [twin(lrn.critic, 0), twin(lrn.critic, 1)]
        self.q_t = [twin(lrn.critic_target, 0), twin(lrn.critic_target, 1)]
        self.actor_adam = adam_state(lrn.actor_opt, lrn.actor.parameters(), actor_to_ref)
        self.critic_adam = adam_state(lrn.critic_opt, lrn.critic.parameters(), critic_to_ref)
        self.total_it = lrn.total_it
        self.gen_state = lrn.gen.get_state()


def actor_to_ref(tensors):
    """Actor parameters in ``actor.parameters()`` order -> [(W, b), ...] (already (out, in))."""
    ts = [t.detach().to(D).clone() for t in tensors]
    return [(ts[i], ts[i + 1]) for i in range(0, len(ts), 2)]


def critic_to_ref(tensors):
    """Twin critic tensors in ``critic.parameters()`` order (weights, then biases) ->
    [Q1 layers, Q2 layers] with W (out, in) and b (out,)."""
    ts = [t.detach().to(D).clone() for t in tensors]
    n = len(ts) // 2
    ws, bs = ts[:n], ts[n:]
    return [[(w[q].t().clone(), b[q, 0].clone()) for w, b in zip(ws, bs)] for q in range(2)]


def adam_state(opt, params, to_ref):
    """(m, v, step) in the reference layout; zeros and step 0 before the first step."""
    params = list(params)
    st = [opt.state.get(p, {}) for p in params]
    if not st[0]:
        zeros = [torch.zeros_like(p) for p in params]
        return to_ref(zeros), to_ref(zeros), 0
    return to_ref([s["exp_avg"] for s in st]), to_ref([s["exp_avg_sq"] for s in st]), int(st[0]["step"])


def mlp(layers, x):
    for i, (w, b) in enumerate(layers):
        x = x @ w.T + b
        if i < len(layers) - 1:
            x = torch.relu(x)
    return x


def policy(layers, obs, scale, bias):
    return torch.tanh(mlp(layers, obs)) * scale + bias


def flat(layers):
    return [t for wb in layers for t in wb]


def adam(params, grads, m, v, step, lr, b1=0.9, b2=0.999, eps=1e-8):
    """Adam (Kingma & Ba) as torch defines it: p -= lr / bc1 * m / (sqrt(v) / sqrt(bc2) + eps)."""
    bc1, bc2 = 1 - b1**step, 1 - b2**step
    out_p, out_m, out_v = [], [], []
    for p, g, mm, vv in zip(params, grads, m, v):
        mm = b1 * mm + (1 - b1) * g
        vv = b2 * vv + (1 - b2) * g * g
        out_p.append(p - lr / bc1 * mm / (vv.sqrt() / math.sqrt(bc2) + eps))
        out_m.append(mm)
        out_v.append(vv)
    return out_p, out_m, out_v


def regroup(ts, like):
    """Flat list -> the nested (W, b) layout of ``like``."""
    it = iter(ts)
    if isinstance(like[0], list):
        return [[(next(it), next(it)) for _ in q] for q in like]
    return [(next(it), next(it)) for _ in like]


def reference_update(s: RefState, batch: dict, cfg: TD3Config, sp: Spec):
    """One TD3 update, float64, from the state ``s``. Returns a dict of results."""
    t = {k: torch.tensor(v[0], dtype=D) for k, v in batch.items()}
    low, high, scale, bias = sp.bounds()
    it = s.total_it + 1
    # Target policy smoothing: the learner's N(0, 1) draw (float32), from its generator state.
    g = torch.Generator()
    g.set_state(s.gen_state)
    eps = torch.randn((sp.batch, sp.act), generator=g).to(D)
    noise = torch.clamp(eps * cfg.policy_noise, -cfg.noise_clip, cfg.noise_clip) * scale
    a_next = torch.clamp(policy(s.actor_t, t["next_obs"], scale, bias) + noise, low, high)
    x_next = torch.cat([t["next_obs"], a_next], 1)
    q_next = torch.minimum(mlp(s.q_t[0], x_next), mlp(s.q_t[1], x_next))
    y = t["rew"] + cfg.discount * (1 - t["term"]) * q_next  # only `terminated` stops bootstrapping

    # Critic step: MSE(Q1, y) + MSE(Q2, y).
    q_params = [p.clone().requires_grad_() for p in flat(s.q[0]) + flat(s.q[1])]
    q1, q2 = regroup(q_params[: len(q_params) // 2], s.q[0]), regroup(q_params[len(q_params) // 2 :], s.q[1])
    x = torch.cat([t["obs"], t["act"]], 1)
    critic_loss = ((mlp(q1, x) - y) ** 2).mean() + ((mlp(q2, x) - y) ** 2).mean()
    c_grads = torch.autograd.grad(critic_loss, q_params)
    m, v, step = s.critic_adam
    new_q, new_m, new_v = adam([p.detach() for p in q_params], c_grads, flat(m[0]) + flat(m[1]),
                               flat(v[0]) + flat(v[1]), step + 1, cfg.critic_lr)
    n = len(new_q) // 2
    out = {
        "critic_loss": critic_loss.item(),
        "critic_grads": regroup(list(c_grads[:n]), s.q[0]), "critic_grads2": regroup(list(c_grads[n:]), s.q[1]),
        "q": [regroup(new_q[:n], s.q[0]), regroup(new_q[n:], s.q[1])],
        "critic_m": [regroup(new_m[:n], s.q[0]), regroup(new_m[n:], s.q[1])],
        "critic_v": [regroup(new_v[:n], s.q[0]), regroup(new_v[n:], s.q[1])],
        "actor": s.actor, "actor_t": s.actor_t, "q_t": s.q_t, "actor_step": False,
    }
    if it % cfg.policy_delay:
        return out
    # Actor step: -Q1(s, pi(s)).mean() with the critic after this update's critic step.
    a_params = [p.clone().requires_grad_() for p in flat(s.actor)]
    actor = regroup(a_params, s.actor)
    q1_new = out["q"][0]
    actor_loss = -mlp(q1_new, torch.cat([t["obs"], policy(actor, t["obs"], scale, bias)], 1)).mean()
    a_grads = torch.autograd.grad(actor_loss, a_params)
    m, v, step = s.actor_adam
    new_a, new_m, new_v = adam([p.detach() for p in a_params], a_grads, flat(m), flat(v), step + 1, cfg.actor_lr)
    tau = cfg.tau
    lerp = lambda tgt, src: [(1 - tau) * a + tau * b for a, b in zip(tgt, src)]  # noqa: E731
    out.update(
        actor_step=True,
        actor_loss=actor_loss.item(),
        actor_grads=regroup(list(a_grads), s.actor),
        actor=regroup(new_a, s.actor),
        actor_m=regroup(new_m, s.actor),
        actor_v=regroup(new_v, s.actor),
        actor_t=regroup(lerp(flat(s.actor_t), new_a), s.actor),
        q_t=[regroup(lerp(flat(s.q_t[q]), flat(out["q"][q])), s.q[q]) for q in range(2)],
    )
    return out


# --------------------------------------------------------------------------- comparisons


RTOL = 1e-4


def close(got, want, what, atol_rel=1e-5, atol=0.0):
    got, want = got.to(D), want.to(D)
    tol = atol + atol_rel * float(want.abs().max())
    torch.testing.assert_close(got, want, rtol=RTOL, atol=tol, msg=lambda m: f"{what}: {m}")


def check_weights(got_layers, want_layers, old_layers, m, v, step, lr, what, atol=1e-6):
    """Weights after an Adam step: equal to the reference's within float32 rounding, except
    possibly where the step is ill-conditioned (sqrt(v) at float32 rounding level next to
    Adam's eps = 1e-8, so m / sqrt(v) = g / |g| flips with the rounding of g); any entry
    that differs must be such an entry and must equal Adam's formula applied to the
    learner's own moments. Returns how many differ."""
    differ = 0
    bc1, bc2 = 1 - 0.9**step, 1 - 0.999**step
    for (gw, gb), (ww, wb), (ow, ob), (mw, mb), (vw, vb) in zip(got_layers, want_layers, old_layers, m, v):
        for got, want, old, mm, vv, name in ((gw, ww, ow, mw, vw, "W"), (gb, wb, ob, mb, vb, "b")):
            got = got.to(D)
            denom = vv.sqrt() / math.sqrt(bc2) + 1e-8
            formula = old - lr / bc1 * mm / denom
            torch.testing.assert_close(got, formula, rtol=RTOL, atol=atol, msg=lambda m_: f"{what} {name}: {m_}")
            bad = ~torch.isclose(got, want, rtol=RTOL, atol=atol)
            ill = denom < 1e-6 * (1 + float(vv.sqrt().max()))  # |g| below ~1e-6 of this tensor's scale
            assert not (bad & ~ill).any(), f"{what} {name}: {int((bad & ~ill).sum())} well-conditioned entries differ"
            differ += int(bad.sum())
    return differ


def learner_critic(lrn, attr="critic"):
    c = getattr(lrn, attr)
    return critic_to_ref(list(c.parameters()))


def compare(lrn: TD3Learner, before: RefState, ref: dict, cfg: TD3Config, weight_atol=1e-6, loss_rtol=1e-5):
    """Everything the learner holds after the update against the reference."""
    assert lrn.last_losses["critic_loss"] == pytest.approx(ref["critic_loss"], rel=loss_rtol)
    # Critic: gradients from Adam's first moment, moments, weights.
    m, v, step = adam_state(lrn.critic_opt, lrn.critic.parameters(), critic_to_ref)
    assert step == before.critic_adam[2] + 1
    m_old = before.critic_adam[0]
    differ = 0
    for q, key in ((0, "critic_grads"), (1, "critic_grads2")):
        for (gw, gb), (mw, mb), (ow, ob) in zip(ref[key], m[q], m_old[q]):
            close((mw - 0.9 * ow) / 0.1, gw, f"Q{q + 1} weight gradient")
            close((mb - 0.9 * ob) / 0.1, gb, f"Q{q + 1} bias gradient")
        for name, got, want in (("m", m[q], ref["critic_m"][q]), ("v", v[q], ref["critic_v"][q])):
            for (a, b), (c, d) in zip(got, want):
                close(a, c, f"Q{q + 1} Adam {name}")
                close(b, d, f"Q{q + 1} Adam {name}")
        differ += check_weights(learner_critic(lrn)[q], ref["q"][q], before.q[q], m[q], v[q], step,
                                cfg.critic_lr, f"Q{q + 1}", weight_atol)
    # Actor and the targets.
    got_actor = actor_to_ref(lrn.actor.parameters())
    got_actor_t = actor_to_ref(lrn.actor_target.parameters())
    got_q_t = learner_critic(lrn, "critic_target")
    if ref["actor_step"]:
        assert lrn.last_losses["actor_loss"] == pytest.approx(ref["actor_loss"], rel=loss_rtol, abs=1e-7)
        am, av, astep = adam_state(lrn.actor_opt, lrn.actor.parameters(), actor_to_ref)
        assert astep == before.actor_adam[2] + 1
        for (gw, gb), (mw, mb), (ow, ob) in zip(ref["actor_grads"], am, before.actor_adam[0]):
            close((mw - 0.9 * ow) / 0.1, gw, "actor weight gradient")
            close((mb - 0.9 * ob) / 0.1, gb, "actor bias gradient")
        for name, got, want in (("m", am, ref["actor_m"]), ("v", av, ref["actor_v"])):
            for (a, b), (c, d) in zip(got, want):
                close(a, c, f"actor Adam {name}")
                close(b, d, f"actor Adam {name}")
        differ += check_weights(got_actor, ref["actor"], before.actor, am, av, astep, cfg.actor_lr, "actor",
                                weight_atol)
    else:
        assert "actor_loss" not in lrn.last_losses
        for (a, b), (c, d) in zip(got_actor, before.actor):  # untouched, bit for bit
            assert torch.equal(a, c) and torch.equal(b, d)
    for (a, b), (c, d) in zip(got_actor_t, ref["actor_t"]):
        torch.testing.assert_close(a, c, rtol=RTOL, atol=weight_atol)
        torch.testing.assert_close(b, d, rtol=RTOL, atol=weight_atol)
    for q in range(2):
        for (a, b), (c, d) in zip(got_q_t[q], ref["q_t"][q]):
            torch.testing.assert_close(a, c, rtol=RTOL, atol=weight_atol)
            torch.testing.assert_close(b, d, rtol=RTOL, atol=weight_atol)
    return differ


def run_two_updates(cfg: TD3Config, seed: int, sp: Spec = SMALL, **tol):
    lrn = sp.learner(cfg, seed)
    differ = 0
    for j in range(2):  # update 1: critic only; update 2: critic, actor, polyak
        batch = make_batch(sp, 100 * seed + j)
        before = RefState(lrn)
        ref = reference_update(before, batch, cfg, sp)
        assert ref["actor_step"] == (j == 1)
        lrn.updates(batch)
        assert lrn.total_it == j + 1
        differ += compare(lrn, before, ref, cfg, **tol)
        for t in _all_state_tensors(lrn):
            assert t.dtype == torch.float32
    return lrn, differ


def _all_state_tensors(lrn):
    mods = [lrn.actor, lrn.actor_target, lrn.critic, lrn.critic_target]
    out = [p for m in mods for p in m.state_dict().values()]
    for opt in (lrn.actor_opt, lrn.critic_opt):
        for st in opt.state.values():
            out += [st["exp_avg"], st["exp_avg_sq"], st["step"]]
    return out


# --------------------------------------------------------------------------- tests

CASES = [
    pytest.param(CFG, 0, id="32-24"),
    # clipping of the noise and of the next action both happen; other gamma and tau
    pytest.param(replace(CFG, policy_noise=1.0, noise_clip=1.2, discount=0.9, tau=0.05), 1, id="clipping"),
    pytest.param(replace(CFG, hidden_sizes=(16, 12, 8)), 2, id="three-hidden"),
    pytest.param(replace(CFG, hidden_sizes=(20,), actor_lr=1e-3, critic_lr=5e-4), 3, id="one-hidden"),
]


@pytest.mark.parametrize("cfg,seed", CASES)
def test_two_updates_match_float64_reference(cfg, seed):
    _, differ = run_two_updates(cfg, seed)
    assert differ <= 3  # entries where Adam's step is ill-conditioned stay rare


def test_reference_sees_noise_and_action_clipping():
    # The 'clipping' case really exercises both clips (so the comparison covers them).
    cfg, seed = CASES[1].values
    lrn = SMALL.learner(cfg, seed)
    g = torch.Generator()
    g.set_state(lrn.gen.get_state())
    eps = torch.randn((SMALL.batch, SMALL.act), generator=g)
    assert (eps.abs() * cfg.policy_noise > cfg.noise_clip).any()
    s = RefState(lrn)
    t = {k: torch.tensor(v[0], dtype=D) for k, v in make_batch(SMALL, 100 * seed).items()}
    low, high, scale, bias = SMALL.bounds()
    raw = policy(s.actor_t, t["next_obs"], scale, bias) + torch.clamp(eps.to(D) * cfg.policy_noise, -cfg.noise_clip,
                                                                       cfg.noise_clip) * scale
    assert ((raw < low) | (raw > high)).any()


def test_hopper_sizes_match_float64_reference():
    # The benchmark's sizes: 256-256 networks, batch 256, Hopper's 11 obs / 3 actions.
    _, differ = run_two_updates(TD3Config(), 4, HOPPER)
    assert differ <= 10


# --------------------------------------------------------------------------- bf16 autocast


def rel_err(got, want):
    got, want = got.to(D), want.to(D)
    return float((got - want).norm() / want.norm().clamp_min(1e-30))


def _cat(ts):
    return torch.cat([t.reshape(-1).to(D) for t in ts])


@pytest.mark.parametrize("sp,cfg,seed", [pytest.param(SMALL, CFG, 5, id="32-24"),
                                         pytest.param(HOPPER, TD3Config(), 6, id="hopper")])
def test_bf16_autocast_stays_close_and_keeps_float32_state(sp, cfg, seed):
    """precision='bf16': the matrix products round to bfloat16 (8 significant bits: ~0.4%
    per product, more where a sum cancels), except the critics' float32 output layer; the
    master weights, gradients and Adam state stay float32. Against the same float64 reference, at bf16 tolerance (observed values
    in brackets, seeds 5-8, both sizes): losses within 1% [0.15%]; all critic (actor)
    gradients together within 10% relative norm [7%]; the Adam step of all weights
    together within 35% [25%: Adam's first steps are ~lr * sign(g), and the sign of the
    smallest gradients flips with bf16 rounding; a random direction would be ~140%]; no
    weight further than 2 lr from the reference's (a flipped step). Then 50 more
    updates: every state tensor is float32 and finite."""
    cfg = replace(cfg, precision="bf16")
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
    for t in _all_state_tensors(lrn):
        assert t.dtype == torch.float32 and torch.isfinite(t).all()


def test_bf16_keeps_q_and_the_td_error_in_float32():
    """Large returns: Q near 1000 (a bfloat16 Q would be a multiple of 4 there) while the
    TD error is O(1). The critics' output layer runs in float32, so the loss (the mean
    squared TD error) still matches the float64 reference to 1%."""
    cfg = replace(CFG, precision="bf16")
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
    from terl_ray.config import ConfigError, run_config

    with pytest.raises(ConfigError, match="td3.precision"):
        run_config({"td3": {"precision": "fp16"}})
    assert run_config({"td3": {"precision": "bf16"}}).td3.precision == "bf16"
    with pytest.raises(ValueError, match="precision"):
        SMALL.learner(replace(CFG, precision="float16"), 0)
