#!/usr/bin/env bash
# make run's job (scripts/run-main.sh: sweep + report) on the smoke config, 2 seeds: it must print
# the per-phase summary table of the four methods and the path of report.md, and write the report.
# Usage: make_run_test.sh SOURCE_DIR SCFL_BINARY
set -euo pipefail
src=$1 bin=$2
out=$(mktemp -d)/make-run
log=$out.log
SCFL=$bin "$src/scripts/run-main.sh" --config "$src/configs/smoke.yaml" --out "$out" --seeds 1-2 \
  --set env.horizon=5 > "$log" 2>&1 || { cat "$log"; echo "make_run_test: run-main.sh failed"; exit 1; }
fail() { cat "$log"; echo "make_run_test: $1"; exit 1; }
grep -q '^| phase | method | seeds | reliability P_cov | J_load | throughput (Mbit/s) |$' "$log" || fail "no summary table"
for m in scfl fed_mappo fed_mappo_ewc static_kmeans; do
  for p in urban suburban rural; do
    grep -q "^| $p | $m | 2 | " "$log" || fail "no row for $m on $p"
  done
done
grep -q "^report: $out/report.md" "$log" || fail "no report path"
[[ -s $out/report.md ]] || fail "no report.md"
[[ -s $out/tidy/paired.csv ]] || fail "no paired.csv"
echo "make_run_test: ok"
