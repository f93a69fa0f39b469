#!/usr/bin/env bash
# Copy a finished run's small result files into the repository's results tree:
#   scripts/collect_result.sh RUN_DIR results/mujoco-300k/Hopper-v5/td3-s0
# config.yaml, tests.csv, summary.json and the event log (gzipped); never checkpoints.
set -euo pipefail
run="$1"; dest="$2"
[ -f "$run/summary.json" ] || { echo "error: $run has no summary.json: the run is not finished (continue it with --resume)" >&2; exit 2; }
mkdir -p "$dest"
cp "$run/config.yaml" "$run/tests.csv" "$run/summary.json" "$dest/"
gzip -9 -c "$run/events.jsonl" > "$dest/events.jsonl.gz"
[ -f "$run/learning_curve.png" ] && cp "$run/learning_curve.png" "$dest/" || true
echo "collected $run -> $dest ($(du -sh "$dest" | cut -f1))"
