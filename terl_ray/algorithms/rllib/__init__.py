"""PPO and SAC through RLlib: their config section (:mod:`.config`, ``rllib``). Their
driver needs Ray and lives at the Ray edge, :mod:`terl_ray.baselines.rllib`."""
