#!/usr/bin/env bash
# The actor check of issue 24 (docs/erl-family.md, "The actors of ERL and PDERL"): ERL (TD3)
# on Hopper-v5, 100,000 steps, seeds 0-2, with TD3's 256-256 ReLU actor (erl.actor: td3)
# and with the authors' 128-128 LayerNorm tanh actor (erl.actor: authors); PDERL the same
# when asked (ALGOS="erl pderl").
#
#   scripts/check_erl_actor.sh [ALGO ACTOR SEED]...   # default: every ERL run not yet in results/
#   ALGOS="erl pderl" scripts/check_erl_actor.sh      # ERL and PDERL
#
# The paper preset otherwise (learning from 10,000 steps, tests of 5 episodes every 5,000
# steps; each test also records the RL agent's own return, tests.csv's rl_return). Runs go
# to runs/erl-actor-100k/<algo>-<actor>-s<seed>/, one at a time (each uses the machine's
# CPUs through its own local Ray; one torch thread per individual); a run with a checkpoint
# is continued with --resume; a finished run's small files go to
# results/erl-actor-100k/Hopper-v5/<algo>-<actor>-s<seed>/ (scripts/collect_result.sh), and a
# run already collected there is skipped.
#
# Cost, per run: ~90,000 TD3 updates of the RL agent (one per step after learning starts at
# 10,000) and 100,000 inference steps plus the tests. Measured 2026-12-18 on the loaded 2-core
# development machine (load average ~8): a 2,000-step in-process ERL run on Hopper-v5 took
# 7.6 CPU-s (one generation, 2,015 steps, cut at the budget; startup of 11 individuals
# included); one TD3 update at batch 256 took 15.3 CPU-ms with TD3's actor and 15.0 with the
# authors' (same critic; 5.1 ms on an idle core, docs/configuration.md). So ~90,000 x 5-15 ms =
# 8-23 CPU-min of updates a run, the rollouts and tests a few CPU-min more; on a quiet
# 2-core machine ERL ran Hopper at 146 env steps/s (docs/erl-family.md, 20k steps), i.e.
# ~12 min wall a run. The 6 ERL runs: ~1.2-2.5 CPU-hours, ~1.2 h wall on a quiet machine;
# PDERL's 6 (152 env steps/s there, plus its distillations): about as much again.
set -euo pipefail
cd "$(dirname "$0")/.."
budget=100000
env=Hopper-v5
runs=()
if [ $# -eq 0 ]; then
  for algo in ${ALGOS:-erl}; do
    for seed in 0 1 2; do
      for actor in td3 authors; do runs+=("$algo $actor $seed"); done
    done
  done
else
  while [ $# -ge 3 ]; do runs+=("$1 $2 $3"); shift 3; done
fi
for r in "${runs[@]}"; do
  read -r algo actor seed <<<"$r"
  case "$algo" in erl|pderl) ;; *) echo "error: algo $algo: use erl or pderl" >&2; exit 2;; esac
  case "$actor" in td3|authors) ;; *) echo "error: actor $actor: use td3 or authors" >&2; exit 2;; esac
  dest="results/erl-actor-100k/$env/$algo-$actor-s$seed"
  out="runs/erl-actor-100k/$env/$algo-$actor-s$seed"
  if [ -f "$dest/summary.json" ]; then echo "skip: $dest is done"; continue; fi
  mkdir -p "$(dirname "$out")"
  exec 9>"$out.lock"
  if ! flock -n 9; then echo "skip: $out is running in another process"; exec 9>&-; continue; fi
  if [ -d "$out/checkpoints" ] && [ ! -f "$out/summary.json" ]; then
    python -m terl_ray.run --resume "$out" --no-progress
  elif [ ! -f "$out/summary.json" ]; then
    python -m terl_ray.run --preset paper --algo "$algo" --env "$env" --total-steps $budget --seed "$seed" \
      --set "$algo.actor=$actor" --set checkpoint_every=25000 --out "$out" --no-progress
  fi
  scripts/collect_result.sh "$out" "$dest"
  exec 9>&-
done
