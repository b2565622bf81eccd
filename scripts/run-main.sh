#!/usr/bin/env bash
# The main job of `make run`: the reduced reproduction of the paper's Section VI (docs/experiments.md).
# scfl, fed_mappo, fed_mappo_ewc and static_kmeans, seeds 1-3, on configs/reduced.yaml (the paper's
# sizes, 30 episodes per phase), as one `scfl sweep` (embedded runs, 2 at a time, resumable) plus
# `scfl report`, which prints the per-phase summary table (each method's reliability, J_load and
# throughput with the 95 % t-interval over seeds) and the path of report.md (figures/ beside it).
#
#   scripts/run-main.sh [--config FILE] [--out DIR] [--seeds 1-3] [--methods a,b,...] [--jobs N]
#                       [any other scfl sweep option, e.g. --set training.epochs=5]
#   make run ARGS="--seeds 1-5"
set -euo pipefail
cd "$(dirname "$0")/.."
config=configs/reduced.yaml out=runs/reduced seeds=1-3 jobs=2
methods=scfl,fed_mappo,fed_mappo_ewc,static_kmeans
extra=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --config) config=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --seeds) seeds=$2; shift 2 ;;
    --methods) methods=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    *) extra+=("$1"); shift ;;
  esac
done
scfl=${SCFL:-build/bin/scfl}
[[ -x $scfl ]] || { echo "run-main.sh: $scfl not built (make build)" >&2; exit 2; }
start=$(date +%s)
rc=0
"$scfl" sweep --config "$config" --methods "$methods" --seeds "$seeds" --out "$out" --jobs "$jobs" \
  ${extra[@]+"${extra[@]}"} || rc=$?
[[ $rc -eq 2 || $rc -eq 130 ]] && exit $rc   # bad input or interrupted: nothing to report
report_rc=0
"$scfl" report "$out" || report_rc=$?
echo "make run: $(( $(date +%s) - start )) s wall time (sweep exit $rc, report exit $report_rc)"
[[ $rc -ne 0 ]] && exit $rc
exit $report_rc
