"""Environment checks: the paper's nine tasks, discrete and unknown ids refused."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from terl_ray.core.config import ConfigError
from terl_ray.core.envs import PAPER_ENVS, check_env, env_rng_state, make_env, set_env_rng_state


def test_nine_paper_envs():
    assert len(PAPER_ENVS) == 9 and len(set(PAPER_ENVS)) == 9


@pytest.mark.parametrize("env_id", PAPER_ENVS)
def test_paper_envs_pass_check_env(env_id):
    spec = check_env(env_id)
    env = gym.make(env_id)
    try:
        assert isinstance(env.action_space, gym.spaces.Box)
        assert spec.env_id == env_id
        assert spec.obs_dim == env.observation_space.shape[0]
        assert spec.act_dim == env.action_space.shape[0]
        np.testing.assert_allclose(spec.act_low, env.action_space.low)
        np.testing.assert_allclose(spec.act_high, env.action_space.high)
        np.testing.assert_allclose(spec.act_scale, (env.action_space.high - env.action_space.low) / 2)
        np.testing.assert_allclose(spec.act_bias, (env.action_space.high + env.action_space.low) / 2)
        assert spec.max_episode_steps == env.spec.max_episode_steps and spec.max_episode_steps > 0
    finally:
        env.close()


def test_pendulum_spec_values():
    spec = check_env("Pendulum-v1")
    assert (spec.obs_dim, spec.act_dim, spec.act_low, spec.act_high, spec.max_episode_steps) == (
        3, 1, (-2.0,), (2.0,), 200)
    np.testing.assert_allclose(spec.act_scale, [2.0])


def test_discrete_action_space_refused():
    with pytest.raises(ConfigError) as exc:
        check_env("CartPole-v1")
    msg = str(exc.value)
    assert "CartPole-v1" in msg and "Discrete" in msg and "Box" in msg


def test_unknown_id_refused_with_a_hint():
    with pytest.raises(ConfigError) as exc:
        check_env("NoSuchEnv-v0")
    msg = str(exc.value)
    assert msg.startswith("unknown environment 'NoSuchEnv-v0'")
    with pytest.raises(ConfigError, match="did you mean.*Pendulum-v1"):
        check_env("Pendulum-v0")


def test_make_env_is_seeded_and_rng_state_round_trips():
    a, b = make_env("Pendulum-v1", 3), make_env("Pendulum-v1", 3)
    oa, _ = a.reset()
    ob, _ = b.reset()
    np.testing.assert_array_equal(oa, ob)  # same seed, same episode stream
    c = make_env("Pendulum-v1", 4)
    assert not np.array_equal(c.reset()[0], make_env("Pendulum-v1", 3).reset()[0])
    s = env_rng_state(a)
    first = a.reset()[0]
    set_env_rng_state(a, s)
    np.testing.assert_array_equal(a.reset()[0], first)
    set_env_rng_state(b, s)  # another env continues a's stream
    np.testing.assert_array_equal(b.reset()[0], first)
