#include "core/experiment/results.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <system_error>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/atomic_file.h"
#include "core/common/version.h"
#include "core/experiment/config.h"

namespace scfl::experiment {
namespace {

std::string G17(double v) { return absl::StrFormat("%.17g", v); }

// RFC 4180: a field with a comma, a quote or a line break is quoted, its quotes doubled.
std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

// nlohmann_json writes a double in the shortest form that reads back as the same double; JSON has
// no NaN / Inf, so a non-finite value is written as null.
nlohmann::json Number(double v) {
  if (!std::isfinite(v)) return nullptr;
  return v;
}

nlohmann::json Numbers(const std::vector<double>& v) {
  nlohmann::json a = nlohmann::json::array();
  for (double x : v) a.push_back(Number(x));
  return a;
}

absl::Status IoError(const std::string& path, absl::string_view what) {
  return absl::InvalidArgumentError(
      absl::StrCat(path, ": cannot ", what, " (", std::strerror(errno), ")"));
}

}  // namespace

void AddStep(const env::StepResult& step, EpisodeRow* row) {
  row->kpis += step.kpis;
  row->total_reward += step.total_reward;
  row->energy_j += step.energy_j.sum();
  row->violations += step.violations_boundary + step.violations_collision;
}

void FinishEpisode(int steps, EpisodeRow* row) {
  if (steps > 0) row->kpis /= static_cast<double>(steps);
}

namespace {

// The KPI columns both CSVs share (num_users through violations), header and values.
constexpr char kKpiColumns[] =
    "num_users,throughput_mbps,jfi_rate,coverage,min_qos_mbps,jfi_load,total_reward,energy_j,"
    "violations";

std::string KpiFields(const EpisodeRow& r) {
  return absl::StrCat(r.num_users, ",", G17(r.kpis.throughput_mbps), ",", G17(r.kpis.jfi_rate), ",",
                      G17(r.kpis.coverage), ",", G17(r.kpis.min_qos_mbps), ",",
                      G17(r.kpis.jfi_load), ",", G17(r.total_reward), ",", G17(r.energy_j), ",",
                      r.violations);
}

}  // namespace

std::string EpisodesCsvHeader() {
  return absl::StrCat("method,seed,phase,episode,episode_in_phase,", kKpiColumns, ",rounds");
}

std::string EpisodeCsvLine(const EpisodeRow& r) {
  return absl::StrCat(CsvField(r.method), ",", r.seed, ",", CsvField(r.phase), ",", r.episode, ",",
                      r.episode_in_phase, ",", KpiFields(r), ",", r.rounds);
}

std::string EvaluationsCsvHeader() {
  return absl::StrCat("method,seed,after_task,phase,policy,episode,", kKpiColumns);
}

std::string EvaluationCsvLine(const EvaluationRow& e) {
  const EpisodeRow& r = e.episode;
  return absl::StrCat(CsvField(r.method), ",", r.seed, ",", CsvField(e.after_task), ",",
                      CsvField(r.phase), ",", CsvField(e.policy), ",", r.episode, ",",
                      KpiFields(r));
}

std::string RoundJsonLine(const std::string& method, uint64_t seed, int episode,
                          const std::string& phase, const RoundSummary& s) {
  // ordered_json keeps the documented key order in the file.
  nlohmann::ordered_json j;
  j["method"] = method;
  j["seed"] = seed;
  j["episode"] = episode;
  j["phase"] = phase;
  j["round"] = s.round;
  j["client_ids"] = s.client_ids;
  j["weights"] = Numbers(s.weights);
  j["cosines"] = Numbers(s.cosines);
  j["client_grad_norms"] = Numbers(s.client_grad_norms);
  j["conflicting_pairs"] = s.conflicting_pairs;
  j["conflicts_resolved"] = s.conflicts_resolved;
  j["g_agg_norm"] = Number(s.g_agg_norm);
  j["ewc_penalty"] = Number(s.ewc_penalty);
  j["ewc_grad_norm"] = Number(s.ewc_grad_norm);
  j["update_norm_before"] = Number(s.update_norm_before);
  j["update_norm_after"] = Number(s.update_norm_after);
  j["anchor_norms"] = Numbers(s.anchor_norms);
  j["anchor_dot_before"] = Numbers(s.anchor_dot_before);
  j["anchor_dot_after"] = Numbers(s.anchor_dot_after);
  j["num_projections"] = s.num_projections;
  j["step_norm"] = Number(s.step_norm);
  j["entropies"] = Numbers(s.entropies);
  j["approx_kls"] = Numbers(s.approx_kls);
  j["clip_fractions"] = Numbers(s.clip_fractions);
  nlohmann::json norms = nlohmann::json::array();
  for (const std::vector<double>& client : s.objective_grad_norms) norms.push_back(Numbers(client));
  j["objective_grad_norms"] = std::move(norms);
  return j.dump();
}

RunFolder::RunFolder(std::string dir, std::string method, uint64_t seed)
    : dir_(std::move(dir)), method_(std::move(method)), seed_(seed) {}

absl::StatusOr<RunFolder> RunFolder::Create(const std::string& dir, const RunConfig& config) {
  if (dir.empty()) return absl::InvalidArgumentError("run folder: the path is empty");
  RunFolder f(dir, config.method, config.seed);
  auto make_dir = [](const std::string& d) -> absl::Status {
    std::error_code ec;
    std::filesystem::create_directories(d, ec);
    if (ec || !std::filesystem::is_directory(d, ec)) {
      return absl::InvalidArgumentError(absl::StrCat(
          d, ": cannot create the folder (", ec ? ec.message() : "not a directory", ")"));
    }
    return absl::OkStatus();
  };
  if (absl::Status s = make_dir(dir); !s.ok()) return s;
  // A new run never inherits an earlier run's resume state (core/experiment/resume.h), nor its
  // replay logs.
  {
    std::error_code ec;
    std::filesystem::remove(std::filesystem::path(dir) / kResumeStateFile, ec);
    for (const std::string& stale : f.StaleReplayLogs()) std::filesystem::remove(stale, ec);
  }
  // config.yaml first: a run killed at any instant of the folder's creation leaves either no run
  // (an empty folder: a plain run starts it) or one with its config (--resume starts it again).
  // With checkpoints/ first, a kill in between left a folder both refused.
  if (absl::Status s = WriteFileAtomically(f.config_path(), ToYaml(config)); !s.ok()) return s;
  if (absl::Status s = make_dir(dir + "/checkpoints"); !s.ok()) return s;
  {
    // What built the run: the version and git commit of the binary (core/common/version.h), and
    // when the folder was created (UTC, ISO 8601).
    const std::time_t now = std::time(nullptr);
    char created[32];
    std::strftime(created, sizeof created, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
    nlohmann::ordered_json j;
    j["version"] = std::string(Version());
    j["commit"] = std::string(GitCommit());
    j["created"] = created;
    j["method"] = config.method;
    j["seed"] = config.seed;
    if (absl::Status s = WriteFileAtomically(dir + "/run.json", j.dump(2) + "\n"); !s.ok()) {
      return s;
    }
  }
  f.episodes_ = std::make_unique<std::ofstream>(f.episodes_path(), std::ios::binary | std::ios::trunc);
  if (!*f.episodes_) return IoError(f.episodes_path(), "write");
  const std::string episodes_header = EpisodesCsvHeader() + "\n";
  *f.episodes_ << episodes_header << std::flush;
  if (!*f.episodes_) return IoError(f.episodes_path(), "write");
  f.lengths_.episodes = static_cast<int64_t>(episodes_header.size());
  f.rounds_ = std::make_unique<std::ofstream>(f.rounds_path(), std::ios::binary | std::ios::trunc);
  if (!*f.rounds_) return IoError(f.rounds_path(), "write");
  f.evaluations_ =
      std::make_unique<std::ofstream>(f.evaluations_path(), std::ios::binary | std::ios::trunc);
  if (!*f.evaluations_) return IoError(f.evaluations_path(), "write");
  const std::string evaluations_header = EvaluationsCsvHeader() + "\n";
  *f.evaluations_ << evaluations_header << std::flush;
  if (!*f.evaluations_) return IoError(f.evaluations_path(), "write");
  f.lengths_.evaluations = static_cast<int64_t>(evaluations_header.size());
  return f;
}

absl::StatusOr<RunFolder> RunFolder::Reopen(const std::string& dir, const RunConfig& config,
                                            const LogLengths& lengths) {
  RunFolder f(dir, config.method, config.seed);
  const std::pair<std::string, int64_t> logs[] = {{f.episodes_path(), lengths.episodes},
                                                  {f.rounds_path(), lengths.rounds},
                                                  {f.evaluations_path(), lengths.evaluations}};
  std::vector<std::pair<std::string, int64_t>> cut(std::begin(logs), std::end(logs));
  if (lengths.replay >= 0) cut.emplace_back(f.replay_path(lengths.replay_generation), lengths.replay);
  // Check every log before cutting any.
  for (const auto& [path, length] : cut) {
    std::error_code ec;
    const auto size = std::filesystem::file_size(path, ec);
    if (ec) return absl::InvalidArgumentError(absl::StrCat(path, ": cannot resume (", ec.message(), ")"));
    if (static_cast<int64_t>(size) < length) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": has ", size, " bytes, fewer than the ",
                                                     length, " the resume state recorded"));
    }
  }
  for (const auto& [path, length] : cut) {
    if (absl::Status s = TruncateFile(path, length); !s.ok()) return s;
  }
  if (lengths.replay >= 0) {
    const std::string path = f.replay_path(lengths.replay_generation);
    f.replay_ = std::make_unique<std::ofstream>(path, std::ios::binary | std::ios::app);
    if (!*f.replay_) return IoError(path, "append to");
  }
  f.episodes_ = std::make_unique<std::ofstream>(f.episodes_path(), std::ios::binary | std::ios::app);
  f.rounds_ = std::make_unique<std::ofstream>(f.rounds_path(), std::ios::binary | std::ios::app);
  f.evaluations_ =
      std::make_unique<std::ofstream>(f.evaluations_path(), std::ios::binary | std::ios::app);
  if (!*f.episodes_) return IoError(f.episodes_path(), "append to");
  if (!*f.rounds_) return IoError(f.rounds_path(), "append to");
  if (!*f.evaluations_) return IoError(f.evaluations_path(), "append to");
  f.lengths_ = lengths;
  return f;
}

absl::StatusOr<std::vector<std::string>> RunFolder::FlushLogs() {
  std::vector<std::string> paths;
  for (const auto& [stream, path] : {std::pair{episodes_.get(), episodes_path()},
                                     std::pair{rounds_.get(), rounds_path()},
                                     std::pair{evaluations_.get(), evaluations_path()}}) {
    stream->flush();
    if (!*stream) return IoError(path, "write");
    paths.push_back(path);
  }
  if (replay_ != nullptr) {
    const std::string path = replay_path(lengths_.replay_generation);
    replay_->flush();
    if (!*replay_) return IoError(path, "write");
    paths.push_back(path);
  }
  return paths;
}

absl::Status RunFolder::StartReplayLog(int64_t generation, std::string_view bytes) {
  const std::string path = replay_path(generation);
  replay_.reset();
  lengths_.replay = -1;
  auto log = std::make_unique<std::ofstream>(path, std::ios::binary | std::ios::trunc);
  if (!*log) return IoError(path, "write");
  log->write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!*log) return IoError(path, "write");
  replay_ = std::move(log);
  lengths_.replay = static_cast<int64_t>(bytes.size());
  lengths_.replay_generation = generation;
  return absl::OkStatus();
}

absl::Status RunFolder::AppendReplay(std::string_view bytes) {
  if (replay_ == nullptr) return absl::FailedPreconditionError(dir_ + ": no replay log is open");
  replay_->write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!*replay_) return IoError(replay_path(lengths_.replay_generation), "append to");
  lengths_.replay += static_cast<int64_t>(bytes.size());
  return absl::OkStatus();
}

std::vector<std::string> RunFolder::StaleReplayLogs() const {
  std::vector<std::string> stale;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir_, ec)) {
    const std::string name = e.path().filename().string();
    if (name.size() < 12 || name.rfind("replay.", 0) != 0 || !name.ends_with(".log")) continue;
    const std::string digits = name.substr(7, name.size() - 11);
    if (digits.empty() || digits.find_first_not_of("0123456789") != std::string::npos) continue;
    if (replay_ != nullptr && name == ReplayLogFile(lengths_.replay_generation)) continue;
    stale.push_back(e.path().string());
  }
  std::sort(stale.begin(), stale.end());
  return stale;
}

absl::Status RunFolder::Sync() {
  absl::StatusOr<std::vector<std::string>> paths = FlushLogs();
  if (!paths.ok()) return paths.status();
  for (const std::string& path : *paths) {
    if (absl::Status s = SyncFile(path); !s.ok()) return s;
  }
  return absl::OkStatus();
}

absl::Status RunFolder::AppendEpisode(const EpisodeRow& row) {
  const std::string line = EpisodeCsvLine(row) + "\n";
  *episodes_ << line << std::flush;
  if (!*episodes_) return IoError(episodes_path(), "append to");
  lengths_.episodes += static_cast<int64_t>(line.size());
  return absl::OkStatus();
}

absl::Status RunFolder::AppendRound(int episode, const std::string& phase,
                                    const RoundSummary& summary) {
  const std::string line = RoundJsonLine(method_, seed_, episode, phase, summary) + "\n";
  *rounds_ << line << std::flush;
  if (!*rounds_) return IoError(rounds_path(), "append to");
  lengths_.rounds += static_cast<int64_t>(line.size());
  return absl::OkStatus();
}

absl::Status RunFolder::AppendEvaluation(const EvaluationRow& row) {
  const std::string line = EvaluationCsvLine(row) + "\n";
  *evaluations_ << line << std::flush;
  if (!*evaluations_) return IoError(evaluations_path(), "append to");
  lengths_.evaluations += static_cast<int64_t>(line.size());
  return absl::OkStatus();
}

absl::Status RunFolder::WriteCheckpoint(const std::string& task, std::string_view bytes) {
  if (task.empty() || task == "." || task == ".." ||
      task.find_first_of("/\\") != std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(
        dir_, "/checkpoints: bad task name \"", task, "\" (it must be a plain file name)"));
  }
  return WriteFileAtomically(checkpoint_path(task), bytes);
}

}  // namespace scfl::experiment
