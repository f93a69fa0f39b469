#!/usr/bin/env bash
# The TERL-vs-TD3 studies at 300,000 steps (docs/reproduction.md): MuJoCo tasks x seeds x
# {TERL (paper preset), TD3 (ours)}.
#
#   scripts/study_mujoco_300k.sh                                   # the 3-seed study (results/mujoco-300k)
#   scripts/study_mujoco_300k.sh --seeds "3 4 5 6 7 8 9" --results results/mujoco-300k-10seeds
#   scripts/study_mujoco_300k.sh --results results/mujoco-300k-10seeds Hopper-v5 terl 3   # one run
#
# Options (before any ENV ALGO SEED triple):
#   --seeds "S ..."     seeds of the default list (default "0 1 2")
#   --envs "E ..."      tasks of the default list (default "Hopper-v5 Walker2d-v5 HalfCheetah-v5")
#   --algos "A ..."     arms of the default list (default "terl td3")
#   --results DIR       where finished runs' small files go (default results/mujoco-300k)
#   --runs DIR          where runs and their checkpoints live (default runs/<basename of --results>)
#   --order seed|task   default list order: every task and arm of a seed before the next seed
#                       (default), or every seed of a task before the next task
#   --budget N          environment steps per run (default 300000)
#
# A run whose results are already in DIR is skipped; a run with a checkpoint under --runs is
# continued with --resume; a finished run's small files are copied to
# DIR/<env>/<algo>-s<seed>/ (scripts/collect_result.sh) with commit.txt: the commit of the
# tree that ran it, then one line per start and the finish, each with the time and the load. The script refuses to start from a tree with uncommitted changes to
# terl_ray/ (that commit would not say what ran): run it from a git worktree of its own at a
# fixed commit, so that work on the main checkout cannot change a run under way.
#
# TERL uses both cores of a 2-core machine in its exploration stage; TD3 is pinned to one
# CPU (resources.cpus_per_individual=1, one torch thread). Two copies of this script can go
# side by side on different runs: a per-run lock makes a copy skip the run the other is doing.
#
# Ray starts its workers at the script's niceness plus RAY_worker_niceness (Ray's default 15,
# capped at 19), so `nice -n 10` alone would run them at 19, level with a test suite at nice
# 19 beside them. The script sets RAY_worker_niceness=0 unless it is set: under `nice -n 10`
# the workers run at 10. It changes no number a run computes.
set -euo pipefail
export RAY_worker_niceness="${RAY_worker_niceness:-0}"
cd "$(dirname "$0")/.."
budget=300000
seeds="0 1 2"
envs="Hopper-v5 Walker2d-v5 HalfCheetah-v5"
algos="terl td3"
results="results/mujoco-300k"
runs_dir=""
order="seed"
while [ $# -gt 0 ]; do
  case "$1" in
    --seeds) seeds="$2"; shift 2 ;;
    --envs) envs="$2"; shift 2 ;;
    --algos) algos="$2"; shift 2 ;;
    --results) results="$2"; shift 2 ;;
    --runs) runs_dir="$2"; shift 2 ;;
    --order) order="$2"; shift 2 ;;
    --budget) budget="$2"; shift 2 ;;
    --*) echo "study: unknown option $1 (see the header of $0)" >&2; exit 2 ;;
    *) break ;;
  esac
done
runs_dir="${runs_dir:-runs/$(basename "$results")}"
case "$order" in seed|task) ;; *) echo "study: --order must be seed or task, not '$order'" >&2; exit 2 ;; esac
for s in $seeds; do
  [[ "$s" =~ ^[0-9]+$ ]] || { echo "study: seed '$s' is not a non-negative integer (--seeds \"3 4 5\")" >&2; exit 2; }
done
for a in $algos; do
  case "$a" in terl|td3) ;; *) echo "study: arm '$a' is not terl or td3" >&2; exit 2 ;; esac
done

commit="$(git rev-parse HEAD 2>/dev/null || echo unknown)"
if [ "$commit" != unknown ] && [ -n "$(git status --porcelain -- terl_ray)" ]; then
  echo "study: terl_ray/ has uncommitted changes, so commit $commit would not say what ran;" \
       "commit them, or run from a clean worktree (git worktree add ../study $commit)" >&2
  exit 2
fi

runs=()
if [ $# -eq 0 ]; then
  if [ "$order" = seed ]; then
    for seed in $seeds; do for env in $envs; do for algo in $algos; do runs+=("$env $algo $seed"); done; done; done
  else
    for env in $envs; do for seed in $seeds; do for algo in $algos; do runs+=("$env $algo $seed"); done; done; done
  fi
else
  while [ $# -ge 3 ]; do runs+=("$1 $2 $3"); shift 3; done
  [ $# -eq 0 ] || { echo "study: runs are ENV ALGO SEED triples; '$*' is left over" >&2; exit 2; }
fi
echo "study: ${#runs[@]} runs, budget $budget, results in $results, runs in $runs_dir, commit $commit"
for r in "${runs[@]}"; do
  read -r env algo seed <<<"$r"
  dest="$results/$env/$algo-s$seed"
  out="$runs_dir/$env/$algo-s$seed"
  if [ -f "$dest/summary.json" ]; then echo "skip: $dest is done"; continue; fi
  mkdir -p "$(dirname "$out")"
  # One process per run: a second copy of this script (another list of runs) skips a run
  # the first one is doing instead of resuming it beside it.
  exec 9>"$out.lock"
  if ! flock -n 9; then echo "skip: $out is running in another process"; exec 9>&-; continue; fi
  if [ -f "$dest/summary.json" ]; then echo "skip: $dest is done"; exec 9>&-; continue; fi
  # $out.commit: the commit a run started at (beside its folder: --out must not exist yet).
  if [ -f "$out.commit" ] && [ "$(head -n1 "$out.commit")" != "$commit" ]; then
    echo "skip: $out was started at commit $(head -n1 "$out.commit"), this tree is $commit;" \
         "resume it from a worktree at that commit" >&2
    exec 9>&-; continue
  fi
  [ -f "$out.commit" ] || echo "$commit" > "$out.commit"
  echo "started $(date -u +%FT%TZ), load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out.commit"
  echo "study: $env $algo seed $seed (started $(date -u +%FT%TZ), load $(cut -d' ' -f1-3 /proc/loadavg))"
  if [ -d "$out/checkpoints" ] && [ ! -f "$out/summary.json" ]; then
    python -m terl_ray.run --resume "$out" --no-progress
  elif [ ! -f "$out/summary.json" ]; then
    if [ "$algo" = td3 ]; then
      python -m terl_ray.run --algo td3 --preset paper --env "$env" --total-steps "$budget" --seed "$seed" \
        --set resources.cpus_per_individual=1 --out "$out" --no-progress
    else
      # One thread for b in stage 2: two spinning OpenMP threads collapse beside any other
      # process on a 2-core machine (docs/configuration.md, benchmarks/threads_under_load.py).
      python -m terl_ray.run --preset paper --env "$env" --total-steps "$budget" --seed "$seed" \
        --set resources.stage2_threads=1 --out "$out" --no-progress
    fi
  fi
  echo "finished $(date -u +%FT%TZ), load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out.commit"
  scripts/collect_result.sh "$out" "$dest"
  cp "$out.commit" "$dest/commit.txt"
  exec 9>&-
done
