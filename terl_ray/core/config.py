"""Configuration: one frozen dataclass per concern, validated before any work starts.

The CLI, the Tune YAML files and the checkpoints all read and write these classes.
Defaults are the ones fixed by ``TERL-SPEC.md`` (TD3 defaults from Fujimoto et al. 2018).
Every field carries a docstring underneath it; :func:`field_help` reads them for the CLI.
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import inspect
import math
import textwrap
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration value is invalid. The message names the field and the fix."""


@dataclass(frozen=True)
class TD3Config:
    """TD3 learner settings (Fujimoto et al. 2018, sfujim/TD3 defaults)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of actor and critics (ReLU MLPs)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the twin critics."""
    batch_size: int = 256
    """Transitions per gradient update."""
    discount: float = 0.99
    """Discount factor gamma of the TD target."""
    tau: float = 0.005
    """Polyak rate of the target networks."""
    policy_noise: float = 0.2
    """Std of target policy smoothing noise, as a fraction of max_action."""
    noise_clip: float = 0.5
    """Clip of target policy smoothing noise, as a fraction of max_action."""
    policy_delay: int = 2
    """Actor and target updates happen every policy_delay-th critic update."""
    buffer_capacity: int = 1_000_000
    """Capacity of the shared replay buffer, in transitions."""
    learning_starts: int = 10_000
    """Gradient updates start once the buffer holds this many transitions."""
    random_steps: int = 0
    """Total environment steps at the start taken with uniform random actions."""
    sample_chunk: int = 1_000
    """Most updates whose batches are fetched from the buffer in one call."""
    device: str = "cpu"
    """Torch device of the learners: 'cpu', 'cuda', 'cuda:1', or 'auto'."""
    torch_threads: int = 1
    """Torch intra-op threads per learner process (1 is fastest for 256-wide nets)."""
    precision: str = "float32"
    """Matrix products of the TD3 update: 'float32' (exact TD3; the default), 'bf16'
    (bfloat16 operands with float32 master weights, gradients, Adam state and critic output
    layer, so Q and the TD error are float32; needs a CPU with AMX, refused elsewhere, or a
    GPU), or 'auto' (bf16 on a CPU with AMX, float32 on any other CPU and on CUDA), resolved
    where the learner runs. Acting is float32 in all three. Not the default: bf16's learning
    parity with float32 at the study budget is not measured yet (docs/performance.md)."""
    cuda_graphs: bool = False
    """CUDA only (td3.device 'cuda', 'cuda:N', or 'auto' on a GPU machine): run each update as
    one CUDA-graph replay (captured once per batch size and step kind, Adam and targets
    inside) instead of launching its kernels one by one; the same maths as eager."""


@dataclass(frozen=True)
class PSOConfig:
    """Particle swarm update on flattened actor weights (paper: w = 0, c1 = c2 = 1)."""

    w: float = 0.0
    """Inertia weight applied to the previous velocity."""
    c1: float = 1.0
    """Cognitive coefficient (pBest is the particle itself, so this term is zero)."""
    c2: float = 1.0
    """Social coefficient: pull toward gBest, the best individual's actor."""
    interval_stage1: int = 10_000
    """Environment steps between PSO updates in the exploration stage."""
    interval_stage2: int = 1_000
    """Environment steps between PSO updates in the exploitation stage."""


@dataclass(frozen=True)
class TERLConfig:
    """Population and two-stage controller settings (Algorithm 1)."""

    pop_size: int = 5
    """Number of individuals n, each a full TD3 agent."""
    ratio: float = 0.25
    """Exploration ratio: stage 1 while t < ratio * total_steps. 1.0 = exploration only."""
    sigma: float = 0.1
    """Std of Gaussian exploration noise during evaluations, as a fraction of max_action."""
    test_every: int = 5_000
    """Total environment steps between tests of the best individual."""
    test_episodes: int = 5
    """Noise-free episodes per test; their mean is the reported return."""
    copy_rule: str = "population_best"
    """When a stage-2 episode of an individual i != b copies i's actor into b:
    'population_best' (Algorithm 1 line 17: i's new best beats max(B) = B[b]) or
    'own_best' (the exploitation-stage prose: the episode beats i's own previous best
    B[i]; then B[b] = max(B[b], B[i])). docs/algorithm.md has both readings."""


@dataclass(frozen=True)
class ResourceConfig:
    """Ray resources of the population service."""

    cpus_per_individual: float | None = None
    """CPUs reserved per individual actor; None = cluster CPUs / pop_size, capped at 1."""
    gpus_per_individual: float = 0.0
    """GPUs per individual actor (fractional allowed); > 0 also needs td3.device != 'cpu'."""
    cpus_buffer: float = 0.0
    """CPUs reserved for the shared replay-buffer actor."""
    placement: str = "SPREAD"
    """Placement strategy of individuals over nodes: 'SPREAD' or 'PACK'."""
    stage2_threads: int | None = None
    """Torch threads of b in stage 2, where b is the only individual that trains (the
    others only run episodes). None = auto: under Ray, the CPUs the population's
    individuals hold on b's node, rounded, within [td3.torch_threads, 4]; in-process,
    td3.torch_threads. (At 256-wide layers 2 threads make an update ~1.5x faster.)"""


@dataclass(frozen=True)
class RLlibConfig:
    """Settings of the RLlib baselines (algo 'ppo' or 'sac'; ignored by terl and td3).

    Hyperparameters left at None take the values of RLlib's tuned MuJoCo examples
    (``rllib/examples/algorithms/ppo/mujoco_ppo.py`` and ``.../sac/mujoco_sac.py``),
    listed in ``terl_ray/baselines/rllib.py``.
    """

    num_env_runners: int = 0
    """Remote EnvRunner actors that sample; 0 = sample on the trial's own (local) EnvRunner."""
    num_envs_per_env_runner: int = 1
    """Environments stepped together (vectorised) by each EnvRunner."""
    cpus_per_env_runner: float = 1.0
    """CPUs reserved per remote EnvRunner."""
    num_learners: int = 0
    """Remote Learner actors; 0 = the gradient updates run in the trial's own process."""
    cpus_per_learner: float = 1.0
    """CPUs per Learner (a remote one, or the local one counted in the trial's own bundle)."""
    gpus_per_learner: float = 0.0
    """GPUs per Learner (fractional allowed); with num_learners = 0 the trial's process gets them."""
    cpus_main: float = 1.0
    """CPUs of the trial's own process (driver, local EnvRunner, test episodes)."""
    torch_threads: int = 1
    """Torch intra-op threads of the trial's own process (like td3.torch_threads)."""
    train_batch_size: int | None = None
    """PPO: environment steps sampled per training iteration (tuned 2048). None = tuned."""
    minibatch_size: int | None = None
    """Transitions per gradient step: PPO's SGD minibatch (tuned 512, at most
    train_batch_size), SAC's train batch (tuned 256). None = the tuned value."""
    num_epochs: int | None = None
    """PPO: passes over each training batch (tuned 10). None = the tuned value."""
    lr: float | None = None
    """PPO: Adam learning rate (tuned 3e-4). SAC keeps its tuned actor/critic/alpha rates."""
    learning_starts: int | None = None
    """SAC: environment steps sampled before updates start. None = td3.learning_starts, the
    same warm-up as the TD3 baseline (the default 10,000 is also RLlib's tuned value)."""
    updates_per_step: float | None = 1.0
    """SAC: gradient updates per sampled environment step; 1.0 = TD3's ratio (one episode
    fragment, then as many updates as it took steps). None = RLlib's "natural" ratio (one
    update per sampled fragment, i.e. 1 per train_batch_size steps on one env)."""
    replay_capacity: int | None = None
    """SAC: replay capacity in transitions (tuned 100,000). None = the tuned value."""
    replay: str = "uniform"
    """SAC: 'uniform' (RLlib's ``EpisodeReplayBuffer``, the default) or 'prioritized'
    (``PrioritizedEpisodeReplayBuffer`` with alpha 0.6, beta 0.4: the tuned example's).
    Uniform by default, for speed and for the comparison: on Hopper-v5 it made RLlib SAC's
    one-update-per-step phase ~9% faster (7.20 vs 6.59 steps/s; no difference on
    Pendulum-v1; docs/baselines.md), and TD3 (ours) and SAC as published replay uniformly,
    so the baselines differ in one thing less. 'prioritized' gives the tuned example's."""
    hidden_sizes: tuple[int, ...] | None = None
    """Hidden layer widths of policy and value/Q networks (tuned [256, 256]; PPO's extra head
    layer takes the last width). None = the tuned value."""


@dataclass(frozen=True)
class ERLConfig:
    """ERL (Khadka & Tumer, NeurIPS 2018), TD3 variant (algo 'erl'; ignored otherwise).

    Defaults are the authors' (``ShawK91/Evolutionary-Reinforcement-Learning`` at commit
    ``6019399f``): ``run_erl.py`` class ``Parameters`` for the population, the per-task
    values and the probabilities; ``core/mod_neuro_evo.py`` ``SSNE.mutate_inplace`` for the
    mutation constants (hard-coded there) and ``SSNE.epoch`` for the tournament size. A
    field left at None takes the per-task value of :data:`ERL_TASK_DEFAULTS` (the authors'
    ``if env_tag == ...`` table; every other task takes their ``else`` branch).
    """

    pop_size: int = 10
    """EA actors k (run_erl.py: pop_size = 10); the RL agent is one more individual."""
    elite_fraction: float | None = None
    """Fraction of k kept as elites, int(fraction * k) >= 1 (run_erl.py: Hopper, Ant 0.3;
    Reacher, Walker2d 0.2; else 0.1). None = the task's value."""
    num_evals: int | None = None
    """Noise-free episodes per fitness evaluation, their mean is the fitness (run_erl.py:
    Hopper, Reacher 5; Walker2d 3; else 1). None = the task's value."""
    synch_period: int | None = None
    """The RL actor replaces the worst EA actor (once it trains) when the episode count is a
    multiple of this (run_erl.py synch_period: Hopper, Ant 1; else 10). The count grows by
    k * num_evals + 1 a generation, so the injection comes every synch_period /
    gcd(synch_period, k * num_evals + 1) generations (erl_injection_period; 10 for the
    authors' k = 10 and any num_evals of their table, 1 on Hopper and Ant); the run's
    ``algorithm`` record logs it. None = the task's value."""
    tournament_size: int = 3
    """Entrants per selection tournament (mod_neuro_evo.py SSNE.epoch: tournament_size=3)."""
    crossover_prob: float = 0.0
    """Probability of crossing each pair of selected members (run_erl.py: 0.0; the
    unselected slots are always filled by crossover)."""
    mutation_prob: float = 0.9
    """Probability that a non-elite member is mutated (run_erl.py: 0.9)."""
    mut_strength: float = 0.05
    """Std of a normal mutation, relative to the weight (mutate_inplace: mut_strength)."""
    mut_fraction: float = 0.1
    """Mutations per weight matrix: uniform in [0, ceil(fraction * size)) (num_mutation_frac)."""
    super_mut_strength: float = 10.0
    """Std of a super mutation, relative to the weight (super_mut_strength)."""
    super_mut_prob: float = 0.05
    """Probability that a mutation is a super mutation (super_mut_prob)."""
    reset_prob: float = 0.05
    """Probability that a mutation resets the weight to N(0, 1) (reset_prob - super_mut_prob)."""
    weight_clamp: float = 1_000_000.0
    """Mutated weights are clipped to [-clamp, clamp] (regularize_weight(w, 1000000))."""
    rl_sigma: float = 0.1
    """Gaussian exploration noise of the RL agent's episode, fraction of max_action (TD3's;
    the authors' DDPG used OU noise, theta 0.15, sigma 0.2, scale 0.3)."""
    actor: str = "td3"
    """Architecture of every actor (EA members and the RL agent's): 'td3' (TD3's actor,
    td3.hidden_sizes ReLU, today's default) or 'authors' (the authors' ddpg.py Actor:
    128-128 tanh with their LayerNorm, the one their operators were tuned on). The critic
    and the rest of the learner are TD3's either way."""


#: run_erl.py ``Parameters``: the values that depend on the task (by gymnasium id without
#: its version). Tasks not listed (the authors' ``else`` branches) take ``ERL_OTHER_TASKS``.
ERL_TASK_DEFAULTS: dict[str, dict[str, Any]] = {
    "Hopper": {"elite_fraction": 0.3, "num_evals": 5, "synch_period": 1},
    "Ant": {"elite_fraction": 0.3, "num_evals": 1, "synch_period": 1},
    "Reacher": {"elite_fraction": 0.2, "num_evals": 5, "synch_period": 10},
    "Walker2d": {"elite_fraction": 0.2, "num_evals": 3, "synch_period": 10},
}
ERL_OTHER_TASKS: dict[str, Any] = {"elite_fraction": 0.1, "num_evals": 1, "synch_period": 10}


def task_name(env: str) -> str:
    """'Hopper-v5' -> 'Hopper' (the key of the per-task tables)."""
    return env.split("-v")[0] if "-v" in env else env


def erl_settings(cfg: "RunConfig") -> dict[str, Any]:
    """Every ERL setting of a run, the per-task ones resolved (what the run uses)."""
    e = cfg.erl
    task = ERL_TASK_DEFAULTS.get(task_name(cfg.env), ERL_OTHER_TASKS)
    out = {f.name: getattr(e, f.name) for f in fields(e)}
    for k, v in task.items():
        if out[k] is None:
            out[k] = v
    return out


def erl_injection_period(pop_size: int, num_evals: int, synch_period: int) -> int:
    """Generations between two injections of ERL's RL actor: ``run_erl.py`` injects when
    ``num_games % synch_period == 0``, and ``num_games`` grows by ``k * num_evals + 1`` a
    generation (every EA episode and the RL agent's), so after generation g (from 1) it is
    ``g * m`` with ``m = k * num_evals + 1``, a multiple of ``synch_period`` exactly when g is
    a multiple of ``synch_period / gcd(synch_period, m)``. (Only once the RL agent trains.)"""
    m = int(pop_size) * int(num_evals) + 1
    return int(synch_period) // math.gcd(int(synch_period), m)


@dataclass(frozen=True)
class CEMRLConfig:
    """CEM-RL (Pourchot & Sigaud, ICLR 2019) with TD3 (algo 'cemrl'; ignored otherwise).

    Defaults are the authors' (``apourchot/CEM-RL``): ``es_grad.py``'s argument parser
    (the paper's runs: ``python es_grad.py --env ENV --use_td3``, README) and ``ES.py``
    class ``sepCEM`` (``tau = 0.95`` is hard-coded there). The code has no per-task table.
    """

    pop_size: int = 10
    """Members sampled per generation (es_grad.py --pop_size 10)."""
    n_grad: int | None = None
    """Members trained by TD3 gradient steps each generation, the first n_grad samples
    (es_grad.py --n_grad 5). None = pop_size // 2 (5 at the default size)."""
    parents: int | None = None
    """Elites the distribution is refit on (es_grad.py passes parents = pop_size // 2).
    None = pop_size // 2."""
    sigma_init: float = 1e-3
    """Initial variance of every weight, cov = sigma_init (es_grad.py --sigma_init 1e-3;
    sepCEM uses it as the variance, not the std)."""
    damp: float = 1e-3
    """Initial noise added to the refit variance (es_grad.py --damp 1e-3)."""
    damp_limit: float = 1e-5
    """Limit the noise decays to (es_grad.py --damp_limit 1e-5)."""
    damp_tau: float = 0.95
    """Decay of the noise per generation: damp = tau damp + (1 - tau) damp_limit (sepCEM.tau)."""
    elitism: bool = False
    """The last sample is replaced by the previous generation's best member (es_grad.py
    --elitism, off by default)."""
    antithetic: bool | None = None
    """Antithetic sampling (pairs mu +- eps). None = on for an even pop_size, as es_grad.py
    passes antithetic = not pop_size % 2."""
    n_episodes: int = 1
    """Noise-free episodes per fitness evaluation (es_grad.py --n_episodes 1)."""


def cemrl_settings(cfg: "RunConfig") -> dict[str, Any]:
    """Every CEM-RL setting of a run, the None defaults resolved."""
    c = cfg.cemrl
    out = {f.name: getattr(c, f.name) for f in fields(c)}
    half = c.pop_size // 2
    out["n_grad"] = half if c.n_grad is None else c.n_grad
    out["parents"] = half if c.parents is None else c.parents
    out["antithetic"] = (c.pop_size % 2 == 0) if c.antithetic is None else c.antithetic
    return out


@dataclass(frozen=True)
class PDERLConfig:
    """PDERL (Bodnar, Day & Lio, AAAI 2020), TD3 variant (algo 'pderl'; ignored otherwise).

    Defaults are the authors' (``crisbodnar/pderl``): ``parameters.py`` class ``Parameters``
    for the population, the per-task values (:data:`PDERL_TASK_DEFAULTS`, its ``if
    cla.env == ...`` branches; every other task takes the ``else`` values), the
    probabilities, ``mutation_batch_size`` and the genetic memory ``individual_bs``;
    ``run_pderl.py``'s ``-mut_mag`` default for the mutation magnitude (the README runs
    ``-distil -proximal_mut``); ``core/mod_neuro_evo.py`` ``SSNE`` for the tournament size,
    the distillation's 12 epochs and batch of 128 and the sensitivity floor 0.01;
    ``core/ddpg.py`` ``GeneticAgent`` for the distillation's Adam rate.
    """

    pop_size: int = 10
    """EA actors k (parameters.py: pop_size = 10); the RL agent is one more individual."""
    elite_fraction: float | None = None
    """Fraction of k kept as elites, int(fraction * k) >= 1 (parameters.py: Reacher, Walker2d,
    Ant, Hopper 0.2; else 0.1). None = the task's value."""
    num_evals: int | None = None
    """Noise-free episodes per fitness evaluation (parameters.py: Hopper, Reacher 3;
    Walker2d 5; else 1). None = the task's value."""
    synch_period: int | None = None
    """The RL actor (with its genetic memory) replaces the worst member every this many
    generations (parameters.py rl_to_ea_synch_period: Hopper, Ant, Walker2d 1; else 10).
    None = the task's value."""
    tournament_size: int = 3
    """Entrants per selection tournament (mod_neuro_evo.py SSNE.epoch: tournament_size=3)."""
    crossover_prob: float = 0.0
    """Probability of distilling a selected member with another selected one (parameters.py:
    0.0). Only 0.0 is offered; the unselected slots always receive distillation children."""
    mutation_prob: float = 0.9
    """Probability that a member other than the new elites is proximally mutated (0.9)."""
    mutation_mag: float = 0.05
    """Std of the proximal mutation's Gaussian noise before its scaling (run_pderl.py
    -mut_mag, default 0.05)."""
    mutation_batch_size: int = 256
    """Recent states of the member on which the sensitivities are measured (parameters.py
    mutation_batch_size = 256)."""
    sensitivity_floor: float = 0.01
    """Sensitivities below this (but not 0, which counts as 1) count as this
    (mod_neuro_evo.py proximal_mutate: scaling[scaling < 0.01] = 0.01)."""
    genetic_memory: int = 8000
    """Transitions each member (and the RL agent) remembers, the latest ones (parameters.py
    individual_bs = 8000); a distillation child gets half of each parent's."""
    distil_epochs: int = 12
    """Passes over the child's memory in a distillation (distilation_crossover: 12)."""
    distil_batch_size: int = 128
    """States per imitation step, at most the memory's size (distilation_crossover: min(128, len))."""
    distil_lr: float = 1e-3
    """Adam rate of the child's imitation (ddpg.py GeneticAgent: Adam(lr=1e-3), fresh per child)."""
    rl_sigma: float = 0.1
    """Gaussian exploration noise of the RL agent's episode, fraction of max_action (TD3's;
    the authors' DDPG used OU noise)."""
    actor: str = "td3"
    """Architecture of every actor (members and the RL agent's): 'td3' (TD3's actor,
    td3.hidden_sizes ReLU, today's default) or 'authors' (their ddpg.py Actor: 128-128 tanh
    with their LayerNorm, ls = 128). The critic and the rest of the learner are TD3's."""


#: parameters.py ``Parameters``: the values that depend on the task (gymnasium id without
#: its version). Tasks not listed take ``PDERL_OTHER_TASKS``.
PDERL_TASK_DEFAULTS: dict[str, dict[str, Any]] = {
    "Hopper": {"elite_fraction": 0.2, "num_evals": 3, "synch_period": 1},
    "Ant": {"elite_fraction": 0.2, "num_evals": 1, "synch_period": 1},
    "Walker2d": {"elite_fraction": 0.2, "num_evals": 5, "synch_period": 1},
    "Reacher": {"elite_fraction": 0.2, "num_evals": 3, "synch_period": 10},
}
PDERL_OTHER_TASKS: dict[str, Any] = {"elite_fraction": 0.1, "num_evals": 1, "synch_period": 10}


def pderl_settings(cfg: "RunConfig") -> dict[str, Any]:
    """Every PDERL setting of a run, the per-task ones resolved (what the run uses)."""
    p = cfg.pderl
    task = PDERL_TASK_DEFAULTS.get(task_name(cfg.env), PDERL_OTHER_TASKS)
    out = {f.name: getattr(p, f.name) for f in fields(p)}
    for k, v in task.items():
        if out[k] is None:
            out[k] = v
    return out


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


def section_of(algo: str) -> str:
    """The config section of a population method: 'erl-re2' -> 'erl_re2'."""
    return algo.replace("-", "_")


@dataclass(frozen=True)
class RunConfig:
    """One TERL run: the task, the budget and the service around the algorithm."""

    env: str = "Pendulum-v1"
    """Gymnasium environment id with a continuous (Box) action space."""
    total_steps: int = 1_000_000
    """Total environment steps m of all individuals together."""
    seed: int = 0
    """Master seed; every other seed is derived from it."""
    algo: str = "terl"
    """Algorithm: 'terl' (population), 'td3' (single-agent baseline on the same learner),
    the evolutionary baselines 'erl' (ERL, TD3 variant), 'cemrl' (CEM-RL), 'pderl' (PDERL,
    TD3 variant) and 'erl-re2' (ERL-Re2), or the
    RLlib baselines 'ppo' and 'sac'."""
    schedule: str = "parallel"
    """'sequential' (Algorithm 1 one evaluation at a time) or 'parallel'."""
    checkpoint_every: int = 50_000
    """Total environment steps between checkpoints (0 = only at the end)."""
    keep_checkpoints: int = 2
    """Number of most recent checkpoints kept on disk."""
    td3: TD3Config = field(default_factory=TD3Config)
    """TD3 learner settings."""
    pso: PSOConfig = field(default_factory=PSOConfig)
    """PSO settings."""
    terl: TERLConfig = field(default_factory=TERLConfig)
    """Population and controller settings."""
    resources: ResourceConfig = field(default_factory=ResourceConfig)
    """Ray resources."""
    rllib: RLlibConfig = field(default_factory=RLlibConfig)
    """RLlib baseline settings (algo 'ppo' / 'sac' only)."""
    erl: ERLConfig = field(default_factory=ERLConfig)
    """ERL settings (algo 'erl' only)."""
    cemrl: CEMRLConfig = field(default_factory=CEMRLConfig)
    """CEM-RL settings (algo 'cemrl' only)."""
    pderl: PDERLConfig = field(default_factory=PDERLConfig)
    """PDERL settings (algo 'pderl' only)."""
    erl_re2: ERLRe2Config = field(default_factory=ERLRe2Config)
    """ERL-Re2 settings (algo 'erl-re2' only)."""


SCHEDULES = ("sequential", "parallel")
#: terl.copy_rule: the two readings of the stage-2 copy into b (docs/algorithm.md).
COPY_RULES = ("population_best", "own_best")
TD3_PRECISIONS = ("float32", "bf16", "auto")
ALGOS = ("terl", "td3", "ppo", "sac", "erl", "cemrl", "pderl", "erl-re2")
#: Population methods run by the generation loop (terl_ray.loops.generations).
GENERATION_ALGOS = ("erl", "cemrl", "pderl", "erl-re2")
#: RLlib's baselines (terl_ray.baselines.rllib), run through Ray Tune only.
RLLIB_ALGOS = ("ppo", "sac")
SAC_REPLAYS = ("uniform", "prioritized")
#: Actor architectures of ERL and PDERL (``erl.actor``, ``pderl.actor``).
ERL_ACTORS = ("td3", "authors")


def actor_arch(cfg: "RunConfig") -> str:
    """The actor architecture of a run: 'authors' for ERL / PDERL with ``actor: authors``,
    else 'td3' (every other method's actor is TD3's, ERL-Re2's its own)."""
    if cfg.algo in ("erl", "pderl"):
        return getattr(cfg, cfg.algo).actor
    return "td3"


def _fail(path: str, value: Any, fix: str) -> None:
    raise ConfigError(f"{path} = {value!r} is invalid: {fix}")


def validate(cfg: RunConfig) -> RunConfig:
    """Check every field; raise :class:`ConfigError` naming the field and the fix.

    Returns the config unchanged so calls can be chained.
    """
    t, p, g, r = cfg.td3, cfg.pso, cfg.terl, cfg.resources
    if not isinstance(cfg.env, str) or not cfg.env:
        _fail("env", cfg.env, "give a gymnasium id such as 'Hopper-v5'")
    if cfg.total_steps < 1:
        _fail("total_steps", cfg.total_steps, "use a positive number of environment steps")
    if cfg.seed < 0:
        _fail("seed", cfg.seed, "use a non-negative integer")
    if cfg.algo not in ALGOS:
        _fail("algo", cfg.algo, f"choose one of {', '.join(ALGOS)}")
    if cfg.schedule not in SCHEDULES:
        _fail("schedule", cfg.schedule, f"choose one of {', '.join(SCHEDULES)}")
    if cfg.checkpoint_every < 0:
        _fail("checkpoint_every", cfg.checkpoint_every, "use 0 (end only) or a positive step count")
    if cfg.keep_checkpoints < 1:
        _fail("keep_checkpoints", cfg.keep_checkpoints, "keep at least 1 checkpoint")
    if not t.hidden_sizes or any(int(h) < 1 for h in t.hidden_sizes):
        _fail("td3.hidden_sizes", t.hidden_sizes, "give positive layer widths, e.g. [256, 256]")
    for name in ("actor_lr", "critic_lr"):
        if not getattr(t, name) > 0:
            _fail(f"td3.{name}", getattr(t, name), "use a positive learning rate such as 3e-4")
    if t.batch_size < 1:
        _fail("td3.batch_size", t.batch_size, "use a positive batch size such as 256")
    if not 0.0 <= t.discount <= 1.0:
        _fail("td3.discount", t.discount, "use a value in [0, 1], e.g. 0.99")
    if not 0.0 < t.tau <= 1.0:
        _fail("td3.tau", t.tau, "use a value in (0, 1], e.g. 0.005")
    for name in ("policy_noise", "noise_clip"):
        if getattr(t, name) < 0:
            _fail(f"td3.{name}", getattr(t, name), "use a non-negative fraction of max_action")
    if t.policy_delay < 1:
        _fail("td3.policy_delay", t.policy_delay, "use a positive integer, e.g. 2")
    if t.buffer_capacity < t.batch_size:
        _fail("td3.buffer_capacity", t.buffer_capacity, "make it at least td3.batch_size")
    if t.learning_starts < 0:
        _fail("td3.learning_starts", t.learning_starts, "use a non-negative step count")
    if t.learning_starts > t.buffer_capacity:
        _fail("td3.learning_starts", t.learning_starts, "it cannot exceed td3.buffer_capacity")
    if t.random_steps < 0:
        _fail("td3.random_steps", t.random_steps, "use a non-negative step count")
    if t.sample_chunk < 1:
        _fail("td3.sample_chunk", t.sample_chunk, "use a positive number of updates")
    if not (t.device in ("cpu", "cuda", "auto") or t.device.startswith("cuda:")):
        _fail("td3.device", t.device, "use 'cpu', 'cuda', 'cuda:N' or 'auto'")
    if t.torch_threads < 1:
        _fail("td3.torch_threads", t.torch_threads, "use at least 1 thread")
    if t.precision not in TD3_PRECISIONS:
        _fail("td3.precision", t.precision, f"choose one of {', '.join(map(repr, TD3_PRECISIONS))}")
    if not isinstance(t.cuda_graphs, bool):
        _fail("td3.cuda_graphs", t.cuda_graphs, "use true or false")
    # 'auto' is resolved where the learner runs (a driver without a GPU may start workers
    # with one): the learner refuses cuda_graphs there if 'auto' turns out to be the CPU.
    if t.cuda_graphs and t.device == "cpu":
        _fail("td3.cuda_graphs", t.cuda_graphs,
              f"it needs td3.device: cuda (or cuda:N, or auto on a GPU machine), not {t.device!r}; "
              "on the CPU set td3.cuda_graphs: false")
    if p.w < 0 or not math.isfinite(p.w):
        _fail("pso.w", p.w, "use a finite non-negative inertia weight (paper: 0)")
    for name in ("c1", "c2"):
        if getattr(p, name) < 0:
            _fail(f"pso.{name}", getattr(p, name), "use a non-negative coefficient (paper: 1)")
    for name in ("interval_stage1", "interval_stage2"):
        if getattr(p, name) < 1:
            _fail(f"pso.{name}", getattr(p, name), "use a positive step count")
    if g.pop_size < 1:
        _fail("terl.pop_size", g.pop_size, "use a population of at least 1 (paper: 5)")
    if not (isinstance(g.ratio, (int, float)) and 0.0 <= g.ratio <= 1.0):
        _fail("terl.ratio", g.ratio, "use a ratio in [0, 1] (1.0 = exploration only, 0.0 = exploitation only)")
    if g.copy_rule not in COPY_RULES:
        _fail("terl.copy_rule", g.copy_rule, f"choose one of {', '.join(COPY_RULES)}")
    if g.sigma < 0:
        _fail("terl.sigma", g.sigma, "use a non-negative noise fraction (paper: 0.1)")
    if g.test_every < 1:
        _fail("terl.test_every", g.test_every, "use a positive step count (paper: 5000)")
    if g.test_episodes < 1:
        _fail("terl.test_episodes", g.test_episodes, "run at least 1 test episode (paper: 5)")
    if r.cpus_per_individual is not None and r.cpus_per_individual <= 0:
        _fail("resources.cpus_per_individual", r.cpus_per_individual, "use a positive CPU count or null for auto")
    if r.gpus_per_individual < 0:
        _fail("resources.gpus_per_individual", r.gpus_per_individual, "use 0 or a positive (fractional) GPU count")
    if r.gpus_per_individual > 0 and t.device == "cpu":
        _fail("td3.device", t.device, "set td3.device to 'cuda' or 'auto' when resources.gpus_per_individual > 0")
    if r.cpus_buffer < 0:
        _fail("resources.cpus_buffer", r.cpus_buffer, "use a non-negative CPU count")
    if r.placement not in ("SPREAD", "PACK"):
        _fail("resources.placement", r.placement, "choose 'SPREAD' or 'PACK'")
    if r.stage2_threads is not None and not (isinstance(r.stage2_threads, int) and 1 <= r.stage2_threads <= 256):
        _fail("resources.stage2_threads", r.stage2_threads, "use a thread count >= 1, or null for auto")
    _validate_rllib(cfg.rllib)
    _validate_erl(cfg.erl)
    _validate_cemrl(cfg.cemrl)
    _validate_pderl(cfg.pderl)
    _validate_erl_re2(cfg.erl_re2)
    if cfg.algo == "erl-re2" and t.random_steps:
        _fail("td3.random_steps", t.random_steps, "use 0 with algo 'erl-re2': its RL agent takes uniform random "
              "actions for its first td3.learning_starts steps itself (the authors' init_steps)")
    if actor_arch(cfg) == "authors" and t.cuda_graphs:
        _fail("td3.cuda_graphs", t.cuda_graphs, f"{cfg.algo}.actor 'authors' runs eagerly: set td3.cuda_graphs: false")
    if cfg.algo in GENERATION_ALGOS and t.random_steps:
        _fail("td3.random_steps", t.random_steps, f"use 0 with algo {cfg.algo!r} (its authors take no random steps)")
    return cfg


def _validate_erl(e: ERLConfig) -> None:
    if e.pop_size < 2:
        _fail("erl.pop_size", e.pop_size, "use at least 2 EA actors (authors: 10)")
    if e.elite_fraction is not None and not (0.0 < e.elite_fraction < 1.0 and int(e.elite_fraction * e.pop_size) < e.pop_size):
        _fail("erl.elite_fraction", e.elite_fraction, "use a fraction in (0, 1) that leaves a non-elite member, or null for the task's value")
    for name in ("num_evals", "synch_period"):
        v = getattr(e, name)
        if v is not None and v < 1:
            _fail(f"erl.{name}", v, "use a positive integer, or null for the task's value")
    if e.tournament_size < 1:
        _fail("erl.tournament_size", e.tournament_size, "use a positive tournament size (authors: 3)")
    for name in ("crossover_prob", "mutation_prob", "super_mut_prob", "reset_prob", "mut_fraction"):
        v = getattr(e, name)
        if not 0.0 <= v <= 1.0:
            _fail(f"erl.{name}", v, "use a probability in [0, 1]")
    if e.super_mut_prob + e.reset_prob > 1.0:
        _fail("erl.reset_prob", e.reset_prob, "make super_mut_prob + reset_prob at most 1")
    for name in ("mut_strength", "super_mut_strength", "rl_sigma"):
        if getattr(e, name) < 0:
            _fail(f"erl.{name}", getattr(e, name), "use a non-negative strength")
    if not e.weight_clamp > 0:
        _fail("erl.weight_clamp", e.weight_clamp, "use a positive bound (authors: 1000000)")
    _validate_actor("erl", e.actor)


def _validate_actor(section: str, actor: str) -> None:
    if actor not in ERL_ACTORS:
        _fail(f"{section}.actor", actor, "choose 'td3' (TD3's 256-256 ReLU actor, the default) or 'authors' "
              "(the authors' 128-128 tanh actor with LayerNorm)")


def _validate_cemrl(c: CEMRLConfig) -> None:
    if c.pop_size < 2:
        _fail("cemrl.pop_size", c.pop_size, "use at least 2 members (authors: 10)")
    if c.n_grad is not None and not 0 <= c.n_grad <= c.pop_size:
        _fail("cemrl.n_grad", c.n_grad, "use 0..pop_size members trained by gradient steps, or null for pop_size // 2")
    if c.parents is not None and not 1 <= c.parents <= c.pop_size:
        _fail("cemrl.parents", c.parents, "use 1..pop_size elites, or null for pop_size // 2")
    if c.parents is None and c.pop_size // 2 < 1:
        _fail("cemrl.pop_size", c.pop_size, "use at least 2 members, so pop_size // 2 parents exist")
    if not c.sigma_init > 0:
        _fail("cemrl.sigma_init", c.sigma_init, "use a positive initial variance (authors: 1e-3)")
    for name in ("damp", "damp_limit"):
        if getattr(c, name) < 0:
            _fail(f"cemrl.{name}", getattr(c, name), "use a non-negative noise (authors: 1e-3, 1e-5)")
    if not 0.0 <= c.damp_tau <= 1.0:
        _fail("cemrl.damp_tau", c.damp_tau, "use a decay in [0, 1] (authors: 0.95)")
    for name in ("elitism", "antithetic"):
        v = getattr(c, name)
        if not (isinstance(v, bool) or (v is None and name == "antithetic")):
            _fail(f"cemrl.{name}", v, "use true or false" + (", or null for auto" if name == "antithetic" else ""))
    if c.antithetic and c.pop_size % 2:
        _fail("cemrl.antithetic", c.antithetic, "antithetic sampling needs an even cemrl.pop_size (or set it false)")
    if c.n_episodes < 1:
        _fail("cemrl.n_episodes", c.n_episodes, "use at least 1 episode per evaluation")


def _validate_pderl(p: PDERLConfig) -> None:
    if p.pop_size < 2:
        _fail("pderl.pop_size", p.pop_size, "use at least 2 EA actors (authors: 10)")
    if p.elite_fraction is not None and not (0.0 < p.elite_fraction < 1.0 and int(p.elite_fraction * p.pop_size) < p.pop_size):
        _fail("pderl.elite_fraction", p.elite_fraction, "use a fraction in (0, 1) that leaves a non-elite member, or null for the task's value")
    for name in ("num_evals", "synch_period"):
        v = getattr(p, name)
        if v is not None and v < 1:
            _fail(f"pderl.{name}", v, "use a positive integer, or null for the task's value")
    if p.tournament_size < 1:
        _fail("pderl.tournament_size", p.tournament_size, "use a positive tournament size (authors: 3)")
    if p.crossover_prob != 0.0:
        _fail("pderl.crossover_prob", p.crossover_prob, "only 0.0 (the authors' value) is offered: selected members "
              "are not distilled among themselves")
    if not 0.0 <= p.mutation_prob <= 1.0:
        _fail("pderl.mutation_prob", p.mutation_prob, "use a probability in [0, 1]")
    for name in ("mutation_mag", "sensitivity_floor", "distil_lr", "rl_sigma"):
        if not getattr(p, name) >= 0:
            _fail(f"pderl.{name}", getattr(p, name), "use a non-negative number")
    for name in ("mutation_batch_size", "genetic_memory", "distil_epochs", "distil_batch_size"):
        if getattr(p, name) < 1:
            _fail(f"pderl.{name}", getattr(p, name), "use a positive integer")
    if p.genetic_memory < 2:
        _fail("pderl.genetic_memory", p.genetic_memory, "use at least 2 transitions (authors: 8000)")
    _validate_actor("pderl", p.actor)


def _validate_erl_re2(e: ERLRe2Config) -> None:
    if e.pop_size < 2:
        _fail("erl_re2.pop_size", e.pop_size, "use at least 2 EA heads (authors' run.sh: 5)")
    if not (0.0 < e.elite_fraction < 1.0 and int(e.elite_fraction * e.pop_size) < e.pop_size):
        _fail("erl_re2.elite_fraction", e.elite_fraction, "use a fraction in (0, 1) that leaves a non-elite member")
    for name in ("num_evals", "time_steps", "tournament_size", "K", "pr", "batch_size", "policy_delay"):
        if getattr(e, name) < 1:
            _fail(f"erl_re2.{name}", getattr(e, name), "use a positive integer")
    if e.K > e.pop_size + 1:
        _fail("erl_re2.K", e.K, "use at most pop_size + 1 policies (the population and the RL agent)")
    if e.synch_period is not None and e.synch_period < 1:
        _fail("erl_re2.synch_period", e.synch_period, "use a positive integer, or null for the task's value")
    for name in ("theta", "mutation_prob", "prob_reset_and_sup", "frac"):
        if not 0.0 <= getattr(e, name) <= 1.0:
            _fail(f"erl_re2.{name}", getattr(e, name), "use a probability / fraction in [0, 1]")
    if 2 * e.prob_reset_and_sup > 1.0:
        _fail("erl_re2.prob_reset_and_sup", e.prob_reset_and_sup, "use at most 0.5 (super mutation + reset)")
    if e.crossover_prob != 0.0:
        _fail("erl_re2.crossover_prob", e.crossover_prob, "only 0.0 (the authors' value) is offered")
    for name in ("encoder_sizes", "critic_sizes", "pevfa_sizes"):
        v = getattr(e, name)
        if not v or any(int(h) < 1 for h in v):
            _fail(f"erl_re2.{name}", v, "give positive layer widths, e.g. [400, 300]")
    for name in ("lr", "tau", "grad_clip"):
        if not getattr(e, name) > 0:
            _fail(f"erl_re2.{name}", getattr(e, name), "use a positive number")
    if not 0.0 <= e.discount <= 1.0:
        _fail("erl_re2.discount", e.discount, "use a value in [0, 1], e.g. 0.99")
    for name in ("mut_strength", "super_mut_strength", "policy_noise", "noise_clip", "actor_alpha", "ea_actor_alpha",
                 "rl_sigma", "train_min_buffer"):
        if getattr(e, name) < 0:
            _fail(f"erl_re2.{name}", getattr(e, name), "use a non-negative number")
    if not isinstance(e.layer_norm, bool):
        _fail("erl_re2.layer_norm", e.layer_norm, "use true or false")


def _validate_rllib(x: RLlibConfig) -> None:
    for name in ("num_env_runners", "num_learners"):
        if getattr(x, name) < 0:
            _fail(f"rllib.{name}", getattr(x, name), "use 0 (run in the trial's process) or a positive count")
    if x.num_envs_per_env_runner < 1:
        _fail("rllib.num_envs_per_env_runner", x.num_envs_per_env_runner, "use at least 1 environment")
    for name in ("cpus_per_env_runner", "cpus_per_learner", "gpus_per_learner"):
        if getattr(x, name) < 0:
            _fail(f"rllib.{name}", getattr(x, name), "use a non-negative (fractional) count")
    if not x.cpus_main > 0:
        _fail("rllib.cpus_main", x.cpus_main, "use a positive CPU count, e.g. 1")
    if x.torch_threads < 1:
        _fail("rllib.torch_threads", x.torch_threads, "use at least 1 thread")
    if x.replay not in SAC_REPLAYS:
        _fail("rllib.replay", x.replay, f"use one of {', '.join(SAC_REPLAYS)} ('prioritized' = RLlib's tuned example)")
    for name in ("train_batch_size", "minibatch_size", "num_epochs", "replay_capacity"):
        v = getattr(x, name)
        if v is not None and v < 1:
            _fail(f"rllib.{name}", v, "use a positive integer, or null for RLlib's tuned value")
    if x.learning_starts is not None and x.learning_starts < 0:
        _fail("rllib.learning_starts", x.learning_starts, "use a non-negative step count, or null for td3.learning_starts")
    if x.updates_per_step is not None and not x.updates_per_step > 0:
        _fail("rllib.updates_per_step", x.updates_per_step, "use a positive ratio (1.0 = TD3's), or null for RLlib's")
    if x.lr is not None and not x.lr > 0:
        _fail("rllib.lr", x.lr, "use a positive learning rate such as 3e-4, or null for the tuned value")
    if x.hidden_sizes is not None and (not x.hidden_sizes or any(int(h) < 1 for h in x.hidden_sizes)):
        _fail("rllib.hidden_sizes", x.hidden_sizes, "give positive layer widths, e.g. [256, 256], or null")


# --------------------------------------------------------------------------- dict / YAML


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain, YAML/JSON-ready dict of a config dataclass (tuples become lists)."""

    def conv(v: Any) -> Any:
        if is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in fields(v)}
        if isinstance(v, tuple):
            return [conv(x) for x in v]
        return v

    return conv(cfg)


def _coerce(path: str, ftype: Any, value: Any) -> Any:
    """Coerce a YAML scalar to the field's declared type, or fail with the field named."""
    tname = ftype if isinstance(ftype, str) else getattr(ftype, "__name__", str(ftype))
    if value is None:
        if "None" in tname:
            return None
        _fail(path, value, f"give a value of type {tname}")
    if tname.startswith("tuple"):
        if not isinstance(value, (list, tuple)) or not all(isinstance(x, int) and not isinstance(x, bool) for x in value):
            _fail(path, value, "give a list of integers, e.g. [256, 256]")
        return tuple(int(x) for x in value)
    base = tname.replace(" | None", "").strip()
    if base == "int":
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            _fail(path, value, "give a whole number")
        return int(value)
    if base == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            try:
                return float(value)  # YAML reads "3e-4" as a string
            except (TypeError, ValueError):
                _fail(path, value, "give a number")
        return float(value)
    if base == "str":
        if not isinstance(value, str):
            _fail(path, value, "give a string")
        return value
    return value


def from_dict(cls: type, data: dict[str, Any] | None, path: str = "") -> Any:
    """Build a (nested) config dataclass from a dict; unknown keys are an error."""
    data = dict(data or {})
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'config'} must be a mapping of field names to values")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        where = f"{path}." if path else ""
        raise ConfigError(
            f"unknown config field {where}{unknown[0]!s}: valid fields here are {', '.join(sorted(known))}"
        )
    kwargs = {}
    for name, value in data.items():
        f = known[name]
        sub = f"{path}.{name}" if path else name
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else None  # type: ignore[misc]
        if is_dataclass(default):
            if not isinstance(value, dict):
                raise ConfigError(f"{sub} must be a mapping, got {value!r}")
            kwargs[name] = from_dict(type(default), value, sub)
        else:
            kwargs[name] = _coerce(sub, f.type, value)
    return cls(**kwargs)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, with a clear error if the file is missing or unreadable."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {str(p)!r} does not exist: check the path")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {str(p)!r} is not valid YAML: {str(exc).splitlines()[0]}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(p)!r} must hold a mapping of field names to values")
    return data


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge: values of ``override`` win, nested mappings merge."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def parse_set(items: list[str]) -> dict[str, Any]:
    """``--set FIELD=VALUE`` items as dotted overrides (each value read as YAML). Raises
    ConfigError for an item without ``=``."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set {item!r} is invalid: write FIELD=VALUE, e.g. --set td3.batch_size=128")
        k, v = item.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


def run_config(data: dict[str, Any] | None = None, **overrides: Any) -> RunConfig:
    """A validated :class:`RunConfig` from a dict (e.g. YAML) plus dotted overrides.

    ``run_config({"env": "Hopper-v5"}, **{"terl.pop_size": 3})``.
    """
    merged = copy.deepcopy(dict(data or {}))  # never write into the caller's nested dicts
    for key, value in overrides.items():
        node = merged
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return validate(from_dict(RunConfig, merged))


def field_help(cls: type) -> dict[str, str]:
    """The docstring written under each field of a dataclass (used as CLI help)."""
    src = textwrap.dedent(inspect.getsource(cls))
    body = ast.parse(src).body[0].body  # type: ignore[attr-defined]
    out: dict[str, str] = {}
    for a, b in zip(body, body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(getattr(b, "value", None), ast.Constant):
            out[a.target.id] = str(b.value.value)  # type: ignore[union-attr]
    return out


__all__ = [
    "ERL_ACTORS",
    "actor_arch",
    "CEMRLConfig",
    "ERLRe2Config",
    "PDERLConfig",
    "PDERL_TASK_DEFAULTS",
    "COPY_RULES",
    "ConfigError",
    "ERLConfig",
    "ERL_TASK_DEFAULTS",
    "GENERATION_ALGOS",
    "RLLIB_ALGOS",
    "PSOConfig",
    "RLlibConfig",
    "ResourceConfig",
    "RunConfig",
    "TD3Config",
    "TERLConfig",
    "cemrl_settings",
    "erl_re2_settings",
    "pderl_settings",
    "section_of",
    "erl_settings",
    "erl_injection_period",
    "field_help",
    "from_dict",
    "load_yaml",
    "merge",
    "parse_set",
    "replace",
    "run_config",
    "to_dict",
    "validate",
]
