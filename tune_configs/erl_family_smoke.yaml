name: erl_family_smoke
description: >
  A tiny check of the evolutionary baselines that finishes in minutes on 2 cores: ERL
  (TD3 variant), CEM-RL, PDERL (TD3 variant) and ERL-Re2 on Pendulum-v1, 2 seeds each,
  2,000 steps, populations of 4, 32-32 nets (ERL-Re2: a 64-48 encoder, 64-64 critic and
  PeVFA, short rollouts of 50 steps, training from 400 transitions), tests of 2 episodes
  every 500 steps, a checkpoint every 1,000 steps. ERL and PDERL run 4 EA workers + the
  RL agent (5 x 0.18 + 0.1 = 1.0 CPU a trial), ERL-Re2 likewise, CEM-RL 4 workers (0.82
  CPU), so two trials run at once on a 2-core machine.
base:
  env: Pendulum-v1
  total_steps: 2000
  checkpoint_every: 1000
  td3: {learning_starts: 400, hidden_sizes: [32, 32], batch_size: 32, buffer_capacity: 100000}
  terl: {test_every: 500, test_episodes: 2}
  erl: {pop_size: 4}
  cemrl: {pop_size: 4}
  pderl: {pop_size: 4}
  erl_re2: {pop_size: 4, time_steps: 50, train_min_buffer: 400, encoder_sizes: [64, 48], critic_sizes: [64, 64],
            pevfa_sizes: [64, 64], pr: 16, batch_size: 32}
  resources: {cpus_per_individual: 0.18}
grid:
  algo: [erl, cemrl, pderl, erl-re2]
  seed: [0, 1]
smoke:
  total_steps: 2000
  checkpoint_every: 1000
  td3.learning_starts: 400
tune:
  max_concurrent_trials: 2
