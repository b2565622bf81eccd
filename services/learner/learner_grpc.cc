// LearnerGrpcService: forwards to a LearnerApi (the class or, in tests, anything implementing it).
#include "services/common/grpc_adapter.h"
#include "services/learner/learner_service.h"

namespace scfl::services {
namespace {

constexpr const char* kService = "LearnerService";  // the label EnvService uses too

}  // namespace

LearnerGrpcService::LearnerGrpcService(LearnerApi* api, Metrics* metrics)
    : api_(api), metrics_(metrics) {
  ServeRawStream("Act", &LearnerGrpcService::Act);
}

grpc::Status LearnerGrpcService::Configure(grpc::ServerContext* context,
                                           const pb::ConfigureLearnerRequest* request,
                                           pb::ConfigureLearnerResponse* response) {
  return ForwardRpc(metrics_, kService, "Configure",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "Configure"); !s.ok()) return s;
                      return api_->Configure(*request, response);
                    });
}

grpc::Status LearnerGrpcService::Act(grpc::ServerContext* context, RawStream* stream) {
  return ServeStream<pb::ActRequest, pb::ActResponse>(
      metrics_, kService, "Act", context, stream,
      [&](const pb::ActRequest& request, pb::ActResponse* response) {
        if (absl::Status s = RequireDriver(*context, "Act"); !s.ok()) return s;
        return api_->Act(request, response);
      });
}

grpc::Status LearnerGrpcService::RunSteps(grpc::ServerContext* context, const pb::RunStepsRequest* request,
                                          pb::RunStepsResponse* response) {
  return ForwardRpc(metrics_, kService, "RunSteps",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "RunSteps"); !s.ok()) return s;
                      return api_->RunSteps(*request, response);
                    });
}

grpc::Status LearnerGrpcService::GetRewardStats(grpc::ServerContext* context,
                                                const pb::GetRewardStatsRequest* request,
                                                pb::GetRewardStatsResponse* response) {
  return ForwardRpc(metrics_, kService, "GetRewardStats",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "GetRewardStats"); !s.ok()) return s;
                      return api_->GetRewardStats(*request, response);
                    });
}

grpc::Status LearnerGrpcService::NormaliseRewards(grpc::ServerContext* context,
                                                  const pb::NormaliseRewardsRequest* request,
                                                  pb::NormaliseRewardsResponse* response) {
  return ForwardRpc(metrics_, kService, "NormaliseRewards",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "NormaliseRewards"); !s.ok()) return s;
                      return api_->NormaliseRewards(*request, response);
                    });
}

grpc::Status LearnerGrpcService::SetAdvantages(grpc::ServerContext* context,
                                               const pb::SetAdvantagesRequest* request,
                                               pb::SetAdvantagesResponse* response) {
  return ForwardRpc(metrics_, kService, "SetAdvantages",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "SetAdvantages"); !s.ok()) return s;
                      return api_->SetAdvantages(*request, response);
                    });
}

grpc::Status LearnerGrpcService::ComputeUpdate(grpc::ServerContext* context,
                                               const pb::ComputeUpdateRequest* request,
                                               pb::ComputeUpdateResponse* response) {
  return ForwardRpc(metrics_, kService, "ComputeUpdate",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "ComputeUpdate"); !s.ok()) return s;
                      return api_->ComputeUpdate(*request, response);
                    });
}

grpc::Status LearnerGrpcService::SetActor(grpc::ServerContext* context, const pb::SetActorRequest* request,
                                          pb::SetActorResponse* response) {
  return ForwardRpc(metrics_, kService, "SetActor",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "SetActor"); !s.ok()) return s;
                      return api_->SetActor(*request, response);
                    });
}

grpc::Status LearnerGrpcService::GetFisher(grpc::ServerContext* context, const pb::GetFisherRequest* request,
                                           pb::GetFisherResponse* response) {
  return ForwardRpc(metrics_, kService, "GetFisher",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "GetFisher"); !s.ok()) return s;
                      return api_->GetFisher(*request, response);
                    });
}

grpc::Status LearnerGrpcService::EndInterval(grpc::ServerContext* context,
                                             const pb::EndIntervalRequest* request,
                                             pb::EndIntervalResponse* response) {
  return ForwardRpc(metrics_, kService, "EndInterval",
                    [&] {
                      if (absl::Status s = RequireDriver(*context, "EndInterval"); !s.ok()) return s;
                      return api_->EndInterval(*request, response);
                    });
}

grpc::Status LearnerGrpcService::GetStatus(grpc::ServerContext* context,
                                           const pb::GetLearnerStatusRequest* request,
                                           pb::LearnerStatus* response) {
  return ForwardRpc(metrics_, kService, "GetStatus",
                    [&] {
                      if (absl::Status s = RequireAnyCaller(*context); !s.ok()) return s;
                      return api_->GetStatus(*request, response);
                    });
}

grpc::Status LearnerGrpcService::SaveState(grpc::ServerContext* context,
                                           const pb::SaveLearnerStateRequest* request,
                                           pb::LearnerState* response) {
  return ForwardRpc(metrics_, kService, "SaveState", [&] {
    if (absl::Status s = RequireDriver(*context, "SaveState"); !s.ok()) return s;
    return api_->SaveState(*request, response);
  });
}

grpc::Status LearnerGrpcService::RestoreState(grpc::ServerContext* context,
                                              const pb::LearnerState* request,
                                              pb::RestoreLearnerStateResponse* response) {
  return ForwardRpc(metrics_, kService, "RestoreState", [&] {
    if (absl::Status s = RequireDriver(*context, "RestoreState"); !s.ok()) return s;
    return api_->RestoreState(*request, response);
  });
}

}  // namespace scfl::services
