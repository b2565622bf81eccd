// LearnerGrpcService: forwards to a LearnerApi (the class or, in tests, anything implementing it).
#include "services/common/grpc_adapter.h"
#include "services/learner/learner_service.h"

namespace scfl::services {
namespace {

constexpr const char* kService = "LearnerService";  // the label EnvService uses too

}  // namespace

LearnerGrpcService::LearnerGrpcService(LearnerApi* api, Metrics* metrics)
    : api_(api), metrics_(metrics) {}

grpc::Status LearnerGrpcService::Configure(grpc::ServerContext*,
                                           const pb::ConfigureLearnerRequest* request,
                                           pb::ConfigureLearnerResponse* response) {
  return ForwardRpc(metrics_, kService, "Configure",
                    [&] { return api_->Configure(*request, response); });
}

grpc::Status LearnerGrpcService::Act(
    grpc::ServerContext*, grpc::ServerReaderWriter<pb::ActResponse, pb::ActRequest>* stream) {
  return ServeStream(metrics_, kService, "Act", stream,
                     [&](const pb::ActRequest& request, pb::ActResponse* response) {
                       return api_->Act(request, response);
                     });
}

grpc::Status LearnerGrpcService::RunSteps(grpc::ServerContext*, const pb::RunStepsRequest* request,
                                          pb::RunStepsResponse* response) {
  return ForwardRpc(metrics_, kService, "RunSteps",
                    [&] { return api_->RunSteps(*request, response); });
}

grpc::Status LearnerGrpcService::GetRewardStats(grpc::ServerContext*,
                                                const pb::GetRewardStatsRequest* request,
                                                pb::GetRewardStatsResponse* response) {
  return ForwardRpc(metrics_, kService, "GetRewardStats",
                    [&] { return api_->GetRewardStats(*request, response); });
}

grpc::Status LearnerGrpcService::NormaliseRewards(grpc::ServerContext*,
                                                  const pb::NormaliseRewardsRequest* request,
                                                  pb::NormaliseRewardsResponse* response) {
  return ForwardRpc(metrics_, kService, "NormaliseRewards",
                    [&] { return api_->NormaliseRewards(*request, response); });
}

grpc::Status LearnerGrpcService::SetAdvantages(grpc::ServerContext*,
                                               const pb::SetAdvantagesRequest* request,
                                               pb::SetAdvantagesResponse* response) {
  return ForwardRpc(metrics_, kService, "SetAdvantages",
                    [&] { return api_->SetAdvantages(*request, response); });
}

grpc::Status LearnerGrpcService::ComputeUpdate(grpc::ServerContext*,
                                               const pb::ComputeUpdateRequest* request,
                                               pb::ComputeUpdateResponse* response) {
  return ForwardRpc(metrics_, kService, "ComputeUpdate",
                    [&] { return api_->ComputeUpdate(*request, response); });
}

grpc::Status LearnerGrpcService::SetActor(grpc::ServerContext*, const pb::SetActorRequest* request,
                                          pb::SetActorResponse* response) {
  return ForwardRpc(metrics_, kService, "SetActor",
                    [&] { return api_->SetActor(*request, response); });
}

grpc::Status LearnerGrpcService::GetFisher(grpc::ServerContext*, const pb::GetFisherRequest* request,
                                           pb::GetFisherResponse* response) {
  return ForwardRpc(metrics_, kService, "GetFisher",
                    [&] { return api_->GetFisher(*request, response); });
}

grpc::Status LearnerGrpcService::EndInterval(grpc::ServerContext*,
                                             const pb::EndIntervalRequest* request,
                                             pb::EndIntervalResponse* response) {
  return ForwardRpc(metrics_, kService, "EndInterval",
                    [&] { return api_->EndInterval(*request, response); });
}

grpc::Status LearnerGrpcService::GetStatus(grpc::ServerContext*,
                                           const pb::GetLearnerStatusRequest* request,
                                           pb::LearnerStatus* response) {
  return ForwardRpc(metrics_, kService, "GetStatus",
                    [&] { return api_->GetStatus(*request, response); });
}

}  // namespace scfl::services
