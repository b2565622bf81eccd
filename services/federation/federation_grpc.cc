// FederationGrpcService: forwards to a FederationApi (the class or, in tests, anything implementing
// it).
#include "services/common/grpc_adapter.h"
#include "services/federation/federation_service.h"

namespace scfl::services {
namespace {

constexpr const char* kService = "FederationService";  // the label EnvService uses too

}  // namespace

FederationGrpcService::FederationGrpcService(FederationApi* api, Metrics* metrics)
    : api_(api), metrics_(metrics) {}

grpc::Status FederationGrpcService::Configure(grpc::ServerContext*,
                                              const pb::ConfigureFederationRequest* request,
                                              pb::ConfigureFederationResponse* response) {
  return ForwardRpc(metrics_, kService, "Configure",
                    [&] { return api_->Configure(*request, response); });
}

grpc::Status FederationGrpcService::Join(grpc::ServerContext*, const pb::JoinRequest* request,
                                         pb::JoinResponse* response) {
  return ForwardRpc(metrics_, kService, "Join",
                    [&] { return api_->Join(*request, response); });
}

grpc::Status FederationGrpcService::MergeRewardStats(grpc::ServerContext*,
                                                     const pb::MergeRewardStatsRequest* request,
                                                     pb::MergeRewardStatsResponse* response) {
  return ForwardRpc(metrics_, kService, "MergeRewardStats",
                    [&] { return api_->MergeRewardStats(*request, response); });
}

grpc::Status FederationGrpcService::ComputeAdvantages(grpc::ServerContext*,
                                                      const pb::ComputeAdvantagesRequest* request,
                                                      pb::ComputeAdvantagesResponse* response) {
  return ForwardRpc(metrics_, kService, "ComputeAdvantages",
                    [&] { return api_->ComputeAdvantages(*request, response); });
}

grpc::Status FederationGrpcService::SubmitGradients(grpc::ServerContext*,
                                                    const pb::SubmitGradientsRequest* request,
                                                    pb::SubmitGradientsResponse* response) {
  return ForwardRpc(metrics_, kService, "SubmitGradients",
                    [&] { return api_->SubmitGradients(*request, response); });
}

grpc::Status FederationGrpcService::EndTask(grpc::ServerContext*, const pb::EndTaskRequest* request,
                                            pb::EndTaskResponse* response) {
  return ForwardRpc(metrics_, kService, "EndTask",
                    [&] { return api_->EndTask(*request, response); });
}

grpc::Status FederationGrpcService::CentralAct(
    grpc::ServerContext*,
    grpc::ServerReaderWriter<pb::CentralActResponse, pb::CentralActRequest>* stream) {
  return ServeStream(metrics_, kService, "CentralAct", stream,
                     [&](const pb::CentralActRequest& request, pb::CentralActResponse* response) {
                       return api_->CentralAct(request, response);
                     });
}

grpc::Status FederationGrpcService::Checkpoint(grpc::ServerContext*,
                                               const pb::CheckpointRequest* request,
                                               pb::CheckpointResponse* response) {
  return ForwardRpc(metrics_, kService, "Checkpoint",
                    [&] { return api_->Checkpoint(*request, response); });
}

grpc::Status FederationGrpcService::Restore(grpc::ServerContext*, const pb::RestoreRequest* request,
                                            pb::RestoreResponse* response) {
  return ForwardRpc(metrics_, kService, "Restore",
                    [&] { return api_->Restore(*request, response); });
}

grpc::Status FederationGrpcService::GetStatus(grpc::ServerContext*,
                                              const pb::GetFederationStatusRequest* request,
                                              pb::FederationStatus* response) {
  return ForwardRpc(metrics_, kService, "GetStatus",
                    [&] { return api_->GetStatus(*request, response); });
}

}  // namespace scfl::services
