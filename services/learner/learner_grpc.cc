// LearnerGrpcService: forwards to a LearnerApi (the class or, in tests, anything implementing it).
#include <chrono>

#include "services/common/server.h"
#include "services/learner/learner_service.h"

namespace scfl::services {
namespace {

constexpr const char* kService = "LearnerService";  // the label EnvService uses too

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace

LearnerGrpcService::LearnerGrpcService(LearnerApi* api, Metrics* metrics)
    : api_(api), metrics_(metrics) {}

template <typename Request, typename Response>
grpc::Status LearnerGrpcService::Forward(const char* method,
                                         absl::Status (LearnerApi::*call)(const Request&, Response*),
                                         const Request* request, Response* response) {
  const auto start = std::chrono::steady_clock::now();
  const absl::Status status = (api_->*call)(*request, response);
  if (metrics_ != nullptr) metrics_->RecordRpc(kService, method, SecondsSince(start), status.code());
  return ToGrpc(status);
}

grpc::Status LearnerGrpcService::Configure(grpc::ServerContext*,
                                           const pb::ConfigureLearnerRequest* request,
                                           pb::ConfigureLearnerResponse* response) {
  return Forward("Configure", &LearnerApi::Configure, request, response);
}

grpc::Status LearnerGrpcService::Act(
    grpc::ServerContext*, grpc::ServerReaderWriter<pb::ActResponse, pb::ActRequest>* stream) {
  pb::ActRequest request;
  while (stream->Read(&request)) {
    pb::ActResponse response;
    const auto start = std::chrono::steady_clock::now();
    const absl::Status status = api_->Act(request, &response);
    if (metrics_ != nullptr) metrics_->RecordRpc(kService, "Act", SecondsSince(start), status.code());
    if (!status.ok()) return ToGrpc(status);
    if (!stream->Write(response)) {
      return grpc::Status(grpc::StatusCode::CANCELLED, "Act: the client closed the stream");
    }
  }
  return grpc::Status::OK;
}

grpc::Status LearnerGrpcService::RunSteps(grpc::ServerContext*, const pb::RunStepsRequest* request,
                                          pb::RunStepsResponse* response) {
  return Forward("RunSteps", &LearnerApi::RunSteps, request, response);
}

grpc::Status LearnerGrpcService::GetRewardStats(grpc::ServerContext*,
                                                const pb::GetRewardStatsRequest* request,
                                                pb::GetRewardStatsResponse* response) {
  return Forward("GetRewardStats", &LearnerApi::GetRewardStats, request, response);
}

grpc::Status LearnerGrpcService::NormaliseRewards(grpc::ServerContext*,
                                                  const pb::NormaliseRewardsRequest* request,
                                                  pb::NormaliseRewardsResponse* response) {
  return Forward("NormaliseRewards", &LearnerApi::NormaliseRewards, request, response);
}

grpc::Status LearnerGrpcService::SetAdvantages(grpc::ServerContext*,
                                               const pb::SetAdvantagesRequest* request,
                                               pb::SetAdvantagesResponse* response) {
  return Forward("SetAdvantages", &LearnerApi::SetAdvantages, request, response);
}

grpc::Status LearnerGrpcService::ComputeUpdate(grpc::ServerContext*,
                                               const pb::ComputeUpdateRequest* request,
                                               pb::ComputeUpdateResponse* response) {
  return Forward("ComputeUpdate", &LearnerApi::ComputeUpdate, request, response);
}

grpc::Status LearnerGrpcService::SetActor(grpc::ServerContext*, const pb::SetActorRequest* request,
                                          pb::SetActorResponse* response) {
  return Forward("SetActor", &LearnerApi::SetActor, request, response);
}

grpc::Status LearnerGrpcService::GetFisher(grpc::ServerContext*, const pb::GetFisherRequest* request,
                                           pb::GetFisherResponse* response) {
  return Forward("GetFisher", &LearnerApi::GetFisher, request, response);
}

grpc::Status LearnerGrpcService::EndInterval(grpc::ServerContext*,
                                             const pb::EndIntervalRequest* request,
                                             pb::EndIntervalResponse* response) {
  return Forward("EndInterval", &LearnerApi::EndInterval, request, response);
}

grpc::Status LearnerGrpcService::GetStatus(grpc::ServerContext*,
                                           const pb::GetLearnerStatusRequest* request,
                                           pb::LearnerStatus* response) {
  return Forward("GetStatus", &LearnerApi::GetStatus, request, response);
}

}  // namespace scfl::services
