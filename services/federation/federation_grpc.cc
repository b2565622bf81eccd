// FederationGrpcService: forwards to a FederationApi (the class or, in tests, anything implementing
// it).
#include "services/common/grpc_adapter.h"
#include "services/federation/federation_service.h"

namespace scfl::services {
namespace {

constexpr const char* kService = "FederationService";  // the label EnvService uses too

// The UAV ids a request speaks for (a learner may only speak for its own).
template <typename Clients>
std::vector<int> ClientIds(const Clients& clients) {
  std::vector<int> ids;
  for (const auto& c : clients) ids.push_back(c.uav_id());
  return ids;
}

}  // namespace

FederationGrpcService::FederationGrpcService(FederationApi* api, Metrics* metrics)
    : api_(api), metrics_(metrics) {
  ServeRawStream("CentralAct", &FederationGrpcService::CentralAct);
}

grpc::Status FederationGrpcService::Configure(grpc::ServerContext* context,
                                              const pb::ConfigureFederationRequest* request,
                                              pb::ConfigureFederationResponse* response) {
  return ForwardRpc(metrics_, kService, "Configure",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "Configure"); !s.ok()) return s;
                      return api_->Configure(*request, response);
                    });
}

grpc::Status FederationGrpcService::Join(grpc::ServerContext* context, const pb::JoinRequest* request,
                                         pb::JoinResponse* response) {
  return ForwardRpc(metrics_, kService, "Join",
                    [&] {
                      if (absl::Status s = RequireSelfOrDriver(*context, "Join", {request->uav_id()}); !s.ok()) return s;
                      return api_->Join(*request, response);
                    });
}

grpc::Status FederationGrpcService::MergeRewardStats(grpc::ServerContext* context,
                                                     const pb::MergeRewardStatsRequest* request,
                                                     pb::MergeRewardStatsResponse* response) {
  return ForwardRpc(metrics_, kService, "MergeRewardStats",
                    [&] {
                      if (absl::Status s = RequireSelfOrDriver(*context, "MergeRewardStats", ClientIds(request->clients())); !s.ok()) return s;
                      return api_->MergeRewardStats(*request, response);
                    });
}

grpc::Status FederationGrpcService::ComputeAdvantages(grpc::ServerContext* context,
                                                      const pb::ComputeAdvantagesRequest* request,
                                                      pb::ComputeAdvantagesResponse* response) {
  return ForwardRpc(metrics_, kService, "ComputeAdvantages",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "ComputeAdvantages"); !s.ok()) return s;
                      return api_->ComputeAdvantages(*request, response);
                    });
}

grpc::Status FederationGrpcService::SubmitGradients(grpc::ServerContext* context,
                                                    const pb::SubmitGradientsRequest* request,
                                                    pb::SubmitGradientsResponse* response) {
  return ForwardRpc(metrics_, kService, "SubmitGradients",
                    [&] {
                      if (absl::Status s = RequireSelfOrDriver(*context, "SubmitGradients", ClientIds(request->clients())); !s.ok()) return s;
                      return api_->SubmitGradients(*request, response);
                    });
}

grpc::Status FederationGrpcService::EndTask(grpc::ServerContext* context, const pb::EndTaskRequest* request,
                                            pb::EndTaskResponse* response) {
  return ForwardRpc(metrics_, kService, "EndTask",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "EndTask"); !s.ok()) return s;
                      return api_->EndTask(*request, response);
                    });
}

grpc::Status FederationGrpcService::CentralAct(grpc::ServerContext* context, RawStream* stream) {
  return ServeStream<pb::CentralActRequest, pb::CentralActResponse>(
      metrics_, kService, "CentralAct", context, stream,
      [&](const pb::CentralActRequest& request, pb::CentralActResponse* response) {
        if (absl::Status s = RequireDriver(*context, "CentralAct"); !s.ok()) return s;
        return api_->CentralAct(request, response);
      });
}

grpc::Status FederationGrpcService::Checkpoint(grpc::ServerContext* context,
                                               const pb::CheckpointRequest* request,
                                               pb::CheckpointResponse* response) {
  return ForwardRpc(metrics_, kService, "Checkpoint",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "Checkpoint"); !s.ok()) return s;
                      return api_->Checkpoint(*request, response);
                    });
}

grpc::Status FederationGrpcService::Restore(grpc::ServerContext* context, const pb::RestoreRequest* request,
                                            pb::RestoreResponse* response) {
  return ForwardRpc(metrics_, kService, "Restore",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "Restore"); !s.ok()) return s;
                      return api_->Restore(*request, response);
                    });
}

grpc::Status FederationGrpcService::GetStatus(grpc::ServerContext* context,
                                              const pb::GetFederationStatusRequest* request,
                                              pb::FederationStatus* response) {
  return ForwardRpc(metrics_, kService, "GetStatus",
                    [&] {
                      if (absl::Status s = RequireAnyCaller(*context); !s.ok()) return s;
                      return api_->GetStatus(*request, response);
                    });
}

}  // namespace scfl::services
