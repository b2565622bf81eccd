#!/usr/bin/env bash
# The measured bounds of docs/reliability.md ("Bounds", "Under hostile input"): the peak RSS and
# threads of scfl-env, scfl-federation and scfl-learner under issue 10's hostile cases. Runs, from
# an existing build (cmake --build build):
#   build/bin/scfl-hostile          every case, each against a freshly started service: 2,000 idle
#                                   streams, 400 MB requests (one, and 8 at once), 10,000 EndTask
#                                   calls, a million-user EvaluateDeployment, a flood of Act feedback
#   build/bin/scfl-rpc-mutate       REQUESTS mutated / random / raw requests per RPC (default 2000),
#                                   then each service's peak RSS and threads
#   build/bin/scfl-load             64 learners x 20 rounds and 8 stuck clients against a federation
# and prints their tables. Logs (and the services' stderr) in $HOSTILE_OUT (default build/hostile/).
# Exit 1 when a tool reported a failure (a service died, a wrong code, a round lost).
#
#   scripts/hostile-bounds.sh [REQUESTS]
set -uo pipefail
cd "$(dirname "$0")/.."
requests=${1:-2000}
bin=build/bin
out=${HOSTILE_OUT:-build/hostile}
mkdir -p "$out"
for b in scfl-hostile scfl-rpc-mutate scfl-load scfl-env scfl-federation scfl-learner; do
  [ -x "$bin/$b" ] || { echo "hostile-bounds: $bin/$b is missing; build first" >&2; exit 2; }
done
failed=0
echo "## scfl-hostile"
"$bin/scfl-hostile" 2> "$out/hostile.err" | tee "$out/hostile.md" || failed=1
echo
echo "## scfl-rpc-mutate --requests $requests"
start=$(date +%s)
"$bin/scfl-rpc-mutate" --requests "$requests" > "$out/mutate.md" 2> "$out/mutate.err" || failed=1
grep -E "RSS|RPCs," "$out/mutate.md"
echo "($(( $(date +%s) - start )) s; the per-RPC table in $out/mutate.md)"
echo
echo "## scfl-load --learners 64 --rounds 20 --stalled 8 --idle-timeout 5"
"$bin/scfl-load" --learners 64 --rounds 20 --stalled 8 --idle-timeout 5 2> "$out/load.err" \
  | tee "$out/load.txt" || failed=1
exit $failed
