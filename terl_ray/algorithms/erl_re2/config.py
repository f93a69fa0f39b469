"""ERL-Re2's config section (``erl_re2``): the authors' settings, their resolution and
the check."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

from terl_ray.core.config import fail, task_name

if TYPE_CHECKING:  # pragma: no cover
    from terl_ray.algorithms.config import RunConfig


@dataclass(frozen=True)
class ERLRe2Config:
    """ERL-Re2 (Hao et al., ICLR 2023) (algo 'erl-re2'; ignored otherwise).

    Defaults are the authors' (``yeshenpy/ERL-Re2``) as its ``run.sh`` runs it (``-OFF_TYPE=1
    -pr=64 -pop_size=5 -prob_reset_and_sup=0.05 -time_steps=200 -theta=0.5 -frac=0.7
    -gamma=0.99 -TD3_noise=0.2 -EA -RL -K=1 -actor_alpha=1.0 -EA_actor_alpha=1.0 -tau=0.005``);
    ``parameters.py`` for the rest (elite fraction, evaluations, probabilities, batch 128,
    the embedding width ``ls`` = 300, the per-task synchronisation, ``init_steps`` 10,000 =
    our ``td3.learning_starts`` default); ``core/ddpg.py`` for the networks, the learning
    rates (1e-3 everywhere), the gradient clipping (10) and TD3's constants;
    ``core/mod_neuro_evo.py`` for the head mutation's constants; ``core/agent.py`` for the
    RL agent's exploration noise and the 5,000-transition training threshold. The learner
    is :class:`terl_ray.algorithms.erl_re2.learner.ERLRe2Learner`, not TERL's TD3 (``td3.*`` other
    than ``learning_starts``, ``buffer_capacity``, ``sample_chunk``, ``device`` and
    ``torch_threads`` does not apply).
    """

    pop_size: int = 5
    """EA heads k (run.sh -pop_size=5); the RL agent is one more individual."""
    elite_fraction: float = 0.2
    """Fraction of k kept as elites, int(fraction * k) >= 1 (parameters.py: 0.2)."""
    num_evals: int = 1
    """Episodes per full-episode fitness evaluation (parameters.py num_evals = 1)."""
    synch_period: int | None = None
    """The RL head replaces the worst member every this many generations (parameters.py:
    HalfCheetah, Hopper, Ant, Walker2d, Humanoid 1; else 10). None = the task's value."""
    theta: float = 0.5
    """Probability that a generation's fitness is full episodes; otherwise a short rollout
    of time_steps steps plus the PeVFA's estimate of the rest (run.sh -theta=0.5)."""
    time_steps: int = 200
    """H, the steps of a short fitness rollout (run.sh -time_steps=200)."""
    tournament_size: int = 3
    """Entrants per selection tournament (mod_neuro_evo.py SSNE.epoch: 3)."""
    crossover_prob: float = 0.0
    """Probability of crossing selected members (parameters.py 0.0; only 0.0 is offered:
    their code would distil there, which their heads cannot run)."""
    mutation_prob: float = 0.9
    """Probability that a head other than the new elites is mutated (parameters.py 0.9)."""
    mut_strength: float = 0.1
    """Std of a normal mutation relative to the weight (mutate_inplace: mut_strength = 0.1)."""
    super_mut_strength: float = 10.0
    """Std of a super mutation relative to the weight (mutate_inplace: 10)."""
    prob_reset_and_sup: float = 0.05
    """Probability of a super mutation of a row, and again of a reset (run.sh 0.05)."""
    frac: float = 0.7
    """Fraction of a mutated row's weights that change (run.sh -frac=0.7)."""
    weight_clamp: float = 1_000_000.0
    """Mutated rows are clipped to [-clamp, clamp] (mutate_inplace: 1000000)."""
    K: int = 1
    """Policies whose PeVFA value trains the encoder at each actor step (run.sh -K=1)."""
    actor_alpha: float = 1.0
    """Weight of the RL actor's loss in the encoder's loss (run.sh -actor_alpha=1.0)."""
    ea_actor_alpha: float = 1.0
    """Weight of the PeVFA term in the encoder's loss (run.sh -EA_actor_alpha=1.0)."""
    pr: int = 64
    """Width of the PeVFA's policy embedding (run.sh -pr=64)."""
    encoder_sizes: tuple[int, ...] = (400, 300)
    """Widths of the shared state encoder; the last is the embedding width ls (ddpg.py
    shared_state_embedding: 400, args.ls = 300)."""
    critic_sizes: tuple[int, ...] = (400, 300)
    """Hidden widths of each of TD3's twin critics (ddpg.py Critic: 400, 300)."""
    pevfa_sizes: tuple[int, ...] = (400, 300)
    """Hidden widths of each PeVFA value branch (ddpg.py Policy_Value_Network: 400, 300)."""
    layer_norm: bool = True
    """The authors' LayerNorm after every hidden layer of encoder, critic and PeVFA (use_ln)."""
    lr: float = 1e-3
    """Adam rate of the RL head, encoder, critic and PeVFA (ddpg.py TD3: 1e-3 each)."""
    batch_size: int = 128
    """Transitions per update (parameters.py batch_size = 128)."""
    discount: float = 0.99
    """gamma of the TD targets and of the short rollouts' returns (run.sh -gamma=0.99)."""
    tau: float = 0.005
    """Polyak rate of every target network (run.sh -tau=0.005)."""
    policy_noise: float = 0.2
    """Std of the target smoothing noise, fraction of max_action (run.sh -TD3_noise=0.2)."""
    noise_clip: float = 0.5
    """Clip of the target smoothing noise, fraction of max_action (TD3.train noise_clip=0.5)."""
    policy_delay: int = 2
    """Head and encoder steps on every policy_delay-th update of a call (TD3.train policy_freq=2)."""
    grad_clip: float = 10.0
    """Gradient norm clip of every network's step (clip_grad_norm_(..., 10))."""
    train_min_buffer: int = 5000
    """Training needs this many transitions in the buffer (agent.py train_ddpg: >= 5000)."""
    rl_sigma: float = 0.1
    """Gaussian exploration noise of the RL agent, fraction of max_action (agent.py:
    N(0, 0.1) on actions in [-1, 1])."""


#: parameters.py: tasks whose RL head is injected every generation; others every 10.
ERL_RE2_SYNCH_EVERY_GENERATION = ("HalfCheetah", "Hopper", "Ant", "Walker2d", "Humanoid")


def erl_re2_settings(cfg: "RunConfig") -> dict[str, Any]:
    """Every ERL-Re2 setting of a run, the per-task one resolved; ``init_steps`` is
    ``td3.learning_starts`` (parameters.py init_steps = 10000, our default)."""
    e = cfg.erl_re2
    out = {f.name: getattr(e, f.name) for f in fields(e)}
    if out["synch_period"] is None:
        out["synch_period"] = 1 if task_name(cfg.env) in ERL_RE2_SYNCH_EVERY_GENERATION else 10
    out["init_steps"] = int(cfg.td3.learning_starts)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def validate_erl_re2(e: ERLRe2Config) -> None:
    if e.pop_size < 2:
        fail("erl_re2.pop_size", e.pop_size, "use at least 2 EA heads (authors' run.sh: 5)")
    if not (0.0 < e.elite_fraction < 1.0 and int(e.elite_fraction * e.pop_size) < e.pop_size):
        fail("erl_re2.elite_fraction", e.elite_fraction, "use a fraction in (0, 1) that leaves a non-elite member")
    for name in ("num_evals", "time_steps", "tournament_size", "K", "pr", "batch_size", "policy_delay"):
        if getattr(e, name) < 1:
            fail(f"erl_re2.{name}", getattr(e, name), "use a positive integer")
    if e.K > e.pop_size + 1:
        fail("erl_re2.K", e.K, "use at most pop_size + 1 policies (the population and the RL agent)")
    if e.synch_period is not None and e.synch_period < 1:
        fail("erl_re2.synch_period", e.synch_period, "use a positive integer, or null for the task's value")
    for name in ("theta", "mutation_prob", "prob_reset_and_sup", "frac"):
        if not 0.0 <= getattr(e, name) <= 1.0:
            fail(f"erl_re2.{name}", getattr(e, name), "use a probability / fraction in [0, 1]")
    if 2 * e.prob_reset_and_sup > 1.0:
        fail("erl_re2.prob_reset_and_sup", e.prob_reset_and_sup, "use at most 0.5 (super mutation + reset)")
    if e.crossover_prob != 0.0:
        fail("erl_re2.crossover_prob", e.crossover_prob, "only 0.0 (the authors' value) is offered")
    for name in ("encoder_sizes", "critic_sizes", "pevfa_sizes"):
        v = getattr(e, name)
        if not v or any(int(h) < 1 for h in v):
            fail(f"erl_re2.{name}", v, "give positive layer widths, e.g. [400, 300]")
    for name in ("lr", "tau", "grad_clip"):
        if not getattr(e, name) > 0:
            fail(f"erl_re2.{name}", getattr(e, name), "use a positive number")
    if not 0.0 <= e.discount <= 1.0:
        fail("erl_re2.discount", e.discount, "use a value in [0, 1], e.g. 0.99")
    for name in ("mut_strength", "super_mut_strength", "policy_noise", "noise_clip", "actor_alpha", "ea_actor_alpha",
                 "rl_sigma", "train_min_buffer"):
        if getattr(e, name) < 0:
            fail(f"erl_re2.{name}", getattr(e, name), "use a non-negative number")
    if not isinstance(e.layer_norm, bool):
        fail("erl_re2.layer_norm", e.layer_norm, "use true or false")



__all__ = ["ERLRe2Config", "ERL_RE2_SYNCH_EVERY_GENERATION", "erl_re2_settings", "validate_erl_re2"]
