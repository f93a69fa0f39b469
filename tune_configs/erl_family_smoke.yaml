name: erl_family_smoke
description: >
  A tiny check of the evolutionary baselines that finishes in minutes on 2 cores: ERL
  (TD3 variant) and CEM-RL on Pendulum-v1, 2 seeds each, 2,000 steps, populations of 4,
  32-32 nets, tests of 2 episodes every 500 steps, a checkpoint every 1,000 steps.
  ERL runs 4 EA workers + the RL agent (5 x 0.18 + 0.1 = 1.0 CPU a trial), CEM-RL 4
  workers (0.82 CPU), so two trials run at once on a 2-core machine.
base:
  env: Pendulum-v1
  total_steps: 2000
  checkpoint_every: 1000
  td3: {learning_starts: 400, hidden_sizes: [32, 32], batch_size: 32, buffer_capacity: 100000}
  terl: {test_every: 500, test_episodes: 2}
  erl: {pop_size: 4}
  cemrl: {pop_size: 4}
  resources: {cpus_per_individual: 0.18}
grid:
  algo: [erl, cemrl]
  seed: [0, 1]
smoke:
  total_steps: 2000
  checkpoint_every: 1000
  td3.learning_starts: 400
tune:
  max_concurrent_trials: 2
