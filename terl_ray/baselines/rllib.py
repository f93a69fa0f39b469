"""PPO and SAC from RLlib (new API stack), run and tested under TERL's protocol.

Settings: RLlib's own tuned MuJoCo examples
---------------------------------------------
The installed ``ray`` wheel ships no tuned examples, so the values below are copied from
the ray repository (``ray-project/ray``):

- **PPO**: ``rllib/examples/algorithms/ppo/mujoco_ppo.py`` (commit 151e6f88):
  ``train_batch_size_per_learner=2048, minibatch_size=512, num_epochs=10, lr=3e-4,
  vf_loss_coeff=1.0, entropy_coeff=[[0, 0.01], [2_000_000, 0.0]], gamma=0.99,
  lambda_=0.95, kl_coeff=0.5, clip_param=0.2, vf_clip_param=10.0, grad_clip=50.0,
  grad_clip_by="global_norm"``; model ``DefaultModelConfig(vf_share_layers=False,
  fcnet_hiddens=[256, 256], fcnet_kernel_initializer=orthogonal_, fcnet_activation="tanh",
  head_fcnet_hiddens=[256], head_fcnet_activation=None, free_log_std=True)``; observations
  normalised by a ``MeanStdFilter`` env-to-module connector.
- **SAC**: ``rllib/examples/algorithms/sac/mujoco_sac.py`` (commit 4f0739af; the same values
  as ``.../sac/halfcheetah_sac.py``): ``initial_alpha=1.001, actor_lr=2e-4, critic_lr=8e-4,
  alpha_lr=9e-4, lr=None, target_entropy="auto", n_step=(1, 5), tau=0.005,
  train_batch_size_per_learner=256, target_network_update_freq=1,
  replay_buffer_config={"type": "PrioritizedEpisodeReplayBuffer", "capacity": 100000,
  "alpha": 0.6, "beta": 0.4}, num_steps_sampled_before_learning_starts=10000``; model
  ``DefaultModelConfig(fcnet_hiddens=[256, 256], fcnet_activation="relu",
  fcnet_kernel_initializer=xavier_uniform_, head_fcnet_hiddens=[],
  head_fcnet_kernel_initializer="orthogonal_", head_fcnet_kernel_initializer_kwargs={"gain": 0.01})``.

Deployment is ours, not the examples' (they use 4 remote EnvRunners x 16 envs and one
remote Learner): by default every trial samples on its own local EnvRunner with one env
and updates in its own process (``rllib.num_env_runners = 0``, ``rllib.num_learners = 0``),
so a trial is one 1-CPU bundle; :func:`rllib_bundles` counts whatever is configured.

What the protocol changes, and why (each one a field of :class:`~terl_ray.algorithms.rllib.config.RLlibConfig`):

- SAC's update-to-data ratio: one gradient update per environment step
  (``rllib.updates_per_step = 1.0``, TD3's ratio). RLlib's "natural" ratio is one update
  per sampled fragment; with one env that is one update per 256 steps, which is not SAC.
  We set ``training_intensity`` so that each fragment of ``F`` steps is followed by ``F``
  updates, and ``F`` = the largest divisor of ``terl.test_every`` in [5, 256] (250 for
  5,000), so tests fall exactly on multiples of ``test_every``.
- SAC's replay: uniform (``EpisodeReplayBuffer``, capacity as tuned) unless
  ``rllib.replay = 'prioritized'`` (the tuned ``PrioritizedEpisodeReplayBuffer``): ~9%
  faster on Hopper-v5 at one update per step, and the TD3 baseline's (and published
  SAC's) kind of replay (docs/baselines.md has the measurements and the profile).
- SAC's target networks take one polyak step (tau) after every gradient update
  (``target_network_update_freq = 0``): RLlib counts that frequency in sampled env steps,
  and our ``F`` updates after a fragment all see the same count, so the tuned ``1`` would
  step them once per fragment.
- SAC's warm-up: ``rllib.learning_starts`` (None = ``td3.learning_starts``, the TD3
  baseline's; its default 10,000 equals the tuned value).
- Iteration size: ``min_time_s_per_iteration = 0`` and ``min_sample_timesteps_per_iteration
  = min(1000, test_every)`` (SAC; PPO's iteration is its 2048-step batch), so a test is
  never more than one iteration late.

The test protocol (TERL-SPEC.md, "Reported performance"): every ``terl.test_every``
environment steps (RLlib's ``num_env_steps_sampled_lifetime``) the current policy runs
``terl.test_episodes`` episodes without exploration on a separate gymnasium test env made
here (seeded like the TD3 baseline's test env), through the RLModule's inference path:
``forward_inference`` -> inference action distribution -> ``to_deterministic()`` (PPO:
the Gaussian mean; SAC: tanh of the mean, the squashed Gaussian's mode, applied by hand
because RLlib's ``TorchSquashedGaussian.to_deterministic()`` skips the tanh, ray-project/ray
issue #51544) -> the same unsquashing to the action bounds as RLlib's
``NormalizeAndClipActions``; PPO's observations go through the training
``MeanStdFilter``'s statistics without updating them. Test steps do not count. A test
record's ``t`` is the step count when it ran, and ``due_t`` lists the multiples of
``test_every`` it stands for (a PPO iteration is 2,048 steps, so a test can run up to an
iteration after its point, and one test covers every point an iteration crossed), the
same convention as TERL's coordinator; a final test runs at the last step.

Entry points: :func:`rllib_bundles` (a trial's placement-group bundles), :func:`run_rllib`
(one run in this process, writes the run folder; the Tune trainable
``terl_ray.service.tune.rllib_trainable`` runs it in a trial), and
``python -m terl_ray.baselines.rllib --algo sac --env Hopper-v5 ...`` (one run, no Tune).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from terl_ray.core.checkpoints import CheckpointError, begin_checkpoint, choose, commit_checkpoint, set_aside
from terl_ray.core.checkpoints import list_checkpoints as core_list_checkpoints
from terl_ray.algorithms.config import RLLIB_ALGOS, RunConfig, validate
from terl_ray.core.config import ConfigError, from_dict, to_dict
from terl_ray.loops.base import RunLoop
from terl_ray.raystart import init_ray, start_failure

STATE_FILE = "rllib_state.json"
ALGO_DIR = "algorithm"
BUFFER_FILE = "replay_buffer.pkl"

#: RLlib's tuned MuJoCo PPO (``rllib/examples/algorithms/ppo/mujoco_ppo.py``), training().
PPO_TUNED: dict[str, Any] = {
    "train_batch_size_per_learner": 2048,
    "minibatch_size": 512,
    "num_epochs": 10,
    "lr": 3e-4,
    "vf_loss_coeff": 1.0,
    "entropy_coeff": [[0, 0.01], [2_000_000, 0.0]],
    "gamma": 0.99,
    "lambda_": 0.95,
    "kl_coeff": 0.5,
    "clip_param": 0.2,
    "vf_clip_param": 10.0,
    "grad_clip": 50.0,
    "grad_clip_by": "global_norm",
}
#: ... its ``DefaultModelConfig`` (orthogonal_ named by string so the config stays plain data).
PPO_MODEL: dict[str, Any] = {
    "vf_share_layers": False,
    "fcnet_hiddens": [256, 256],
    "fcnet_kernel_initializer": "orthogonal_",
    "fcnet_activation": "tanh",
    "head_fcnet_hiddens": [256],
    "head_fcnet_activation": None,
    "free_log_std": True,
}
#: RLlib's tuned MuJoCo SAC (``rllib/examples/algorithms/sac/mujoco_sac.py``), training().
SAC_TUNED: dict[str, Any] = {
    "initial_alpha": 1.001,
    "actor_lr": 2e-4,
    "critic_lr": 8e-4,
    "alpha_lr": 9e-4,
    "lr": None,
    "target_entropy": "auto",
    "n_step": (1, 5),
    "tau": 0.005,
    "train_batch_size_per_learner": 256,
    "target_network_update_freq": 1,
    "replay_buffer_config": {"type": "PrioritizedEpisodeReplayBuffer", "capacity": 100_000,
                             "alpha": 0.6, "beta": 0.4},
    "num_steps_sampled_before_learning_starts": 10_000,
}
#: ... its ``DefaultModelConfig``.
SAC_MODEL: dict[str, Any] = {
    "fcnet_hiddens": [256, 256],
    "fcnet_activation": "relu",
    "fcnet_kernel_initializer": "xavier_uniform_",
    "head_fcnet_hiddens": [],
    "head_fcnet_kernel_initializer": "orthogonal_",
    "head_fcnet_kernel_initializer_kwargs": {"gain": 0.01},
}


# --------------------------------------------------------------------------- settings (no Ray)


def sac_fragment_length(test_every: int) -> int:
    """SAC's rollout fragment: the largest divisor of ``test_every`` in [5, 256] (so tests
    fall on exact multiples; 5 = the largest n-step), else 256 (the train batch)."""
    divisors = [d for d in range(5, 257) if test_every % d == 0]
    return max(divisors) if divisors else 256


def resolved_settings(cfg: RunConfig) -> dict[str, Any]:
    """Everything the RLlib algorithm is built with, as plain data (no Ray import).

    Returns ``{"training": ..., "model": ..., "env_runners": ..., "learners": ...,
    "reporting": ...}``: the tuned values with the :class:`RLlibConfig` overrides and the
    protocol settings applied. Logged into ``summary.json`` as ``rllib``.
    """
    if cfg.algo not in RLLIB_ALGOS:
        raise ConfigError(f"algo = {cfg.algo!r} is not an RLlib baseline: use one of {', '.join(RLLIB_ALGOS)}")
    r = cfg.rllib
    runners = {"num_env_runners": r.num_env_runners, "num_envs_per_env_runner": r.num_envs_per_env_runner,
               "num_cpus_per_env_runner": r.cpus_per_env_runner}
    learners = {"num_learners": r.num_learners, "num_cpus_per_learner": r.cpus_per_learner,
                "num_gpus_per_learner": r.gpus_per_learner}
    if cfg.algo == "ppo":
        training = json.loads(json.dumps(PPO_TUNED))
        model = dict(PPO_MODEL)
        if r.train_batch_size is not None:
            training["train_batch_size_per_learner"] = r.train_batch_size
        if r.minibatch_size is not None:
            training["minibatch_size"] = r.minibatch_size
        training["minibatch_size"] = min(training["minibatch_size"], training["train_batch_size_per_learner"])
        if r.num_epochs is not None:
            training["num_epochs"] = r.num_epochs
        if r.lr is not None:
            training["lr"] = r.lr
        runners["rollout_fragment_length"] = "auto"
        runners["obs_filter"] = "MeanStdFilter"
        reporting = {"min_time_s_per_iteration": 0, "min_sample_timesteps_per_iteration": 0}
    else:
        training = {k: (dict(v) if isinstance(v, dict) else v) for k, v in SAC_TUNED.items()}
        model = dict(SAC_MODEL)
        if r.minibatch_size is not None:
            training["train_batch_size_per_learner"] = r.minibatch_size
        if r.replay == "uniform":  # the tuned example's is prioritized: rllib.replay = 'prioritized'
            training["replay_buffer_config"] = {"type": "EpisodeReplayBuffer",
                                                "capacity": training["replay_buffer_config"]["capacity"]}
        if r.replay_capacity is not None:
            training["replay_buffer_config"]["capacity"] = r.replay_capacity
        # One polyak step per gradient update. RLlib steps the target nets when the sampled
        # env-step count has moved target_network_update_freq (tuned: 1) since the last
        # step; our F updates after each fragment share one count, so 1 would step them
        # once per fragment (1 in 250 updates). 0 steps them after every update, which is
        # what the tuned example gets with 1 (it samples between any two of its updates).
        training["target_network_update_freq"] = 0
        training["num_steps_sampled_before_learning_starts"] = (
            cfg.td3.learning_starts if r.learning_starts is None else r.learning_starts)
        fragment = sac_fragment_length(cfg.terl.test_every)
        runners["rollout_fragment_length"] = fragment
        if r.updates_per_step is not None:
            # RLlib (dqn.calculate_rr_weights): updates per training_step =
            # intensity / (B / (F * envs * (R + 1))); steps sampled = F * envs * max(R, 1).
            # Solve for updates = updates_per_step * steps sampled.
            batch = training["train_batch_size_per_learner"] * max(r.num_learners, 1)
            rr = r.num_env_runners
            training["training_intensity"] = float(r.updates_per_step) * batch * max(rr, 1) / (rr + 1)
        reporting = {"min_time_s_per_iteration": 0,
                     "min_sample_timesteps_per_iteration": min(1000, cfg.terl.test_every)}
    if r.hidden_sizes is not None:
        model["fcnet_hiddens"] = [int(h) for h in r.hidden_sizes]
        if cfg.algo == "ppo":
            model["head_fcnet_hiddens"] = [int(r.hidden_sizes[-1])]
    return {"training": training, "model": model, "env_runners": runners, "learners": learners,
            "reporting": reporting}


def _mean_std_filter(env=None, spaces=None, device=None):
    """The env-to-module connector of the tuned PPO example (module level: picklable)."""
    from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter

    return MeanStdFilter()


def build_algo_config(cfg: RunConfig):
    """The RLlib ``AlgorithmConfig`` of a ppo/sac run (not built)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.algorithms.sac import SACConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    s = resolved_settings(cfg)
    runners = dict(s["env_runners"])
    obs_filter = runners.pop("obs_filter", None)
    if obs_filter == "MeanStdFilter":
        runners["env_to_module_connector"] = _mean_std_filter
    conf = PPOConfig() if cfg.algo == "ppo" else SACConfig()
    conf = (
        conf.environment(cfg.env)
        .framework("torch")
        .env_runners(**runners)
        .learners(**s["learners"])
        .resources(num_cpus_for_main_process=cfg.rllib.cpus_main)
        .training(**s["training"])
        .rl_module(model_config=DefaultModelConfig(**s["model"]))
        .reporting(metrics_num_episodes_for_smoothing=5, **s["reporting"])
        .debugging(seed=int(cfg.seed), log_level="WARN")
    )
    return conf


def rllib_bundles(run: dict) -> list[dict[str, float]]:
    """Placement-group bundles of one RLlib trial, counted by RLlib itself
    (``Algorithm.default_resource_request``): the trial's own process (driver, local
    EnvRunner and, with ``num_learners = 0``, the local Learner), one bundle per remote
    EnvRunner, one per remote Learner."""
    cfg = validate(from_dict(RunConfig, run))
    conf = build_algo_config(cfg)
    pgf = conf.algo_class.default_resource_request(conf)
    return [{k: float(v) for k, v in b.items() if v} for b in pgf.bundles]


# --------------------------------------------------------------------------- tests


class PolicyTester:
    """Noise-free test episodes of an RLlib algorithm's current policy on our own env."""

    def __init__(self, cfg: RunConfig):
        from terl_ray.core.envs import make_env
        from terl_ray.loops.individual import individual_seeds

        self.cfg = cfg
        # The TD3 baseline's individual 0 tests on this seed too: the same test episodes' starts.
        self.env = make_env(cfg.env, individual_seeds(cfg.seed, 0)["test_env"])

    def _obs_filter(self, algo) -> Callable[[np.ndarray], np.ndarray]:
        from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter

        runner = algo.env_runner
        pipeline = getattr(runner, "_env_to_module", None) if runner is not None else None
        for piece in getattr(pipeline, "connectors", []) or []:
            if isinstance(piece, MeanStdFilter):
                if piece._filters is None:
                    piece._init_new_filters()
                f = piece._filters[None]
                return lambda obs: np.asarray(f(obs, update=False), np.float32)
        return lambda obs: np.asarray(obs, np.float32)

    def act_fn(self, algo) -> Callable[[np.ndarray], np.ndarray]:
        """obs -> env action, RLlib's inference path with ``explore=False``."""
        import torch
        from ray.rllib.core.columns import Columns
        from ray.rllib.core.distribution.torch.torch_distribution import TorchSquashedGaussian
        from ray.rllib.utils.spaces.space_utils import clip_action, unsquash_action

        module = algo.get_module()
        dist_cls = module.get_inference_action_dist_cls()
        device = next(module.parameters()).device
        space = self.env.action_space
        normalize, clip = bool(algo.config.normalize_actions), bool(algo.config.clip_actions)
        obs_filter = self._obs_filter(algo)

        def act(obs: np.ndarray) -> np.ndarray:
            o = torch.as_tensor(obs_filter(obs)[None], device=device)
            with torch.no_grad():
                out = module.forward_inference({Columns.OBS: o})
                if Columns.ACTIONS in out:
                    a = out[Columns.ACTIONS]
                else:
                    dist = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
                    if isinstance(dist, TorchSquashedGaussian):
                        # SAC: the mode of tanh(N(loc, scale)) is tanh(loc). RLlib's
                        # to_deterministic() returns the *unsquashed* loc (ray-project/ray
                        # issue #51544), which would test a different (clipped-linear) policy.
                        a = dist._squash(dist.loc)
                    else:
                        a = dist.to_deterministic().sample()
            a = a[0].cpu().numpy().astype(np.float64)
            if normalize:
                a = unsquash_action(a, space)
            elif clip:
                a = clip_action(a, space)
            return np.clip(a, space.low, space.high).astype(space.dtype)

        return act

    def run(self, algo, episodes: int) -> list[float]:
        act = self.act_fn(algo)
        out = []
        for _ in range(episodes):
            obs, _ = self.env.reset()
            total, done = 0.0, False
            while not done:
                obs, r, terminated, truncated, _ = self.env.step(act(obs))
                total += float(r)
                done = terminated or truncated
            out.append(total)
        return out


# --------------------------------------------------------------------------- one run


def _lifetime_steps(result: dict) -> int:
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

    v = result.get(ENV_RUNNER_RESULTS, {}).get(NUM_ENV_STEPS_SAMPLED_LIFETIME)
    if v is None:
        v = result.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0)
    return int(v)


def _train_return(result: dict, last: float | None) -> float | None:
    """The mean return of RLlib's latest training episodes (its smoothing window), or
    ``last`` when the iteration reported none (no episode ended yet)."""
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, EPISODE_RETURN_MEAN

    v = result.get(ENV_RUNNER_RESULTS, {}).get(EPISODE_RETURN_MEAN)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return last
    return v if np.isfinite(v) else last


def untrusted(where: str | Path) -> CheckpointError:
    """The one-line refusal to read an RLlib checkpoint without ``--trust-checkpoint``."""
    return CheckpointError(f"--resume {str(where)!r}: an RLlib checkpoint is made of pickles (RLlib's own format "
                           f"and {BUFFER_FILE}), "
                           "which can run code when read; pass --trust-checkpoint (trust_checkpoint=True) if "
                           "nobody else could write this run folder")


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """Complete checkpoints of an RLlib run, oldest first."""
    return core_list_checkpoints(run_dir, STATE_FILE)


class RLlibRun(RunLoop):
    """One PPO or SAC run: the algorithm, the test env, the protocol's bookkeeping.

    What every loop does (events, the test points, the checkpoint rule and record, the
    loop's counters) is :class:`~terl_ray.loops.base.RunLoop`'s; an iteration is one
    ``algo.train()``, and a checkpoint holds RLlib's own state.

    Args:
        cfg: validated config with ``algo`` 'ppo' or 'sac'.
        run_dir: the run folder (written as in :mod:`terl_ray.core.outputs`).
        resume_from: a checkpoint folder written by :meth:`checkpoint` to continue from.
        trust_checkpoint: read ``resume_from`` although it is made of pickles (RLlib's own
            checkpoint format and the replay buffer), which can run code when read: only
            for a run folder nobody else could write. Without it a resume is refused.
    """

    def __init__(self, cfg: RunConfig, run_dir: str | Path, resume_from: str | Path | None = None,
                 trust_checkpoint: bool = False):
        import torch

        self.cfg, self.run_dir = cfg, Path(run_dir)
        # sinks: called with every event as it is emitted (run_rllib: the log)
        RunLoop.__init__(self, timing=("train_s", "test_s", "checkpoint_s"))
        torch.set_num_threads(cfg.rllib.torch_threads)
        self.algo = build_algo_config(cfg).build_algo()
        _drop_empty_logdir(self.algo)
        self.tester = PolicyTester(cfg)
        self.t = 0
        self.next_test_t = cfg.terl.test_every
        # The mean return of the training episodes RLlib last reported (its smoothing
        # window), or None before the first one ended.
        self.train_return: float | None = None
        if resume_from is not None:
            self.load(resume_from, trust_checkpoint)

    def _test(self, out: list[dict], final: bool = False, due: list[int] | None = None) -> None:
        t0 = time.perf_counter()
        returns = self.tester.run(self.algo, self.cfg.terl.test_episodes)
        self.timing["test_s"] += time.perf_counter() - t0
        tail = {} if self.train_return is None else {"train_return": self.train_return}
        self.tested(self.test_record(1, 0, returns, due=due or (), final=final, tail=tail), out)

    def _iteration(self, ev: list[dict]) -> None:
        """One ``algo.train()``, then the test that fell due (``run_iteration``; once the
        budget is spent, ``finish`` runs the final test unless one just ran)."""
        self._flush(ev)
        t0 = time.perf_counter()
        result = self.algo.train()
        self.timing["train_s"] += time.perf_counter() - t0
        self.t = _lifetime_steps(result)
        self.train_return = _train_return(result, self.train_return)
        due = self.tests_due(limit=self.cfg.total_steps)
        if due:  # one test, at the step count it runs
            self._test(ev, due=due)

    # ------------------------------------------------------------------ state

    def state(self) -> dict:
        from terl_ray.core.envs import env_rng_state

        return {"t": self.t, "next_test_t": self.next_test_t, **self.loop_state(),
                "train_return": self.train_return, "test_env_rng": env_rng_state(self.tester.env),
                "timing": dict(self.timing)}

    def save_checkpoint(self, run_dir: str | Path) -> Path:
        """The algorithm (``Algorithm.save_to_path``: modules, optimisers, connector
        states, metrics), SAC's replay buffer (which RLlib's new-stack checkpoints leave
        out), the test env's RNG and our counters, to ``checkpoints/step_<t>/``;
        atomically; old ones pruned."""
        t0 = time.perf_counter()
        tmp, final = begin_checkpoint(run_dir, self.t, subdirs=())
        self.advance_checkpoint_mark()
        self.algo.save_to_path(str((tmp / ALGO_DIR).resolve()))
        buf = getattr(self.algo, "local_replay_buffer", None)
        if buf is not None:
            with open(tmp / BUFFER_FILE, "wb") as fh:
                pickle.dump(buf.get_state(), fh, protocol=pickle.HIGHEST_PROTOCOL)
        # the state, the config, then the manifest; moved into place atomically, old ones pruned
        commit_checkpoint(tmp, final, run_dir, self.state(), self.cfg, state_file=STATE_FILE)
        self.timing["checkpoint_s"] += time.perf_counter() - t0
        return final

    def load(self, ckpt: str | Path, trust_checkpoint: bool = False) -> None:
        from terl_ray.core.envs import set_env_rng_state

        ckpt = Path(ckpt)
        if not trust_checkpoint:
            raise untrusted(ckpt)
        st = json.loads((ckpt / STATE_FILE).read_text())
        self.algo.restore_from_path(str((ckpt / ALGO_DIR).resolve()))
        buf = getattr(self.algo, "local_replay_buffer", None)
        if buf is not None and (ckpt / BUFFER_FILE).exists():
            with open(ckpt / BUFFER_FILE, "rb") as fh:
                buf.set_state(pickle.load(fh))
        self.t = int(st["t"])
        self.next_test_t = int(st["next_test_t"])
        self.load_loop_state(st)
        self.train_return = st.get("train_return")
        self.timing = {k: float(v) for k, v in st.get("timing", self.timing).items()}
        set_env_rng_state(self.tester.env, st["test_env_rng"])
        self.queue_resumed(ckpt)

    def stop(self) -> None:
        try:
            self.algo.stop()
        except Exception:  # noqa: BLE001 - best effort at shutdown
            pass


def _drop_empty_logdir(algo) -> None:
    """Outside a Tune-managed Trainable, RLlib's Trainable base makes an empty folder in
    ``~/ray_results``; remove it if it is still empty (nothing is ever written there)."""
    logdir = getattr(algo, "logdir", None)
    try:
        if logdir and Path(logdir).is_dir() and not any(Path(logdir).iterdir()):
            os.rmdir(logdir)
    except OSError:
        pass


def single_agent(cfg: RunConfig) -> RunConfig:
    """The config an RLlib run records: one agent (``terl.pop_size = 1``, ``terl.ratio =
    1.0``, like the TD3 baseline), so config.yaml, the test records (stage 1, individual 0)
    and summary.json agree."""
    from terl_ray.algorithms.config import run_config

    cfg = validate(cfg)
    if cfg.algo not in RLLIB_ALGOS:
        raise ConfigError(f"algo = {cfg.algo!r}: this runs {', '.join(RLLIB_ALGOS)} only")
    return run_config(to_dict(cfg), **{"terl.pop_size": 1, "terl.ratio": 1.0})


def run_rllib(cfg: RunConfig, run_dir: str | Path, resume_from: str | Path | None = None,
              kept_events: int | None = None, on_events: Callable[[list[dict], Path], None] | None = None,
              progress: bool = False, until_t: int | None = None, trust_checkpoint: bool = False) -> dict | None:
    """One PPO/SAC run in this process (Ray must be initialised); writes the run folder.

    ``on_events(new_events, run_dir)`` is called after every iteration (the Tune
    trainable reports through it). With ``resume_from``, the event log is cut back to the
    checkpoint's event count first. ``until_t`` stops early (with a checkpoint) once that
    many steps are done; then nothing is summarised and None is returned, and
    ``resume_from`` = the last checkpoint continues the run. Returns the summary.
    ``trust_checkpoint``: see :class:`RLlibRun` (a resume is refused without it). The run
    holds its folder while it runs (:func:`terl_ray.core.outputs.hold_run_dir`: a folder
    another process is writing raises ConfigError before anything in it changes).
    """
    from terl_ray.core.outputs import hold_run_dir

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    lock = hold_run_dir(run_dir)
    try:
        return _run_rllib(cfg, run_dir, resume_from, kept_events, on_events, progress, until_t, trust_checkpoint)
    finally:
        os.close(lock)


def _run_rllib(cfg: RunConfig, run_dir: Path, resume_from: str | Path | None, kept_events: int | None,
               on_events: Callable[[list[dict], Path], None] | None, progress: bool, until_t: int | None,
               trust_checkpoint: bool) -> dict | None:
    """The body of :func:`run_rllib`, with the run folder held."""
    from terl_ray.core.outputs import (EventLog, RunOutputs, finish_run, plot_learning_curve, read_events,
                                       truncate_events, write_config)

    cfg = single_agent(cfg)
    events_path = run_dir / "events.jsonl"
    if resume_from is not None:
        if not trust_checkpoint:  # before anything is changed in the run folder
            raise untrusted(run_dir)
        if kept_events is None:
            kept_events = int(json.loads((Path(resume_from) / STATE_FILE).read_text())["num_events"])
        truncate_events(events_path, kept_events)
    else:
        write_config(run_dir, cfg)
    run = RLlibRun(cfg, run_dir, resume_from, trust_checkpoint)
    outputs = RunOutputs(run_dir, history=read_events(events_path))  # tests.csv and tb/, as other runs
    log = EventLog(events_path)
    run.sinks.append(log)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.total_steps, initial=min(run.t, cfg.total_steps), unit="step",
                   dynamic_ncols=True, desc=f"{cfg.algo} {cfg.env}")
    stopped = False
    interrupted: list[int] = []
    main_thread = threading.current_thread() is threading.main_thread()
    old_handlers = {}
    if main_thread:  # Ctrl-C / SIGTERM (ray job stop): stop after this iteration, with a checkpoint
        for sig in (signal.SIGINT, signal.SIGTERM):
            old_handlers[sig] = signal.signal(sig, lambda signum, frame: interrupted.append(signum))
    try:
        while not run.done:
            new = run.run_iteration()
            if run.done:
                new += run.finish()
            stopped = (bool(interrupted) or (until_t is not None and run.t >= until_t)) and not run.done
            if run.checkpoint_due() or run.done or stopped:
                new += run.checkpoint(run_dir)
            outputs.add(new)
            if on_events is not None:
                on_events(new, run_dir)
            if bar is not None:
                bar.n = min(run.t, cfg.total_steps)
                bar.refresh()
            if stopped:
                break
    except BaseException:
        outputs.close()
        raise
    finally:
        for sig, h in old_handlers.items():
            signal.signal(sig, h)
        if bar is not None:
            bar.close()
        log.close()
        perf = {"timing": {k: round(v, 2) for k, v in run.timing.items()}}
        run.stop()
    events = read_events(events_path)  # the log as written: the whole truth
    outputs.finish(events)
    if stopped:
        print(f"stopped at t={run.t}; continue with: python -m terl_ray.baselines.rllib --resume {run_dir}",
              flush=True)
        return None
    plot_learning_curve(run_dir, events, f"{cfg.algo.upper()} (RLlib) on {cfg.env} (seed {cfg.seed})")
    wall = events[-1].get("wall_time", 0.0) if events else 0.0
    return finish_run(run_dir, cfg, events, wall, perf=perf["timing"], rllib=resolved_settings(cfg))


# --------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m terl_ray.baselines.rllib",
                                description="One RLlib PPO/SAC baseline run under TERL's test protocol (no Tune).")
    p.add_argument("--algo", choices=list(RLLIB_ALGOS), help="ppo or sac")
    p.add_argument("--env", help="gymnasium id with a Box action space (default Pendulum-v1)")
    p.add_argument("--total-steps", type=int, help="environment steps (default 1,000,000)")
    p.add_argument("--seed", type=int, help="seed (default 0)")
    p.add_argument("--config", help="YAML file of RunConfig fields")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override any config field, e.g. --set rllib.train_batch_size=1024 (repeatable)")
    p.add_argument("--out", help="run folder (default runs/<env>-<algo>-s<seed>-<time>); must not exist")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its newest valid checkpoint "
                   "(needs --trust-checkpoint: RLlib checkpoints are pickles)")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="with --resume: read the checkpoint's pickles (RLlib's format, the replay buffer), which "
                        "can run code; only for a run folder nobody else could write")
    p.add_argument("--address", help="Ray address ('auto' joins a cluster; default $RAY_ADDRESS, else local)")
    p.add_argument("--num-cpus", type=int, default=2, help="CPUs of the local Ray (default 2)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def check_rllib_env(env_id: str, algo: str):
    """:func:`terl_ray.core.envs.check_env` of ``env_id`` for the RLlib ``algo`` baseline: the
    harness runs PPO and SAC on the tasks TERL runs (a flat Box observation, a bounded Box
    action space: its tests unsquash a Gaussian's mean to the action bounds, as TERL's do),
    so it refuses what TERL refuses, in words that name the RLlib algorithm. Raises
    ConfigError (one line); returns the :class:`~terl_ray.core.envs.EnvSpec`."""
    from terl_ray.core.envs import check_env

    return check_env(env_id, who=f"the RLlib {algo.upper()} baseline (continuous control, as TERL)")


def _prepare(argv: list[str] | None) -> tuple[argparse.Namespace, RunConfig, Path, Path | None]:
    from terl_ray.algorithms.config import run_config
    from terl_ray.core.config import load_yaml
    from terl_ray.core.checkpoints import candidates
    from terl_ray.core.config import parse_set
    from terl_ray.core.outputs import check_new_run_dir, default_out

    args = build_parser().parse_args(argv)
    if args.resume:
        clash = [f"--{k.replace('_', '-')}" for k in ("algo", "env", "total_steps", "seed", "config", "out")
                 if getattr(args, k) is not None] + (["--set"] if args.set else [])
        if clash:
            raise ConfigError(f"--resume continues a run with its own config: drop {', '.join(clash)}")
        run_dir = Path(args.resume)
        # What can be told without reading a pickle first, then the question of trust.
        if not run_dir.is_dir():
            raise ConfigError(f"--resume {str(run_dir)!r}: no such run folder" if not run_dir.exists() else
                              f"--resume {str(run_dir)!r} is a file: give the run folder (it holds checkpoints/)")
        from terl_ray.core.outputs import hold_run_dir

        os.close(hold_run_dir(run_dir))  # refused while another process writes it
        if (run_dir / "summary.json").exists():
            raise ConfigError(f"--resume {str(run_dir)!r}: the run is already complete (summary.json exists)")
        if not candidates(run_dir):
            raise CheckpointError(f"--resume {str(run_dir)!r}: no checkpoint in {run_dir}/checkpoints; start a "
                                  "fresh run")
        if not args.trust_checkpoint:
            raise untrusted(run_dir)
        # The newest checkpoint that matches its manifest; damaged newer ones are reported.
        choice = choose(run_dir, trust=True, state_file=STATE_FILE)
        for line in choice.lines():
            print(line, file=sys.stderr)
        set_aside(choice.damaged)
        cfg = validate(from_dict(RunConfig, json.loads((choice.ckpt / "config.json").read_text())))
        return args, cfg, run_dir, choice.ckpt
    base = load_yaml(args.config) if args.config else {}
    flags = {"algo": args.algo, "env": args.env, "total_steps": args.total_steps, "seed": args.seed}
    overrides = {k: v for k, v in flags.items() if v is not None}
    overrides.update(parse_set(args.set))
    cfg = run_config(base, **overrides)
    if cfg.algo not in RLLIB_ALGOS:
        raise ConfigError(f"algo = {cfg.algo!r}: give --algo ppo or --algo sac (TD3/TERL: python -m terl_ray.run)")
    check_rllib_env(cfg.env, cfg.algo)
    run_dir = check_new_run_dir(Path(args.out) if args.out else default_out(cfg))
    if run_dir.exists() and any(run_dir.iterdir()):
        raise ConfigError(f"--out {str(run_dir)!r} already holds a run: pass --resume {run_dir} or a fresh --out")
    return args, cfg, run_dir, None


def main(argv: list[str] | None = None) -> int:
    try:
        args, cfg, run_dir, resume_from = _prepare(argv)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        init_ray(args.address, args.num_cpus)
    except Exception as exc:  # noqa: BLE001 - e.g. a node that timed out during startup
        print(f"error: {start_failure(exc)}", file=sys.stderr)
        return 3
    try:
        run_rllib(cfg, run_dir, resume_from=resume_from, progress=not args.no_progress and sys.stderr.isatty(),
                  trust_checkpoint=args.trust_checkpoint)
    except ConfigError as exc:  # the run folder taken by another process since _prepare
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
