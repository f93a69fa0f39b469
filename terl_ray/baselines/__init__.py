"""Baselines under TERL's test protocol (TERL-SPEC.md, "Reported performance").

- :mod:`terl_ray.baselines.td3`: **TD3 (ours)**, TERL's own coordinator with one
  individual, i.e. the same ``Individual`` / ``TD3Learner`` / ``ReplayBuffer`` code (there
  is no second TD3 implementation).
- :mod:`terl_ray.baselines.rllib`: **PPO** and **SAC** from RLlib (new API stack) with
  RLlib's tuned MuJoCo settings, tested by our own noise-free episodes on a separate test
  environment every ``terl.test_every`` environment steps.

Every baseline writes the shared run-folder format of :mod:`terl_ray.core.outputs`
(``config.yaml``, ``events.jsonl`` with ``test`` records, ``tests.csv``, ``summary.json``)
and reports the same Tune metrics as TERL's trainable. This package imports neither Ray
nor RLlib at import time.
"""

from terl_ray.algorithms.config import RLLIB_ALGOS  # ("ppo", "sac"): the config knows every algo name

__all__ = ["RLLIB_ALGOS"]
