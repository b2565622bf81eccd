#include "cli/demo.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <vector>

#include "absl/strings/str_format.h"
#include "cli/evaluate.h"
#include "core/common/random.h"
#include "core/env/task_chain.h"

namespace scfl::cli {

int RunDemo(const DemoOptions& options, std::ostream& out, std::ostream& err) {
  namespace fs = std::filesystem;
  std::vector<fs::path> files;
  std::error_code ec;
  if (!fs::is_directory(options.examples_dir, ec)) {
    err << "scfl demo: --examples " << options.examples_dir
        << ": no such folder (run from the repository root, or pass --examples configs/examples)\n";
    return 2;
  }
  for (const auto& e : fs::directory_iterator(options.examples_dir, ec))
    if (e.path().extension() == ".json") files.push_back(e.path());
  if (files.empty()) {
    err << "scfl demo: --examples " << options.examples_dir << ": no *.json scenario in it\n";
    return 2;
  }
  std::sort(files.begin(), files.end());
  out << "== Example deployments (" << options.examples_dir << ") ==\n";
  out << absl::StrFormat("%-28s %5s %5s %10s %8s %8s %9s %8s\n", "scenario", "UAVs", "users", "thr_Mbps",
                         "jfi_rate", "coverage", "minQoS_Mb", "jfi_load");
  for (const auto& f : files) {
    std::ifstream in(f);
    std::stringstream buf;
    buf << in.rdbuf();
    auto scenario = ParseScenario(buf.str());
    absl::StatusOr<env::DeploymentResult> r =
        scenario.ok() ? env::EvaluateDeployment(*scenario, env::SwarmConfig{}) : scenario.status();
    if (!r.ok()) {
      err << f.filename().string() << ": " << r.status().message() << "\n";
      return 1;
    }
    const auto& k = r->metrics;
    out << absl::StrFormat("%-28s %5d %5d %10.2f %8.3f %8.3f %9.3f %8.3f\n", f.filename().string(),
                           static_cast<int>(scenario->uavs.size()), static_cast<int>(scenario->users.size()),
                           k.throughput_mbps, k.jfi_rate, k.coverage, k.min_qos_mbps, k.jfi_load);
  }

  const env::SwarmConfig config;
  auto env_or = env::SwarmEnv::Create(config);
  if (!env_or.ok()) {
    err << env_or.status().message() << "\n";
    return 1;
  }
  env::SwarmEnv& env = *env_or;
  const env::TaskChain chain = env::DefaultTaskChain(options.num_users, options.episodes_per_phase);
  Rng policy = Rng::Stream(options.seed, "demo/random-policy");
  out << "\n== Random policy through the task chain (seed " << options.seed << ", M = " << options.num_users
      << ", N = " << config.num_uavs << ", " << config.horizon << " steps/episode) ==\n";
  out << absl::StrFormat("%-9s %3s %10s %8s %8s %9s %8s %9s %9s %5s\n", "phase", "ep", "thr_Mbps", "jfi_rate",
                         "coverage", "minQoS_Mb", "jfi_load", "reward", "energy_kJ", "viol");
  std::vector<int> actions(config.num_uavs);
  long steps = 0;
  const auto start = std::chrono::steady_clock::now();
  for (int e = 0; e < chain.total_episodes(); ++e) {
    const auto& phase = chain.phases[chain.PhaseOf(e)];
    if (auto s = env.Reset(env::EpisodeSeed(options.seed, e), phase); !s.ok()) {
      err << s.message() << "\n";
      return 1;
    }
    env::Kpis mean;
    double reward = 0.0, energy = 0.0;
    int violations = 0;
    bool done = false;
    while (!done) {
      for (auto& a : actions) a = static_cast<int>(policy.UniformInt(env::kNumActions));
      auto r = env.Step(actions);
      if (!r.ok()) {
        err << r.status().message() << "\n";
        return 1;
      }
      mean += (*r)->kpis;
      reward += (*r)->total_reward;
      energy += (*r)->energy_j.sum();
      violations += (*r)->violations_boundary + (*r)->violations_collision;
      done = (*r)->done;
      ++steps;
    }
    mean /= config.horizon;
    out << absl::StrFormat("%-9s %3d %10.2f %8.3f %8.3f %9.3f %8.3f %9.2f %9.2f %5d\n", phase.name,
                           chain.EpisodeInPhase(e), mean.throughput_mbps, mean.jfi_rate, mean.coverage,
                           mean.min_qos_mbps, mean.jfi_load, reward, energy / 1e3, violations);
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  out << absl::StrFormat("\n%ld env steps in %.3f s (%.0f steps/s)\n", steps, secs, steps / secs);
  return 0;
}

}  // namespace scfl::cli
