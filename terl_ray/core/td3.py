"""TD3 learner (Fujimoto et al. 2018) with twin critics batched into one network.

Two verbs, as in sfujim/TD3: :meth:`TD3Learner.act` and :meth:`TD3Learner.updates`.
Plus the actor as one flat vector (for PSO) and the whole state (for checkpoints).
For the learners built on this one (CEM-RL's gradient phase, the authors' actor of ERL and
PDERL) a small public surface: the action box as device tensors (``action_scale``, ...),
the layer views the update's functions take (``actor_layers``, ``critic_layers``, ...),
the optimiser, polyak and bf16-shadow steps (``critic_adam_step``, ``polyak_update``,
``refresh_shadows``, ...), :meth:`TD3Learner.rebind` and the overridable one-batch update
:meth:`TD3Learner.update_step`; nothing outside this module reads a private attribute of
a learner (``tests/unit/test_layout.py`` checks it).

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
- ``updates(k)`` takes all k batches at once (one transfer to the device per call, i.e.
  per ``td3.sample_chunk``) and never syncs with the host inside the loop (the losses are
  read once, at the end).

The same code runs on CUDA (``td3.device: cuda``): every op above has a CUDA kernel
(``torch._fused_adam_`` included) and nothing in the loop reads a tensor on the host or
branches on a tensor's value. ``td3.cuda_graphs = true`` adds CUDA graphs on top (see
:meth:`TD3Learner._capture`): each update is then one graph replay instead of the 64
(critic step) or 103 (with the actor and polyak steps) torch ops issued from Python one
by one (counted at Hopper sizes; some are views). At batch 256 on a GPU the launches,
not the kernels, are expected to dominate an eager update (not measured yet:
``benchmarks/gpu_check.py``).

``td3.precision = 'bf16'`` runs the update's matrix products on bfloat16 operands, written
out like the float32 path rather than under ``torch.autocast`` (which cast every weight at
every product: 56 casts an update, a fifth of its time, measured on an AMX CPU). The
float32 parameters stay the master weights; beside them the learner keeps bfloat16
*shadows* of every weight and bias a bf16 product reads, refreshed by one
``torch._foreach_copy_`` after each optimiser step (the critic's after its step, the actor's
and both targets' after the actor and polyak steps) and once at the start of every
``updates`` call (so any write to the weights between calls, a PSO step or a checkpoint
load, is seen). The batch is cast once per call, for all k updates. Activations stay
bfloat16 from layer to layer; the products accumulate in float32 and round their output
to bfloat16. Float32 are: the master weights, every gradient handed to Adam (the bf16
weight gradients are cast, the bias gradients are float32 sums), the Adam state, the
critics' output layer (Q, the TD target, the min over the twins, the TD error and the
losses: see ``q_head``), the tanh of the actor's output and the action built from it.
Acting (batch 1) is float32. ``resolve_precision`` probes the CPU once: bf16 needs AMX
(``amx_bf16``), without it the products run emulated and slower than float32, so an
explicit 'bf16' is refused there in one line and ``'auto'`` means float32 there.

Measured on the reference CPU (Xeon with AMX, one thread) and not kept, because not
faster: ``torch.compile`` of the three functions below (inductor, default and
max-autotune: 0-9% slower than eager, 40-55 s to compile); two 2D products per critic
instead of the batched ones; a bmm plus an in-place bias add instead of ``baddbmm``;
preallocated ``out=`` buffers (within noise, and ``out=`` does not mix with autocast).
"""

from __future__ import annotations

import copy
import functools
import math
import os
from typing import TYPE_CHECKING, Sequence

import numpy as np
import torch
from torch import nn

if TYPE_CHECKING:  # annotations only: this module needs torch and numpy, nothing else
    from terl_ray.core.config import TD3Config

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


#: ``td3.precision`` values: 'auto' resolves to one of the other two where the learner runs.
PRECISIONS = ("float32", "bf16", "auto")
LOW = torch.bfloat16  # the dtype of the bf16 path's products
_ANY_CPU_ENV = "TERL_BF16_ANY_CPU"  # '1': allow bf16 on a CPU without AMX (numerics checks, tests)


@functools.lru_cache(maxsize=None)
def cpu_bf16_units() -> tuple[bool, str]:
    """(whether this CPU has AMX bf16 tiles, a short description), probed once per process.

    AMX (``amx_bf16`` and ``amx_tile``) is what makes a bfloat16 product faster than float32
    on a CPU (~5x at 256^3 on a Xeon with AMX); without it oneDNN emulates bf16 with float32
    FMAs plus conversions, slower than float32 itself (measured ~4x slower at 256^3 on an
    AVX-512 Xeon without AMX). Read from torch's cpuinfo (``torch._C._cpu``), else from
    ``/proc/cpuinfo``."""
    flags: dict = {}
    try:
        flags = dict(torch._C._cpu._get_cpu_capability())
    except Exception:  # pragma: no cover - a torch without the probe
        try:
            line = next(ln for ln in open("/proc/cpuinfo") if ln.startswith("flags"))
            flags = {f: True for f in line.split(":", 1)[1].split()}
        except (OSError, StopIteration):
            flags = {}
    amx = bool(flags.get("amx_bf16")) and bool(flags.get("amx_tile"))
    if amx and os.path.exists("/proc/cpuinfo"):
        # Linux lists AMX only where the kernel enables its tile state; without that the
        # CPU has the units but no process can use them.
        try:
            kernel = open("/proc/cpuinfo").read()
            amx = "amx_bf16" in kernel and "amx_tile" in kernel
        except OSError:
            pass
    name = str(flags.get("cpu_name", "this CPU"))
    have = [f for f in ("amx_bf16", "avx512_bf16", "avx512_f", "avx512f", "avx2") if flags.get(f)]
    return amx, f"{name} ({', '.join(have) or 'no AVX flags read'})"


def resolve_precision(precision: str, device: torch.device | str) -> str:
    """The precision a learner on ``device`` runs: 'float32' or 'bf16'.

    'auto': bf16 on a CPU with AMX, float32 elsewhere (CUDA included: bf16 learning parity
    has not been measured on a GPU). 'bf16' on a CPU without AMX raises a one-line
    ValueError (its products would run slower than float32), unless the environment sets
    ``TERL_BF16_ANY_CPU=1`` (to check bf16 numerics on any CPU, as the tests do)."""
    if precision not in PRECISIONS:
        raise ValueError(f"td3.precision = {precision!r}: use 'float32', 'bf16' or 'auto'")
    dev = torch.device(device)
    if precision == "float32":
        return "float32"
    if dev.type != "cpu":
        return "bf16" if precision == "bf16" else "float32"
    amx, what = cpu_bf16_units()
    if precision == "auto":
        return "bf16" if amx else "float32"
    if not amx and os.environ.get(_ANY_CPU_ENV) != "1":
        raise ValueError(
            f"td3.precision = 'bf16' needs a CPU with AMX bf16 units, and {what} has none, so its bf16 "
            f"products would run slower than float32: use td3.precision 'float32' or 'auto' "
            f"(bf16 only where AMX is), or set {_ANY_CPU_ENV}=1 to run bf16 anyway")
    return "bf16"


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


def make_adam(params, lr: float, device: torch.device, capturable: bool = False) -> torch.optim.Adam:
    # capturable=True (CUDA graphs) makes the optimiser's own step() safe to capture too;
    # the fused kernel the learner calls reads the step counts on the device either way.
    try:
        return torch.optim.Adam(params, lr=lr, fused=True, capturable=capturable)
    except (RuntimeError, TypeError):  # pragma: no cover - old torch / unsupported device
        return torch.optim.Adam(params, lr=lr, foreach=True, capturable=capturable)


class _AdamKernel:
    """``torch.optim.Adam.step`` reduced to its kernel, on the optimiser's own state.

    ``step(grads)`` does what ``opt.step()`` does with ``p.grad = g`` for a fused Adam
    (increment the step counters, one ``torch._fused_adam_``) without the per-call
    bookkeeping. The state is created the way Adam creates it on its first step, so
    ``opt.state_dict()`` is the same as after ``opt.step()``. Optimisers that are not
    fused, or with options the kernel call does not pass, go through ``opt.step()``.
    ``capturable`` is not such an option: torch's own fused path ignores it (it only
    changes the foreach and for-loop implementations, which otherwise read the step on
    the host), so a fused kernel call is graph-safe as it stands.
    """

    def __init__(self, opt: torch.optim.Adam):
        self.opt = opt
        (group,) = opt.param_groups
        self.params = list(group["params"])
        self.direct = bool(group.get("fused")) and not (
            group["amsgrad"] or group["maximize"] or group.get("differentiable")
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
#
# The same code runs both precisions. In float32 every tensor is float32 and every
# ``.to(dtype)`` / ``.float()`` below returns its argument itself (no copy, no change of
# a single bit). In bf16 the layer lists hold bfloat16 shadows of the weights, except the
# critics' output layer (float32 masters), and the inputs come as bfloat16: each cast
# below is where a float32 value enters a bf16 product or leaves one.

_F32 = torch.float32


def _sum_f32(g: torch.Tensor, dim: int, keepdim: bool = False) -> torch.Tensor:
    """A bias gradient: the sum over the batch, accumulated and returned in float32."""
    if g.dtype == _F32:
        return g.sum(dim=dim, keepdim=keepdim)
    return g.sum(dim=dim, keepdim=keepdim, dtype=_F32)


def _actor_forward(layers, obs, keep: bool):
    """tanh(pre-activation) of the policy (float32), and the hidden activations if ``keep``."""
    hs = [obs]
    h = obs
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        h = torch.addmm(b, h, w)
        if i < last:
            h = h.relu_()
            if keep:
                hs.append(h)
    return h.float().tanh_(), hs


def q_head(b, h, w):
    """The critics' output layer, Q = h @ W + b (2, B, 1), always in float32: in bf16 the
    hidden activations h are bfloat16, and a bfloat16 Q (8 significant bits: a spacing of
    4 at |Q| = 1000) would drown the TD error in rounding. This layer is a matrix-vector
    product, so float32 costs nothing here but casting h (the caller passes h float32)."""
    return torch.baddbmm(b, h, w)


def _twin_q(critic, x, keep: bool):
    """Q1 and Q2 at x = [obs, act] (B, in), shape (2, B, 1), float32; and, if ``keep``, the
    input of every layer (x, then each hidden activation; the last one float32, as the
    output layer reads it)."""
    h = x.expand(2, -1, -1)
    hs = [h]
    for w, b in critic[:-1]:
        h = torch.baddbmm(b, h, w).relu_()
        if keep:
            hs.append(h)
    h = h.float()
    if keep:
        hs[-1] = h
    return q_head(critic[-1][1], h, critic[-1][0]), hs


def td3_target(actor_t, critic_t, next_obs, rew, nd, eps, policy_noise, noise_clip, scale, bias, low, high):
    """y = r + gamma (1 - term) min(Q1', Q2')(s', clip(pi'(s') + clip(sigma eps, -c, c) max_a, low, high)).

    ``eps`` is N(0, 1) of shape (B, act); ``nd`` = gamma (1 - term); ``next_obs`` in the
    dtype of the products (the action joins it there)."""
    noise = (eps * policy_noise).clamp_(-noise_clip, noise_clip).mul_(scale)
    t, _ = _actor_forward(actor_t, next_obs, keep=False)
    a = torch.addcmul(bias, t, scale).add_(noise)
    a = torch.clamp_(a, low, high)
    q, _ = _twin_q(critic_t, torch.cat([next_obs, a.to(next_obs.dtype)], dim=1), keep=False)
    return torch.addcmul(rew, nd, q.amin(dim=0))


def critic_grads(critic, critic_wt, x, y):
    """Gradients of MSE(Q1, y) + MSE(Q2, y) in the optimiser's order (weights, then
    biases), and the sum of squared TD errors (the loss times the batch size).

    ``x`` = [obs, act] (B, in) in the products' dtype; ``critic_wt`` holds each W
    transposed, (2, out, in). Weight gradients come in their layer's dtype, bias
    gradients in float32."""
    n = x.shape[0]
    q, hs = _twin_q(critic, x, keep=True)
    last = len(critic) - 1
    d = q.sub_(y)  # (2, B, 1): Q - y, float32
    sq = torch.vdot(d.view(-1), d.view(-1))
    g = d.mul_(2.0 / n)  # dL/dQ
    gw, gb = [], []
    for i in range(last, -1, -1):
        gw.append(torch.bmm(hs[i].transpose(1, 2), g))
        gb.append(_sum_f32(g, 1, keepdim=True))
        if i:
            g = _relu_inplace(torch.bmm(g, critic_wt[i]), hs[i])
            g = g.to(critic_wt[i - 1].dtype)
    gw.reverse()
    gb.reverse()
    return gw + gb, sq


def _relu_inplace(g, h):
    return _relu_bw_(g, h, 0.0, grad_input=g)


def actor_grads(actor, actor_w, q1, q1_wt, q1_wa_t, obs, dq, scale, bias):
    """Gradients of -Q1(s, pi(s)).mean() with respect to the actor only, in the
    optimiser's order (W1, b1, W2, b2, ...), and sum_b Q1 (minus the loss times B).

    ``actor_w`` holds nn.Linear weights (out, in); ``q1_wt`` each Q1 weight transposed
    (out, in); ``q1_wa_t`` the action rows of Q1's first layer, transposed (H, act);
    ``dq`` = -1/B, shape (B, 1); ``obs`` in the products' dtype."""
    t, hs = _actor_forward(actor, obs, keep=True)
    a = torch.addcmul(bias, t, scale)
    z = torch.cat([obs, a.to(obs.dtype)], dim=1)
    zs = [z]
    last = len(q1) - 1
    for i, (w, b) in enumerate(q1):
        if i == last:  # the float32 head: its input (kept for the ReLU mask below) in float32
            z = zs[last] = z.to(w.dtype)
        z = torch.addmm(b, z, w)
        if i < last:
            z = z.relu_()
            zs.append(z)
    qsum = z.sum(dtype=torch.float32)
    g = dq
    for i in range(last, 0, -1):
        g = _relu_inplace(torch.mm(g.to(q1_wt[i].dtype), q1_wt[i]), zs[i])
    g = _tanh_bw(torch.mm(g.to(q1_wa_t.dtype), q1_wa_t).float().mul_(scale), t)  # dL/d(pre-tanh), float32
    grads: list[torch.Tensor] = []
    for i in range(len(actor) - 1, -1, -1):
        grads.append(_sum_f32(g, 0))
        g = g.to(hs[i].dtype)
        grads.append(torch.mm(g.t(), hs[i]))
        if i:
            g = _relu_inplace(torch.mm(g, actor_w[i]), hs[i])
    grads.reverse()
    return grads, qsum


class _Static:
    """The static inputs of the graphed update at one batch size ``n``.

    ``flat`` is the buffer each update's batch is copied into (one copy per update, from
    a chunk laid out the same way by :meth:`rows`); its segments are x = [obs, act], obs,
    next_obs, rew and gamma (1 - term), each contiguous and starting on a 512-byte
    boundary, so a graphed update sees the shapes and strides an eager one sees. ``eps``
    receives the target policy noise of each update.
    """

    _ALIGN = 128  # float32 elements: 512 bytes, the CUDA caching allocator's alignment

    def __init__(self, n: int, obs_dim: int, act_dim: int, device: torch.device):
        self.segs: list[tuple[int, int, tuple[int, int]]] = []
        off = 0
        for shape in ((n, obs_dim + act_dim), (n, obs_dim), (n, obs_dim), (n, 1), (n, 1)):
            size = shape[0] * shape[1]
            self.segs.append((off, size, shape))
            off += -(-size // self._ALIGN) * self._ALIGN
        self.size = off
        self.flat = torch.zeros(off, device=device)
        self.x, self.obs, self.next_obs, self.rew, self.nd = (v[0] for v in self.rows(self.flat.view(1, -1)))
        self.eps = torch.zeros((n, act_dim), device=device)

    def rows(self, t: torch.Tensor) -> list[torch.Tensor]:
        """Views of ``t`` (m, size) per segment, each shaped (m, *segment shape)."""
        return [t[:, off:off + size].view(t.shape[0], *shape) for off, size, shape in self.segs]


_WARMUP = 3  # eager runs of a graphed step before its capture (PyTorch's docs use 3)


def _record_graph(fn, stream) -> torch.cuda.CUDAGraph:
    """Capture the CUDA work of ``fn()`` on ``stream`` into a graph (the one call to
    CUDA's capture, kept apart so that tests can stand a fake in for it on a CPU)."""
    graph = torch.cuda.CUDAGraph()
    with torch.cuda.graph(graph, stream=stream):
        fn()
    return graph


def explore(a: np.ndarray, noise_std: float, rng: np.random.Generator | None,
            bounds: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """A policy's action ``a`` plus Gaussian exploration noise N(0, noise_std * scale) where
    ``noise_std > 0`` (float32 standard normal draws from ``rng``), clipped to [low, high];
    ``bounds`` is (low, high, scale), scale = (high - low) / 2. Every learner's ``act``."""
    low, high, scale = bounds
    if noise_std > 0:
        if rng is None:
            raise ValueError("act with noise needs a numpy Generator")
        a = a + rng.normal(0.0, 1.0, size=a.shape).astype(np.float32) * noise_std * scale
    return np.clip(a, low, high)


class TD3Learner:
    """A complete TD3 agent: actor, twin critics, their targets and optimisers.

    Args:
        obs_dim, act_dim: space sizes.
        act_low, act_high: the action box (per dimension).
        cfg: :class:`~terl_ray.core.config.TD3Config`, or any object with its fields (this
            module does not import ``terl_ray.core.config``, so it runs with torch and numpy
            alone).
        seed: seeds the network initialisation and this learner's own noise generator;
            the global torch RNG is left as it was.

    Raises:
        ValueError: an unknown ``precision``, 'bf16' on a CPU without AMX (see
            :func:`resolve_precision`), or ``cuda_graphs`` on a device that is not CUDA.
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
        #: The precision this learner runs ('float32' or 'bf16'; 'auto' resolved here, where it runs).
        self.precision = resolve_precision(cfg.precision, self.device)
        self._bf16 = self.precision == "bf16"
        # getattr: a config pickled before the field existed has no cuda_graphs (= off).
        self._use_graphs = bool(getattr(cfg, "cuda_graphs", False))
        if self._use_graphs and self.device.type != "cuda":
            raise ValueError(
                f"td3.cuda_graphs = True needs a CUDA device, but td3.device = {cfg.device!r} is "
                f"{self.device.type}: set td3.device: cuda (a machine with an NVIDIA GPU) or td3.cuda_graphs: false"
            )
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
        self.actor_target = clone_module(self.actor)
        self.critic_target: TwinCritic | None = clone_module(self.critic)
        self.actor_opt = make_adam(self.actor.parameters(), cfg.actor_lr, self.device, self._use_graphs)
        self.critic_opt: torch.optim.Adam | None = make_adam(self.critic.parameters(), cfg.critic_lr, self.device,
                                                         self._use_graphs)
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
        # CUDA graphs: static inputs per batch size, graphs per (batch size, actor step?),
        # the stream they are warmed up and captured on, and the loss sums they add into.
        self._static: dict[int, _Static] = {}
        self._graphs: dict[tuple[int, bool], torch.cuda.CUDAGraph] = {}
        self._graph_stream = None
        self._acc = torch.zeros(2, device=self.device) if self._use_graphs else None
        self._bind()

    def _bind(self) -> None:
        """Plain-tensor aliases of the parameters and the optimisers' state (rebuilt after
        a load or a release; parameters are only ever updated in place)."""
        # A graph replays its kernels on the tensors bound when it was captured: any
        # rebinding (new Adam state after a load, a released critic) means recapturing.
        self._graphs = {}
        # bf16: the bfloat16 shadow of each master tensor a bf16 product reads, per group
        # (what one optimiser step changes); float32: the masters themselves, no groups.
        groups: dict[str, tuple[list[torch.Tensor], list[torch.Tensor]]] = {
            "critic": ([], []), "actor": ([], []), "targets": ([], [])}

        def lo(t: torch.Tensor, group: str) -> torch.Tensor:
            t = t.detach()
            if not self._bf16:
                return t
            sh = torch.empty_like(t, dtype=LOW)
            groups[group][0].append(sh)
            groups[group][1].append(t)
            return sh

        lin = [m for m in self.actor.net if isinstance(m, nn.Linear)]
        tlin = [m for m in self.actor_target.net if isinstance(m, nn.Linear)]
        aw = [(lo(m.weight, "actor"), lo(m.bias, "actor")) for m in lin]
        self._a = [(w.t(), b) for w, b in aw]
        self._a_w = [w for w, _ in aw]
        self._at = [(lo(m.weight, "targets").t(), lo(m.bias, "targets")) for m in tlin]
        self._actor_adam = _AdamKernel(self.actor_opt)
        self._shadows = groups
        if self.critic is None:
            self._refresh("actor", "targets")
            return
        last = len(self.critic.weights) - 1

        def twin(c, group):  # hidden layers in the products' dtype, the output layer float32
            return ([lo(w, group) if i < last else w.detach() for i, w in enumerate(c.weights)],
                    [lo(b, group) if i < last else b.detach() for i, b in enumerate(c.biases)])

        ws, bs = twin(self.critic, "critic")
        self._c = list(zip(ws, bs))
        self._c_wt = [w.transpose(1, 2) for w in ws]
        self._q1 = [(w[0], b[0, 0]) for w, b in zip(ws, bs)]
        self._q1_wt = [w[0].t() for w in ws]
        self._q1_wa_t = ws[0][0, self.obs_dim:, :].t()
        self._ct = list(zip(*twin(self.critic_target, "targets")))
        self._critic_adam = _AdamKernel(self.critic_opt)
        # Polyak: critic and actor targets in one foreach kernel.
        self._tgt = [p.detach() for p in (*self.critic_target.parameters(), *self.actor_target.parameters())]
        self._src = [p.detach() for p in (*self.critic.parameters(), *self.actor.parameters())]
        self._refresh("critic", "actor", "targets")
        if self._use_graphs and not (self._actor_adam.direct and self._critic_adam.direct):
            # The graphed step snapshots and restores the Adam state it knows around its
            # warm-up; Optimizer.step() would create state of its own there.
            raise RuntimeError("td3.cuda_graphs needs torch's fused Adam (torch >= 2.3 on CUDA); "
                               "set td3.cuda_graphs: false")

    # ----------------------------------------------------------------- the surface for learners built on this one
    #
    # What a method's own update (CEM-RL's gradient phase, :mod:`terl_ray.algorithms.cemrl.learner`)
    # or a subclass with another actor (:mod:`terl_ray.algorithms.erl.actor`) needs of this
    # learner, so that neither reads a private attribute. Every property returns the
    # learner's own object (no copy): the layer views alias the parameters (or, in bf16,
    # are the shadows :meth:`refresh_shadows` writes), and they are rebuilt, i.e. replaced,
    # by :meth:`rebind`. A released critic (:meth:`release_critic`) leaves the critic's and
    # the targets' critic views None.

    @property
    def action_scale(self) -> torch.Tensor:
        """(high - low) / 2 per action dimension (max_action in sfujim/TD3), float32 on the
        learner's device: the actor's tanh output times this, plus :attr:`action_bias`, is
        the action; the target policy noise is scaled by it."""
        return self._scale

    @property
    def action_bias(self) -> torch.Tensor:
        """(high + low) / 2 per action dimension, float32 on the learner's device."""
        return self._bias

    @property
    def action_low(self) -> torch.Tensor:
        """The action box's lower bounds, float32 on the learner's device."""
        return self._low

    @property
    def action_high(self) -> torch.Tensor:
        """The action box's upper bounds, float32 on the learner's device."""
        return self._high

    @property
    def actor_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The actor's ``nn.Linear`` layers as (W, b) pairs laid out for ``h @ W + b``
        (W = weight.t(), (in, out)), in the products' dtype: the ``actor`` argument of
        :func:`td3_target` (as target policy) and :func:`actor_grads`."""
        return self._a

    @property
    def actor_weights(self) -> list[torch.Tensor]:
        """The actor's ``nn.Linear`` weights as stored, (out, in), in the products' dtype:
        :func:`actor_grads`' ``actor_w`` (the backward pass's products)."""
        return self._a_w

    @property
    def actor_target_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The actor target's layers, laid out as :attr:`actor_layers`."""
        return self._at

    @property
    def critic_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]] | None:
        """Both critics' layers as (W (2, in, out), b (2, 1, out)) pairs; hidden layers in
        the products' dtype, the output layer float32 (:func:`q_head`): the ``critic`` of
        :func:`critic_grads`. None after :meth:`release_critic`."""
        return self._c

    @property
    def critic_weights_t(self) -> list[torch.Tensor] | None:
        """Each critic weight transposed, (2, out, in): :func:`critic_grads`' ``critic_wt``."""
        return self._c_wt

    @property
    def critic_target_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]] | None:
        """The critic target's layers, laid out as :attr:`critic_layers`: the ``critic_t``
        of :func:`td3_target`."""
        return self._ct

    @property
    def q1_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]] | None:
        """Q1 alone (slice 0 of the critic's weights) as (W (in, out), b (out,)) pairs:
        :func:`actor_grads`' ``q1``."""
        return self._q1

    @property
    def q1_weights_t(self) -> list[torch.Tensor] | None:
        """Each Q1 weight transposed, (out, in): :func:`actor_grads`' ``q1_wt``."""
        return self._q1_wt

    @property
    def q1_action_weights_t(self) -> torch.Tensor | None:
        """The action rows of Q1's first layer, transposed, (hidden, act_dim):
        :func:`actor_grads`' ``q1_wa_t``."""
        return self._q1_wa_t

    def to_tensor(self, v: np.ndarray | torch.Tensor) -> torch.Tensor:
        """A batch array as a float32 tensor on the learner's device (a writable float32
        numpy array is used in place, a read-only one, as Ray hands them over, copied)."""
        return self._tensor(v)

    def to_product_dtype(self, t: torch.Tensor) -> torch.Tensor:
        """``t`` in the dtype of the update's matrix products: a bfloat16 copy in bf16,
        ``t`` itself in float32."""
        return self._lo(t)

    def refresh_shadows(self, *groups: str) -> None:
        """bf16: copy the float32 master weights of these groups ('critic', 'actor',
        'targets') into the bfloat16 shadows the layer views hold (one foreach kernel);
        call after a step that changed them and before the next product reads them.
        float32: nothing (the views are the masters)."""
        self._refresh(*groups)

    def critic_adam_step(self, grads: list[torch.Tensor]) -> None:
        """One Adam step of ``critic_opt`` with these gradients, in the order of
        ``critic.parameters()`` (weights, then biases; :func:`critic_grads`' order), cast to
        float32 first in bf16; the fused kernel on the optimiser's own state. The shadows
        are not refreshed."""
        self._critic_adam.step(self._f32(grads))

    def actor_adam_step(self, grads: list[torch.Tensor]) -> None:
        """One Adam step of ``actor_opt`` with these gradients, in the order of
        ``actor.parameters()``, cast to float32 first in bf16. The shadows are not
        refreshed."""
        self._actor_adam.step(self._f32(grads))

    def polyak_update(self) -> None:
        """Both targets toward their networks, ``target <- target + tau (net - target)``
        (``td3.tau``), critic and actor in one ``torch._foreach_lerp_``. The shadows are not
        refreshed."""
        torch._foreach_lerp_(self._tgt, self._src, self.cfg.tau)

    def rebind(self) -> None:
        """Rebuild the views above, the bf16 shadows, the Adam kernels and the polyak
        lists from the current modules and optimisers: needed after assigning a new
        ``actor``, ``actor_target`` or optimiser (a fresh ``actor_opt``, say), since the
        views alias the old ones. Drops captured CUDA graphs (recaptured on use)."""
        self._bind()

    # ----------------------------------------------------------------- acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, noise_std: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
        """Action for one observation; optional Gaussian noise N(0, noise_std * max_action),
        clipped to the action bounds (Algorithm 2, line 4)."""
        o = torch.as_tensor(np.asarray(obs, np.float32), device=self.device).unsqueeze(0)
        return explore(self.actor(o)[0].cpu().numpy(), noise_std, rng, self._np_bounds)

    # ----------------------------------------------------------------- learning

    def _tensor(self, v: np.ndarray) -> torch.Tensor:
        # Arrays from Ray's object store are read-only: torch gets its own copy of those;
        # a writable float32 array (a local buffer's fresh sample) is used in place.
        if isinstance(v, torch.Tensor):
            return v.to(self.device, torch.float32)
        v = np.asarray(v, np.float32)
        t = torch.from_numpy(v) if v.flags.writeable and v.flags.c_contiguous else torch.tensor(v)
        return t.to(self.device)

    def _refresh(self, *groups: str) -> None:
        """bf16: copy the float32 masters of these shadow groups ('critic', 'actor',
        'targets') into their bfloat16 shadows, one foreach kernel. float32: nothing."""
        if not self._bf16:
            return
        dst = [t for g in groups for t in self._shadows[g][0]]
        if dst:
            torch._foreach_copy_(dst, [t for g in groups for t in self._shadows[g][1]])

    def _lo(self, t: torch.Tensor) -> torch.Tensor:
        """``t`` in the dtype of the products (a copy in bf16, ``t`` itself in float32)."""
        return t.to(LOW) if self._bf16 else t

    def _f32(self, grads: list[torch.Tensor]) -> list[torch.Tensor]:
        return [g.float() for g in grads] if self._bf16 else grads

    def updates(self, batches: dict[str, np.ndarray]) -> int:
        """One TD3 update per batch: arrays shaped (k, B, dim). Returns k.

        Each update is one critic step; every ``policy_delay``-th (counted over the
        learner's whole life, as in sfujim/TD3) also an actor step and a polyak step of
        both targets. The k batches go to the device together, and the host waits for
        the device once, to read the losses at the end.
        """
        if self.critic is None:
            raise RuntimeError("this learner released its critic (stage 2, not the best individual)")
        tb = {k: self._tensor(v) for k, v in batches.items()}
        k = tb["rew"].shape[0]
        if not k:
            return 0
        with torch.no_grad():
            # Terms that only depend on the batches, for all k at once.
            x = torch.cat([tb["obs"], tb["act"]], dim=-1)
            nd = torch.rsub(tb["term"], 1.0).mul_(self.cfg.discount)  # spec: only `terminated` stops bootstrapping
        n = x.shape[1]
        dq = self._dq.get(n)
        if dq is None:
            dq = self._dq[n] = torch.full((n, 1), -1.0 / n, device=self.device)
        with torch.no_grad():  # the weights may have been written since the last call (PSO, a load)
            self._refresh("critic", "actor", "targets")
        run = self._run_graphed if self._use_graphs else self._run_eager
        sums, n_actor = run(x, tb["obs"], tb["next_obs"], tb["rew"], nd, dq)
        sums = sums.tolist()  # the one host sync of the call
        self.last_losses = {"critic_loss": sums[0] / (n * k)}
        if n_actor:
            self.last_losses["actor_loss"] = -sums[1] / (n * n_actor)
        return k

    def update_step(self, x, obs, rew, nd, next_obs, eps, dq, actor_step: bool):
        """One TD3 update on one batch, under no_grad: the critic step and, if
        ``actor_step``, the actor step and the polyak step (``x``, ``obs`` and ``next_obs`` in
        the products' dtype; each step refreshes the shadows it changed). Returns the
        sum of squared TD errors and, after an actor step, sum_b Q1 (else None), as device
        tensors.

        The one update both the eager loop and a captured CUDA graph run: a subclass with
        another actor overrides it (:class:`terl_ray.algorithms.erl.actor.AuthorsActorLearner`).
        Its arguments: ``x`` = [obs, act] (B, obs+act); ``rew`` (B, 1); ``nd`` = gamma (1 -
        term) (B, 1); ``eps`` the target policy noise N(0, 1) (B, act) drawn from
        :attr:`gen`; ``dq`` = -1/B (B, 1), the actor loss's gradient with respect to Q1."""
        cfg = self.cfg
        y = td3_target(self._at, self._ct, next_obs, rew, nd, eps, cfg.policy_noise, cfg.noise_clip,
                    self._scale, self._bias, self._low, self._high)
        grads, sq = critic_grads(self._c, self._c_wt, x, y)
        self._critic_adam.step(self._f32(grads))
        self._refresh("critic")  # the actor step below reads the critic after this step
        if not actor_step:
            return sq, None
        grads, qsum = actor_grads(self._a, self._a_w, self._q1, self._q1_wt, self._q1_wa_t, obs, dq,
                                   self._scale, self._bias)
        self._actor_adam.step(self._f32(grads))
        torch._foreach_lerp_(self._tgt, self._src, cfg.tau)
        self._refresh("actor", "targets")
        return sq, qsum

    def _step(self, *args, **kwargs):
        """The old name of :meth:`update_step` (dispatches to it, overrides included)."""
        return self.update_step(*args, **kwargs)

    def _run_eager(self, x, obs, next_obs, rew, nd, dq):
        """The k updates op by op. Returns (sums of the losses' terms on the device, number
        of actor steps)."""
        n = x.shape[1]
        critic_sq, actor_qs = [], []
        with torch.no_grad():
            x, obs, next_obs = self._lo(x), self._lo(obs), self._lo(next_obs)  # all k batches at once
            for xj, oj, rj, ndj, noj in zip(x.unbind(0), obs.unbind(0), rew.unbind(0), nd.unbind(0),
                                            next_obs.unbind(0)):
                self.total_it += 1
                eps = torch.randn((n, self.act_dim), generator=self.gen, device=self.device)
                sq, qsum = self.update_step(xj, oj, rj, ndj, noj, eps, dq, self.total_it % self.cfg.policy_delay == 0)
                critic_sq.append(sq)
                if qsum is not None:
                    actor_qs.append(qsum)
            sums = [torch.stack(critic_sq).sum()]
            if actor_qs:
                sums.append(torch.stack(actor_qs).sum())
        return torch.stack(sums), len(actor_qs)

    def _run_graphed(self, x, obs, next_obs, rew, nd, dq):
        """The k updates as graph replays: per update, one copy of its batch into the
        static inputs, its noise drawn into the static noise buffer, one replay.

        The noise is drawn outside the graph, by the same ``normal_`` on the same
        generator that the eager path's ``torch.randn`` runs: the learner's own generator
        then never enters a graph (no graph-safe RNG state to register, nothing to redo
        after ``load_state_dict`` restores it), and the graphed and eager paths consume
        the same draws. It costs one small kernel launch per update.
        """
        k, n = x.shape[:2]
        st = self._static.get(n)
        if st is None:
            st = self._static[n] = _Static(n, self.obs_dim, self.act_dim, self.device)
        d = self.cfg.policy_delay
        actor_steps = [(self.total_it + j) % d == 0 for j in range(1, k + 1)]
        for a in sorted(set(actor_steps)):  # capture before the loop: capturing syncs
            if (n, a) not in self._graphs:
                self._graphs[(n, a)] = self._capture(st, dq, a)
        with torch.no_grad():
            chunk = torch.empty((k, st.size), device=self.device)  # padding left unset: never read
            for view, src in zip(st.rows(chunk), (x, obs, next_obs, rew, nd)):
                view.copy_(src)
            self._acc.zero_()
            for j, a in enumerate(actor_steps):
                self.total_it += 1
                st.flat.copy_(chunk[j])
                st.eps.normal_(generator=self.gen)  # what torch.randn((n, act), generator) draws
                self._graphs[(n, a)].replay()
        n_actor = sum(actor_steps)
        return (self._acc if n_actor else self._acc[:1]), n_actor

    def _graph_state(self) -> list[torch.Tensor]:
        """Every tensor a graphed step writes outside its own scratch memory."""
        out = [*self._src, *self._tgt, self._acc]
        for kern in (self._critic_adam, self._actor_adam):
            out += [*kern.m, *kern.v, *kern.steps]
        for shadows, _ in self._shadows.values():  # bf16: the refreshes inside the step write these
            out += shadows
        return out

    def _graph_body(self, st: _Static, dq: torch.Tensor, actor_step: bool) -> None:
        with torch.no_grad():
            sq, qsum = self.update_step(self._lo(st.x), self._lo(st.obs), st.rew, st.nd, self._lo(st.next_obs),
                                        st.eps, dq, actor_step)
            self._acc[0].add_(sq)
            if qsum is not None:
                self._acc[1].add_(qsum)

    def _capture(self, st: _Static, dq: torch.Tensor, actor_step: bool) -> torch.cuda.CUDAGraph:
        """One update (critic step, plus actor and polyak steps if ``actor_step``) at
        ``st``'s batch size as a CUDA graph, Adam and the targets included.

        As PyTorch's CUDA-graph docs require, the step first runs eagerly a few times on
        the side stream the capture then uses (so cuBLAS handles and workspaces for that
        stream exist before capture and nothing lazy happens inside it). Those warm-up
        steps write the weights, targets, Adam state and loss sums: all of it is copied
        before and put back after, so capturing leaves the learner exactly as it was
        (capture itself records kernels without running them). Everything the graph
        reads or writes outside its private memory pool lives as long as the learner:
        parameters, optimiser state, ``st``, ``dq`` and ``self._acc``; a graph never
        outlives a :meth:`_bind`.
        """
        dev = self.device
        if self._graph_stream is None:
            self._graph_stream = torch.cuda.Stream(device=dev)
        stream = self._graph_stream
        live = self._graph_state()
        with torch.no_grad():
            saved = [t.clone() for t in live]
            stream.wait_stream(torch.cuda.current_stream(dev))
            with torch.cuda.stream(stream):
                for _ in range(_WARMUP):
                    self._graph_body(st, dq, actor_step)
            torch.cuda.current_stream(dev).wait_stream(stream)
            for t, s in zip(live, saved):
                t.copy_(s)
        del saved
        with torch.cuda.device(dev):
            return _record_graph(lambda: self._graph_body(st, dq, actor_step), stream)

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
        if self._bf16:  # the shadows of the critic and of both targets go with it
            self._shadows["critic"] = self._shadows["targets"] = ([], [])
        self._graphs = {}  # they update the critic: never replay them again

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
        # A generator state is a CPU ByteTensor; torch.load(map_location='cuda') moves it.
        self.gen.set_state(s["gen"].cpu())
        if s["has_critic"]:
            if self.critic is None:
                raise RuntimeError("cannot load a critic into a learner that released it")
            self.critic.load_state_dict(s["critic"])
            self.critic_target.load_state_dict(s["critic_target"])
            self.critic_opt.load_state_dict(copy.deepcopy(s["critic_opt"]))
        else:
            self.release_critic()
        for opt in (self.actor_opt, self.critic_opt):
            # Optimizer.load_state_dict takes the saver's options; capturable is this
            # learner's (graphs or not), not part of the state.
            for group in opt.param_groups if opt is not None else ():
                group["capturable"] = self._use_graphs
        self._bind()  # the optimisers now hold new state tensors (and graphs are recaptured)


def clone_module(module: nn.Module) -> nn.Module:
    m = copy.deepcopy(module)
    for p in m.parameters():
        p.requires_grad_(False)
    return m
