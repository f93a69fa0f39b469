"""Environments: the paper's nine tasks, checks on spaces, and seeding.

Any gymnasium id with a continuous (Box) action space is accepted, written whole (with
its version). Unknown or unversioned ids and discrete action spaces are refused with one
clear line, before any expensive work.
"""

from __future__ import annotations

import difflib
import warnings
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from terl_ray.core.config import ConfigError

#: The paper's tasks (Table 2) at current gymnasium versions, with their random-policy scale.
PAPER_ENVS: tuple[str, ...] = (
    "HalfCheetah-v5",
    "Swimmer-v5",
    "Reacher-v5",
    "Hopper-v5",
    "Ant-v5",
    "Walker2d-v5",
    "BipedalWalker-v3",
    "LunarLanderContinuous-v3",
    "Pendulum-v1",
)

MUJOCO_ENVS = PAPER_ENVS[:6]


@dataclass(frozen=True)
class EnvSpec:
    """What the learner needs to know about a task's spaces."""

    env_id: str
    obs_dim: int
    act_dim: int
    act_low: tuple[float, ...]
    act_high: tuple[float, ...]
    max_episode_steps: int | None

    @property
    def act_scale(self) -> np.ndarray:
        """Half the action range per dimension (TD3's ``max_action``)."""
        return (np.asarray(self.act_high) - np.asarray(self.act_low)) / 2.0

    @property
    def act_bias(self) -> np.ndarray:
        """Centre of the action range per dimension."""
        return (np.asarray(self.act_high) + np.asarray(self.act_low)) / 2.0


def _make_raw(env_id: str, **kwargs) -> gym.Env:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return gym.make(env_id, **kwargs)
    except gym.error.DependencyNotInstalled as exc:  # pragma: no cover - depends on install
        raise ConfigError(f"environment {env_id!r} needs a missing package: {exc}") from exc
    except gym.error.Error as exc:  # NameNotFound, VersionNotFound, DeprecatedEnv, ...
        known = sorted(gym.registry.keys())
        close = difflib.get_close_matches(env_id, known, n=3)
        hint = f"did you mean {', '.join(close)}?" if close else f"try one of {', '.join(PAPER_ENVS)}"
        raise ConfigError(f"unknown environment {env_id!r}: {hint}") from exc
    except ImportError as exc:  # pragma: no cover - depends on install
        raise ConfigError(f"environment {env_id!r} needs a missing package ({exc}): pip install terl_ray") from exc


def check_env(env_id: str, who: str = "TERL (TD3)") -> EnvSpec:
    """Validate an environment id and return its :class:`EnvSpec`. ``who``: the method the
    refusals name (the RLlib baselines run on the same tasks and refuse the same spaces).

    Raises:
        ConfigError: unknown or unversioned id, missing dependency, or a non-Box action space.
    """
    env = _make_raw(env_id)
    try:
        picked = env.spec.id if env.spec is not None else None
        if picked is not None and picked != env_id.split(":")[-1]:
            raise ConfigError(f"environment {env_id!r} names no version (gymnasium would pick {picked!r}): give the "
                              f"whole id, e.g. {picked!r}, so that the run records the task it ran")
        a, o = env.action_space, env.observation_space
        if not isinstance(a, gym.spaces.Box):
            raise ConfigError(
                f"environment {env_id!r} has a {type(a).__name__} action space: {who} needs a "
                "continuous Box action space, e.g. Pendulum-v1 or Hopper-v5"
            )
        if not np.all(np.isfinite(a.low)) or not np.all(np.isfinite(a.high)):
            raise ConfigError(f"environment {env_id!r} has an unbounded action space: {who} needs finite bounds")
        if not isinstance(o, gym.spaces.Box) or len(o.shape) != 1:
            raise ConfigError(
                f"environment {env_id!r} has observation space {o}: {who} needs a flat Box observation "
                "(wrap it with gymnasium.wrappers.FlattenObservation)"
            )
        return EnvSpec(
            env_id=env_id,
            obs_dim=int(o.shape[0]),
            act_dim=int(a.shape[0]),
            act_low=tuple(float(x) for x in a.low),
            act_high=tuple(float(x) for x in a.high),
            max_episode_steps=env.spec.max_episode_steps if env.spec else None,
        )
    finally:
        env.close()


def make_env(env_id: str, seed: int, render_mode: str | None = None, spec: EnvSpec | None = None) -> gym.Env:
    """A checked environment whose RNG is seeded once with ``seed``.

    Later resets pass no seed, so the episode stream continues from the env's own
    generator (whose state the checkpoints save, see :func:`env_rng_state`).
    ``render_mode`` (e.g. ``"rgb_array"``, for ``python -m terl_ray.play --video``)
    changes what ``render()`` gives, never the episodes. ``spec``: the run's resolved
    :class:`EnvSpec` of ``env_id`` (:func:`check_env`'s), so the id is not checked again.
    """
    if spec is None or spec.env_id != env_id:
        check_env(env_id)
    env = _make_raw(env_id, **({"render_mode": render_mode} if render_mode else {}))
    env.reset(seed=int(seed))
    env.action_space.seed(int(seed))
    return env


def env_rng_state(env: gym.Env) -> dict:
    """The state of the environment's own random generator (for checkpoints)."""
    return env.unwrapped.np_random.bit_generator.state


def set_env_rng_state(env: gym.Env, state: dict) -> None:
    """Restore the environment's random generator from :func:`env_rng_state`."""
    env.unwrapped.np_random.bit_generator.state = state
