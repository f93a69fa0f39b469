"""TD3 learner (Fujimoto et al. 2018) with twin critics batched into one network.

Two verbs, as in sfujim/TD3: :meth:`TD3Learner.act` and :meth:`TD3Learner.updates`.
Plus the actor as one flat vector (for PSO) and the whole state (for checkpoints).

The update is TD3's, term for term: clipped target policy smoothing noise, the min of the
twin target critics, bootstrapping stopped only by ``terminated``, critic loss
MSE(Q1, y) + MSE(Q2, y), and every ``policy_delay``-th update an actor step on
-Q1(s, pi(s)).mean() with the critic *after* this update's critic step, then polyak on
both targets. ``tests/unit/test_td3_reference.py`` checks it against a plain float64
implementation.

At batch 256 and 256-wide layers one update is ~0.4 GFLOP of matrix products, a few ms
on one core, so the time not spent in matrix products (one torch op costs a few us to
dispatch; autograd adds a graph node per op) is what separates an update from the
floor. Hence:

- the twin critics are one module whose weights carry a leading axis of 2 and run with
  batched matmuls (``torch.baddbmm``), Q1 alone as slice 0 of the same weights;
- forward *and backward* are written out by hand on plain tensors that alias the
  parameters (no autograd graph): the ReLU backward runs in place
  (``threshold_backward`` into the incoming gradient), no gradient is formed that the
  step does not use (the actor step forms no critic weight gradient and, of Q1's input
  gradient, only the action columns; the critic step none for its input), the bias
  gradients are plain sums, and the TD target terms that only depend on the batch
  (``[obs, act]``, ``discount * (1 - term)``) are formed for all k batches at once;
- Adam is the optimiser's own fused kernel (``torch._fused_adam_``), called on the
  optimiser's own state tensors, so ``Optimizer.step``'s per-call bookkeeping (as long as
  the kernel, on the critic) is skipped while the state stays a ``torch.optim.Adam``
  state (checkpoints unchanged; on CPU fused Adam is ~2.3x faster than foreach); both
  polyak steps are one ``torch._foreach_lerp_``;
- ``updates(k)`` takes all k batches at once and never syncs with the host inside the
  loop (the losses are read once, at the end).

``td3.precision = 'bf16'`` runs the matrix products of the update (forward and backward)
under ``torch.autocast(dtype=torch.bfloat16)``, with float32 master weights, gradients
and Adam state; the critics' output layer stays float32, so Q, the TD target and the TD
error are float32 (see ``_q_head``).

Measured on the reference CPU (Xeon with AMX, one thread) and not kept, because not
faster: ``torch.compile`` of the three functions below (inductor, default and
max-autotune: 0-9% slower than eager, 40-55 s to compile); two 2D products per critic
instead of the batched ones; a bmm plus an in-place bias add instead of ``baddbmm``;
preallocated ``out=`` buffers (within noise, and ``out=`` does not mix with autocast).
"""

from __future__ import annotations

import contextlib
import copy
import math
from typing import Sequence

import numpy as np
import torch
from torch import nn

from .config import TD3Config

# ReLU backward in place: g <- g where h > 0 else 0 (h is the ReLU's output).
_relu_bw_ = torch.ops.aten.threshold_backward.grad_input
_tanh_bw = torch.ops.aten.tanh_backward


def resolve_device(name: str) -> torch.device:
    """'auto' picks CUDA when present; an unavailable CUDA device is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"td3.device = {name!r} but no CUDA device is visible: use 'cpu' or 'auto'")
    return dev


def _init_linear_(w: torch.Tensor, b: torch.Tensor, fan_in: int) -> None:
    # nn.Linear's default init: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weight and bias.
    bound = 1.0 / math.sqrt(fan_in)
    nn.init.uniform_(w, -bound, bound)
    nn.init.uniform_(b, -bound, bound)


class Actor(nn.Module):
    """Deterministic policy: MLP with ReLU, tanh output scaled to the action box."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], scale: np.ndarray, bias: np.ndarray):
        super().__init__()
        dims = [obs_dim, *hidden, act_dim]
        layers: list[nn.Module] = []
        for k, (a, b) in enumerate(zip(dims, dims[1:])):
            layers.append(nn.Linear(a, b))
            if k < len(dims) - 2:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))
        self.register_buffer("bias", torch.as_tensor(bias, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs)) * self.scale + self.bias


class TwinCritic(nn.Module):
    """Q1 and Q2 as one network: every weight has a leading axis of size 2.

    ``forward`` returns shape (2, B, 1); slice [0] is Q1, the critic the actor follows.
    Each slice is initialised like an ``nn.Linear`` stack, so this equals two critics.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int]):
        super().__init__()
        dims = [obs_dim + act_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(dims, dims[1:]):
            w = torch.empty(2, a, b)
            bb = torch.empty(2, 1, b)
            for q in range(2):
                # Same order of draws as nn.Linear(a, b) would make (weight then bias).
                wt = torch.empty(b, a)
                bt = torch.empty(b)
                _init_linear_(wt, bt, a)
                w[q] = wt.t()
                bb[q, 0] = bt
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(bb))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        h = torch.cat([obs, act], dim=-1)
        if h.dim() == 2:
            h = h.unsqueeze(0).expand(2, -1, -1)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if k < last:
                h = torch.relu(h)
        return h

    def q1(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q1 only (the actor's objective), shape (B, 1)."""
        h = torch.cat([obs, act], dim=-1)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.addmm(b[0], h, w[0])
            if k < last:
                h = torch.relu(h)
        return h


def _adam(params, lr: float, device: torch.device) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # pragma: no cover - old torch / unsupported device
        return torch.optim.Adam(params, lr=lr, foreach=True)


class _AdamKernel:
    """``torch.optim.Adam.step`` reduced to its kernel, on the optimiser's own state.

    ``step(grads)`` does what ``opt.step()`` does with ``p.grad = g`` for a fused Adam
    (increment the step counters, one ``torch._fused_adam_``) without the per-call
    bookkeeping. The state is created the way Adam creates it on its first step, so
    ``opt.state_dict()`` is the same as after ``opt.step()``. Optimisers that are not
    fused, or with options the kernel call does not pass, go through ``opt.step()``.
    """

    def __init__(self, opt: torch.optim.Adam):
        self.opt = opt
        (group,) = opt.param_groups
        self.params = list(group["params"])
        self.direct = bool(group.get("fused")) and not (
            group["amsgrad"] or group["maximize"] or group.get("capturable") or group.get("differentiable")
            or group.get("decoupled_weight_decay") or torch.is_tensor(group["lr"])
        )
        if not self.direct:
            return
        for p in self.params:
            st = opt.state[p]
            if not st:  # as Adam's _init_group does on the first step (fused: float32 step on the device)
                st["step"] = torch.zeros((), dtype=torch.float32, device=p.device)
                st["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                st["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        self.p = [p.detach() for p in self.params]
        self.m = [opt.state[p]["exp_avg"] for p in self.params]
        self.v = [opt.state[p]["exp_avg_sq"] for p in self.params]
        self.steps = [opt.state[p]["step"] for p in self.params]
        beta1, beta2 = group["betas"]
        self.kw = dict(amsgrad=False, lr=float(group["lr"]), beta1=float(beta1), beta2=float(beta2),
                       weight_decay=float(group["weight_decay"]), eps=float(group["eps"]), maximize=False,
                       grad_scale=None, found_inf=None)

    def step(self, grads: list[torch.Tensor]) -> None:
        if self.direct:
            torch._foreach_add_(self.steps, 1)
            torch._fused_adam_(self.p, grads, self.m, self.v, [], self.steps, **self.kw)
            return
        for p, g in zip(self.params, grads):
            p.grad = g
        self.opt.step()
        self.opt.zero_grad(set_to_none=True)


# --------------------------------------------------------------------------- the update's maths
#
# Plain functions of plain tensors (no autograd graph). Layer lists hold (W, b) pairs
# laid out for ``h @ W + b``:
#   actor:  W (in, out) = nn.Linear.weight.t(), b (out,)
#   critic: W (2, in, out), b (2, 1, out)       (both critics, batched)
#   q1:     W (in, out), b (out,)               (slice 0 of the critic)


def _actor_forward(layers, obs, keep: bool):
    """tanh(pre-activation) of the policy, and the hidden activations if ``keep``."""
    hs = [obs]
    h = obs
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        h = torch.addmm(b, h, w)
        if i < last:
            h = h.relu_()
            if keep:
                hs.append(h)
    return h.tanh_(), hs


def _q_head(b, h, w):
    """The critics' output layer, Q = h @ W + b (2, B, 1), always in float32: under bf16
    autocast the hidden activations h are bfloat16, and a bfloat16 Q (8 significant bits:
    a spacing of 4 at |Q| = 1000) would drown the TD error in rounding. This layer is a
    matrix-vector product, so float32 costs nothing here but casting h."""
    if h.dtype == w.dtype:
        return torch.baddbmm(b, h, w)
    with torch.autocast(h.device.type, enabled=False):
        return torch.baddbmm(b, h.to(w.dtype), w)


def _target(actor_t, critic_t, next_obs, rew, nd, eps, policy_noise, noise_clip, scale, bias, low, high):
    """y = r + gamma (1 - term) min(Q1', Q2')(s', clip(pi'(s') + clip(sigma eps, -c, c) max_a, low, high)).

    ``eps`` is N(0, 1) of shape (B, act); ``nd`` = gamma (1 - term)."""
    noise = (eps * policy_noise).clamp_(-noise_clip, noise_clip).mul_(scale)
    t, _ = _actor_forward(actor_t, next_obs, keep=False)
    a = torch.addcmul(bias, t, scale).add_(noise)
    a = torch.clamp_(a, low, high)
    h = torch.cat([next_obs, a], dim=1).expand(2, -1, -1)
    for w, b in critic_t[:-1]:
        h = torch.baddbmm(b, h, w).relu_()
    return torch.addcmul(rew, nd, _q_head(critic_t[-1][1], h, critic_t[-1][0]).amin(dim=0))


def _critic_grads(critic, critic_wt, x, y):
    """Gradients of MSE(Q1, y) + MSE(Q2, y) in the optimiser's order (weights, then
    biases), and the sum of squared TD errors (the loss times the batch size).

    ``x`` = [obs, act] (B, in); ``critic_wt`` holds each W transposed, (2, out, in)."""
    n = x.shape[0]
    h = x.expand(2, -1, -1)
    hs = [h]
    last = len(critic) - 1
    for w, b in critic[:-1]:
        h = torch.baddbmm(b, h, w).relu_()
        hs.append(h)
    d = _q_head(critic[-1][1], h, critic[-1][0]).sub_(y)  # (2, B, 1): Q - y, float32
    sq = torch.vdot(d.view(-1), d.view(-1))
    g = d.mul_(2.0 / n)  # dL/dQ
    gw, gb = [], []
    for i in range(last, -1, -1):
        gw.append(torch.bmm(hs[i].transpose(1, 2), g))
        gb.append(g.sum(dim=1, keepdim=True))
        if i:
            g = _relu_inplace(torch.bmm(g, critic_wt[i]), hs[i])
    gw.reverse()
    gb.reverse()
    return gw + gb, sq


def _relu_inplace(g, h):
    return _relu_bw_(g, h, 0.0, grad_input=g)


def _actor_grads(actor, actor_w, q1, q1_wt, q1_wa_t, obs, dq, scale, bias):
    """Gradients of -Q1(s, pi(s)).mean() with respect to the actor only, in the
    optimiser's order (W1, b1, W2, b2, ...), and sum_b Q1 (minus the loss times B).

    ``actor_w`` holds nn.Linear weights (out, in); ``q1_wt`` each Q1 weight transposed
    (out, in); ``q1_wa_t`` the action rows of Q1's first layer, transposed (H, act);
    ``dq`` = -1/B, shape (B, 1)."""
    t, hs = _actor_forward(actor, obs, keep=True)
    a = torch.addcmul(bias, t, scale)
    z = torch.cat([obs, a], dim=1)
    zs = [z]
    last = len(q1) - 1
    for i, (w, b) in enumerate(q1):
        z = torch.addmm(b, z, w)
        if i < last:
            z = z.relu_()
            zs.append(z)
    qsum = z.sum(dtype=torch.float32)
    g = dq
    for i in range(last, 0, -1):
        g = _relu_inplace(torch.mm(g, q1_wt[i]), zs[i])
    g = _tanh_bw(torch.mm(g, q1_wa_t).mul_(scale), t)  # dL/d(pre-tanh)
    grads: list[torch.Tensor] = []
    for i in range(len(actor) - 1, -1, -1):
        grads.append(g.sum(dim=0))
        grads.append(torch.mm(g.t(), hs[i]))
        if i:
            g = _relu_inplace(torch.mm(g, actor_w[i]), hs[i])
    grads.reverse()
    return grads, qsum


class TD3Learner:
    """A complete TD3 agent: actor, twin critics, their targets and optimisers.

    Args:
        obs_dim, act_dim: space sizes.
        act_low, act_high: the action box (per dimension).
        cfg: :class:`~terl_ray.config.TD3Config`.
        seed: seeds the network initialisation and this learner's own noise generator;
            the global torch RNG is left as it was.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        act_low: Sequence[float],
        act_high: Sequence[float],
        cfg: TD3Config,
        seed: int,
    ):
        self.cfg = cfg
        self.device = resolve_device(cfg.device)
        low = np.asarray(act_low, np.float32)
        high = np.asarray(act_high, np.float32)
        scale, bias = (high - low) / 2.0, (high + low) / 2.0
        self.obs_dim, self.act_dim = obs_dim, act_dim
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.actor = Actor(obs_dim, act_dim, cfg.hidden_sizes, scale, bias)
            self.critic: TwinCritic | None = TwinCritic(obs_dim, act_dim, cfg.hidden_sizes)
        self.actor.to(self.device)
        self.critic.to(self.device)
        self.actor_target = _clone(self.actor)
        self.critic_target: TwinCritic | None = _clone(self.critic)
        self.actor_opt = _adam(self.actor.parameters(), cfg.actor_lr, self.device)
        self.critic_opt: torch.optim.Adam | None = _adam(self.critic.parameters(), cfg.critic_lr, self.device)
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(int(seed) + 1)
        self._low = torch.as_tensor(low, device=self.device)
        self._high = torch.as_tensor(high, device=self.device)
        self._scale = torch.as_tensor(scale, device=self.device)
        self._bias = torch.as_tensor(bias, device=self.device)
        self._np_bounds = (low, high, scale.astype(np.float32))
        self.total_it = 0
        self.last_losses: dict[str, float] = {}
        self._dq: dict[int, torch.Tensor] = {}
        if cfg.precision not in ("float32", "bf16"):
            raise ValueError(f"td3.precision = {cfg.precision!r}: use 'float32' or 'bf16'")
        self._bf16 = cfg.precision == "bf16"
        self._bind()

    def _bind(self) -> None:
        """Plain-tensor aliases of the parameters and the optimisers' state (rebuilt after
        a load or a release; parameters are only ever updated in place)."""
        lin = [m for m in self.actor.net if isinstance(m, nn.Linear)]
        tlin = [m for m in self.actor_target.net if isinstance(m, nn.Linear)]
        self._a = [(m.weight.detach().t(), m.bias.detach()) for m in lin]
        self._a_w = [m.weight.detach() for m in lin]
        self._at = [(m.weight.detach().t(), m.bias.detach()) for m in tlin]
        self._actor_adam = _AdamKernel(self.actor_opt)
        if self.critic is None:
            return
        ws = [w.detach() for w in self.critic.weights]
        bs = [b.detach() for b in self.critic.biases]
        self._c = list(zip(ws, bs))
        self._c_wt = [w.transpose(1, 2) for w in ws]
        self._q1 = [(w[0], b[0, 0]) for w, b in zip(ws, bs)]
        self._q1_wt = [w[0].t() for w in ws]
        self._q1_wa_t = ws[0][0, self.obs_dim:, :].t()
        self._ct = [(w.detach(), b.detach()) for w, b in zip(self.critic_target.weights, self.critic_target.biases)]
        self._critic_adam = _AdamKernel(self.critic_opt)
        # Polyak: critic and actor targets in one foreach kernel.
        self._tgt = [p.detach() for p in (*self.critic_target.parameters(), *self.actor_target.parameters())]
        self._src = [p.detach() for p in (*self.critic.parameters(), *self.actor.parameters())]

    # ----------------------------------------------------------------- acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, noise_std: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
        """Action for one observation; optional Gaussian noise N(0, noise_std * max_action),
        clipped to the action bounds (Algorithm 2, line 4)."""
        o = torch.as_tensor(np.asarray(obs, np.float32), device=self.device).unsqueeze(0)
        a = self.actor(o)[0].cpu().numpy()
        low, high, scale = self._np_bounds
        if noise_std > 0:
            if rng is None:
                raise ValueError("act with noise needs a numpy Generator")
            a = a + rng.normal(0.0, 1.0, size=a.shape).astype(np.float32) * noise_std * scale
        return np.clip(a, low, high)

    # ----------------------------------------------------------------- learning

    def _tensor(self, v: np.ndarray) -> torch.Tensor:
        # Arrays from Ray's object store are read-only: torch gets its own copy of those;
        # a writable float32 array (a local buffer's fresh sample) is used in place.
        if isinstance(v, torch.Tensor):
            return v.to(self.device, torch.float32)
        v = np.asarray(v, np.float32)
        t = torch.from_numpy(v) if v.flags.writeable and v.flags.c_contiguous else torch.tensor(v)
        return t.to(self.device)

    def updates(self, batches: dict[str, np.ndarray]) -> int:
        """One TD3 update per batch: arrays shaped (k, B, dim). Returns k.

        Each update is one critic step; every ``policy_delay``-th (counted over the
        learner's whole life, as in sfujim/TD3) also an actor step and a polyak step of
        both targets.
        """
        if self.critic is None:
            raise RuntimeError("this learner released its critic (stage 2, not the best individual)")
        tb = {k: self._tensor(v) for k, v in batches.items()}
        k = tb["rew"].shape[0]
        if not k:
            return 0
        cfg = self.cfg
        critic_sq, actor_qs = [], []
        amp = torch.autocast(self.device.type, dtype=torch.bfloat16) if self._bf16 else contextlib.nullcontext()
        f32 = (lambda gs: [g.float() for g in gs]) if self._bf16 else (lambda gs: gs)
        with torch.no_grad(), amp:
            # Terms that only depend on the batches, for all k at once.
            x = torch.cat([tb["obs"], tb["act"]], dim=-1)
            nd = torch.rsub(tb["term"], 1.0).mul_(cfg.discount)  # spec: only `terminated` stops bootstrapping
            n = x.shape[1]
            dq = self._dq.get(n)
            if dq is None:
                dq = self._dq[n] = torch.full((n, 1), -1.0 / n, device=self.device)
            for xj, obs, rew, ndj, next_obs in zip(
                x.unbind(0), tb["obs"].unbind(0), tb["rew"].unbind(0), nd.unbind(0), tb["next_obs"].unbind(0)
            ):
                self.total_it += 1
                eps = torch.randn((n, self.act_dim), generator=self.gen, device=self.device)
                y = _target(self._at, self._ct, next_obs, rew, ndj, eps, cfg.policy_noise, cfg.noise_clip,
                            self._scale, self._bias, self._low, self._high)
                grads, sq = _critic_grads(self._c, self._c_wt, xj, y)
                self._critic_adam.step(f32(grads))
                critic_sq.append(sq)
                if self.total_it % cfg.policy_delay == 0:
                    grads, qsum = _actor_grads(self._a, self._a_w, self._q1, self._q1_wt, self._q1_wa_t, obs, dq,
                                                self._scale, self._bias)
                    self._actor_adam.step(f32(grads))
                    torch._foreach_lerp_(self._tgt, self._src, cfg.tau)
                    actor_qs.append(qsum)
            self.last_losses = {"critic_loss": float(torch.stack(critic_sq).sum()) / (n * k)}
            if actor_qs:
                self.last_losses["actor_loss"] = -float(torch.stack(actor_qs).sum()) / (n * len(actor_qs))
        return k

    # ----------------------------------------------------------------- weights

    def get_actor_flat(self) -> np.ndarray:
        """The actor's parameters as one float32 vector (a PSO particle)."""
        with torch.no_grad():
            return torch.nn.utils.parameters_to_vector(self.actor.parameters()).cpu().numpy().copy()

    def set_actor_flat(self, flat: np.ndarray) -> None:
        """Load actor parameters from :meth:`get_actor_flat` (target left as it is, spec)."""
        n = self.actor_num_params()
        flat = np.asarray(flat, np.float32)
        if flat.shape != (n,):
            raise ValueError(f"actor vector has shape {flat.shape}, expected ({n},)")
        if not flat.flags.writeable:  # Ray hands arguments over as read-only views
            flat = flat.copy()
        vec = torch.from_numpy(flat).to(self.device)
        with torch.no_grad():  # in place: the parameters keep their storage (and their aliases)
            i = 0
            for p in self.actor.parameters():
                p.copy_(vec[i : i + p.numel()].view_as(p))
                i += p.numel()

    def actor_num_params(self) -> int:
        return sum(p.numel() for p in self.actor.parameters())

    def release_critic(self) -> None:
        """Stage 2 (paper, "Exploitation Stage"): non-best individuals stop keeping a critic."""
        self.critic = self.critic_target = self.critic_opt = None
        self._c = self._c_wt = self._q1 = self._q1_wt = self._q1_wa_t = self._ct = None
        self._critic_adam = self._tgt = self._src = None

    # ----------------------------------------------------------------- checkpoints

    def state_dict(self) -> dict:
        """Everything needed to continue exactly: nets, targets, optimisers, counters, RNG."""
        s = {
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "total_it": self.total_it,
            "gen": self.gen.get_state(),
            "has_critic": self.critic is not None,
        }
        if self.critic is not None:
            s.update(
                critic=self.critic.state_dict(),
                critic_target=self.critic_target.state_dict(),
                critic_opt=self.critic_opt.state_dict(),
            )
        return s

    def load_state_dict(self, s: dict) -> None:
        # Optimizer.load_state_dict keeps the given moment tensors (no copy): deep-copy them
        # so that a state taken from a live learner does not tie the two learners' Adam.
        self.actor.load_state_dict(s["actor"])
        self.actor_target.load_state_dict(s["actor_target"])
        self.actor_opt.load_state_dict(copy.deepcopy(s["actor_opt"]))
        self.total_it = int(s["total_it"])
        self.gen.set_state(s["gen"])
        if s["has_critic"]:
            if self.critic is None:
                raise RuntimeError("cannot load a critic into a learner that released it")
            self.critic.load_state_dict(s["critic"])
            self.critic_target.load_state_dict(s["critic_target"])
            self.critic_opt.load_state_dict(copy.deepcopy(s["critic_opt"]))
        else:
            self.release_critic()
        self._bind()  # the optimisers now hold new state tensors


def _clone(module: nn.Module) -> nn.Module:
    m = copy.deepcopy(module)
    for p in m.parameters():
        p.requires_grad_(False)
    return m
