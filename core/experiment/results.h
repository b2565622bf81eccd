// What a run writes (SPEC 9): one row per episode (episodes.csv), one JSON object per federated round
// (rounds.jsonl), the resolved configuration (config.yaml) and checkpoints, all in one run folder:
//
//   DIR/config.yaml            ToYaml(config): every key with its effective value
//   DIR/run.json               version, git commit (core/common/version.h), creation time (UTC),
//                              method, seed
//   DIR/episodes.csv           EpisodesCsvHeader() then one EpisodeCsvLine per episode
//   DIR/rounds.jsonl           one RoundJsonLine per federated round
//   DIR/evaluations.csv        EvaluationsCsvHeader() then one line per frozen-policy evaluation
//                              episode at the end of every phase (core/experiment/evaluation.h)
//   DIR/checkpoints/<task>.ckpt  binary checkpoints (e.g. GbsServer::Save() at a task end)
//   DIR/replay.<g>.log         Fed-MADDPG's replay transitions, for the resume state of an
//                              embedded run (core/experiment/resume.h)
//
// Doubles are written so that they read back bit-exactly (%.17g in the CSV, nlohmann_json's shortest
// round-trip form in the JSON), so two runs that agree bit for bit give byte-identical files.
#ifndef SCFL_CORE_EXPERIMENT_RESULTS_H_
#define SCFL_CORE_EXPERIMENT_RESULTS_H_

#include <cstdint>
#include <fstream>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/env/network.h"
#include "core/env/swarm_env.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/resume.h"

namespace scfl::experiment {

struct RunConfig;  // core/experiment/config.h

// One episode's results (one row of the per-episode CSV).
struct EpisodeRow {
  std::string method;
  uint64_t seed = 0;
  std::string phase;
  int episode = 0;           // 0-based over the chain
  int episode_in_phase = 0;
  int num_users = 0;         // M
  env::Kpis kpis;            // the five KPIs averaged over the episode's steps
  double total_reward = 0;   // sum over steps of sum_i w . r_i
  double energy_j = 0;       // sum over steps and UAVs of (P_fly + P_tx) dt
  int violations = 0;        // C1/C2 clips + C3 cancellations over the episode
  int rounds = 0;            // federated rounds applied during the episode (with
                             // training.rollout_envs > 1: its group's, on the group's first row)
};

// One frozen-policy evaluation episode (one row of evaluations.csv, SPEC 9).
struct EvaluationRow {
  std::string after_task;  // the task after which the policy was saved
  std::string policy;      // "trained" or "untrained"
  EpisodeRow episode;      // method, seed, phase, episode = evaluation episode index, KPIs
};

// Adds one step's outcome to an episode's sums (KPIs, reward, energy, violations).
void AddStep(const env::StepResult& step, EpisodeRow* row);
// Turns the sums of `steps` steps into the row: the KPIs become their mean over the steps.
void FinishEpisode(int steps, EpisodeRow* row);

// Returns the episodes.csv header line (no newline):
// method,seed,phase,episode,episode_in_phase,num_users,throughput_mbps,jfi_rate,coverage,
// min_qos_mbps,jfi_load,total_reward,energy_j,violations,rounds
std::string EpisodesCsvHeader();

// Returns the CSV line of `row` (no newline), doubles with %.17g. Method and phase names are written
// as they are when they contain no ',', '"' or line break, else quoted as RFC 4180 says.
std::string EpisodeCsvLine(const EpisodeRow& row);

// Returns the evaluations.csv header line (no newline):
// method,seed,after_task,phase,policy,episode,num_users,throughput_mbps,jfi_rate,coverage,
// min_qos_mbps,jfi_load,total_reward,energy_j,violations
std::string EvaluationsCsvHeader();
// Returns the CSV line of `row` (no newline), written as EpisodeCsvLine writes its fields.
std::string EvaluationCsvLine(const EvaluationRow& row);

// Returns one rounds.jsonl line (no newline): a JSON object with the keys method, seed, episode,
// phase, then every field of `summary` under its own name (round, client_ids, weights, cosines,
// client_grad_norms, conflicting_pairs, conflicts_resolved, g_agg_norm, ewc_penalty, ewc_grad_norm,
// update_norm_before, update_norm_after, anchor_norms, anchor_dot_before, anchor_dot_after,
// num_projections, step_norm, entropies, approx_kls, clip_fractions, objective_grad_norms; the last
// an array of per-client arrays). Doubles in the shortest form that reads back exactly; a
// non-finite double is written as null (JSON has no NaN / Inf).
std::string RoundJsonLine(const std::string& method, uint64_t seed, int episode,
                          const std::string& phase, const RoundSummary& summary);

// A run folder (layout above). Create makes the folders and writes config.yaml; the Append calls add
// one line each and flush it, so a live run can be tailed. Thread safety: none (one writer).
class RunFolder {
 public:
  // Creates DIR and DIR/checkpoints (parents included; existing folders are reused), writes
  // DIR/config.yaml and starts DIR/episodes.csv (header) and DIR/rounds.jsonl, replacing files of an
  // earlier run in the same folder. The config's method name and seed go into every round line.
  // Errors: InvalidArgument naming the path that could not be created or written, with the reason.
  // config.yaml and run.json are written atomically (core/common/atomic_file.h).
  static absl::StatusOr<RunFolder> Create(const std::string& dir, const RunConfig& config);

  // Reopens the run folder `dir` of `config` to continue it (a resumed run, core/experiment/
  // resume.h): cuts episodes.csv, rounds.jsonl and evaluations.csv back to `lengths` and appends
  // from there; config.yaml, run.json and the checkpoints stay. With lengths.replay >= 0 the
  // replay log of lengths.replay_generation is cut back and continued too (other generations
  // stay, until the next StartReplayLog's state removes them). Errors: InvalidArgument naming a
  // log that is missing or shorter than its recorded length (the folder is then unchanged).
  static absl::StatusOr<RunFolder> Reopen(const std::string& dir, const RunConfig& config,
                                          const LogLengths& lengths);

  // The logs' lengths so far (what has been appended, headers included).
  const LogLengths& lengths() const { return lengths_; }
  // Flushes the three logs and fsyncs them (before their lengths are recorded).
  absl::Status Sync();
  // Flushes the three logs to the kernel and returns their paths, for a writer that fsyncs them
  // before it writes a state recording their lengths (scfl run's BackgroundWriter). Error: a
  // write failed (names the file).
  absl::StatusOr<std::vector<std::string>> FlushLogs();

  // Starts the replay log of generation `generation` (creating or replacing the file) with
  // `bytes` (its header and first records); it is the folder's replay log from now on (appended
  // to, flushed and listed by FlushLogs and Sync). Error: the write failed (names the file).
  absl::Status StartReplayLog(int64_t generation, std::string_view bytes);
  // Appends records to the replay log. Errors: none open (FailedPrecondition); the write failed.
  absl::Status AppendReplay(std::string_view bytes);
  // The replay log files of the folder other than the open one's (DIR/replay.<g>.log): what a
  // state that records the open one makes obsolete once it is on disk.
  std::vector<std::string> StaleReplayLogs() const;

  // Appends EpisodeCsvLine(row) to episodes.csv. Error: the write failed (names the file).
  absl::Status AppendEpisode(const EpisodeRow& row);
  // Appends RoundJsonLine(config method, config seed, episode, phase, summary) to rounds.jsonl.
  absl::Status AppendRound(int episode, const std::string& phase, const RoundSummary& summary);
  // Appends EvaluationCsvLine(row) to evaluations.csv (started with its header by Create).
  absl::Status AppendEvaluation(const EvaluationRow& row);
  // Writes `bytes` to DIR/checkpoints/<task>.ckpt atomically (replacing it). Errors: a task name that is empty,
  // "." / "..", or contains '/' or '\\' (it must stay inside checkpoints/); the write failed.
  absl::Status WriteCheckpoint(const std::string& task, std::string_view bytes);

  const std::string& dir() const { return dir_; }
  std::string episodes_path() const { return dir_ + "/episodes.csv"; }
  std::string rounds_path() const { return dir_ + "/rounds.jsonl"; }
  std::string evaluations_path() const { return dir_ + "/evaluations.csv"; }
  std::string config_path() const { return dir_ + "/config.yaml"; }
  std::string replay_path(int64_t generation) const { return dir_ + "/" + ReplayLogFile(generation); }
  std::string checkpoint_path(const std::string& task) const {
    return dir_ + "/checkpoints/" + task + ".ckpt";
  }

 private:
  RunFolder(std::string dir, std::string method, uint64_t seed);

  std::string dir_;
  std::string method_;
  uint64_t seed_ = 0;
  // unique_ptr keeps RunFolder movable into a StatusOr.
  std::unique_ptr<std::ofstream> episodes_;
  std::unique_ptr<std::ofstream> rounds_;
  std::unique_ptr<std::ofstream> evaluations_;
  std::unique_ptr<std::ofstream> replay_;  // null: no replay log (lengths_.replay == -1)
  LogLengths lengths_;
};

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_RESULTS_H_
