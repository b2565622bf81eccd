// The three services' behaviour as C++ interfaces over the proto messages (ARCHITECTURE principle
// 3). Each service class (services/NAME/NAME_service.h) implements one of them; so does each gRPC
// client (services/common/clients.h). The run driver (services/platform/driver.h) sees only these
// interfaces, so the embedded mode (the classes, called directly: no serialisation, no sockets) and
// the distributed mode (the clients, over gRPC) run one code path.
//
// Every method returns OK and fills the response, or an error status whose message names the bad
// field (INVALID_ARGUMENT for a bad request, FAILED_PRECONDITION for a call out of order, e.g.
// before Configure). A refused request changes nothing. The streaming RPCs (EnvService.Step,
// LearnerService.Act, FederationService.CentralAct) appear here as one request -> one response.
#ifndef SCFL_SERVICES_COMMON_API_H_
#define SCFL_SERVICES_COMMON_API_H_

#include "absl/status/status.h"
#include "scfl/v1/env.pb.h"
#include "scfl/v1/federation.pb.h"
#include "scfl/v1/learner.pb.h"

namespace scfl::services {

namespace pb = ::scfl::v1;

class EnvApi {
 public:
  virtual ~EnvApi() = default;
  virtual absl::Status Configure(const pb::ConfigureEnvRequest& request,
                                 pb::ConfigureEnvResponse* response) = 0;
  virtual absl::Status Reset(const pb::ResetRequest& request, pb::ResetResponse* response) = 0;
  // Blocks until every UAV's action for request.t is in (see env.proto), then returns the step.
  virtual absl::Status Step(const pb::StepRequest& request, pb::StepResponse* response) = 0;
  virtual absl::Status SetAbsent(const pb::SetAbsentRequest& request,
                                 pb::SetAbsentResponse* response) = 0;
  virtual absl::Status GetState(const pb::GetStateRequest& request,
                                pb::GetStateResponse* response) = 0;
  virtual absl::Status GetSteps(const pb::GetStepsRequest& request,
                                pb::GetStepsResponse* response) = 0;
  virtual absl::Status EvaluateDeployment(const pb::EvaluateDeploymentRequest& request,
                                          pb::EvaluateDeploymentResponse* response) = 0;
};

class LearnerApi {
 public:
  virtual ~LearnerApi() = default;
  virtual absl::Status Configure(const pb::ConfigureLearnerRequest& request,
                                 pb::ConfigureLearnerResponse* response) = 0;
  virtual absl::Status Act(const pb::ActRequest& request, pb::ActResponse* response) = 0;
  virtual absl::Status RunSteps(const pb::RunStepsRequest& request,
                                pb::RunStepsResponse* response) = 0;
  virtual absl::Status GetRewardStats(const pb::GetRewardStatsRequest& request,
                                      pb::GetRewardStatsResponse* response) = 0;
  virtual absl::Status NormaliseRewards(const pb::NormaliseRewardsRequest& request,
                                        pb::NormaliseRewardsResponse* response) = 0;
  virtual absl::Status SetAdvantages(const pb::SetAdvantagesRequest& request,
                                     pb::SetAdvantagesResponse* response) = 0;
  virtual absl::Status ComputeUpdate(const pb::ComputeUpdateRequest& request,
                                     pb::ComputeUpdateResponse* response) = 0;
  virtual absl::Status SetActor(const pb::SetActorRequest& request,
                                pb::SetActorResponse* response) = 0;
  virtual absl::Status GetFisher(const pb::GetFisherRequest& request,
                                 pb::GetFisherResponse* response) = 0;
  virtual absl::Status EndInterval(const pb::EndIntervalRequest& request,
                                   pb::EndIntervalResponse* response) = 0;
  virtual absl::Status GetStatus(const pb::GetLearnerStatusRequest& request,
                                 pb::LearnerStatus* response) = 0;
  virtual absl::Status SaveState(const pb::SaveLearnerStateRequest& request,
                                 pb::LearnerState* response) = 0;
  virtual absl::Status RestoreState(const pb::LearnerState& request,
                                    pb::RestoreLearnerStateResponse* response) = 0;
};

class FederationApi {
 public:
  virtual ~FederationApi() = default;
  virtual absl::Status Configure(const pb::ConfigureFederationRequest& request,
                                 pb::ConfigureFederationResponse* response) = 0;
  virtual absl::Status Join(const pb::JoinRequest& request, pb::JoinResponse* response) = 0;
  virtual absl::Status MergeRewardStats(const pb::MergeRewardStatsRequest& request,
                                        pb::MergeRewardStatsResponse* response) = 0;
  virtual absl::Status ComputeAdvantages(const pb::ComputeAdvantagesRequest& request,
                                         pb::ComputeAdvantagesResponse* response) = 0;
  virtual absl::Status SubmitGradients(const pb::SubmitGradientsRequest& request,
                                       pb::SubmitGradientsResponse* response) = 0;
  virtual absl::Status EndTask(const pb::EndTaskRequest& request,
                               pb::EndTaskResponse* response) = 0;
  virtual absl::Status CentralAct(const pb::CentralActRequest& request,
                                  pb::CentralActResponse* response) = 0;
  virtual absl::Status Checkpoint(const pb::CheckpointRequest& request,
                                  pb::CheckpointResponse* response) = 0;
  virtual absl::Status Restore(const pb::RestoreRequest& request,
                               pb::RestoreResponse* response) = 0;
  virtual absl::Status GetStatus(const pb::GetFederationStatusRequest& request,
                                 pb::FederationStatus* response) = 0;
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_API_H_
