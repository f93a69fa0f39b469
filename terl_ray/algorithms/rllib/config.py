"""The RLlib baselines' config section (``rllib``; algos 'ppo' and 'sac') and its check.
The driver that reads it is :mod:`terl_ray.baselines.rllib`."""

from __future__ import annotations

from dataclasses import dataclass

from terl_ray.core.config import fail

SAC_REPLAYS = ("uniform", "prioritized")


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


def validate_rllib(x: RLlibConfig) -> None:
    for name in ("num_env_runners", "num_learners"):
        if getattr(x, name) < 0:
            fail(f"rllib.{name}", getattr(x, name), "use 0 (run in the trial's process) or a positive count")
    if x.num_envs_per_env_runner < 1:
        fail("rllib.num_envs_per_env_runner", x.num_envs_per_env_runner, "use at least 1 environment")
    for name in ("cpus_per_env_runner", "cpus_per_learner", "gpus_per_learner"):
        if getattr(x, name) < 0:
            fail(f"rllib.{name}", getattr(x, name), "use a non-negative (fractional) count")
    if not x.cpus_main > 0:
        fail("rllib.cpus_main", x.cpus_main, "use a positive CPU count, e.g. 1")
    if x.torch_threads < 1:
        fail("rllib.torch_threads", x.torch_threads, "use at least 1 thread")
    if x.replay not in SAC_REPLAYS:
        fail("rllib.replay", x.replay, f"use one of {', '.join(SAC_REPLAYS)} ('prioritized' = RLlib's tuned example)")
    for name in ("train_batch_size", "minibatch_size", "num_epochs", "replay_capacity"):
        v = getattr(x, name)
        if v is not None and v < 1:
            fail(f"rllib.{name}", v, "use a positive integer, or null for RLlib's tuned value")
    if x.learning_starts is not None and x.learning_starts < 0:
        fail("rllib.learning_starts", x.learning_starts, "use a non-negative step count, or null for td3.learning_starts")
    if x.updates_per_step is not None and not x.updates_per_step > 0:
        fail("rllib.updates_per_step", x.updates_per_step, "use a positive ratio (1.0 = TD3's), or null for RLlib's")
    if x.lr is not None and not x.lr > 0:
        fail("rllib.lr", x.lr, "use a positive learning rate such as 3e-4, or null for the tuned value")
    if x.hidden_sizes is not None and (not x.hidden_sizes or any(int(h) < 1 for h in x.hidden_sizes)):
        fail("rllib.hidden_sizes", x.hidden_sizes, "give positive layer widths, e.g. [256, 256], or null")



__all__ = ["RLlibConfig", "SAC_REPLAYS", "validate_rllib"]
