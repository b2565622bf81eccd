#include "cli/eval.h"
#include "core/common/atomic_file.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <optional>
#include <ostream>
#include <sstream>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/experiment/config.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/method.h"
#include "core/experiment/results.h"

namespace scfl::cli {
namespace {

std::optional<std::string> ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// The tasks that have a checkpoint in DIR/checkpoints, for error messages.
std::string Available(const std::string& dir) {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir + "/checkpoints", ec)) {
    if (e.path().extension() == ".ckpt") names.push_back(e.path().stem().string());
  }
  std::sort(names.begin(), names.end());
  return names.empty() ? "none" : absl::StrJoin(names, ", ");
}

}  // namespace

int RunEval(const EvalOptions& o, std::ostream& out, std::ostream& err) {
  auto fail = [&](int code, const std::string& why) {
    err << "scfl eval-run: " << why << "\n";
    return code;
  };
  if (o.episodes < 0) return fail(2, absl::StrCat("--episodes: must be >= 0 (got ", o.episodes, ")"));
  if (o.untrained && !o.checkpoint.empty()) {
    return fail(2, "--untrained and --checkpoint exclude each other");
  }
  const std::string config_path = o.run_dir + "/config.yaml";
  if (!std::filesystem::exists(config_path)) {
    return fail(2, absl::StrCat("--run ", o.run_dir, ": no config.yaml (not a run folder)"));
  }
  absl::StatusOr<experiment::RunConfig> config = experiment::LoadRunConfig(config_path);
  if (!config.ok()) return fail(2, std::string(config.status().message()));
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config->method);
  if (!method.ok()) return fail(2, std::string(method.status().message()));
  const experiment::RunOptions& trainer = config->run;

  std::vector<int> phases;
  std::vector<std::string> names;
  for (int j = 0; j < static_cast<int>(trainer.chain.phases.size()); ++j) {
    names.push_back(trainer.chain.phases[j].name);
    if (o.phase.empty() || o.phase == trainer.chain.phases[j].name) phases.push_back(j);
  }
  if (phases.empty()) {
    return fail(2, absl::StrCat("--phase: no phase \"", o.phase, "\" in the run's chain (",
                                absl::StrJoin(names, ", "), ")"));
  }

  experiment::PolicySource source{.checkpoint = std::nullopt, .sampled = o.sampled};
  std::string after_task = "initial";
  if (!o.untrained) {
    after_task = o.checkpoint.empty() ? names.back() : o.checkpoint;
    if (experiment::Learns(*method)) {
      const std::string path = o.run_dir + "/checkpoints/" + after_task + ".ckpt";
      if (after_task.find_first_of("/\\") != std::string::npos) {
        return fail(2, absl::StrCat("--checkpoint: \"", after_task, "\" is not a task name"));
      }
      source.checkpoint = ReadAll(path);
      if (!source.checkpoint.has_value()) {
        return fail(2, absl::StrCat("--checkpoint: ", path, " cannot be read (checkpoints: ",
                                    Available(o.run_dir), ")"));
      }
    }
  }
  absl::StatusOr<std::unique_ptr<experiment::FrozenPolicy>> policy =
      experiment::LoadPolicy(trainer, *method, source);
  if (!policy.ok()) return fail(2, std::string(policy.status().message()));

  std::string csv = experiment::EvaluationsCsvHeader() + "\n";
  for (int j : phases) {
    absl::StatusOr<std::vector<experiment::EvaluationRow>> rows =
        experiment::EvaluatePolicy(trainer, *method, j, o.episodes, after_task, **policy);
    if (!rows.ok()) return fail(1, std::string(rows.status().message()));
    for (const experiment::EvaluationRow& r : *rows) {
      absl::StrAppend(&csv, experiment::EvaluationCsvLine(r), "\n");
    }
  }
  if (o.out_path.empty()) {
    out << csv << std::flush;
    return 0;
  }
  if (absl::Status s = WriteFileAtomically(o.out_path, csv); !s.ok()) {
    return fail(1, absl::StrCat("--out: ", s.message()));
  }
  return 0;
}

}  // namespace scfl::cli
