name: paper_erl
description: >
  The evolutionary baselines of the paper's Table 2 under TERL's protocol, for a cluster:
  ERL (TD3 variant), CEM-RL, PDERL (TD3 variant) and ERL-Re2 on the paper's nine tasks x 5
  seeds, 1M steps each, every default of the authors' code (ERL's and PDERL's per-task
  elite fraction, episodes per fitness and synchronisation period; CEM-RL's es_grad.py /
  sepCEM settings; PDERL's genetic memory, distillation and proximal mutation; ERL-Re2's
  run.sh settings, its learner and warm-up of 10,000 random steps) with TERL's TD3 learner
  (ERL-Re2: its own) and tests (5 noise-free episodes every 5,000 steps). 180 trials: ERL
  and PDERL take 11 CPUs a trial (10 EA workers + the RL agent), CEM-RL 10 (one per
  member), ERL-Re2 6 (5 heads' workers + the RL agent), plus 0.1 for each trial's driver.
  A run ends after the generation that reaches 1M steps.
base:
  total_steps: 1000000
  checkpoint_every: 50000
grid:
  algo: [erl, cemrl, pderl, erl-re2]
  env: [HalfCheetah-v5, Swimmer-v5, Reacher-v5, Hopper-v5, Ant-v5, Walker2d-v5,
        BipedalWalker-v3, LunarLanderContinuous-v3, Pendulum-v1]
  seed: [0, 1, 2, 3, 4]
tune:
  cpus_per_individual: 1.0
