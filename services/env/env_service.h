// The EnvService (protos/scfl/v1/env.proto) over core/env: the run's env copies
// (experiment::RolloutEnvs: one env::SwarmEnv, or E of them in lockstep with
// training.rollout_envs) built from the run config, reset as every mode resets them
// (experiment::StartEpisode, env::EpisodeSeed(seed, episode) and the chain's phase of the
// episode), stepped through the barrier of env.proto, with each copy's episode row accumulated as
// the embedded loop accumulates it. No algorithm of its own
// (ARCHITECTURE principle 2): validation, the barrier, conversions and metrics.
//
// The Step barrier: a request carries actions for step t (the env's current t) of some UAVs. The
// submissions for t collect until every present UAV has one (quorum and rejoin: SetAbsent marks
// the UAVs whose learners dropped out; they take the hover action env::kHoverAction, and their
// own actions are refused while absent); the caller (or the SetAbsent call) that completes the set
// steps the env once (actions in UAV id order) and every caller waiting on t gets the same
// response. A caller that has waited the step timeout without the step being taken fails with
// DEADLINE_EXCEEDED naming the missing UAVs; the submissions for t are then dropped (every caller
// waiting on t gets that error), so nothing is half-applied and t can be submitted afresh.
// Configure or Reset while submissions are pending drop them the same way (ABORTED). The step
// timeout is the constructor's, or, when that is zero, twice the configured run's
// federation.learner_deadline_s (longer than the driver takes to drop a learner that stopped
// answering, so the barrier never gives up on the UAVs still present first).
//
// Thread-safe: every method may be called from any thread (the gRPC server's).
#ifndef SCFL_SERVICES_ENV_ENV_SERVICE_H_
#define SCFL_SERVICES_ENV_ENV_SERVICE_H_

#include <memory>
#include <optional>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "core/env/swarm_env.h"
#include "core/experiment/config.h"
#include "core/experiment/results.h"
#include "core/experiment/rollout_envs.h"
#include "scfl/v1/env.grpc.pb.h"
#include "services/common/api.h"
#include "services/common/grpc_adapter.h"
#include "services/common/metrics.h"

namespace scfl::services {

class EnvService final : public EnvApi {
 public:
  // `metrics` may be nullptr (nothing recorded); it must outlive the service. A zero
  // `step_timeout` derives it from the configured run (see above).
  explicit EnvService(Metrics* metrics, absl::Duration step_timeout = absl::Seconds(30));
  ~EnvService() override;

  // Errors: InvalidArgument "config: KEY: reason" for a config the strict loader refuses (or that
  // the env refuses); nothing changes then.
  absl::Status Configure(const pb::ConfigureEnvRequest& request,
                         pb::ConfigureEnvResponse* response) override;
  // Errors: FailedPrecondition before Configure; InvalidArgument "episode: ..." outside
  // [0, total_episodes).
  absl::Status Reset(const pb::ResetRequest& request, pb::ResetResponse* response) override;
  // Errors: FailedPrecondition before Reset or after the episode's last step; InvalidArgument
  // naming the field for a t other than the env's current t, an empty action list, a uav_id
  // outside [0, N), a UAV twice (in the request or already submitted for t), an action outside
  // [0, 7); DeadlineExceeded (see above); Aborted when a Configure / Reset dropped the step.
  absl::Status Step(const pb::StepRequest& request, pb::StepResponse* response) override;
  // Replaces the set of absent UAVs (see above); completes a pending step whose present UAVs have
  // all submitted. Errors: FailedPrecondition before Configure; InvalidArgument "uav_ids[j]" (outside
  // [0, N) or repeated), "uav_ids" (all N: at least one UAV must act). Nothing changes then.
  absl::Status SetAbsent(const pb::SetAbsentRequest& request,
                         pb::SetAbsentResponse* response) override;
  // Errors: FailedPrecondition before Reset.
  absl::Status GetState(const pb::GetStateRequest& request,
                        pb::GetStateResponse* response) override;
  // The steps taken since the last Reset or GetSteps (at most the horizon), then forgotten.
  // Errors: FailedPrecondition before Reset.
  absl::Status GetSteps(const pb::GetStepsRequest& request,
                        pb::GetStepsResponse* response) override;
  // The `scfl evaluate` contract (experiment::EvaluateScenarioJson, SPEC constants); needs no
  // Configure. Errors: InvalidArgument "scenario_json: <problem>".
  absl::Status EvaluateDeployment(const pb::EvaluateDeploymentRequest& request,
                                  pb::EvaluateDeploymentResponse* response) override;

 private:
  // The submissions for one step t; shared with the callers waiting on it.
  struct PendingStep {
    int t = 0;
    std::vector<int> actions;  // E x N (copy c's UAV i at c N + i), -1 = not yet submitted
    int submitted = 0;
    bool finished = false;
    absl::Status status;       // the outcome, once finished
    pb::StepResponse response;
  };

  // Finishes the pending step (if any) with `status` and wakes its waiters.
  void DropPending(const absl::Status& status) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Whether every present UAV has submitted its action for the pending step.
  bool Complete(const PendingStep& pending) const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Takes the pending step (absent UAVs hovering), finishes it and wakes its waiters.
  void FinishPending() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Duration StepTimeout() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Steps the env with the pending actions and fills pending_->response.
  absl::Status TakeStep(PendingStep* pending) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  Metrics* const metrics_;
  const absl::Duration step_timeout_;

  absl::Mutex mu_;
  absl::CondVar step_done_;
  std::optional<experiment::RunConfig> config_ ABSL_GUARDED_BY(mu_);
  std::optional<experiment::RolloutEnvs> envs_ ABSL_GUARDED_BY(mu_);
  bool reset_ ABSL_GUARDED_BY(mu_) = false;  // an episode has been started
  int episode_ ABSL_GUARDED_BY(mu_) = -1;
  std::vector<experiment::EpisodeRow> rows_ ABSL_GUARDED_BY(mu_);  // per copy, the episode's sums
  std::shared_ptr<PendingStep> pending_ ABSL_GUARDED_BY(mu_);
  std::vector<pb::StepResponse> steps_ ABSL_GUARDED_BY(mu_);  // since Reset / GetSteps
  std::vector<bool> absent_ ABSL_GUARDED_BY(mu_);  // per UAV: its learner dropped out (hovers)
};

// The gRPC adapter: forwards every call to an EnvApi, maps the status (ToGrpc) and records
// Metrics::RecordRpc("EnvService", method, seconds, code); for the Step stream one record per
// message. Step reads a request, calls the class, writes the response, until the client closes;
// an error ends the stream with that status.
class EnvGrpcService final : public RawStreamService<::scfl::v1::EnvService> {
 public:
  // Neither pointer is owned; `metrics` may be nullptr.
  EnvGrpcService(EnvApi* impl, Metrics* metrics);

  grpc::Status Configure(grpc::ServerContext* context, const pb::ConfigureEnvRequest* request,
                         pb::ConfigureEnvResponse* response) override;
  grpc::Status Reset(grpc::ServerContext* context, const pb::ResetRequest* request,
                     pb::ResetResponse* response) override;
  // Served raw (ServeRawStream): a message that is not a StepRequest is INVALID_ARGUMENT.
  grpc::Status Step(grpc::ServerContext* context, RawStream* stream);
  grpc::Status SetAbsent(grpc::ServerContext* context, const pb::SetAbsentRequest* request,
                         pb::SetAbsentResponse* response) override;
  grpc::Status GetState(grpc::ServerContext* context, const pb::GetStateRequest* request,
                        pb::GetStateResponse* response) override;
  grpc::Status GetSteps(grpc::ServerContext* context, const pb::GetStepsRequest* request,
                        pb::GetStepsResponse* response) override;
  grpc::Status EvaluateDeployment(grpc::ServerContext* context,
                                  const pb::EvaluateDeploymentRequest* request,
                                  pb::EvaluateDeploymentResponse* response) override;

 private:
  EnvApi* const impl_;
  Metrics* const metrics_;
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_ENV_ENV_SERVICE_H_
