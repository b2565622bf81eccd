// gRPC clients of the three services, each implementing its services/common/api.h interface (the
// gRPC binding of the loop's ports and the learners' connection to the env use them). Every call
// carries a deadline; the streaming RPCs keep one stream open per episode (env Step: closed after
// the step that ends the episode; federation CentralAct) or per use (learner Act) and reopen it
// lazily, each stream with its own deadline.
// Errors carry the peer's name and the RPC, e.g.
//   "learner 2 at 127.0.0.1:40123: Act: UNAVAILABLE: Socket closed".
// Not thread-safe: one driver thread per client.
#ifndef SCFL_SERVICES_COMMON_CLIENTS_H_
#define SCFL_SERVICES_COMMON_CLIENTS_H_

#include <chrono>
#include <memory>
#include <string>

#include "grpcpp/grpcpp.h"
#include "scfl/v1/env.grpc.pb.h"
#include "scfl/v1/federation.grpc.pb.h"
#include "scfl/v1/learner.grpc.pb.h"
#include "services/common/api.h"
#include "services/common/channel_options.h"

namespace scfl::services {

struct ClientTimeouts {
  std::chrono::milliseconds call{60'000};     // unary calls
  std::chrono::milliseconds stream{900'000};  // one stream (an episode or an interval)
};

// Waits until `channel` is connected; DeadlineExceeded naming `name` after `timeout`.
absl::Status WaitConnected(const std::shared_ptr<grpc::Channel>& channel, const std::string& name,
                           std::chrono::milliseconds timeout);

// How a process's channels are made: the credentials (MakeChannelCredentials of its
// ClientSecurity, built once; nullptr = plaintext) and the bounds (services/common/channel_options.h).
struct ChannelConfig {
  std::shared_ptr<grpc::ChannelCredentials> credentials;
  ChannelLimits limits;
};

// A channel to host:port (or unix:PATH) with `config`'s credentials, message-size bound and
// keepalive. The default config is plaintext with the default bounds (in-process tests).
std::shared_ptr<grpc::Channel> MakeChannel(const std::string& address,
                                           const ChannelConfig& config = {});

template <typename Request, typename Response>
class StreamCall;  // one bidi stream, request -> response (clients.cc)

class EnvClient final : public EnvApi {
 public:
  EnvClient(std::shared_ptr<grpc::Channel> channel, std::string name, ClientTimeouts timeouts = {});
  ~EnvClient() override;
  absl::Status Configure(const pb::ConfigureEnvRequest& request,
                         pb::ConfigureEnvResponse* response) override;
  absl::Status Reset(const pb::ResetRequest& request, pb::ResetResponse* response) override;
  absl::Status Step(const pb::StepRequest& request, pb::StepResponse* response) override;
  absl::Status SetAbsent(const pb::SetAbsentRequest& request,
                         pb::SetAbsentResponse* response) override;
  absl::Status GetState(const pb::GetStateRequest& request, pb::GetStateResponse* response) override;
  absl::Status GetSteps(const pb::GetStepsRequest& request, pb::GetStepsResponse* response) override;
  absl::Status EvaluateDeployment(const pb::EvaluateDeploymentRequest& request,
                                  pb::EvaluateDeploymentResponse* response) override;

 private:
  std::unique_ptr<pb::EnvService::Stub> stub_;
  std::string name_;
  ClientTimeouts timeouts_;
  std::unique_ptr<StreamCall<pb::StepRequest, pb::StepResponse>> step_;
};

class LearnerClient final : public LearnerApi {
 public:
  LearnerClient(std::shared_ptr<grpc::Channel> channel, std::string name,
                ClientTimeouts timeouts = {});
  ~LearnerClient() override;
  absl::Status Configure(const pb::ConfigureLearnerRequest& request,
                         pb::ConfigureLearnerResponse* response) override;
  absl::Status Act(const pb::ActRequest& request, pb::ActResponse* response) override;
  absl::Status RunSteps(const pb::RunStepsRequest& request, pb::RunStepsResponse* response) override;
  absl::Status GetRewardStats(const pb::GetRewardStatsRequest& request,
                              pb::GetRewardStatsResponse* response) override;
  absl::Status NormaliseRewards(const pb::NormaliseRewardsRequest& request,
                                pb::NormaliseRewardsResponse* response) override;
  absl::Status SetAdvantages(const pb::SetAdvantagesRequest& request,
                             pb::SetAdvantagesResponse* response) override;
  absl::Status ComputeUpdate(const pb::ComputeUpdateRequest& request,
                             pb::ComputeUpdateResponse* response) override;
  absl::Status SetActor(const pb::SetActorRequest& request, pb::SetActorResponse* response) override;
  absl::Status GetFisher(const pb::GetFisherRequest& request, pb::GetFisherResponse* response) override;
  absl::Status EndInterval(const pb::EndIntervalRequest& request,
                           pb::EndIntervalResponse* response) override;
  absl::Status GetStatus(const pb::GetLearnerStatusRequest& request,
                         pb::LearnerStatus* response) override;
  absl::Status SaveState(const pb::SaveLearnerStateRequest& request,
                         pb::LearnerState* response) override;
  absl::Status RestoreState(const pb::LearnerState& request,
                            pb::RestoreLearnerStateResponse* response) override;

  // Whether the channel is connected now (a learner that dropped out may rejoin): never blocks;
  // when not, it starts connecting at once (the reconnect backoff reset). Thread-safe.
  bool Ready();

 private:
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<pb::LearnerService::Stub> stub_;
  std::string name_;
  ClientTimeouts timeouts_;
  std::unique_ptr<StreamCall<pb::ActRequest, pb::ActResponse>> act_;
};

class FederationClient final : public FederationApi {
 public:
  FederationClient(std::shared_ptr<grpc::Channel> channel, std::string name,
                   ClientTimeouts timeouts = {});
  ~FederationClient() override;
  absl::Status Configure(const pb::ConfigureFederationRequest& request,
                         pb::ConfigureFederationResponse* response) override;
  absl::Status Join(const pb::JoinRequest& request, pb::JoinResponse* response) override;
  absl::Status MergeRewardStats(const pb::MergeRewardStatsRequest& request,
                                pb::MergeRewardStatsResponse* response) override;
  absl::Status ComputeAdvantages(const pb::ComputeAdvantagesRequest& request,
                                 pb::ComputeAdvantagesResponse* response) override;
  absl::Status SubmitGradients(const pb::SubmitGradientsRequest& request,
                               pb::SubmitGradientsResponse* response) override;
  absl::Status EndTask(const pb::EndTaskRequest& request, pb::EndTaskResponse* response) override;
  absl::Status CentralAct(const pb::CentralActRequest& request,
                          pb::CentralActResponse* response) override;
  absl::Status Checkpoint(const pb::CheckpointRequest& request,
                          pb::CheckpointResponse* response) override;
  absl::Status Restore(const pb::RestoreRequest& request, pb::RestoreResponse* response) override;
  absl::Status GetStatus(const pb::GetFederationStatusRequest& request,
                         pb::FederationStatus* response) override;

 private:
  std::unique_ptr<pb::FederationService::Stub> stub_;
  std::string name_;
  ClientTimeouts timeouts_;
  std::unique_ptr<StreamCall<pb::CentralActRequest, pb::CentralActResponse>> central_;
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_CLIENTS_H_
