name: ablations_300k
description: >
  The paper's Figure 5 ablations and the copy-rule reading, at the 300k budget of the
  MuJoCo study (docs/ablations.md): Hopper-v5 and Walker2d-v5 x seeds 0-4 x three
  variants of TERL, every other setting the paper preset (n = 5, PSO w = 0, c1 = c2 = 1,
  intervals 10,000 / 1,000, tests of 5 episodes every 5,000 steps, parallel schedule):
  exploration-only (ratio 1.0: stage 2 never starts), exploitation-only (ratio 0.0:
  stage 2 from t = 0, b = 0 the one trained individual) and own-best (terl.copy_rule
  own_best: the exploitation-stage prose's copy rule). 30 trials. The TERL reference arm
  is seeds 0-4 of the 10-seed study (results/mujoco-300k, results/mujoco-300k-10seeds),
  TD3 likewise. Each trial reserves 1 CPU (5 x 0.18 + 0.1 for its driver), so two run at
  once on a 2-core machine (--num-cpus 2, the default), as two study runs do side by side.
  Export: python -m terl_ray.tune tune_configs/ablations_300k.yaml --export results/ablations-300k
base:
  total_steps: 300000
  checkpoint_every: 50000
  # As the study's TERL runs (scripts/study_mujoco_300k.sh): one torch thread for b in
  # stage 2, since two trials share the 2 cores (docs/configuration.md).
  resources: {stage2_threads: 1}
grid:
  seed: [0, 1, 2, 3, 4]       # seed first: a partly run grid has whole seeds of every variant
  env: [Hopper-v5, Walker2d-v5]
variants:                     # each changes one field of the paper preset
  exploration-only: {terl.ratio: 1.0}
  exploitation-only: {terl.ratio: 0.0}
  own-best: {terl.copy_rule: own_best}
tune:
  max_concurrent_trials: 2
  cpus_per_individual: 0.18
