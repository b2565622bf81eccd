#!/usr/bin/env bash
# scfl sweep killed (SIGKILL) mid-way and started again finishes only the missing runs, and the
# report is the same as an uninterrupted sweep's (tidy CSVs and report.md byte for byte, but for
# the folder's name). Usage: sweep_kill_test.sh SOURCE_DIR SCFL_BINARY
set -euo pipefail
src=$1 bin=$2
tmp=$(mktemp -d)
args=(--config "$src/configs/smoke.yaml" --methods scfl,fed_mappo --seeds 1-4 --set env.horizon=10
      --set chain.0.episodes=6 --jobs 1 --no-progress)
fail() { echo "sweep_kill_test: $1"; exit 1; }
"$bin" sweep "${args[@]}" --out "$tmp/a" > "$tmp/a.log" 2>&1 || { cat "$tmp/a.log"; fail "uninterrupted sweep failed"; }
"$bin" sweep "${args[@]}" --out "$tmp/b" > "$tmp/b.log" 2>&1 &
pid=$!
for _ in $(seq 1 400); do  # until the second run has a marker, then kill -9 mid-way
  n=$(find "$tmp/b" -name sweep-done.json 2>/dev/null | wc -l || true)
  [[ $n -ge 2 ]] && break
  sleep 0.02
done
kill -KILL $pid 2>/dev/null || true
wait $pid 2>/dev/null || true
done_before=$(find "$tmp/b" -name sweep-done.json | wc -l)
[[ $done_before -ge 2 && $done_before -lt 8 ]] || fail "killed at $done_before of 8 runs (want 2..7)"
"$bin" sweep "${args[@]}" --out "$tmp/b" > "$tmp/b2.log" 2>&1 || { cat "$tmp/b2.log"; fail "resumed sweep failed"; }
grep -q "$done_before already finished, $((8 - done_before)) to run" "$tmp/b2.log" || { cat "$tmp/b2.log"; fail "did not resume"; }
"$bin" report "$tmp/a" --no-figures --quiet > /dev/null
"$bin" report "$tmp/b" --no-figures --quiet > /dev/null
diff -r "$tmp/a/tidy" "$tmp/b/tidy" || fail "tidy CSVs differ"
diff <(sed "s#$tmp/a#DIR#g" "$tmp/a/report.md") <(sed "s#$tmp/b#DIR#g" "$tmp/b/report.md") || fail "report.md differs"
rm -rf "$tmp"
echo "sweep_kill_test: ok (killed after $done_before of 8 runs)"
