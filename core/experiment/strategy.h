// The strategies the method registry picks (core/experiment/method.h): whether a method's UAVs are
// per-UAV G-MAPPO agents with a GBS, or a central planner chooses their actions, and which
// planner. The one place that turns a MethodSpec's learner kind into objects; the loop, the
// bindings and the services ask here.
#ifndef SCFL_CORE_EXPERIMENT_STRATEGY_H_
#define SCFL_CORE_EXPERIMENT_STRATEGY_H_

#include <memory>

#include "absl/status/statusor.h"
#include "core/baselines/planners.h"
#include "core/experiment/method.h"
#include "core/experiment/run_options.h"

namespace scfl::experiment {

// True for the G-MAPPO methods (UavAgent per UAV + GbsServer); false for the central planners.
bool UsesAgents(const MethodSpec& method);

// True for a method with learnt state (a checkpoint, a trained and an untrained policy): the
// G-MAPPO methods and Fed-MADDPG; false for the K-means heuristics.
bool Learns(const MethodSpec& method);

// The central planner of a baseline, built from the run's options and seed: Fed-MADDPG
// (baselines::FedMaddpgPlanner) or K-means (baselines::KmeansPlanner). FailedPrecondition for a
// G-MAPPO method; InvalidArgument for bad options.
absl::StatusOr<std::unique_ptr<baselines::CentralPlanner>> MakePlanner(const RunOptions& options,
                                                                      const MethodSpec& method);

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_STRATEGY_H_
