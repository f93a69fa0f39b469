name: baselines_classic
description: >
  The baselines of the paper's Table 2, classic-control half: TD3 (ours) and PPO
  (RLlib, tuned MuJoCo settings) on BipedalWalker-v3, LunarLanderContinuous-v3 and
  Pendulum-v1 x 5 seeds, 1M steps each, tested like TERL (SAC is left out, see grid).
  30 trials of about one CPU.
base:
  total_steps: 1000000
  checkpoint_every: 50000
  schedule: sequential
grid:
  # sac is left out: RLlib SAC at one update per step runs at ~7 env steps/s on the
  # development machine (docs/baselines.md: profile and measurements), i.e. ~40 h per 1M-step
  # trial; RLlib's own options do not get it to a usable speed. Add it back by hand
  # (algo: [td3, ppo, sac]) where that is affordable.
  algo: [td3, ppo]
  env: [BipedalWalker-v3, LunarLanderContinuous-v3, Pendulum-v1]
  seed: [0, 1, 2, 3, 4]
smoke:
  rllib.hidden_sizes: [32, 32]
  rllib.train_batch_size: 500
  rllib.minibatch_size: 32
tune:
  cpus_per_individual: 1.0
