"""A plain float64 TD3, and the checks of the fast learner built on it.

Shared by ``tests/unit/test_td3_reference.py``, ``tests/unit/test_td3_gpu.py`` and
``benchmarks/gpu_check.py``; it needs torch and numpy only (no pytest, no
``terl_ray.core.config``): the GPU machine the benchmark is meant for may have nothing else.
Every config argument is a ``TD3Config`` or any dataclass with its fields.

The learner writes forward and backward by hand on plain tensors, batches the twin
critics and calls Adam's fused kernel directly (``terl_ray/core/td3.py``). The reference here
is the most direct reading of TD3 (Fujimoto et al. 2018) there is: separate Q1 and Q2,
``x @ W.T + b`` layers, autograd for the gradients, Adam written as its formula, all in
float64 on the CPU, whatever device the learner is on. :func:`run_two_updates` runs two
consecutive updates so that both paths run: update 1 is a critic step only, update 2
(``policy_delay`` = 2) a critic step, an actor step with the critic after that critic
step, and the polyak step of both targets.

Each reference update starts from the learner's own state just before the update
(weights, targets, Adam moments and step counts, and the state of its noise generator,
so the target smoothing noise is the same draw: on CUDA, drawn by a CUDA generator) and
the learner is compared after it: losses, gradients (read back from Adam's first moment,
m = b1 m_old + (1 - b1) g), Adam moments, and every weight.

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
moments (as every entry must), and they are counted, to stay rare. (On the CPU at the
seeds used none occurs, and at the small sizes the comparison also passes with
rtol = 1e-6.) The same holds between two float32 runs whose kernels round differently
(eager and graphed, on CUDA): :func:`assert_learners_close` allows such flipped steps,
few and each at most two Adam steps wide.
"""

from __future__ import annotations

import io
import math
import warnings
from dataclasses import dataclass, replace

import numpy as np
import torch

from terl_ray.core.td3 import TD3Learner

D = torch.float64
CPU = torch.device("cpu")


@dataclass(frozen=True)
class Spec:
    """Space sizes, action box and batch size of a check."""

    obs: int = 5
    act: int = 2
    low: tuple = (-1.0, 0.0)
    high: tuple = (1.0, 3.0)  # max_action (1, 1.5), bias (0, 1.5): not symmetric
    batch: int = 64

    def bounds(self):
        low, high = torch.tensor(self.low, dtype=D), torch.tensor(self.high, dtype=D)
        return low, high, (high - low) / 2, (high + low) / 2

    def learner(self, cfg, seed: int) -> TD3Learner:
        return TD3Learner(self.obs, self.act, self.low, self.high, cfg, seed)


SMALL = Spec()
HOPPER = Spec(obs=11, act=3, low=(-1.0,) * 3, high=(1.0,) * 3, batch=256)  # the benchmark's sizes


def small_cases(base) -> list[tuple[str, object, int]]:
    """(id, config, seed) of the small reference cases, built on ``base``'s fields."""
    cfg = replace(base, hidden_sizes=(32, 24), batch_size=SMALL.batch)
    return [
        ("32-24", cfg, 0),
        # clipping of the noise and of the next action both happen; other gamma and tau
        ("clipping", replace(cfg, policy_noise=1.0, noise_clip=1.2, discount=0.9, tau=0.05), 1),
        ("three-hidden", replace(cfg, hidden_sizes=(16, 12, 8)), 2),
        ("one-hidden", replace(cfg, hidden_sizes=(20,), actor_lr=1e-3, critic_lr=5e-4), 3),
    ]


def make_batch(sp: Spec, seed: int, k: int = 1) -> dict[str, np.ndarray]:
    """k batches (k, B, dim) of random transitions, float32 as a buffer returns them."""
    g = np.random.default_rng(seed)
    n = (k, sp.batch)
    return {
        "obs": g.normal(size=(*n, sp.obs)).astype(np.float32),
        "act": g.uniform(sp.low, sp.high, size=(*n, sp.act)).astype(np.float32),
        "rew": g.normal(size=(*n, 1)).astype(np.float32),
        "next_obs": g.normal(size=(*n, sp.obs)).astype(np.float32),
        "term": (g.random((*n, 1)) < 0.3).astype(np.float32),
    }


# --------------------------------------------------------------------------- the reference


def _d(t: torch.Tensor) -> torch.Tensor:
    return t.detach().to(CPU, D).clone()


class RefState:
    """The learner's state as float64 CPU tensors in the plainest layout: per network a
    list of (W (out, in), b (out,)) layers; Q1 and Q2 separate; Adam moments per tensor."""

    def __init__(self, lrn: TD3Learner):
        lin = lambda net: [(_d(m.weight), _d(m.bias)) for m in net.net if hasattr(m, "weight")]  # noqa: E731

        def twin(c, q):
            return [(_d(w[q].t()), _d(b[q, 0])) for w, b in zip(c.weights, c.biases)]

        self.actor, self.actor_t = lin(lrn.actor), lin(lrn.actor_target)
        self.q = [twin(lrn.critic, 0), twin(lrn.critic, 1)]
        self.q_t = [twin(lrn.critic_target, 0), twin(lrn.critic_target, 1)]
        self.actor_adam = adam_state(lrn.actor_opt, lrn.actor.parameters(), actor_to_ref)
        self.critic_adam = adam_state(lrn.critic_opt, lrn.critic.parameters(), critic_to_ref)
        self.total_it = lrn.total_it
        self.gen_state = lrn.gen.get_state()
        self.gen_device = lrn.gen.device


def learner_noise(s: RefState, sp: Spec) -> torch.Tensor:
    """The learner's N(0, 1) draw of the next update, float32 -> float64 on the CPU: the
    same generator kind (a CUDA generator draws other numbers than a CPU one) from the
    same state."""
    g = torch.Generator(device=s.gen_device)
    g.set_state(s.gen_state)
    return torch.randn((sp.batch, sp.act), generator=g, device=s.gen_device).to(CPU, D)


def actor_to_ref(tensors):
    """Actor parameters in ``actor.parameters()`` order -> [(W, b), ...] (already (out, in))."""
    ts = [_d(t) for t in tensors]
    return [(ts[i], ts[i + 1]) for i in range(0, len(ts), 2)]


def critic_to_ref(tensors):
    """Twin critic tensors in ``critic.parameters()`` order (weights, then biases) ->
    [Q1 layers, Q2 layers] with W (out, in) and b (out,)."""
    ts = [_d(t) for t in tensors]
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


def reference_update(s: RefState, batch: dict, cfg, sp: Spec):
    """One TD3 update, float64, from the state ``s``. Returns a dict of results."""
    t = {k: torch.tensor(v[0], dtype=D) for k, v in batch.items()}
    low, high, scale, bias = sp.bounds()
    it = s.total_it + 1
    # Target policy smoothing: the learner's N(0, 1) draw (float32), from its generator state.
    eps = learner_noise(s, sp)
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
# Most ill-conditioned Adam entries (see check_weights) allowed in the two updates of
# run_two_updates: at the small sizes, and at Hopper sizes (256-256, batch 256).
FLIP_LIMIT_SMALL = 3
FLIP_LIMIT_HOPPER = 10


def assert_approx(got: float, want: float, what: str, rel: float, abs_: float = 0.0) -> None:
    """|got - want| <= max(rel |want|, abs_) (pytest.approx's rule, without pytest)."""
    assert abs(got - want) <= max(rel * abs(want), abs_), f"{what}: {got!r} != {want!r} (rel {rel}, abs {abs_})"


def close(got, want, what, atol_rel=1e-5, atol=0.0):
    got, want = got.to(CPU, D), want.to(CPU, D)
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
            got = got.to(CPU, D)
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


def compare(lrn: TD3Learner, before: RefState, ref: dict, cfg, weight_atol=1e-6, loss_rtol=1e-5):
    """Everything the learner holds after the update against the reference."""
    assert_approx(lrn.last_losses["critic_loss"], ref["critic_loss"], "critic loss", loss_rtol)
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
        assert_approx(lrn.last_losses["actor_loss"], ref["actor_loss"], "actor loss", loss_rtol, 1e-7)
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


def run_two_updates(cfg, seed: int, sp: Spec = SMALL, **tol):
    """Two updates of a fresh learner, each compared with the reference. Returns the
    learner and the number of ill-conditioned weight entries that differed."""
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
        for t in all_state_tensors(lrn):
            assert t.dtype == torch.float32
    return lrn, differ


def all_state_tensors(lrn):
    """Nets, targets and Adam state (m, v, step), in a fixed order."""
    mods = [lrn.actor, lrn.actor_target, lrn.critic, lrn.critic_target]
    out = [p for m in mods for p in m.state_dict().values()]
    for opt in (lrn.actor_opt, lrn.critic_opt):
        for st in opt.state.values():
            out += [st["exp_avg"], st["exp_avg_sq"], st["step"]]
    return out


# --------------------------------------------------------------------------- eager vs CUDA graphs


def assert_learners_close(a: TD3Learner, b: TD3Learner, what: str, lr: float, updates: int,
                          rtol: float = 1e-4, atol: float = 1e-5, max_flipped: int = 10) -> dict:
    """Two learners that ran the same updates in float32 hold the same state within float32
    rounding: every tensor within ``rtol`` (and ``atol`` times its largest entry: a
    gradient summed over a batch that cancels carries an absolute rounding error of ~16 u
    of that scale when two kernels sum in different orders), except at most
    ``max_flipped`` weight or target entries where an ill-conditioned Adam step flipped
    (see the module docstring), each within 2 lr per update of the other. The counters,
    the noise generator (bit for bit: both consume the same draws) and the losses agree.
    Returns {"max_rel": largest |a - b| / scale over all tensors, "bitwise": all equal}."""
    assert a.total_it == b.total_it, f"{what}: total_it {a.total_it} != {b.total_it}"
    assert torch.equal(a.gen.get_state(), b.gen.get_state()), f"{what}: noise generators differ"
    assert a.last_losses.keys() == b.last_losses.keys(), what
    for key in a.last_losses:
        assert_approx(a.last_losses[key], b.last_losses[key], f"{what}: {key}", 1e-5, 1e-7)
    max_rel, bitwise, flipped = 0.0, True, 0
    for ta, tb in zip(all_state_tensors(a), all_state_tensors(b)):
        ta, tb = ta.to(CPU, D), tb.to(CPU, D)
        bitwise &= torch.equal(ta, tb)
        scale = float(tb.abs().max()) or 1.0
        diff = (ta - tb).abs()
        max_rel = max(max_rel, float(diff.max()) / scale)
        bad = diff > atol * scale + rtol * tb.abs()
        flipped += int(bad.sum())
        assert float(diff.max()) <= max(atol * scale, 2.01 * lr * updates), f"{what}: an entry moved apart"
    assert flipped <= max_flipped, f"{what}: {flipped} entries differ beyond float32 rounding"
    return {"max_rel": max_rel, "bitwise": bitwise}


def check_graphs_match_eager(base, seed: int = 0, sp: Spec = HOPPER, make=None) -> dict:
    """An eager and a graphed learner from the same seed, fed the same calls: k = 3, 1, 4
    (so calls start on either step kind and graphs of both kinds replay), a
    ``set_actor_flat`` in between (in place: the graphs stay valid), then a call at half
    the batch size (a second capture). They agree after every call. Returns the last
    :func:`assert_learners_close` summary. ``make(cfg, seed)`` builds the learners
    (default ``sp.learner``; the CPU tests pass one that fakes the graphs)."""
    make = make or sp.learner
    eager = make(replace(base, cuda_graphs=False), seed)
    graph = make(replace(base, cuda_graphs=True), seed)
    lr = max(base.actor_lr, base.critic_lr)
    done, out = 0, {}
    calls = [make_batch(sp, 10 * seed + 1, k=3), make_batch(sp, 10 * seed + 2, k=1), "flat",
             make_batch(sp, 10 * seed + 3, k=4),
             {k: v[:, : sp.batch // 2] for k, v in make_batch(sp, 10 * seed + 4, k=3).items()}]
    for j, call in enumerate(calls):
        if isinstance(call, str):
            vec = eager.get_actor_flat() * 0.9
            eager.set_actor_flat(vec)
            graph.set_actor_flat(vec)
            continue
        assert eager.updates(call) == graph.updates(call)
        done += call["rew"].shape[0]
        out = assert_learners_close(eager, graph, f"eager vs graphs, call {j}", lr, done)
    return out


def check_round_trip_with_graphs(base, seed: int = 0, sp: Spec = HOPPER, make=None) -> None:
    """Checkpoints and graphs. A graphed learner trains, its state goes through bytes
    (``torch.load`` with ``map_location`` = the device, as ``Individual.set_state`` loads)
    into a second graphed learner that had captured graphs of its own first, and into an
    eager one; all three train on the same batches and agree. Had the second kept its old
    graphs, they would step the Adam tensors that the load replaced. ``make`` as in
    :func:`check_graphs_match_eager`."""
    make = make or sp.learner
    cfg = replace(base, cuda_graphs=True)
    a = make(cfg, seed)
    a.updates(make_batch(sp, seed + 1, k=3))  # total_it = 3: the next call starts on an actor step
    c = make(cfg, seed + 1)
    c.updates(make_batch(sp, seed + 2, k=2))  # c's own graphs, both kinds
    e = make(replace(cfg, cuda_graphs=False), seed + 2)
    bio = io.BytesIO()
    torch.save(a.state_dict(), bio)
    for lrn in (c, e):
        lrn.load_state_dict(torch.load(io.BytesIO(bio.getvalue()), weights_only=False, map_location=a.device))
        for p, q in zip(all_state_tensors(a), all_state_tensors(lrn)):
            assert torch.equal(p, q), "the loaded state differs"
        assert torch.equal(a.gen.get_state(), lrn.gen.get_state())
    more = make_batch(sp, seed + 3, k=4)
    for lrn in (a, c, e):
        lrn.updates(more)
    lr = max(base.actor_lr, base.critic_lr)
    assert_learners_close(a, c, "graphed, then graphed after a state round trip", lr, 4)
    assert_learners_close(a, e, "graphed, then eager after a state round trip", lr, 4)


def host_syncs(lrn: TD3Learner, sp: Spec, k: int, seed: int = 0) -> int:
    """How many times one ``updates`` call of k batches, already on the device, waits for
    the device (CUDA's sync debug mode flags each such call). The loss read at the end is
    one; a sync inside the loop would make the count grow with k."""
    b = {key: torch.as_tensor(v, device=lrn.device) for key, v in make_batch(sp, seed, k=k).items()}
    torch.cuda.synchronize(lrn.device)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            lrn.updates(b)
        finally:
            torch.cuda.set_sync_debug_mode("default")
    return sum("synchroniz" in str(w.message) for w in seen)


def check_host_syncs(cfg, sp: Spec = HOPPER) -> tuple[int, int]:
    """Host syncs of one call of k = 1 and of k = 8, after a first call of k = 2 (which
    captures both step kinds' graphs: capturing syncs). They must be equal, and at least
    one (the loss read, which shows the count works). Returns both counts."""
    lrn = sp.learner(cfg, 0)
    lrn.updates(make_batch(sp, 1, k=2))
    n1, n8 = host_syncs(lrn, sp, 1, seed=2), host_syncs(lrn, sp, 8, seed=3)
    assert 1 <= n1 == n8, f"host syncs per call: {n1} at k = 1, {n8} at k = 8"
    return n1, n8
