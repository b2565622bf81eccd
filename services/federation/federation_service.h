// The FederationService (protos/scfl/v1/federation.proto): the macro GBS over the network. It
// hosts the core objects a run's loop binds to (core/experiment/ports.h): experiment::GbsServer
// for the G-MAPPO methods and, for the baselines, the central planner of the method's registry
// entry (experiment::MakePlanner: baselines::FedMaddpgPlanner or KmeansPlanner, behind CentralAct:
// one call per step, feedback_only for the outcome of an episode's last step). The service only
// validates and converts the messages, locks and forwards (ARCHITECTURE principles 2 and 3).
//
// Sizes: N = env.num_uavs, K = 5 objectives, P = |theta|. Client lists are validated whole (ids
// distinct and in [0, N); the interval calls need at least federation.quorum UAVs: quorum and
// rejoin, docs/reliability.md) and processed in ascending id order, so arrival order never changes
// a result. Errors: FailedPrecondition before Configure, for
// an RPC the method does not have (Join / MergeRewardStats / ComputeAdvantages / SubmitGradients /
// EndTask for the baselines, CentralAct for G-MAPPO, Checkpoint for static K-means) or out of
// order; InvalidArgument naming the field otherwise. A refused call changes nothing
// (Checkpoint bytes equal before and after). Thread safety: every method locks one mutex.
//
// Round ids (federation.proto): MergeRewardStats, ComputeAdvantages and EndTask carry `interval`
// (GbsServer::num_intervals() when they are applied), SubmitGradients `round`
// (GbsServer::num_rounds()). Per RPC the last applied request and its response are kept: a
// byte-identical repeat gets that response again and changes nothing (no metrics either). Any
// other id than the next is FailedPrecondition naming the field; a missing one InvalidArgument.
// Within interval k: MergeRewardStats(k) at most once, then ComputeAdvantages(k) (which makes the
// intervals done k + 1); EndTask(k + 1) at most once and before MergeRewardStats(k + 1). Both
// counters are in the GBS checkpoint; Checkpoint is refused while an interval is open (statistics
// merged, advantages not computed), so a restored federation expects exactly the next ids. The
// repeat cache itself is not checkpointed: after Restore a repeat of a call made before it is
// refused as stale.
#ifndef SCFL_SERVICES_FEDERATION_FEDERATION_SERVICE_H_
#define SCFL_SERVICES_FEDERATION_FEDERATION_SERVICE_H_

#include <cstdint>
#include <optional>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "core/align/gdpo.h"
#include "core/baselines/planners.h"
#include "core/common/random.h"
#include "core/experiment/config.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/method.h"
#include "core/nn/types.h"
#include "scfl/v1/federation.grpc.pb.h"
#include "services/common/api.h"
#include "services/common/grpc_adapter.h"
#include "services/common/metrics.h"

namespace scfl::services {

class FederationService final : public FederationApi {
 public:
  // `metrics` receives RecordRound / RecordTaskEnd; may be nullptr (nothing recorded).
  explicit FederationService(Metrics* metrics);

  // (Re)creates the GBS (G-MAPPO), the Fed-MADDPG learner or the K-means planner of the config's
  // method. Errors: InvalidArgument "config: KEY: ...".
  absl::Status Configure(const pb::ConfigureFederationRequest& request,
                         pb::ConfigureFederationResponse* response) override;
  // The current global actor, the ids' counters and the global GDPO statistics (a UAV joining or
  // rejoining). Read-only. Errors: "uav_id" outside [0, N); FailedPrecondition for baselines.
  absl::Status Join(const pb::JoinRequest& request, pb::JoinResponse* response) override;
  // The interval statistics of the UAVs that answered (distinct ids, at least federation.quorum
  // of them: quorum and rejoin), merged in id order. Errors: "clients[j].uav_id" (outside [0, N)
  // or repeated), "clients[j].stats" (not K moments, ...), "clients" (fewer than the quorum).
  absl::Status MergeRewardStats(const pb::MergeRewardStatsRequest& request,
                                pb::MergeRewardStatsResponse* response) override;
  // The advantages of the UAVs given (at least federation.quorum; an absent UAV contributes no
  // sample to the critic's fit), ascending id. Errors: "states" (not state_dim x (T + 1) with
  // T >= 1, non-finite), "clients[j].uav_id", "clients[j].rewards" (not T x K, non-finite),
  // "clients" (fewer than the quorum).
  absl::Status ComputeAdvantages(const pb::ComputeAdvantagesRequest& request,
                                 pb::ComputeAdvantagesResponse* response) override;
  // One round (GbsServer::ApplyRound; Metrics::RecordRound). Errors: "clients" (empty),
  // "clients[j].uav_id", "clients[j].gradient" (not P finite values), "clients[j].num_samples"
  // (< 1), "clients[j].diagnostics" (bad, or given for some clients only).
  absl::Status SubmitGradients(const pb::SubmitGradientsRequest& request,
                               pb::SubmitGradientsResponse* response) override;
  // GbsServer::EndTask with the Fishers rebuilt from their sums (DiagonalFisher::FromSums, merged in
  // id order); Metrics::RecordTaskEnd. Errors: "task" (empty), "fishers" (given to a method
  // without EWC), "fishers[j].uav_id", "fishers[j].sum_sq" (not P finite values >= 0),
  // "fishers[j].count" (< 0, or 0 with non-zero sums); FailedPrecondition from the GBS (no round
  // to take the anchor from, EWC without samples).
  absl::Status EndTask(const pb::EndTaskRequest& request, pb::EndTaskResponse* response) override;
  // The central planner of the baselines, one step per call (see above). Errors: "episode", "t"
  // (not the step after the pending transition, or a K-means step of another episode),
  // "rewards" (not K x N), "observations" (not obs_dim x N), "state" (not state_dim),
  // "uav_positions" (not 3 x N), "user_positions" (not 3 x M at t = 0); FailedPrecondition for a
  // pending transition without rewards, rewards or feedback_only with nothing pending, K-means
  // steps before a t = 0 placement.
  absl::Status CentralAct(const pb::CentralActRequest& request,
                          pb::CentralActResponse* response) override;
  // G-MAPPO: GbsServer::Save() (round = rounds applied). Fed-MADDPG: FedMaddpg::Save() and the
  // reward statistics of the team reward (round = updates taken); refused (FailedPrecondition)
  // while a transition is pending. The random streams are not part of a checkpoint; with
  // request.resume they are (CentralPlanner::SaveState, for static K-means too: the resume state
  // of a distributed run).
  absl::Status Checkpoint(const pb::CheckpointRequest& request,
                          pb::CheckpointResponse* response) override;
  // Restores a Checkpoint (with request.resume: a resume state) of a federation with the same
  // config shapes and method; forgets any pending transition. Errors: InvalidArgument
  // "state: ..." (nothing changes).
  absl::Status Restore(const pb::RestoreRequest& request, pb::RestoreResponse* response) override;
  // Always OK; configured = false before Configure.
  absl::Status GetStatus(const pb::GetFederationStatusRequest& request,
                         pb::FederationStatus* response) override;

  // The GBS state as Checkpoint returns it, also while an interval is open (tests compare states
  // with it); "" before Configure or for a baseline.
  std::string GbsStateForTesting();

  // The last applied request of one RPC and its response (see "Round ids").
  struct Applied {
    int64_t id = -1;
    std::string request, response;
  };

 private:
  struct State {
    experiment::RunConfig config;
    experiment::MethodSpec method;
    int num_agents = 0, obs_dim = 0, state_dim = 0;
    std::optional<experiment::GbsServer> server;          // G-MAPPO methods
    std::unique_ptr<baselines::CentralPlanner> planner;   // the baselines (MakePlanner)
    Applied merge, advantages, gradients, end_task, central;
  };

  absl::StatusOr<State*> Configured() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<experiment::GbsServer*> Server() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  Metrics* metrics_;
  absl::Mutex mu_;
  std::optional<State> state_ ABSL_GUARDED_BY(mu_);
};

// The gRPC adapter: forwards every call to `api`, maps the status (ToGrpc) and records each call
// (each CentralAct message) with Metrics::RecordRpc("FederationService", method, seconds,
// code). The CentralAct stream answers every request until the client closes it; an error ends it
// with that status. `metrics` may be nullptr.
class FederationGrpcService final : public RawStreamService<::scfl::v1::FederationService> {
 public:
  FederationGrpcService(FederationApi* api, Metrics* metrics);

  grpc::Status Configure(grpc::ServerContext* context, const pb::ConfigureFederationRequest* request,
                         pb::ConfigureFederationResponse* response) override;
  grpc::Status Join(grpc::ServerContext* context, const pb::JoinRequest* request,
                    pb::JoinResponse* response) override;
  grpc::Status MergeRewardStats(grpc::ServerContext* context,
                                const pb::MergeRewardStatsRequest* request,
                                pb::MergeRewardStatsResponse* response) override;
  grpc::Status ComputeAdvantages(grpc::ServerContext* context,
                                 const pb::ComputeAdvantagesRequest* request,
                                 pb::ComputeAdvantagesResponse* response) override;
  grpc::Status SubmitGradients(grpc::ServerContext* context,
                               const pb::SubmitGradientsRequest* request,
                               pb::SubmitGradientsResponse* response) override;
  grpc::Status EndTask(grpc::ServerContext* context, const pb::EndTaskRequest* request,
                       pb::EndTaskResponse* response) override;
  // Served raw (ServeRawStream): a message that is not a CentralActRequest is INVALID_ARGUMENT.
  grpc::Status CentralAct(grpc::ServerContext* context, RawStream* stream);
  grpc::Status Checkpoint(grpc::ServerContext* context, const pb::CheckpointRequest* request,
                          pb::CheckpointResponse* response) override;
  grpc::Status Restore(grpc::ServerContext* context, const pb::RestoreRequest* request,
                       pb::RestoreResponse* response) override;
  grpc::Status GetStatus(grpc::ServerContext* context, const pb::GetFederationStatusRequest* request,
                         pb::FederationStatus* response) override;

 private:
  FederationApi* api_;
  Metrics* metrics_;
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_FEDERATION_FEDERATION_SERVICE_H_
