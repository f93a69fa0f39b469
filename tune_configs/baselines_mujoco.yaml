name: baselines_mujoco
description: >
  The baselines of the paper's Table 2, MuJoCo half, under TERL's test protocol (5
  noise-free test episodes every 5,000 steps on a separate test env): TD3 (ours: TERL's
  coordinator with one individual, the same learner code), and PPO from RLlib with
  RLlib's tuned MuJoCo settings (terl_ray/baselines/rllib.py), x six tasks x 5 seeds,
  1M steps each (SAC is left out, see grid). 60 trials; each takes about one CPU (td3:
  1 individual + 0.1 driver; ppo/sac: one bundle, sampling on its own EnvRunner,
  rllib.num_env_runners = 0).
base:
  total_steps: 1000000
  checkpoint_every: 50000
  schedule: sequential        # td3: one individual, nothing to overlap; tests exactly when due
grid:
  # sac is left out: RLlib SAC at one update per step runs at ~7 env steps/s on the
  # development machine (docs/baselines.md: profile and measurements), i.e. ~40 h per 1M-step
  # trial; RLlib's own options do not get it to a usable speed. Add it back by hand
  # (algo: [td3, ppo, sac]) where that is affordable.
  algo: [td3, ppo]
  env: [HalfCheetah-v5, Swimmer-v5, Reacher-v5, Hopper-v5, Ant-v5, Walker2d-v5]
  seed: [0, 1, 2, 3, 4]
smoke:                        # with --smoke (plus the generic shrink of every grid)
  rllib.hidden_sizes: [32, 32]
  rllib.train_batch_size: 500
  rllib.minibatch_size: 32
tune:
  cpus_per_individual: 1.0
