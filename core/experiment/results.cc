#include "core/experiment/results.h"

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
  for (const std::string& d : {dir, dir + "/checkpoints"}) {
    std::error_code ec;
    std::filesystem::create_directories(d, ec);
    if (ec || !std::filesystem::is_directory(d, ec)) {
      return absl::InvalidArgumentError(absl::StrCat(
          d, ": cannot create the folder (", ec ? ec.message() : "not a directory", ")"));
    }
  }
  {
    std::ofstream out(f.config_path(), std::ios::binary | std::ios::trunc);
    if (!out) return IoError(f.config_path(), "write");
    out << ToYaml(config);
    out.flush();
    if (!out) return IoError(f.config_path(), "write");
  }
  {
    // What built the run: the version and git commit of the binary (core/common/version.h), and
    // when the folder was created (UTC, ISO 8601).
    const std::string path = dir + "/run.json";
    const std::time_t now = std::time(nullptr);
    char created[32];
    std::strftime(created, sizeof created, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
    nlohmann::ordered_json j;
    j["version"] = std::string(Version());
    j["commit"] = std::string(GitCommit());
    j["created"] = created;
    j["method"] = config.method;
    j["seed"] = config.seed;
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out << j.dump(2) << '\n';
    out.flush();
    if (!out) return IoError(path, "write");
  }
  f.episodes_ = std::make_unique<std::ofstream>(f.episodes_path(), std::ios::binary | std::ios::trunc);
  if (!*f.episodes_) return IoError(f.episodes_path(), "write");
  *f.episodes_ << EpisodesCsvHeader() << '\n' << std::flush;
  if (!*f.episodes_) return IoError(f.episodes_path(), "write");
  f.rounds_ = std::make_unique<std::ofstream>(f.rounds_path(), std::ios::binary | std::ios::trunc);
  if (!*f.rounds_) return IoError(f.rounds_path(), "write");
  f.evaluations_ =
      std::make_unique<std::ofstream>(f.evaluations_path(), std::ios::binary | std::ios::trunc);
  if (!*f.evaluations_) return IoError(f.evaluations_path(), "write");
  *f.evaluations_ << EvaluationsCsvHeader() << '\n' << std::flush;
  if (!*f.evaluations_) return IoError(f.evaluations_path(), "write");
  return f;
}

absl::Status RunFolder::AppendEpisode(const EpisodeRow& row) {
  *episodes_ << EpisodeCsvLine(row) << '\n' << std::flush;
  if (!*episodes_) return IoError(episodes_path(), "append to");
  return absl::OkStatus();
}

absl::Status RunFolder::AppendRound(int episode, const std::string& phase,
                                    const RoundSummary& summary) {
  *rounds_ << RoundJsonLine(method_, seed_, episode, phase, summary) << '\n' << std::flush;
  if (!*rounds_) return IoError(rounds_path(), "append to");
  return absl::OkStatus();
}

absl::Status RunFolder::AppendEvaluation(const EvaluationRow& row) {
  *evaluations_ << EvaluationCsvLine(row) << '\n' << std::flush;
  if (!*evaluations_) return IoError(evaluations_path(), "append to");
  return absl::OkStatus();
}

absl::Status RunFolder::WriteCheckpoint(const std::string& task, std::string_view bytes) {
  if (task.empty() || task == "." || task == ".." ||
      task.find_first_of("/\\") != std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(
        dir_, "/checkpoints: bad task name \"", task, "\" (it must be a plain file name)"));
  }
  const std::string path = checkpoint_path(task);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return IoError(path, "write");
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.flush();
  if (!out) return IoError(path, "write");
  return absl::OkStatus();
}

}  // namespace scfl::experiment
