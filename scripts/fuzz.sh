#!/usr/bin/env bash
# The long fuzz runs of docs/reliability.md ("Fuzzing"): builds the libFuzzer harnesses with clang,
# ASan and UBSan (the `fuzz` CMake preset, build-fuzz/) and runs each for RUNS iterations (default
# 1,000,000) from its seeds, one after the other, then the live-service mutation loop.
#
#   scripts/fuzz.sh [RUNS] [HARNESS...]      e.g. scripts/fuzz.sh 1000000
#                                                 scripts/fuzz.sh 100000 config_yaml
#
# FUZZ_MAX_LEN=B caps the input size (default 65536). FUZZ_MAX_TIME=S caps each harness at S seconds (libFuzzer -max_total_time; the log then says how
# many iterations were done). Per harness: build-fuzz/fuzz/NAME.log (libFuzzer's output; its last "#N DONE" line is the
# iteration count), a crash or a hang leaves crash-* / timeout-* in build-fuzz/fuzz/NAME/ and makes
# the script exit 1 after the others have run. The corpus grows in build-fuzz/fuzz/corpus/NAME.
set -uo pipefail
cd "$(dirname "$0")/.."
runs=${1:-1000000}
shift || true
harnesses=("$@")
[ ${#harnesses[@]} -eq 0 ] && harnesses=(convert env_requests federation_requests learner_requests
                                         scenario_json config_yaml)
export CCACHE_DIR=${CCACHE_DIR:-$HOME/.ccache}
cmake --preset fuzz >/dev/null || exit 2
cmake --build --preset fuzz >/dev/null || exit 2
out=build-fuzz/fuzz
mkdir -p "$out"
failed=0
for h in "${harnesses[@]}"; do
  corpus=build-fuzz/tests/fuzz/corpus/$h
  mkdir -p "$corpus" "$out/$h"
  start=$(date +%s)
  ASAN_OPTIONS=detect_leaks=0 build-fuzz/bin/fuzz_$h -runs="$runs" -max_len="${FUZZ_MAX_LEN:-65536}" -timeout=10 \
    -rss_limit_mb=4096 -artifact_prefix="$out/$h/" -print_final_stats=1 \
    ${FUZZ_MAX_TIME:+-max_total_time=$FUZZ_MAX_TIME} "$corpus" \
    > "$out/$h.log" 2>&1
  rc=$?
  secs=$(( $(date +%s) - start ))
  done_line=$(grep -E '^#[0-9]+[[:space:]]+DONE' "$out/$h.log" | tail -1)
  crashes=$(ls "$out/$h"/crash-* 2>/dev/null | wc -l)
  hangs=$(ls "$out/$h"/timeout-* 2>/dev/null | wc -l)
  echo "$h: rc $rc, ${done_line:-no DONE line}, crashes $crashes, hangs $hangs, ${secs} s"
  [ $rc -ne 0 ] && failed=1
done
exit $failed
