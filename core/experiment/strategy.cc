#include "core/experiment/strategy.h"

#include "absl/strings/str_format.h"

namespace scfl::experiment {

bool UsesAgents(const MethodSpec& method) { return method.learner == LearnerKind::kMappo; }

bool Learns(const MethodSpec& method) { return method.learner != LearnerKind::kStaticKmeans; }

absl::StatusOr<std::unique_ptr<baselines::CentralPlanner>> MakePlanner(const RunOptions& options,
                                                                      const MethodSpec& method) {
  switch (method.learner) {
    case LearnerKind::kMaddpg: {
      absl::StatusOr<std::unique_ptr<baselines::FedMaddpgPlanner>> p =
          baselines::FedMaddpgPlanner::Create(MaddpgOptionsOf(options),
                                              Eigen::VectorXd(options.env.reward.weights), options.seed);
      if (!p.ok()) return p.status();
      return std::unique_ptr<baselines::CentralPlanner>(*std::move(p));
    }
    case LearnerKind::kStaticKmeans:
      return std::unique_ptr<baselines::CentralPlanner>(std::make_unique<baselines::KmeansPlanner>(
          options.env, options.kmeans_altitude_m, method.place_at_reset, options.seed));
    case LearnerKind::kMappo: break;
  }
  return absl::FailedPreconditionError(absl::StrFormat(
      "method %s is a G-MAPPO method: its UAVs act in their own agents, not in a central planner",
      method.name));
}

}  // namespace scfl::experiment
