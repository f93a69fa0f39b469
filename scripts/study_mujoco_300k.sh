#!/usr/bin/env bash
# The TERL-vs-TD3 study of results/mujoco-300k (README, "Reproduction"): 3 MuJoCo tasks x
# seeds 0-2 x {TERL (paper preset), TD3 (ours)}, 300,000 steps each.
#
#   scripts/study_mujoco_300k.sh [ENV ALGO SEED]...   # default: every run not yet in results/
#
# A run whose results are already committed is skipped; a run with a checkpoint in
# runs/mujoco-300k is continued with --resume; a finished run's small files are copied to
# results/mujoco-300k/<env>/<algo>-s<seed>/ (scripts/collect_result.sh). Runs go one at a
# time: TERL uses both cores of a 2-core machine; TD3 is pinned to one CPU
# (resources.cpus_per_individual=1, one torch thread) so two TD3 runs can go side by side
# (start two copies of this script with different runs; a run one copy is doing, the other skips).
set -euo pipefail
cd "$(dirname "$0")/.."
budget=300000
runs=()
if [ $# -eq 0 ]; then
  for env in Hopper-v5 Walker2d-v5 HalfCheetah-v5; do
    for seed in 0 1 2; do
      for algo in terl td3; do runs+=("$env $algo $seed"); done
    done
  done
else
  while [ $# -ge 3 ]; do runs+=("$1 $2 $3"); shift 3; done
fi
for r in "${runs[@]}"; do
  read -r env algo seed <<<"$r"
  dest="results/mujoco-300k/$env/$algo-s$seed"
  out="runs/mujoco-300k/$env/$algo-s$seed"
  if [ -f "$dest/summary.json" ]; then echo "skip: $dest is done"; continue; fi
  mkdir -p "$(dirname "$out")"
  # One process per run: a second copy of this script (another list of runs) skips a run
  # the first one is doing instead of resuming it beside it.
  exec 9>"$out.lock"
  if ! flock -n 9; then echo "skip: $out is running in another process"; exec 9>&-; continue; fi
  if [ -f "$dest/summary.json" ]; then echo "skip: $dest is done"; exec 9>&-; continue; fi
  if [ -d "$out/checkpoints" ] && [ ! -f "$out/summary.json" ]; then
    python -m terl_ray.run --resume "$out" --no-progress
  elif [ ! -f "$out/summary.json" ]; then
    if [ "$algo" = td3 ]; then
      python -m terl_ray.run --algo td3 --preset paper --env "$env" --total-steps $budget --seed "$seed" \
        --set resources.cpus_per_individual=1 --out "$out" --no-progress
    else
      # One thread for b in stage 2: two spinning OpenMP threads collapse beside any other
      # process on a 2-core machine (docs/configuration.md, benchmarks/threads_under_load.py).
      python -m terl_ray.run --preset paper --env "$env" --total-steps $budget --seed "$seed" \
        --set resources.stage2_threads=1 --out "$out" --no-progress
    fi
  fi
  scripts/collect_result.sh "$out" "$dest"
  exec 9>&-
done
