"""ERL-Re2's learner: shared state encoder, linear policy heads, TD3 critic and PeVFA.

``yeshenpy/ERL-Re2`` (read, not copied), ``core/ddpg.py``: ``shared_state_embedding``,
``Actor`` (a linear head on the embedding), ``Critic`` (TD3's twin critic on the raw state
and action), ``Policy_Value_Network`` (the PeVFA) and ``TD3.train``; run with ``run.sh``'s
flags (``-OFF_TYPE=1 -pr=64 -K=1 -actor_alpha=1.0 -EA_actor_alpha=1.0 -TD3_noise=0.2
-tau=0.005 -gamma=0.99 -EA -RL``). This is a learner beside :class:`~terl_ray.core.td3.TD3Learner`,
not a variant of it: the encoder and the PeVFA define the method, so every network, rate
and batch size here is the authors' (``ERLRe2Config``), not TERL's TD3 settings.

Networks (``ls`` = the embedding width, 300; ``pr`` = the policy embedding width, 64):

- encoder: Linear(obs, 400) -> LayerNorm -> tanh -> Linear(400, ls) -> LayerNorm -> tanh,
  where LayerNorm is the authors' own: ``gamma (x - mean) / (std + 1e-6) + beta`` with the
  *unbiased* std;
- a policy is the encoder plus a linear head: ``tanh(W z + b)``, scaled to the action box
  (their environments' boxes are [-1, 1]: the scaling is ours, for any box); the RL head's
  initial weights and bias are multiplied by 0.1 (``Actor(args, init=True)``);
- critic: two branches Linear(obs + act, 400) -> LN -> leaky ReLU -> Linear(400, 300) -> LN
  -> leaky ReLU -> Linear(300, 1), the output layer's initial weights and bias x 0.1;
- PeVFA (``OFF_TYPE`` 1): two branches; each embeds the head's flat vector (weight
  row-major, then bias) *cut into act chunks of ls + 1 numbers* (``param.reshape([-1, ls +
  1])``: chunk k is not row k with its bias but the k-th run of ls + 1 numbers of that
  vector, as the code has it) by Linear(ls + 1, pr) -> leaky -> Linear(pr, pr) -> leaky ->
  Linear(pr, pr), averages the act chunks, and maps [state, action, embedding] through the
  critic's 400-300 shape with LN to one value.

One update (``TD3.train``'s loop body, iteration ``it`` of one call; the counter restarts
every call, so the first update of a call always has an actor step):

1. PeVFA: a policy is drawn from the population and the RL agent (``random.sample(range(k
   + 1), 1)``); ``y = r + gamma (1 - term) min(PeVFA_target(s', pi(s'), theta))`` with
   ``pi`` the drawn head on the *current* encoder; loss ``MSE(Q1, y) + MSE(Q2, y)`` at
   (s, a, theta); gradient norm clipped to 10; Adam.
2. Critic: TD3's target with the target head on the target encoder, smoothing noise
   N(0, 0.2) clipped to 0.5 (fractions of max_action), actions clipped to the box; loss
   ``MSE(Q1, y) + MSE(Q2, y)``; clip 10; Adam.
3. Every ``policy_delay``-th iteration (``it % 2 == 0``):
   - the RL head: ``-Q1(s, pi_rl(z(s))).mean()``, clip 10, Adam (the encoder is not
     stepped here);
   - the encoder: ``actor_alpha * that loss + EA_actor_alpha * sum_j -PeVFA.Q1(s,
     pi_j(z(s)), theta_j).mean()`` over ``K`` policies drawn from the population and the RL
     agent (``random.sample(range(k + 1), K)``; the PeVFA term only once the EA has
     evaluated at least once, ``evo_times > 0``), clip 10, Adam. The authors' code
     back-propagates the first term through a graph built *before* the head's Adam step
     (``backward(retain_graph=True)``, then ``total_loss.backward()``), and torch 1.1, which
     they ran, updated parameters through ``.data``, unseen by autograd: the saved head
     weight the backward multiplies by is the *stepped* one. So here the first term has the
     pre-step value and its gradient to the embedding goes through the stepped head
     weights (see :meth:`ERLRe2Learner._encoder_actor_term`). (A current torch refuses to
     run their code at that line; this is what it computed.)
   - polyak (tau 0.005) of the encoder, critic, RL head and PeVFA targets.

Gradients come from autograd (a plain reading, checked against a float64 reference in
``tests/unit/test_erl_re2_reference.py``); the hand-written kernels of ``TD3Learner`` are
for TERL's hot loop and are not reused here.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from terl_ray.core.nets import AuthorsLayerNorm, Encoder
from terl_ray.core.td3 import explore, resolve_device

if TYPE_CHECKING:
    from terl_ray.algorithms.config import ERLRe2Config


class _ValueNet(nn.Module):
    """One branch of the critic / PeVFA value net: Linear -> LN -> leaky, twice, Linear(1) x0.1."""

    def __init__(self, in_dim: int, sizes: Sequence[int], layer_norm: bool):
        super().__init__()
        dims = [in_dim, *sizes]
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims, dims[1:]))
        self.norms = nn.ModuleList(AuthorsLayerNorm(b) for b in sizes) if layer_norm else None
        self.out = nn.Linear(dims[-1], 1)
        with torch.no_grad():
            self.out.weight.mul_(0.1)
            self.out.bias.mul_(0.1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for k, lin in enumerate(self.hidden):
            x = lin(x)
            if self.norms is not None:
                x = self.norms[k](x)
            x = F.leaky_relu(x)
        return self.out(x)


class TwinCriticLN(nn.Module):
    """``Critic``: TD3's twin critic on [state, action], each 400-300 with LN and leaky ReLU."""

    def __init__(self, obs_dim: int, act_dim: int, sizes: Sequence[int], layer_norm: bool):
        super().__init__()
        self.q1_net = _ValueNet(obs_dim + act_dim, sizes, layer_norm)
        self.q2_net = _ValueNet(obs_dim + act_dim, sizes, layer_norm)

    def forward(self, s, a):
        x = torch.cat([s, a], -1)
        return self.q1_net(x), self.q2_net(x)

    def q1(self, s, a):
        return self.q1_net(torch.cat([s, a], -1))


class _PolicyEmbedding(nn.Module):
    """``policy_w_l1..3`` (or ``l4..6``): Linear(ls + 1, pr) -> leaky -> Linear -> leaky -> Linear."""

    def __init__(self, chunk: int, pr: int):
        super().__init__()
        self.l1, self.l2, self.l3 = nn.Linear(chunk, pr), nn.Linear(pr, pr), nn.Linear(pr, pr)

    def forward(self, chunks: torch.Tensor) -> torch.Tensor:
        return self.l3(F.leaky_relu(self.l2(F.leaky_relu(self.l1(chunks)))))


class PeVFA(nn.Module):
    """``Policy_Value_Network`` with ``OFF_TYPE`` 1: Q(s, a, theta) for a head theta, twice."""

    def __init__(self, obs_dim: int, act_dim: int, embed_dim: int, pr: int, sizes: Sequence[int], layer_norm: bool):
        super().__init__()
        self.act_dim, self.chunk, self.pr = act_dim, embed_dim + 1, pr
        self.emb1, self.emb2 = _PolicyEmbedding(self.chunk, pr), _PolicyEmbedding(self.chunk, pr)
        self.v1 = _ValueNet(obs_dim + act_dim + pr, sizes, layer_norm)
        self.v2 = _ValueNet(obs_dim + act_dim + pr, sizes, layer_norm)

    def embed(self, emb: _PolicyEmbedding, theta: torch.Tensor) -> torch.Tensor:
        """``param.reshape([-1, ls + 1])`` -> MLP -> reshape (-1, act, pr) -> mean over act.
        ``theta``: (P,) one head, or (B, P)."""
        t = theta.reshape(-1, theta.shape[-1])
        out = emb(t.reshape(-1, self.chunk)).reshape(t.shape[0], self.act_dim, self.pr)
        return out.mean(1)

    def _x(self, s, a, e):
        return torch.cat([s, a, e.expand(s.shape[0], -1)], -1)

    def forward(self, s, a, theta):
        return self.v1(self._x(s, a, self.embed(self.emb1, theta))), self.v2(self._x(s, a, self.embed(self.emb2, theta)))

    def q1(self, s, a, theta):
        return self.v1(self._x(s, a, self.embed(self.emb1, theta)))


def _polyak(target: nn.Module, source: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.mul_(1.0 - tau).add_(s, alpha=tau)


def _clip_step(opt: torch.optim.Optimizer, params: list[torch.Tensor], grads: Sequence[torch.Tensor], clip: float):
    for p, g in zip(params, grads):
        p.grad = g.detach().clone()
    nn.utils.clip_grad_norm_(params, clip)
    opt.step()


def _frozen(m: nn.Module) -> nn.Module:
    c = copy.deepcopy(m)
    for p in c.parameters():
        p.requires_grad_(False)
    return c


class ERLRe2Learner:
    """The RL agent of ERL-Re2 (module docstring), and a policy container for EA workers.

    A *policy* of this method is the encoder plus one head; as one flat vector (what
    :meth:`get_actor_flat` returns and the generation loop sends to a worker) it is the
    encoder's parameters then the head's. A *head* alone is ``W`` (act x ls, row-major)
    then ``b`` (act), the vector the GA and the PeVFA act on.

    Args:
        obs_dim, act_dim, act_low, act_high: the task's spaces.
        cfg: ``ERLRe2Config`` (the authors' networks and rates).
        device: torch device name (``td3.device``).
        seed: initial weights, noise generator and policy draws.
    """

    def __init__(self, obs_dim: int, act_dim: int, act_low: Sequence[float], act_high: Sequence[float],
                 cfg: "ERLRe2Config", device: str, seed: int):
        self.cfg = cfg
        self.device = resolve_device(device)
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.embed_dim = int(cfg.encoder_sizes[-1])
        low, high = np.asarray(act_low, np.float32), np.asarray(act_high, np.float32)
        self._np_bounds = (low, high, ((high - low) / 2).astype(np.float32))
        self._scale = torch.as_tensor((high - low) / 2, device=self.device)
        self._bias = torch.as_tensor((high + low) / 2, device=self.device)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            self.encoder = Encoder(obs_dim, cfg.encoder_sizes, cfg.layer_norm)
            self.head = nn.Linear(self.embed_dim, act_dim)
            with torch.no_grad():  # the RL agent's Actor(args, init=True)
                self.head.weight.mul_(0.1)
                self.head.bias.mul_(0.1)
            self.critic: TwinCriticLN | None = TwinCriticLN(obs_dim, act_dim, cfg.critic_sizes, cfg.layer_norm)
            self.pevfa: PeVFA | None = PeVFA(obs_dim, act_dim, self.embed_dim, cfg.pr, cfg.pevfa_sizes, cfg.layer_norm)
        for m in (self.encoder, self.head, self.critic, self.pevfa):
            m.to(self.device)
        self.encoder_target = _frozen(self.encoder)
        self.head_target = _frozen(self.head)
        self.critic_target = _frozen(self.critic)
        self.pevfa_target = _frozen(self.pevfa)
        lr = cfg.lr
        self.head_opt = torch.optim.Adam(self.head.parameters(), lr=lr)
        self.encoder_opt = torch.optim.Adam(self.encoder.parameters(), lr=lr)
        self.critic_opt: torch.optim.Adam | None = torch.optim.Adam(self.critic.parameters(), lr=lr)
        self.pevfa_opt: torch.optim.Adam | None = torch.optim.Adam(self.pevfa.parameters(), lr=lr)
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(int(seed) + 1)
        self.draws = np.random.default_rng(np.random.SeedSequence([int(seed), 0x52_45_32]))
        self.total_it = 0
        self.last_losses: dict[str, float] = {}

    # ----------------------------------------------------------------- sizes, vectors

    @property
    def head_size(self) -> int:
        return self.embed_dim * self.act_dim + self.act_dim

    @property
    def encoder_size(self) -> int:
        return sum(p.numel() for p in self.encoder.parameters())

    def actor_num_params(self) -> int:
        return self.encoder_size + self.head_size

    def get_head(self) -> np.ndarray:
        with torch.no_grad():
            return nn.utils.parameters_to_vector(self.head.parameters()).cpu().numpy().copy()

    def get_encoder(self) -> np.ndarray:
        with torch.no_grad():
            return nn.utils.parameters_to_vector(self.encoder.parameters()).cpu().numpy().copy()

    def get_actor_flat(self) -> np.ndarray:
        """The policy (encoder then head) as one float32 vector."""
        return np.concatenate([self.get_encoder(), self.get_head()]).astype(np.float32)

    def set_actor_flat(self, flat: np.ndarray) -> None:
        """Load a policy from :meth:`get_actor_flat` (targets left as they are)."""
        flat = np.asarray(flat, np.float32)
        if flat.shape != (self.actor_num_params(),):
            raise ValueError(f"policy vector has shape {flat.shape}, expected ({self.actor_num_params()},)")
        vec = torch.from_numpy(flat.copy()).to(self.device)
        with torch.no_grad():
            nn.utils.vector_to_parameters(vec[:self.encoder_size], self.encoder.parameters())
            nn.utils.vector_to_parameters(vec[self.encoder_size:], self.head.parameters())

    def set_head(self, head: np.ndarray) -> None:
        with torch.no_grad():
            nn.utils.vector_to_parameters(torch.as_tensor(np.asarray(head, np.float32), device=self.device),
                                          self.head.parameters())

    def _head_wb(self, theta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = self.embed_dim * self.act_dim
        return theta[:n].reshape(self.act_dim, self.embed_dim), theta[n:]

    def _scaled(self, normalised: torch.Tensor) -> torch.Tensor:
        return normalised * self._scale + self._bias

    # ----------------------------------------------------------------- acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, noise_std: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
        """The policy's action, optional Gaussian noise N(0, noise_std * max_action), clipped."""
        o = torch.as_tensor(np.asarray(obs, np.float32), device=self.device).unsqueeze(0)
        return explore(self._scaled(torch.tanh(self.head(self.encoder(o))))[0].cpu().numpy(), noise_std, rng,
                       self._np_bounds)

    @torch.no_grad()
    def pevfa_values(self, obs: np.ndarray, heads: np.ndarray) -> np.ndarray:
        """``min(Q1, Q2)`` of the PeVFA (not its target) at (s_i, pi_i(s_i), theta_i) for each
        row: the bootstrap of a short fitness rollout (``Agent.evaluate`` with
        ``use_n_step_return``), pi_i the head on the current encoder."""
        if self.pevfa is None:
            raise RuntimeError("this learner released its PeVFA")
        out = []
        for s, h in zip(np.asarray(obs, np.float32), np.asarray(heads, np.float32)):
            st = torch.as_tensor(s, device=self.device).unsqueeze(0)
            th = torch.as_tensor(h, device=self.device)
            w, b = self._head_wb(th)
            a = self._scaled(torch.tanh(F.linear(self.encoder(st), w, b)))
            q1, q2 = self.pevfa(st, a, th)
            out.append(float(torch.min(q1, q2)[0, 0]))
        return np.asarray(out, np.float64)

    # ----------------------------------------------------------------- learning

    def _tensor(self, v) -> torch.Tensor:
        return torch.tensor(np.asarray(v, np.float32), device=self.device)  # its own copy (Ray arrays are read-only)

    def draw(self, k: int, batch: int) -> tuple[torch.Tensor, int, list[int]]:
        """One update's randomness: the target smoothing noise (standard normal, (batch,
        act)), the PeVFA's policy index in [0, k] and the encoder's K distinct indices."""
        eps = torch.randn((batch, self.act_dim), generator=self.gen, device=self.device)
        pv = int(self.draws.integers(k + 1))
        enc = [int(i) for i in self.draws.choice(k + 1, size=min(self.cfg.K, k + 1), replace=False)]
        return eps, pv, enc

    def _theta(self, j: int, ea_heads: torch.Tensor) -> torch.Tensor:
        """Head j of ``all_actors``: the EA heads 0..k-1, then the RL head (its current weights)."""
        if j == ea_heads.shape[0]:
            return nn.utils.parameters_to_vector(self.head.parameters()).detach()
        return ea_heads[j]

    def _encoder_actor_term(self, z: torch.Tensor, s: torch.Tensor, w_old: torch.Tensor, b_old: torch.Tensor):
        """``-Q1(s, pi_rl(z)).mean()`` at the pre-step head (its value), with its gradient to
        z through the stepped head weights: what ``total_loss.backward()`` computes in the
        authors' code (module docstring, step 3)."""
        w_new = self.head.weight.detach()
        pre = F.linear(z, w_new) + F.linear(z.detach(), w_old - w_new) + b_old
        return -self.critic.q1(s, self._scaled(torch.tanh(pre))).mean()

    def update(self, batch: dict[str, torch.Tensor], it: int, eps: torch.Tensor, pv: int, enc_idx: Sequence[int],
               ea_heads: torch.Tensor, evo_active: bool) -> dict[str, float]:
        """One iteration of ``TD3.train`` (module docstring) on one batch with the given
        draws. ``batch``: obs, act, rew, next_obs, term as (B, .) tensors. Returns the losses."""
        c = self.cfg
        s, a, r, s2 = batch["obs"], batch["act"], batch["rew"], batch["next_obs"]
        nd = (1.0 - batch["term"]) * c.discount
        out: dict[str, float] = {}
        # 1. PeVFA on one policy of the population or the RL agent.
        th = self._theta(pv, ea_heads)
        w, b = self._head_wb(th)
        with torch.no_grad():
            a2 = self._scaled(torch.tanh(F.linear(self.encoder(s2), w, b)))
            y = r + nd * torch.min(*self.pevfa_target(s2, a2, th))
        q1, q2 = self.pevfa(s, a, th)
        pv_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        params = list(self.pevfa.parameters())
        _clip_step(self.pevfa_opt, params, torch.autograd.grad(pv_loss, params), c.grad_clip)
        out["pevfa_loss"] = float(pv_loss.detach())
        # 2. TD3 critic.
        with torch.no_grad():
            noise = (eps * c.policy_noise).clamp(-c.noise_clip, c.noise_clip)
            na = (torch.tanh(self.head_target(self.encoder_target(s2))) + noise).clamp(-1.0, 1.0)
            y = r + nd * torch.min(*self.critic_target(s2, self._scaled(na)))
        q1, q2 = self.critic(s, a)
        c_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        params = list(self.critic.parameters())
        _clip_step(self.critic_opt, params, torch.autograd.grad(c_loss, params), c.grad_clip)
        out["critic_loss"] = float(c_loss.detach())
        if it % c.policy_delay:
            return out
        # 3. RL head, then the encoder, then the targets.
        z = self.encoder(s)
        w_old, b_old = self.head.weight.detach().clone(), self.head.bias.detach().clone()
        actor_loss = -self.critic.q1(s, self._scaled(torch.tanh(self.head(z)))).mean()
        params = list(self.head.parameters())
        _clip_step(self.head_opt, params, torch.autograd.grad(actor_loss, params, retain_graph=True), c.grad_clip)
        total = c.actor_alpha * self._encoder_actor_term(z, s, w_old, b_old)
        if evo_active:
            ea = 0.0
            for j in enc_idx:
                th = self._theta(j, ea_heads)
                w, b = self._head_wb(th)
                ea = ea - self.pevfa.q1(s, self._scaled(torch.tanh(F.linear(z, w, b))), th).mean()
            total = total + c.ea_actor_alpha * ea
        params = list(self.encoder.parameters())
        _clip_step(self.encoder_opt, params, torch.autograd.grad(total, params), c.grad_clip)
        for tgt, src in ((self.encoder_target, self.encoder), (self.critic_target, self.critic),
                         (self.head_target, self.head), (self.pevfa_target, self.pevfa)):
            _polyak(tgt, src, c.tau)
        out["actor_loss"] = float(actor_loss.detach())
        out["encoder_loss"] = float(total.detach())
        return out

    def updates(self, batches: dict[str, np.ndarray], it0: int, ea_heads: np.ndarray, evo_active: bool) -> int:
        """``len`` of the chunk updates (arrays (k, B, .)), the first numbered ``it0`` within
        this call of ``TD3.train``. ``ea_heads``: (k, head_size), fixed during the call."""
        if self.critic is None:
            raise RuntimeError("this learner released its critic and PeVFA (an EA worker)")
        tb = {k: self._tensor(v) for k, v in batches.items()}
        heads = self._tensor(ea_heads)
        n = tb["rew"].shape[0]
        sums: dict[str, list[float]] = {}
        for j in range(n):
            eps, pv, enc = self.draw(heads.shape[0], tb["rew"].shape[1])
            losses = self.update({k: v[j] for k, v in tb.items()}, it0 + j, eps, pv, enc, heads, evo_active)
            self.total_it += 1
            for key, v in losses.items():
                sums.setdefault(key, []).append(v)
        self.last_losses = {k: float(np.mean(v)) for k, v in sums.items()}
        return n

    # ----------------------------------------------------------------- roles, checkpoints

    def release_critic(self) -> None:
        """An EA worker keeps only a policy (encoder + head) to act with."""
        self.critic = self.critic_target = self.critic_opt = None
        self.pevfa = self.pevfa_target = self.pevfa_opt = None

    def state_dict(self) -> dict:
        s = {"encoder": self.encoder.state_dict(), "head": self.head.state_dict(),
             "encoder_target": self.encoder_target.state_dict(), "head_target": self.head_target.state_dict(),
             "head_opt": self.head_opt.state_dict(), "encoder_opt": self.encoder_opt.state_dict(),
             "gen": self.gen.get_state(), "draws": self.draws.bit_generator.state, "total_it": self.total_it,
             "has_critic": self.critic is not None}
        if self.critic is not None:
            s.update(critic=self.critic.state_dict(), critic_target=self.critic_target.state_dict(),
                     critic_opt=self.critic_opt.state_dict(), pevfa=self.pevfa.state_dict(),
                     pevfa_target=self.pevfa_target.state_dict(), pevfa_opt=self.pevfa_opt.state_dict())
        return s

    def load_state_dict(self, s: dict) -> None:
        for name in ("encoder", "head", "encoder_target", "head_target"):
            getattr(self, name).load_state_dict(s[name])
        self.head_opt.load_state_dict(copy.deepcopy(s["head_opt"]))
        self.encoder_opt.load_state_dict(copy.deepcopy(s["encoder_opt"]))
        self.gen.set_state(s["gen"].cpu())
        self.draws.bit_generator.state = s["draws"]
        self.total_it = int(s["total_it"])
        if s["has_critic"]:
            if self.critic is None:
                raise RuntimeError("cannot load a critic into a learner that released it")
            for name in ("critic", "critic_target", "pevfa", "pevfa_target"):
                getattr(self, name).load_state_dict(s[name])
            self.critic_opt.load_state_dict(copy.deepcopy(s["critic_opt"]))
            self.pevfa_opt.load_state_dict(copy.deepcopy(s["pevfa_opt"]))
        else:
            self.release_critic()


__all__ = ["AuthorsLayerNorm", "ERLRe2Learner", "Encoder", "PeVFA", "TwinCriticLN"]
