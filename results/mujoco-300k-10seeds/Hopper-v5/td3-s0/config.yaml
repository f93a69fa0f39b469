env: Hopper-v5
total_steps: 300000
seed: 0
algo: td3
schedule: sequential
checkpoint_every: 50000
keep_checkpoints: 2
td3:
  hidden_sizes:
  - 256
  - 256
  actor_lr: 0.0003
  critic_lr: 0.0003
  batch_size: 256
  discount: 0.99
  tau: 0.005
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
  buffer_capacity: 1000000
  learning_starts: 10000
  random_steps: 0
  sample_chunk: 1000
  device: cpu
  torch_threads: 1
  precision: float32
pso:
  w: 0.0
  c1: 1.0
  c2: 1.0
  interval_stage1: 10000
  interval_stage2: 1000
terl:
  pop_size: 1
  ratio: 1.0
  sigma: 0.1
  test_every: 5000
  test_episodes: 5
resources:
  cpus_per_individual: null
  gpus_per_individual: 0.0
  cpus_buffer: 0.0
  placement: SPREAD
  stage2_threads: null
rllib:
  num_env_runners: 0
  num_envs_per_env_runner: 1
  cpus_per_env_runner: 1.0
  num_learners: 0
  cpus_per_learner: 1.0
  gpus_per_learner: 0.0
  cpus_main: 1.0
  torch_threads: 1
  train_batch_size: null
  minibatch_size: null
  num_epochs: null
  lr: null
  learning_starts: null
  updates_per_step: 1.0
  replay_capacity: null
  hidden_sizes: null
