#!/usr/bin/env bash
# The main job of `make run` on the embedded default. Until the training platform lands this is the
# simulator demo: the example deployments and a random policy through Urban -> Suburban -> Rural.
set -euo pipefail
cd "$(dirname "$0")/.."
exec ./build/bin/scfl demo --examples configs/examples --seed 1 --users 100 --episodes 1
