#include "cli/sweep_schedule.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <functional>
#include <numeric>
#include <queue>

#include <nlohmann/json.hpp>

#include "core/experiment/strategy.h"

namespace scfl::cli {
namespace fs = std::filesystem;

LearnerCost CostOf(experiment::LearnerKind kind) {
  switch (kind) {
    case experiment::LearnerKind::kMappo:
      return kMappoCost;
    case experiment::LearnerKind::kMaddpg:
      return kMaddpgCost;
    case experiment::LearnerKind::kStaticKmeans:
      return kKmeansCost;
  }
  return kMappoCost;
}

double ModelSeconds(const experiment::RunConfig& config, const experiment::MethodSpec& method) {
  const LearnerCost cost = CostOf(method.learner);
  const auto& phases = config.run.chain.phases;
  const double h = config.run.env.horizon;
  const double n = config.run.env.num_uavs;
  const double t = static_cast<double>(phases.size());
  const double v = config.evaluation.episodes;
  const double policies = experiment::Learns(method) ? 2 : 1;
  double us = 0;
  for (const auto& p : phases) {
    const double env = p.users.num_users * kEnvUsPerUavUser;
    us += p.episodes * h * n * (cost.learn_us + env);
    us += t * v * h * policies * n * (cost.infer_us + env);
  }
  return kRunOverheadS + us / 1e6;
}

void CostCalibration::Add(const std::string& method, double model_s, double measured_s) {
  if (!(model_s > 0) || !(measured_s >= 0)) return;
  auto& [m, s] = by_method_[method];
  m += model_s;
  s += measured_s;
  model_ += model_s;
  measured_ += measured_s;
  ++records_;
}

double CostCalibration::Factor(const std::string& method) const {
  if (auto it = by_method_.find(method); it != by_method_.end() && it->second.first > 0) {
    return it->second.second / it->second.first;
  }
  return model_ > 0 ? measured_ / model_ : 1.0;
}

CostCalibration ReadRecordedTimes(const std::string& sweep_dir) {
  CostCalibration c;
  std::error_code ec;
  std::vector<fs::path> dirs;
  for (const auto& e : fs::directory_iterator(sweep_dir, ec)) {
    if (e.is_directory(ec)) dirs.push_back(e.path());
  }
  std::sort(dirs.begin(), dirs.end());
  for (const fs::path& d : dirs) {
    std::ifstream in(d / "sweep-done.json");
    if (!in) continue;
    const nlohmann::json m = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
    if (!m.is_object() || !m.contains("seconds") || !m["seconds"].is_number()) continue;
    if (m.value("resumed_from_episode", 0) > 0) continue;  // part of a run only
    absl::StatusOr<experiment::RunConfig> cfg = experiment::LoadRunConfig((d / "config.yaml").string());
    if (!cfg.ok()) continue;
    absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(cfg->method);
    if (!method.ok()) continue;
    c.Add(cfg->method, ModelSeconds(*cfg, *method), m["seconds"].get<double>());
  }
  return c;
}

std::vector<size_t> LongestFirst(const std::vector<double>& expected) {
  std::vector<size_t> order(expected.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return expected[a] > expected[b]; });
  return order;
}

double ListScheduleMakespan(const std::vector<double>& running_left,
                            const std::vector<double>& queued, int jobs) {
  std::priority_queue<double, std::vector<double>, std::greater<double>> free_at;
  double end = 0;
  for (double r : running_left) {
    free_at.push(std::max(0.0, r));
    end = std::max(end, std::max(0.0, r));
  }
  while (static_cast<int>(free_at.size()) < std::max(1, jobs)) free_at.push(0.0);
  for (double q : queued) {
    const double start = free_at.top();
    free_at.pop();
    free_at.push(start + std::max(0.0, q));
    end = std::max(end, start + std::max(0.0, q));
  }
  return end;
}

}  // namespace scfl::cli
