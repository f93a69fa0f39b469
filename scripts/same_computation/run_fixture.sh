#!/usr/bin/env bash
# Does a tree compute what another computed? Two short sequential runs (TD3 (ours), and TERL
# n = 3 through both stages with PSO) on Hopper-v5, from the terl_ray of TREE (a git worktree
# at the commit to check), into OUT/TAG-td3 and OUT/TAG-terl; then compare two trees' runs:
#   scripts/same_computation/run_fixture.sh /path/to/old-worktree old [OUT]
#   scripts/same_computation/run_fixture.sh /path/to/new-worktree new [OUT]
#   python scripts/same_computation/compare_runs.py OUT/old-td3 OUT/new-td3      # tests and events
#   python scripts/same_computation/weights_digest.py OUT/*-td3/checkpoints/*/individuals/0.pt
# The active Python environment must have terl_ray's dependencies. Used on 2026-12-18 to show
# that the 300k study's seeds 0-2 (commits 2865423 ... 91e1fb5) and the 10-seed study (77c5ef7)
# compute the same (docs/reproduction.md, "The 10-seed study").
set -u
tree=$1; tag=$2; out=${3:-/tmp/fx}
mkdir -p "$out"
cd "$tree"
export PYTHONPATH="$tree"
python -c "import terl_ray,sys; print('terl_ray from', terl_ray.__file__)"
rm -rf $out/$tag-td3 $out/$tag-terl
python -m terl_ray.run --algo td3 --env Hopper-v5 --total-steps 4000 --seed 3 --set td3.learning_starts=1000 \
  --set terl.test_every=1000 --set checkpoint_every=0 --set resources.cpus_per_individual=1 --num-cpus 1 --no-progress --out $out/$tag-td3 > $out/$tag-td3.log 2>&1
echo "td3 rc $?"
python -m terl_ray.run --env Hopper-v5 --total-steps 6000 --pop-size 3 --seed 3 --schedule sequential --set td3.learning_starts=1000 \
  --set pso.interval_stage1=1000 --set pso.interval_stage2=500 --set terl.test_every=1000 --set checkpoint_every=0 --num-cpus 2 --no-progress --out $out/$tag-terl > $out/$tag-terl.log 2>&1
echo "terl rc $?"
