// FederationGrpcService: forwards to a FederationApi (the class or, in tests, anything implementing
// it).
#include <chrono>

#include "services/common/server.h"
#include "services/federation/federation_service.h"

namespace scfl::services {
namespace {

constexpr const char* kService = "FederationService";  // the label EnvService uses too

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace

FederationGrpcService::FederationGrpcService(FederationApi* api, Metrics* metrics)
    : api_(api), metrics_(metrics) {}

template <typename Request, typename Response>
grpc::Status FederationGrpcService::Forward(
    const char* method, absl::Status (FederationApi::*call)(const Request&, Response*),
    const Request* request, Response* response) {
  const auto start = std::chrono::steady_clock::now();
  const absl::Status status = (api_->*call)(*request, response);
  if (metrics_ != nullptr) metrics_->RecordRpc(kService, method, SecondsSince(start), status.code());
  return ToGrpc(status);
}

grpc::Status FederationGrpcService::Configure(grpc::ServerContext*,
                                              const pb::ConfigureFederationRequest* request,
                                              pb::ConfigureFederationResponse* response) {
  return Forward("Configure", &FederationApi::Configure, request, response);
}

grpc::Status FederationGrpcService::Join(grpc::ServerContext*, const pb::JoinRequest* request,
                                         pb::JoinResponse* response) {
  return Forward("Join", &FederationApi::Join, request, response);
}

grpc::Status FederationGrpcService::MergeRewardStats(grpc::ServerContext*,
                                                     const pb::MergeRewardStatsRequest* request,
                                                     pb::MergeRewardStatsResponse* response) {
  return Forward("MergeRewardStats", &FederationApi::MergeRewardStats, request, response);
}

grpc::Status FederationGrpcService::ComputeAdvantages(grpc::ServerContext*,
                                                      const pb::ComputeAdvantagesRequest* request,
                                                      pb::ComputeAdvantagesResponse* response) {
  return Forward("ComputeAdvantages", &FederationApi::ComputeAdvantages, request, response);
}

grpc::Status FederationGrpcService::SubmitGradients(grpc::ServerContext*,
                                                    const pb::SubmitGradientsRequest* request,
                                                    pb::SubmitGradientsResponse* response) {
  return Forward("SubmitGradients", &FederationApi::SubmitGradients, request, response);
}

grpc::Status FederationGrpcService::EndTask(grpc::ServerContext*, const pb::EndTaskRequest* request,
                                            pb::EndTaskResponse* response) {
  return Forward("EndTask", &FederationApi::EndTask, request, response);
}

grpc::Status FederationGrpcService::CentralAct(
    grpc::ServerContext*,
    grpc::ServerReaderWriter<pb::CentralActResponse, pb::CentralActRequest>* stream) {
  pb::CentralActRequest request;
  while (stream->Read(&request)) {
    pb::CentralActResponse response;
    const auto start = std::chrono::steady_clock::now();
    const absl::Status status = api_->CentralAct(request, &response);
    if (metrics_ != nullptr) {
      metrics_->RecordRpc(kService, "CentralAct", SecondsSince(start), status.code());
    }
    if (!status.ok()) return ToGrpc(status);
    if (!stream->Write(response)) {
      return grpc::Status(grpc::StatusCode::CANCELLED, "CentralAct: the client closed the stream");
    }
  }
  return grpc::Status::OK;
}

grpc::Status FederationGrpcService::Checkpoint(grpc::ServerContext*,
                                               const pb::CheckpointRequest* request,
                                               pb::CheckpointResponse* response) {
  return Forward("Checkpoint", &FederationApi::Checkpoint, request, response);
}

grpc::Status FederationGrpcService::Restore(grpc::ServerContext*, const pb::RestoreRequest* request,
                                            pb::RestoreResponse* response) {
  return Forward("Restore", &FederationApi::Restore, request, response);
}

grpc::Status FederationGrpcService::GetStatus(grpc::ServerContext*,
                                              const pb::GetFederationStatusRequest* request,
                                              pb::FederationStatus* response) {
  return Forward("GetStatus", &FederationApi::GetStatus, request, response);
}

}  // namespace scfl::services
