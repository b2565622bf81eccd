// `scfl sweep`: a grid of `scfl run`s (methods x seeds x config keys), run as parallel processes,
// each in its own run folder under one sweep folder (docs/experiments.md).
//
//   scfl sweep --config FILE --out SWEEP_DIR [--methods scfl,fed_mappo,...] [--seeds 1-10]
//              [--grid KEY=V1,V2,...]... [--set KEY=VALUE]... [--spec SWEEP.yaml] [--jobs N]
//              [--emit-k8s DIR] [--image IMAGE] [--dry-run] [--no-progress]
//
// Every run is exactly
//   scfl run --config FILE --method M --seed S [--set KEY=VALUE]... --out SWEEP_DIR/<run-id> --no-progress
// (the --set list: the sweep's --set, then the grid point's keys), its stdout and stderr in
// SWEEP_DIR/logs/<run-id>.log. Run ids: <method>-seed<S>, plus -<key>=<value> per grid key (the key's
// last dotted segment when that is unambiguous). A grid key may use `chain.*.` for every phase of the
// config's chain (`chain.*.users.num_users=40,60` sets M of every phase).
//
// Resumable: a run folder is *finished* when it holds the marker SWEEP_DIR/<run-id>/sweep-done.json
// (written by the sweep after `scfl run` exited 0), a config.yaml equal to the resolved config this
// sweep would run, an episodes.csv with one row per episode of the chain and an evaluations.csv. A
// finished run is skipped; a half-done one of this config with a resume state short of the chain's
// end (a run killed or interrupted) is resumed (`scfl run --resume DIR --no-progress`); any other
// existing folder (of another config, or without a usable resume state) is deleted and run again.
// SWEEP_DIR/sweep.json describes the grid and every run (the manifest `scfl report` reads);
// SWEEP_DIR/.lock keeps a second sweep out of the same folder.
//
// Order: the runs left start longest expected time first (cli/sweep_schedule.h: a cost model of
// each run's config scaled by the run times recorded in SWEEP_DIR), and the progress line's ETA is
// the list schedule of what is left under the same model.
#ifndef SCFL_CLI_SWEEP_H_
#define SCFL_CLI_SWEEP_H_

#include <cstdint>
#include <iosfwd>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"

namespace CLI {
class App;
}

namespace scfl::cli {

struct SweepOptions {
  std::string config_path;
  std::string spec_path;                 // sweep YAML (config, methods, seeds, grid, set); flags win
  std::vector<std::string> methods;      // each entry may hold a comma-separated list
  std::string seeds;                     // "1-10", "1,3,5", "1-3,7"; default "1"
  std::vector<std::string> grid;         // "key=v1,v2,..." (commas inside [] or {} do not split)
  std::vector<std::string> sets;         // "key=value", for every run
  std::string out_dir;
  int jobs = 0;                          // 0 = the number of cores
  std::string emit_k8s_dir;              // write the Kubernetes Indexed Job instead of running
  std::string image = "scfl:latest";     // the image of deploy/Dockerfile
  int k8s_parallelism = 0;               // pods at once (0 = min(runs, 20))
  std::string pvc = "scfl-results";      // the PersistentVolumeClaim that holds SWEEP_DIR
  bool dry_run = false;                  // print the runs (finished or not), run nothing
  bool no_progress = false;
  std::string scfl_binary;               // the scfl that runs each `scfl run`; "" = this one
};

// One run of the grid.
struct SweepRun {
  std::string id;
  std::string method;
  uint64_t seed = 0;
  std::vector<std::pair<std::string, std::string>> point;  // grid key (as given) -> value
  std::vector<std::string> sets;      // the --set list of this run (sweep sets, then the point's)
  std::vector<std::string> args;      // the `scfl run` arguments (without the binary)
  std::string dir;                    // SWEEP_DIR/<id>
  std::string resolved_yaml;          // ToYaml of the config this run resolves to
  int expected_episodes = 0;          // rows episodes.csv must have
  double model_seconds = 0;           // the cost model's time of this run (sweep_schedule.h)
};

struct SweepPlan {
  std::string config_path;
  std::string out_dir;
  std::vector<std::string> methods;
  std::vector<uint64_t> seeds;
  std::vector<std::pair<std::string, std::vector<std::string>>> grid;  // key -> values, as given
  std::vector<std::string> sets;
  std::vector<SweepRun> runs;  // grid point major, then seed, then method
};

// Parses "1-10", "3", "1,4,7", "1-3,9" (ascending ranges, no duplicates).
absl::StatusOr<std::vector<uint64_t>> ParseSeeds(const std::string& text);
// Splits "key=v1,v2" into key and values; commas inside [] or {} stay in the value.
absl::StatusOr<std::pair<std::string, std::vector<std::string>>> ParseGridAxis(const std::string& text);

// Builds the plan: reads the spec file (if any), expands methods x seeds x grid and resolves every
// run's config exactly as `scfl run` would, so a bad method, key or value is refused before
// anything runs. Errors (InvalidArgument) name the option, the run and the problem.
absl::StatusOr<SweepPlan> PlanSweep(const SweepOptions& options);

// True if `run`'s folder is finished (see above); otherwise `why` says what is missing.
bool RunFinished(const SweepRun& run, std::string* why);

// True if `run`'s unfinished folder can be resumed: its config.yaml is this run's and its resume
// state parses, is of that config and is short of the chain's end (`episodes_done` gets where).
bool Resumable(const SweepRun& run, int* episodes_done);
// The `scfl run` arguments that resume `run`.
std::vector<std::string> ResumeArgs(const SweepRun& run);

// The manifest: the grid and every run (id, method, seed, point, args); `status_json` (a JSON object,
// or "") goes under "last_sweep". WriteManifest writes it to SWEEP_DIR/sweep.json (atomically).
std::string ManifestJson(const SweepPlan& plan, const std::string& status_json);
absl::Status WriteManifest(const SweepPlan& plan, const std::string& status_json);

// Writes the Kubernetes manifests of the plan into DIR (docs/experiments.md).
absl::Status EmitK8s(const SweepPlan& plan, const SweepOptions& options);

// `scfl sweep`. Returns 0 when every run finished, 1 when some failed (each named with its log),
// 2 for bad input (one line naming the problem), 130 when interrupted.
int RunSweep(const SweepOptions& options, std::ostream& out, std::ostream& err);

// Registers the `sweep` subcommand and its options on `app`; returns it.
CLI::App* AddSweepCommand(CLI::App& app, SweepOptions* options);

}  // namespace scfl::cli

#endif  // SCFL_CLI_SWEEP_H_
