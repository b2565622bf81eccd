#!/usr/bin/env bash
# The SPEC 9 learning protocol, rerunnable: trains every method on every seed of one candidate
# (a config plus --set overrides), lets each run evaluate itself frozen at the end of every phase
# (greedy, evaluations.csv), adds the sampled evaluations with `scfl eval --sampled`, and writes the
# markdown table of scripts/learning_report.py for every candidate found under OUT.
#
#   scripts/learning-report.sh [--config configs/paper.yaml] [--seeds 1-5] [--label NAME]
#       [--methods scfl,fed_mappo,kmeans_flying,static_kmeans] [--out runs/learning] [--jobs 2]
#       [--set key=value ...]
#
# Finished runs (their evaluations.csv has the rows of every phase) are kept, so the script resumes.
# Writes OUT/report.md (all candidates under OUT) and prints its path.
set -euo pipefail
cd "$(dirname "$0")/.."
all_args="$*"
config=configs/paper.yaml seeds=1-5 label=default out=runs/learning jobs=2
methods=scfl,fed_mappo,kmeans_flying,static_kmeans
sets=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --config) config=$2; shift 2 ;;
    --seeds) seeds=$2; shift 2 ;;
    --label) label=$2; shift 2 ;;
    --methods) methods=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --set) sets+=("$2"); shift 2 ;;
    *) echo "learning-report.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
scfl=${SCFL:-build/bin/scfl}  # SCFL=PATH: a frozen binary, so that builds during a long protocol do not change it
[[ -x $scfl ]] || { echo "learning-report.sh: $scfl not built (make build)" >&2; exit 2; }
if [[ $seeds =~ ^([0-9]+)-([0-9]+)$ ]]; then
  seed_list=$(seq "${BASH_REMATCH[1]}" "${BASH_REMATCH[2]}")
else
  seed_list=${seeds//,/ }
fi
dir=$out/$label
mkdir -p "$dir"
{ echo -n "config $config"; for s in "${sets[@]}"; do echo -n ", --set $s"; done; echo; } > "$dir/overrides.txt"
set_args=()
for s in "${sets[@]}"; do set_args+=(--set "$s"); done
start=$(date +%s)
one_run() {  # method seed
  local m=$1 s=$2 run=$dir/$1-seed$2
  if [[ -f $run/done ]]; then return 0; fi
  rm -rf "$run"
  "$scfl" run --config "$config" --method "$m" --seed "$s" --out "$run" --no-progress \
    "${set_args[@]}" > "$run.log" 2>&1 || { echo "FAILED: $m seed $s (see $run.log)" >&2; return 1; }
  if [[ $m != static_kmeans && $m != kmeans_flying ]]; then
    local phases
    # The chain's phases, in order, from the run's own evaluations (column 4).
    phases=$(tail -n +2 "$run/evaluations.csv" | cut -d, -f4 | awk '!seen[$0]++')
    for p in $phases; do
      "$scfl" eval --run "$run" --checkpoint "$p" --phase "$p" --sampled --out "$run/sampled-$p.csv"
      "$scfl" eval --run "$run" --untrained --phase "$p" --sampled --out "$run/sampled-untrained-$p.csv"
    done
  fi
  touch "$run/done"
  echo "done: $label $m seed $s"
}
pids=()
for m in ${methods//,/ }; do
  for s in $seed_list; do
    one_run "$m" "$s" &
    pids+=($!)
    while [[ $(jobs -rp | wc -l) -ge $jobs ]]; do sleep 0.5; done
  done
done
fail=0
for p in "${pids[@]}"; do wait "$p" || fail=1; done
echo "wall time: $(( $(date +%s) - start )) s for $label" | tee -a "$dir/overrides.txt"
python3 scripts/learning_report.py "$out" --title "Learning report ($out)" \
  --command "scripts/learning-report.sh $all_args" > "$out/report.md"
echo "report: $out/report.md"
exit $fail
