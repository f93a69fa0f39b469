"""Integration-test helpers; the session-wide Ray fixture is in tests/conftest.py."""


import pytest

TINY = {
    "env": "Pendulum-v1",
    "total_steps": 2400,
    "seed": 3,
    "checkpoint_every": 1200,
    "td3": {"learning_starts": 400, "hidden_sizes": [32, 32], "batch_size": 32},
    "terl": {"pop_size": 3, "test_every": 600, "test_episodes": 2},
}


@pytest.fixture
def tiny_cfg():
    """A validated tiny config; pass overrides as dotted keys."""
    from terl_ray.algorithms.config import run_config

    def make(**overrides):
        return run_config(TINY, **overrides)

    return make
