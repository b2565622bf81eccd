// The LearnerService (protos/scfl/v1/learner.proto): one UAV agent of G-MAPPO over the network,
// an adapter over one experiment::UavAgent (core/experiment/agent.h), which holds the learner,
// its random streams and the interval's session state. The service only validates and converts
// the messages, locks, and forwards (ARCHITECTURE principles 2 and 3), so a learner process takes
// exactly the steps of the embedded run's agent.
//
// Protocol, per aggregation interval (UavAgent's): Act(observation) -> action pending;
// Act(feedback [, next observation]) stores the pending (o, a, log pi) with its raw reward, ... ;
// GetRewardStats; NormaliseRewards(global); SetAdvantages(T x K, clip, entropy, minibatch) ->
// num_batches; ComputeUpdate(epoch, batch [, the previous round's actor]) for epoch 0..E-1 and
// batch 0..num_batches-1 in order; [GetFisher [, actor]]; EndInterval [, the last round's actor].
// SetActor replaces the actor on its own.
//
// Errors: FailedPrecondition before Configure or out of order; InvalidArgument naming the field
// for a bad request. A refused call changes nothing (random streams included).
// Thread safety: every method locks one mutex.
#ifndef SCFL_SERVICES_LEARNER_LEARNER_SERVICE_H_
#define SCFL_SERVICES_LEARNER_LEARNER_SERVICE_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <optional>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "core/common/random.h"
#include "core/experiment/config.h"
#include "core/experiment/method.h"
#include "core/experiment/agent.h"
#include "core/experiment/uav_learner.h"
#include "core/nn/types.h"
#include "scfl/v1/learner.grpc.pb.h"
#include "services/common/api.h"
#include "services/common/grpc_adapter.h"
#include "services/common/metrics.h"

namespace scfl::services {

// Returns the initial global actor of a G-MAPPO run config: the GBS's actor before any round,
// what FederationService.Join returns after Configure with the same config (used by scfl-learner
// --config). Errors: FailedPrecondition for a method without learners; InvalidArgument for bad
// options.
absl::StatusOr<nn::Vector> InitialGlobalActor(const experiment::RunConfig& config);

class LearnerService final : public LearnerApi {
 public:
  // `metrics` may be nullptr (nothing recorded); the class itself records nothing today (the gRPC
  // adapter records the RPCs), it is kept for symmetry with the other services.
  // Connects this learner to the run's EnvService at an address, for RunSteps. The default is a
  // gRPC client (EnvClient over MakeChannel); tests pass an in-process env.
  using EnvConnector =
      std::function<absl::StatusOr<std::unique_ptr<EnvApi>>(const std::string& address)>;
  // `env_address`, when non-empty, is used for RunSteps instead of the address Configure gives
  // (scfl-learner --env-address: the env as this host reaches it).
  explicit LearnerService(Metrics* metrics, EnvConnector connect = {},
                          std::string env_address = "");

  // Makes this process UAV request.uav_id of the run config with the global actor given; replaces
  // any previous agent (fresh streams, empty interval, zero counters). Errors: InvalidArgument
  // "config: KEY: ..." for a bad config, "uav_id" outside [0, N), "actor_params" of the wrong
  // size or non-finite; FailedPrecondition for a method without learners (fed_maddpg,
  // static_kmeans: the federation service hosts them).
  absl::Status Configure(const pb::ConfigureLearnerRequest& request,
                         pb::ConfigureLearnerResponse* response) override;
  // First the feedback (when feedback.raw_reward is non-empty: K raw rewards of the pending action,
  // stored with feedback.done), then the observation (when non-empty: obs_dim values; acts, greedy
  // or sampled, and keeps the action pending). An empty request is InvalidArgument.
  absl::Status Act(const pb::ActRequest& request, pb::ActResponse* response) override;
  // Steps the episode with the other learners through the env's Step barrier (see
  // learner.proto). Errors: FailedPrecondition before Configure or without an env address, and
  // as Act; InvalidArgument "max_steps" < 1, "observation" not obs_dim finite values; the env's
  // error, prefixed "env: " (the steps taken before it stay stored). The call holds the learner
  // for the whole rollout.
  absl::Status RunSteps(const pb::RunStepsRequest& request, pb::RunStepsResponse* response) override;
  absl::Status GetRewardStats(const pb::GetRewardStatsRequest& request,
                              pb::GetRewardStatsResponse* response) override;
  // Errors: InvalidArgument for "global" not K moments or empty (count 0); FailedPrecondition with
  // no step stored.
  absl::Status NormaliseRewards(const pb::NormaliseRewardsRequest& request,
                                pb::NormaliseRewardsResponse* response) override;
  // Stores the interval's T x K advantages and the round hyperparameters (the objective weights
  // are the config's env.reward.weights, advantage normalisation its
  // training.normalize_advantages: experiment::UpdateOptionsOf); the next ComputeUpdate starts epoch 0. Returns
  // num_batches = ceil(T / minibatch). Errors: "advantages" not T x K or non-finite,
  // "clip_epsilon" outside [0, 1), "entropy_coef" non-finite, "minibatch" <= 0; FailedPrecondition
  // with no step stored.
  absl::Status SetAdvantages(const pb::SetAdvantagesRequest& request,
                             pb::SetAdvantagesResponse* response) override;
  // The gradient of minibatch `batch` of epoch `epoch`: epoch == current + 1 with batch 0 starts an
  // epoch (a fresh permutation from the "minibatch" stream; the first call after SetAdvantages is
  // epoch 0 batch 0); otherwise epoch == current and batch in [0, num_batches). Errors:
  // InvalidArgument naming "epoch" or "batch" for any other pair; FailedPrecondition before
  // SetAdvantages.
  absl::Status ComputeUpdate(const pb::ComputeUpdateRequest& request,
                             pb::ComputeUpdateResponse* response) override;
  // Errors: "actor_params" of the wrong size or non-finite.
  absl::Status SetActor(const pb::SetActorRequest& request, pb::SetActorResponse* response) override;
  // The interval's EWC Fisher contribution as sums (sum_sq, count). FailedPrecondition with no step.
  absl::Status GetFisher(const pb::GetFisherRequest& request,
                         pb::GetFisherResponse* response) override;
  // Forgets the interval's transitions and advantages (an action still pending stays pending: its
  // feedback goes into the next interval).
  absl::Status EndInterval(const pb::EndIntervalRequest& request,
                           pb::EndIntervalResponse* response) override;
  // Always OK; configured = false before Configure.
  absl::Status GetStatus(const pb::GetLearnerStatusRequest& request,
                         pb::LearnerStatus* response) override;
  // The agent's state between two intervals (UavAgent::SaveState: actor, random streams,
  // counters), for a resumed run. Errors: FailedPrecondition before Configure, with an action
  // pending or the interval's advantages set.
  absl::Status SaveState(const pb::SaveLearnerStateRequest& request,
                         pb::LearnerState* response) override;
  // Restores a SaveState of the agent with the same run config and id. Errors: FailedPrecondition
  // before Configure; InvalidArgument "uav_id" (another agent's state), "state: ..." (malformed
  // or mismatching bytes). Nothing changes then.
  absl::Status RestoreState(const pb::LearnerState& request,
                            pb::RestoreLearnerStateResponse* response) override;

 private:
  absl::StatusOr<experiment::UavAgent*> Configured() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  Metrics* metrics_;
  EnvConnector connect_;
  const std::string env_address_;  // the override of Configure's env_address
  absl::Mutex mu_;
  std::optional<experiment::UavAgent> agent_ ABSL_GUARDED_BY(mu_);
  std::unique_ptr<EnvApi> env_ ABSL_GUARDED_BY(mu_);  // the run's env, for RunSteps
};

// The gRPC adapter: forwards every call to `api`, maps the status (ToGrpc) and records each call
// (each Act message) with Metrics::RecordRpc("LearnerService", method, seconds, code).
// The Act stream answers every request until the client closes it; an error ends it with that
// status. `metrics` may be nullptr.
class LearnerGrpcService final : public RawStreamService<::scfl::v1::LearnerService> {
 public:
  LearnerGrpcService(LearnerApi* api, Metrics* metrics);

  grpc::Status Configure(grpc::ServerContext* context, const pb::ConfigureLearnerRequest* request,
                         pb::ConfigureLearnerResponse* response) override;
  // Served raw (ServeRawStream): a message that is not an ActRequest is INVALID_ARGUMENT.
  grpc::Status Act(grpc::ServerContext* context, RawStream* stream);
  grpc::Status RunSteps(grpc::ServerContext* context, const pb::RunStepsRequest* request,
                        pb::RunStepsResponse* response) override;
  grpc::Status GetRewardStats(grpc::ServerContext* context, const pb::GetRewardStatsRequest* request,
                              pb::GetRewardStatsResponse* response) override;
  grpc::Status NormaliseRewards(grpc::ServerContext* context,
                                const pb::NormaliseRewardsRequest* request,
                                pb::NormaliseRewardsResponse* response) override;
  grpc::Status SetAdvantages(grpc::ServerContext* context, const pb::SetAdvantagesRequest* request,
                             pb::SetAdvantagesResponse* response) override;
  grpc::Status ComputeUpdate(grpc::ServerContext* context, const pb::ComputeUpdateRequest* request,
                             pb::ComputeUpdateResponse* response) override;
  grpc::Status SetActor(grpc::ServerContext* context, const pb::SetActorRequest* request,
                        pb::SetActorResponse* response) override;
  grpc::Status GetFisher(grpc::ServerContext* context, const pb::GetFisherRequest* request,
                         pb::GetFisherResponse* response) override;
  grpc::Status EndInterval(grpc::ServerContext* context, const pb::EndIntervalRequest* request,
                           pb::EndIntervalResponse* response) override;
  grpc::Status GetStatus(grpc::ServerContext* context, const pb::GetLearnerStatusRequest* request,
                         pb::LearnerStatus* response) override;
  grpc::Status SaveState(grpc::ServerContext* context, const pb::SaveLearnerStateRequest* request,
                         pb::LearnerState* response) override;
  grpc::Status RestoreState(grpc::ServerContext* context, const pb::LearnerState* request,
                            pb::RestoreLearnerStateResponse* response) override;

 private:
  LearnerApi* api_;
  Metrics* metrics_;
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_LEARNER_LEARNER_SERVICE_H_
