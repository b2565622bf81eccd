#!/usr/bin/env bash
# The main job of `make run`: SCFL on configs/quick.yaml (the full Urban -> Suburban -> Rural chain
# at the paper's sizes, fewer episodes) in the embedded mode. Prints the progress line and, at the
# end, where the run folder is (runs/quick-scfl: config.yaml, episodes.csv, rounds.jsonl,
# checkpoints/). Extra arguments go to `scfl run`, e.g. `make run ARGS="--mode distributed"`.
set -euo pipefail
cd "$(dirname "$0")/.."
exec ./build/bin/scfl run --config configs/quick.yaml --method scfl --mode embedded \
  --out runs/quick-scfl "$@"
