"""A plain float64 reading of ERL-Re2's update (``yeshenpy/ERL-Re2`` ``core/ddpg.py``
``TD3.train``, one loop iteration), to check :class:`terl_ray.algorithms.erl_re2.learner.ERLRe2Learner`.

Written from the authors' code, not from the learner: layers as ``x @ W.T + b``, their
LayerNorm (unbiased std, eps added to the std), leaky ReLU, autograd for the gradients of
each loss with respect to exactly the parameters its optimiser steps, gradient-norm
clipping and Adam written as their formulas, all in float64 on the CPU. The one
non-obvious term, the encoder's gradient from the RL actor's loss (taken in their code
through a graph built before the head's Adam step, whose saved head weight that step has
already changed in place), is formed here by hand: dL/dz = (dL/dpre) W_new, with dL/dpre
at the pre-step head, then pushed into the encoder by a vector-Jacobian product; the
learner builds it differently (a value/gradient split of the head's linear map).

Each reference update starts from the learner's own state just before the update
(weights, targets, Adam moments and step counts) and is given the same draws (smoothing
noise, the PeVFA's policy, the encoder's K policies).
"""

from __future__ import annotations

import math

import numpy as np
import torch

D = torch.float64
B1, B2, EPS = 0.9, 0.999, 1e-8


def t64(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x.detach().cpu() if torch.is_tensor(x) else x), dtype=D).clone()


def params64(module) -> dict[str, torch.Tensor]:
    return {n: t64(p) for n, p in module.named_parameters()}


def adam64(opt, module) -> dict[str, tuple[torch.Tensor, torch.Tensor, int]]:
    """(m, v, step) of every parameter of ``module`` in ``opt`` (zeros before a first step)."""
    out = {}
    for n, p in module.named_parameters():
        st = opt.state.get(p, {})
        if st:
            out[n] = (t64(st["exp_avg"]), t64(st["exp_avg_sq"]), int(float(st["step"])))
        else:
            out[n] = (torch.zeros_like(t64(p)), torch.zeros_like(t64(p)), 0)
    return out


# --------------------------------------------------------------------------- layers


def lin(x, w, b=None):
    y = x @ w.T
    return y + b if b is not None else y


def layer_norm(x, gamma, beta, eps=1e-6):
    mean = x.mean(-1, keepdim=True)
    std = x.std(-1, keepdim=True)  # unbiased, as torch's default and the authors' LayerNorm
    return gamma * (x - mean) / (std + eps) + beta


def leaky(x):
    return torch.where(x > 0, x, 0.01 * x)


def encoder(P, s, n_layers: int):
    h = s
    for i in range(n_layers):
        h = lin(h, P[f"layers.{2 * i}.weight"], P[f"layers.{2 * i}.bias"])
        h = torch.tanh(layer_norm(h, P[f"layers.{2 * i + 1}.gamma"], P[f"layers.{2 * i + 1}.beta"]))
    return h


def value_branch(P, prefix, x, n_hidden: int):
    for i in range(n_hidden):
        x = lin(x, P[f"{prefix}.hidden.{i}.weight"], P[f"{prefix}.hidden.{i}.bias"])
        x = leaky(layer_norm(x, P[f"{prefix}.norms.{i}.gamma"], P[f"{prefix}.norms.{i}.beta"]))
    return lin(x, P[f"{prefix}.out.weight"], P[f"{prefix}.out.bias"])


def critic(P, s, a, n_hidden, which=(1, 2)):
    x = torch.cat([s, a], -1)
    return [value_branch(P, f"q{q}_net", x, n_hidden) for q in which]


def policy_embedding(P, emb, theta, chunk, act_dim):
    c = theta.reshape(-1, chunk)  # the authors' param.reshape([-1, ls + 1])
    e = lin(leaky(lin(leaky(lin(c, P[f"{emb}.l1.weight"], P[f"{emb}.l1.bias"])), P[f"{emb}.l2.weight"],
                      P[f"{emb}.l2.bias"])), P[f"{emb}.l3.weight"], P[f"{emb}.l3.bias"])
    return e.reshape(act_dim, -1).mean(0)


def pevfa(P, s, a, theta, n_hidden, chunk, act_dim, which=(1, 2)):
    out = []
    for q in which:
        e = policy_embedding(P, f"emb{q}", theta, chunk, act_dim)
        x = torch.cat([s, a, e.expand(s.shape[0], -1)], -1)
        out.append(value_branch(P, f"v{q}", x, n_hidden))
    return out


def head_action(z, theta, act_dim, scale, bias):
    n = theta.numel() - act_dim
    w, b = theta[:n].reshape(act_dim, -1), theta[n:]
    return torch.tanh(lin(z, w, b)) * scale + bias


def mse(x, y):
    return ((x - y) ** 2).mean()


# --------------------------------------------------------------------------- optimiser steps


def clip_(grads: dict[str, torch.Tensor], max_norm: float) -> None:
    total = math.sqrt(sum(float((g ** 2).sum()) for g in grads.values()))
    coef = max_norm / (total + 1e-6)
    if coef < 1.0:
        for g in grads.values():
            g.mul_(coef)


def adam_step(P, M, grads, lr):
    """Adam's formula on every parameter of ``grads``; returns the gradients used."""
    for n, g in grads.items():
        m, v, t = M[n]
        t += 1
        m = B1 * m + (1 - B1) * g
        v = B2 * v + (1 - B2) * g * g
        step = lr * (m / (1 - B1 ** t)) / ((v / (1 - B2 ** t)).sqrt() + EPS)
        P[n] = P[n] - step
        M[n] = (m, v, t)
    return grads


def grads_of(loss, P: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    names = list(P)
    gs = torch.autograd.grad(loss, [P[n] for n in names], allow_unused=True)
    return {n: (g if g is not None else torch.zeros_like(P[n])).detach().clone() for n, g in zip(names, gs)}


def leafs(P):
    return {n: p.detach().clone().requires_grad_(True) for n, p in P.items()}


# --------------------------------------------------------------------------- one update


class RefState:
    """The learner's whole state in float64 (weights, targets, Adam moments)."""

    def __init__(self, lrn):
        self.enc, self.head = params64(lrn.encoder), params64(lrn.head)
        self.critic, self.pevfa = params64(lrn.critic), params64(lrn.pevfa)
        self.enc_t, self.head_t = params64(lrn.encoder_target), params64(lrn.head_target)
        self.critic_t, self.pevfa_t = params64(lrn.critic_target), params64(lrn.pevfa_target)
        self.m_enc, self.m_head = adam64(lrn.encoder_opt, lrn.encoder), adam64(lrn.head_opt, lrn.head)
        self.m_critic, self.m_pevfa = adam64(lrn.critic_opt, lrn.critic), adam64(lrn.pevfa_opt, lrn.pevfa)


def head_vector(head: dict[str, torch.Tensor]) -> torch.Tensor:
    return torch.cat([head["weight"].reshape(-1), head["bias"]])


def reference_update(R: RefState, cfg, dims, batch, it, eps, pv, enc_idx, ea_heads, evo_active) -> dict:
    """One iteration of ``TD3.train`` on ``R`` (in place). ``dims``: (obs, act, ls, scale,
    bias) with scale/bias the action box's. Returns the losses and the gradients each
    optimiser applied (after clipping)."""
    obs_dim, act_dim, ls, scale, bias = dims
    n_enc, n_c, n_p = len(cfg.encoder_sizes), len(cfg.critic_sizes), len(cfg.pevfa_sizes)
    s, a, r, s2 = (t64(batch[k]) for k in ("obs", "act", "rew", "next_obs"))
    nd = (1.0 - t64(batch["term"])) * cfg.discount
    heads = t64(ea_heads)
    k = heads.shape[0]

    def theta(j):
        return head_vector(R.head) if j == k else heads[j]

    out = {}
    # 1. PeVFA on policy pv; its target uses the current encoder.
    th = theta(pv)
    with torch.no_grad():
        a2 = head_action(encoder(R.enc, s2, n_enc), th, act_dim, scale, bias)
        q1t, q2t = pevfa(R.pevfa_t, s2, a2, th, n_p, ls + 1, act_dim)
        y = r + nd * torch.minimum(q1t, q2t)
    P = leafs(R.pevfa)
    q1, q2 = pevfa(P, s, a, th, n_p, ls + 1, act_dim)
    loss = mse(q1, y) + mse(q2, y)
    g = grads_of(loss, P)
    clip_(g, cfg.grad_clip)
    out["g_pevfa"] = adam_step(R.pevfa, R.m_pevfa, g, cfg.lr)
    out["pevfa_loss"] = float(loss.detach())
    # 2. TD3's critic with target smoothing in the normalised action space.
    with torch.no_grad():
        noise = (t64(eps) * cfg.policy_noise).clamp(-cfg.noise_clip, cfg.noise_clip)
        z2 = encoder(R.enc_t, s2, n_enc)
        na = (torch.tanh(lin(z2, R.head_t["weight"], R.head_t["bias"])) + noise).clamp(-1.0, 1.0)
        q1t, q2t = critic(R.critic_t, s2, na * scale + bias, n_c)
        y = r + nd * torch.minimum(q1t, q2t)
    P = leafs(R.critic)
    q1, q2 = critic(P, s, a, n_c)
    loss = mse(q1, y) + mse(q2, y)
    g = grads_of(loss, P)
    clip_(g, cfg.grad_clip)
    out["g_critic"] = adam_step(R.critic, R.m_critic, g, cfg.lr)
    out["critic_loss"] = float(loss.detach())
    if it % cfg.policy_delay:
        return out
    # 3a. the RL head on -Q1(s, pi(z(s))).
    with torch.no_grad():
        z = encoder(R.enc, s, n_enc)
    H = leafs(R.head)
    pre_old = lin(z, H["weight"], H["bias"])
    loss = -critic(R.critic, s, torch.tanh(pre_old) * scale + bias, n_c, which=(1,))[0].mean()
    g = grads_of(loss, H)
    clip_(g, cfg.grad_clip)
    w_old, b_old = R.head["weight"].clone(), R.head["bias"].clone()
    out["g_head"] = adam_step(R.head, R.m_head, g, cfg.lr)
    out["actor_loss"] = float(loss.detach())
    # 3b. the encoder: the actor term's dL/dz through the *stepped* head weight, by hand.
    E = leafs(R.enc)
    z = encoder(E, s, n_enc)
    act_in = (torch.tanh(lin(z.detach(), w_old, b_old)) * scale + bias).requires_grad_(True)
    q = critic(R.critic, s, act_in, n_c, which=(1,))[0]
    dq_da = torch.autograd.grad(q.sum(), act_in)[0]  # dQ1/da per sample
    tanh_pre = torch.tanh(lin(z.detach(), w_old, b_old))
    dl_dpre = -(dq_da / s.shape[0]) * scale * (1.0 - tanh_pre ** 2)
    dl_dz = cfg.actor_alpha * (dl_dpre @ R.head["weight"])
    gz = torch.autograd.grad(z, [E[n] for n in E], grad_outputs=dl_dz, retain_graph=True)
    g = {n: gi.clone() for n, gi in zip(E, gz)}
    if evo_active:
        ea = 0.0
        for j in enc_idx:
            th = theta(j)
            ea = ea - pevfa(R.pevfa, s, head_action(z, th, act_dim, scale, bias), th, n_p, ls + 1, act_dim,
                            which=(1,))[0].mean()
        ge = grads_of(cfg.ea_actor_alpha * ea, E)
        for n in g:
            g[n] = g[n] + ge[n]
    clip_(g, cfg.grad_clip)
    out["g_encoder"] = adam_step(R.enc, R.m_enc, g, cfg.lr)
    # 3c. polyak.
    for tgt, src in ((R.enc_t, R.enc), (R.critic_t, R.critic), (R.head_t, R.head), (R.pevfa_t, R.pevfa)):
        for n in tgt:
            tgt[n] = (1 - cfg.tau) * tgt[n] + cfg.tau * src[n]
    return out


def learner_grads(lrn_opt, module, before: dict) -> dict[str, torch.Tensor]:
    """The gradient Adam applied in the learner's last step, from its first moment:
    g = (m_t - b1 m_{t-1}) / (1 - b1)."""
    now = adam64(lrn_opt, module)
    return {n: (now[n][0] - B1 * before[n][0]) / (1 - B1) for n in now}


def assert_close(name: str, got: dict, want: dict, rtol=1e-4, atol_rel=1e-5) -> None:
    for n in want:
        g, w = t64(got[n]), want[n]
        scale = float(w.abs().max()) or 1.0
        err = (g - w).abs()
        bad = err > atol_rel * scale + rtol * w.abs()
        assert not bad.any(), f"{name}.{n}: max error {float(err.max()):.3g} (scale {scale:.3g})"


def assert_weights_close(name: str, got: dict, want: dict, grads: dict | None, lr: float) -> int:
    """Weights after a step agree to float32 rounding, except where Adam's step is
    ill-conditioned (|g| at float32 rounding of the tensor's gradients: the step's sign
    may flip); such entries are counted and must be within two steps."""
    flips = 0
    for n in want:
        g, w = t64(got[n]), want[n]
        err = (g - w).abs()
        ok = err <= 1e-6 + 1e-5 * w.abs()
        if grads is not None and n in grads:
            gr = grads[n].abs()
            tiny = gr <= 1e-4 * (float(gr.max()) or 1.0)
            flips += int((~ok & tiny).sum())
            ok = ok | (tiny & (err <= 2.5 * lr))
        assert ok.all(), f"{name}.{n}: max error {float(err.max()):.3g}"
    return flips


__all__ = ["RefState", "assert_close", "assert_weights_close", "learner_grads", "reference_update", "t64"]
