"""Unit tests of :class:`terl_ray.loops.individual.Individual` (no Ray): what goes into the
buffer, with which noise, and what never does."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from terl_ray.core.buffer import ReplayBuffer
from terl_ray.algorithms.config import run_config
from terl_ray.core.errors import NonFiniteError
from terl_ray.loops.individual import Individual


class RecordingBuffer(ReplayBuffer):
    """A real buffer that also keeps every episode it was offered."""

    def __init__(self, obs_dim, act_dim):
        super().__init__(obs_dim, act_dim, 100_000)
        self.offered = []

    def add_episode(self, episode, key=None, fitness=0.0):
        self.offered.append({k: np.array(v) for k, v in episode.items()})
        return super().add_episode(episode, key, fitness)


def make(env="Pendulum-v1", **over):
    cfg = run_config(env=env, seed=5, **{"td3.hidden_sizes": [32, 32], "td3.batch_size": 16,
                                         "td3.learning_starts": 1, **over})
    ind = Individual(0, cfg, None)
    buf = RecordingBuffer(ind.spec.obs_dim, ind.spec.act_dim)
    ind.set_buffer(buf)
    return ind, buf


def test_time_limit_truncation_stores_term_0():
    ind, buf = make("Pendulum-v1")  # never terminates: every episode ends by the 200-step limit
    _, steps = ind.evaluate()
    assert steps == 200
    assert buf.offered[0]["term"].sum() == 0.0


def test_real_termination_stores_term_1_on_the_last_step_only():
    ind, buf = make("Hopper-v5")
    for _ in range(5):  # uniform random actions make the hopper fall well before 1,000 steps
        _, steps = ind.evaluate(random_actions=True)
        term = buf.offered[-1]["term"][:, 0]
        assert steps < 1000
        assert term[-1] == 1.0 and term[:-1].sum() == 0.0


def test_evaluate_adds_gaussian_noise_of_sigma_times_max_action():
    ind, buf = make("Pendulum-v1", **{"terl.sigma": 0.1})
    rng = copy.deepcopy(ind.rng)  # the individual's generator, cloned before the episode
    ind.evaluate()
    ep = buf.offered[0]
    max_action = float(np.asarray(ind.spec.act_high)[0])
    # An independent re-implementation of Algorithm 2's action: the noise-free actor plus
    # N(0, (sigma * max_action)^2), clipped to the bounds.
    clean = np.stack([ind.learner.act(o) for o in ep["obs"]])
    want = np.clip(clean + rng.normal(0.0, 1.0, size=clean.shape).astype(np.float32) * 0.1 * max_action,
                   ind.spec.act_low, ind.spec.act_high)
    np.testing.assert_allclose(ep["act"], want, rtol=0, atol=1e-6)
    assert np.abs(ep["act"] - clean).max() > 1e-3  # there really was noise


def test_test_is_noise_free_and_writes_nothing_to_the_buffer():
    ind, buf = make("Pendulum-v1", **{"terl.sigma": 0.5})
    seen = []
    step = ind.test_env.step

    def spy(a):
        seen.append((obs_now[0].copy(), np.array(a)))
        out = step(a)
        obs_now[0] = out[0]
        return out

    reset = ind.test_env.reset
    obs_now = [None]

    def spy_reset(*a, **k):
        out = reset(*a, **k)
        obs_now[0] = out[0]
        return out

    ind.test_env.step, ind.test_env.reset = spy, spy_reset
    returns = ind.test(2)
    assert len(returns) == 2 and len(seen) == 400
    for o, a in seen:
        np.testing.assert_array_equal(a, ind.learner.act(o))  # exactly the deterministic actor
    assert buf.offered == [] and len(buf) == 0


def test_random_steps_take_uniform_actions_from_the_individual_generator():
    ind, buf = make("Pendulum-v1")
    rng = copy.deepcopy(ind.rng)
    ind.evaluate(random_actions=True)
    low, high = np.asarray(ind.spec.act_low, np.float32), np.asarray(ind.spec.act_high, np.float32)
    want = np.stack([rng.uniform(low, high).astype(np.float32) for _ in range(200)])
    np.testing.assert_array_equal(buf.offered[0]["act"], want)
    a = buf.offered[0]["act"]
    assert a.min() >= low.min() and a.max() <= high.max() and a.std() > 0.8  # uniform on [-2, 2]: std 1.15


# --------------------------------------------------------------------------- non-finite


def _poison(ind, value=np.nan):
    flat = ind.learner.get_actor_flat()
    flat[3] = value
    ind.learner.set_actor_flat(flat)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_actor_never_reaches_the_buffer(value):
    ind, buf = make("Pendulum-v1")
    ind.evaluate()
    before = len(buf)
    _poison(ind, value)
    with pytest.raises(NonFiniteError) as exc:
        ind.evaluate()
    assert exc.value.individual == 0 and "action" in exc.value.quantity
    assert len(buf) == before and len(buf.offered) == 1
    with pytest.raises(NonFiniteError, match="test"):
        ind.test(1)
    with pytest.raises(NonFiniteError, match="actor weights"):
        ind.get_actor()  # what PSO and the stage-2 copy read


def test_set_actor_refuses_non_finite_weights():
    ind, _ = make("Pendulum-v1")
    before = ind.learner.get_actor_flat()
    bad = before.copy()
    bad[0] = np.inf
    with pytest.raises(NonFiniteError, match="received"):
        ind.set_actor(bad)
    np.testing.assert_array_equal(ind.learner.get_actor_flat(), before)


def test_diverging_learning_rate_is_caught_in_training():
    ind, buf = make("Pendulum-v1", **{"td3.critic_lr": 1e30, "td3.actor_lr": 1e30})
    ind.evaluate()
    with pytest.raises(NonFiniteError) as exc:
        ind.train(200)
    assert exc.value.quantity in ("critic_loss", "actor_loss", "actor weights")


# --------------------------------------------------------------------------- idempotence


def test_an_episode_offered_twice_under_one_key_is_added_once():
    ind, buf = make("Pendulum-v1")
    f1, s1 = ind.evaluate(key=(0, 0))
    f2, s2 = ind.evaluate(key=(0, 0))  # a retried call: another episode, the same key
    assert (f2, s2) == (f1, s1)  # the first episode's result, not the rerun's
    assert len(buf) == s1 == 200 and len(buf.offered) == 2
    ind.evaluate(key=(0, 1))
    assert len(buf) == 400
