// The run driver: one method on one task chain, through the three services' interfaces (paper
// Algorithm 1; the flow of ARCHITECTURE "one federated round"). It is the same code in both modes:
// embedded, the interfaces are the service classes themselves; distributed, they are gRPC clients.
//
// Per step (G-MAPPO): every learner acts on its o_i(t) (the request also carries the raw reward of
// its previous action, which the learner stores), the env steps once all N actions are in. Every
// `interval` steps and at an episode end: the learners' reward statistics are merged by the
// federation (GDPO, eq. 17), the learners z-score their rewards with them, the federation fits the
// critic on the interval's global states and returns the vector advantages; then epochs x
// ceil(T / minibatch) federated rounds: each learner computes g_i (objective-wise PPO + Stage 1),
// the federation aggregates (Stage 2), projects (Stage 3) and returns the new actor, which every
// learner receives. At the last interval of a phase the federation closes the task (anchor / EWC)
// and is checkpointed. The clip range anneals linearly over the run's steps and the entropy weight
// with the episode (rl::ClipEpsilon, rl::EntropyCoefficient), as in core/experiment/trainer.cc.
// Fed-MADDPG and static K-means are central planners hosted by the federation (CentralAct).
//
// The call sequence of every component and its RNG streams equal the core Trainer's, so the
// episodes are identical to it and between the modes.
#ifndef SCFL_SERVICES_PLATFORM_DRIVER_H_
#define SCFL_SERVICES_PLATFORM_DRIVER_H_

#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/experiment/config.h"
#include "services/common/api.h"

namespace scfl::services {

struct ServiceSet {
  EnvApi* env = nullptr;
  FederationApi* federation = nullptr;
  std::vector<LearnerApi*> learners;  // N for a G-MAPPO method (index = UAV id), else empty
};

struct DriverHooks {
  // After every episode, with its row (rounds counted by the driver).
  std::function<absl::Status(const pb::EpisodeSummary&)> on_episode;
  // After every federated round.
  std::function<absl::Status(int episode, const std::string& phase, const pb::RoundSummary&)>
      on_round;
  // At every task end, with the federation's checkpoint (empty for static K-means).
  std::function<absl::Status(const std::string& task, const std::string& checkpoint)> on_task_end;
  // After every env step (progress display).
  std::function<void(int episode, int t)> on_step;
};

struct DriverOptions {
  // Call the learners of one round concurrently (a small thread pool). Results do not depend on it
  // (each learner only touches its own state). A step's Act calls are always sent to every learner
  // before any answer is awaited (LearnerApi::StartAct / FinishAct).
  bool parallel_learners = true;
};

// Configures every service from `config_yaml` (the resolved config, whose parse is `config`), then
// runs the whole chain. Errors: the first failing call, with the service and RPC named.
absl::Status RunChain(const experiment::RunConfig& config, const std::string& config_yaml,
                      const ServiceSet& services, const DriverHooks& hooks,
                      const DriverOptions& options = {});

}  // namespace scfl::services

#endif  // SCFL_SERVICES_PLATFORM_DRIVER_H_
