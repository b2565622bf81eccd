#include "services/common/clients.h"

#include <functional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "services/common/server.h"

namespace scfl::services {
namespace {

absl::Status Wrap(const absl::Status& s, const std::string& name, const char* rpc) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(name, ": ", rpc, ": ", absl::StatusCodeToString(s.code()),
                                             ": ", std::string(s.message())));
}

template <typename Fn>
absl::Status Unary(const std::string& name, const char* rpc, const ClientTimeouts& t, Fn fn) {
  grpc::ClientContext context;
  SetDeadline(&context, t.call);
  return Wrap(FromGrpc(fn(&context)), name, rpc);
}

}  // namespace

template <typename Request, typename Response>
class StreamCall {
 public:
  using Stream = grpc::ClientReaderWriter<Request, Response>;
  using Opener = std::function<std::unique_ptr<Stream>(grpc::ClientContext*)>;

  StreamCall(Opener open, std::chrono::milliseconds timeout)
      : open_(std::move(open)), timeout_(timeout) {}
  ~StreamCall() { Close().IgnoreError(); }

  // One request -> one response on the open stream (opened on first use).
  absl::Status Call(const Request& request, Response* response) {
    if (absl::Status s = Send(request); !s.ok()) return s;
    return Receive(response);
  }
  // The two halves of Call.
  absl::Status Send(const Request& request) {
    if (!stream_) {
      context_ = std::make_unique<grpc::ClientContext>();
      SetDeadline(context_.get(), timeout_);
      stream_ = open_(context_.get());
    }
    if (stream_->Write(request)) return absl::OkStatus();
    return Failed();
  }
  absl::Status Receive(Response* response) {
    if (stream_ && stream_->Read(response)) return absl::OkStatus();
    return Failed();
  }

  // The stream broke: its final status (never OK).
  absl::Status Failed() {
    absl::Status s = Close();
    if (s.ok()) s = absl::UnavailableError("the stream was closed by the peer");
    return s;
  }

  // Half-closes the stream and returns the server's final status (OK when none is open).
  absl::Status Close() {
    if (!stream_) return absl::OkStatus();
    stream_->WritesDone();
    const grpc::Status s = stream_->Finish();
    stream_.reset();
    context_.reset();
    return FromGrpc(s);
  }

 private:
  Opener open_;
  std::chrono::milliseconds timeout_;
  std::unique_ptr<grpc::ClientContext> context_;
  std::unique_ptr<Stream> stream_;
};

absl::Status WaitConnected(const std::shared_ptr<grpc::Channel>& channel, const std::string& name,
                           std::chrono::milliseconds timeout) {
  if (channel->WaitForConnected(std::chrono::system_clock::now() + timeout)) {
    return absl::OkStatus();
  }
  return absl::DeadlineExceededError(
      absl::StrCat(name, ": not reachable within ", timeout.count(), " ms"));
}

std::shared_ptr<grpc::Channel> MakeChannel(const std::string& address,
                                           const ChannelConfig& config) {
  grpc::ChannelArguments args;
  ApplyClientLimits(config.limits, &args);
  return grpc::CreateCustomChannel(
      address, config.credentials ? config.credentials : grpc::InsecureChannelCredentials(), args);
}

// --- EnvClient ---------------------------------------------------------------------------------

EnvClient::EnvClient(std::shared_ptr<grpc::Channel> channel, std::string name,
                     ClientTimeouts timeouts)
    : stub_(pb::EnvService::NewStub(channel)), name_(std::move(name)), timeouts_(timeouts) {}
EnvClient::~EnvClient() = default;

absl::Status EnvClient::Configure(const pb::ConfigureEnvRequest& request,
                                  pb::ConfigureEnvResponse* response) {
  return Unary(name_, "Configure", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->Configure(c, request, response); });
}

absl::Status EnvClient::Reset(const pb::ResetRequest& request, pb::ResetResponse* response) {
  // One Step stream per episode: close the previous one first.
  if (step_) {
    if (absl::Status s = step_->Close(); !s.ok()) return Wrap(s, name_, "Step");
  }
  return Unary(name_, "Reset", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->Reset(c, request, response); });
}

absl::Status EnvClient::Step(const pb::StepRequest& request, pb::StepResponse* response) {
  if (!step_) {
    step_ = std::make_unique<StreamCall<pb::StepRequest, pb::StepResponse>>(
        [this](grpc::ClientContext* c) { return stub_->Step(c); }, timeouts_.stream);
  }
  absl::Status s = Wrap(step_->Call(request, response), name_, "Step");
  // One stream per episode: closed after its last step, so that no stream stays open once the
  // run is over (an open stream holds the env server's graceful shutdown until its deadline).
  if (s.ok() && response->done()) s = Wrap(step_->Close(), name_, "Step");
  return s;
}

absl::Status EnvClient::SetAbsent(const pb::SetAbsentRequest& request,
                                  pb::SetAbsentResponse* response) {
  return Unary(name_, "SetAbsent", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->SetAbsent(c, request, response); });
}

absl::Status EnvClient::GetState(const pb::GetStateRequest& request,
                                 pb::GetStateResponse* response) {
  return Unary(name_, "GetState", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->GetState(c, request, response); });
}

absl::Status EnvClient::GetSteps(const pb::GetStepsRequest& request,
                                 pb::GetStepsResponse* response) {
  return Unary(name_, "GetSteps", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->GetSteps(c, request, response); });
}

absl::Status EnvClient::EvaluateDeployment(const pb::EvaluateDeploymentRequest& request,
                                           pb::EvaluateDeploymentResponse* response) {
  return Unary(name_, "EvaluateDeployment", timeouts_, [&](grpc::ClientContext* c) {
    return stub_->EvaluateDeployment(c, request, response);
  });
}

// --- LearnerClient -----------------------------------------------------------------------------

LearnerClient::LearnerClient(std::shared_ptr<grpc::Channel> channel, std::string name,
                             ClientTimeouts timeouts)
    : channel_(channel),
      stub_(pb::LearnerService::NewStub(channel)),
      name_(std::move(name)),
      timeouts_(timeouts) {}
LearnerClient::~LearnerClient() = default;

bool LearnerClient::Ready() {
  // A restarted learner is tried at once, not after the reconnect backoff its death built up.
  grpc::experimental::ChannelResetConnectionBackoff(channel_.get());
  return channel_->GetState(/*try_to_connect=*/true) == GRPC_CHANNEL_READY;
}

absl::Status LearnerClient::SaveState(const pb::SaveLearnerStateRequest& request,
                                      pb::LearnerState* response) {
  return Unary(name_, "SaveState", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->SaveState(c, request, response); });
}

absl::Status LearnerClient::RestoreState(const pb::LearnerState& request,
                                         pb::RestoreLearnerStateResponse* response) {
  return Unary(name_, "RestoreState", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->RestoreState(c, request, response); });
}

absl::Status LearnerClient::Configure(const pb::ConfigureLearnerRequest& request,
                                      pb::ConfigureLearnerResponse* response) {
  return Unary(name_, "Configure", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->Configure(c, request, response); });
}

absl::Status LearnerClient::Act(const pb::ActRequest& request, pb::ActResponse* response) {
  if (!act_) {
    act_ = std::make_unique<StreamCall<pb::ActRequest, pb::ActResponse>>(
        [this](grpc::ClientContext* c) { return stub_->Act(c); }, timeouts_.stream);
  }
  return Wrap(act_->Call(request, response), name_, "Act");
}

absl::Status LearnerClient::RunSteps(const pb::RunStepsRequest& request,
                                     pb::RunStepsResponse* response) {
  return Unary(name_, "RunSteps", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->RunSteps(c, request, response); });
}

absl::Status LearnerClient::GetRewardStats(const pb::GetRewardStatsRequest& request,
                                           pb::GetRewardStatsResponse* response) {
  return Unary(name_, "GetRewardStats", timeouts_, [&](grpc::ClientContext* c) {
    return stub_->GetRewardStats(c, request, response);
  });
}

absl::Status LearnerClient::NormaliseRewards(const pb::NormaliseRewardsRequest& request,
                                             pb::NormaliseRewardsResponse* response) {
  return Unary(name_, "NormaliseRewards", timeouts_, [&](grpc::ClientContext* c) {
    return stub_->NormaliseRewards(c, request, response);
  });
}

absl::Status LearnerClient::SetAdvantages(const pb::SetAdvantagesRequest& request,
                                          pb::SetAdvantagesResponse* response) {
  return Unary(name_, "SetAdvantages", timeouts_, [&](grpc::ClientContext* c) {
    return stub_->SetAdvantages(c, request, response);
  });
}

absl::Status LearnerClient::ComputeUpdate(const pb::ComputeUpdateRequest& request,
                                          pb::ComputeUpdateResponse* response) {
  return Unary(name_, "ComputeUpdate", timeouts_, [&](grpc::ClientContext* c) {
    return stub_->ComputeUpdate(c, request, response);
  });
}

absl::Status LearnerClient::SetActor(const pb::SetActorRequest& request,
                                     pb::SetActorResponse* response) {
  return Unary(name_, "SetActor", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->SetActor(c, request, response); });
}

absl::Status LearnerClient::GetFisher(const pb::GetFisherRequest& request,
                                      pb::GetFisherResponse* response) {
  return Unary(name_, "GetFisher", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->GetFisher(c, request, response); });
}

absl::Status LearnerClient::EndInterval(const pb::EndIntervalRequest& request,
                                        pb::EndIntervalResponse* response) {
  // One Act stream per interval: it ends here.
  if (act_) {
    if (absl::Status s = act_->Close(); !s.ok()) return Wrap(s, name_, "Act");
  }
  return Unary(name_, "EndInterval", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->EndInterval(c, request, response); });
}

absl::Status LearnerClient::GetStatus(const pb::GetLearnerStatusRequest& request,
                                      pb::LearnerStatus* response) {
  return Unary(name_, "GetStatus", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->GetStatus(c, request, response); });
}

// --- FederationClient --------------------------------------------------------------------------

FederationClient::FederationClient(std::shared_ptr<grpc::Channel> channel, std::string name,
                                   ClientTimeouts timeouts)
    : stub_(pb::FederationService::NewStub(channel)), name_(std::move(name)), timeouts_(timeouts) {}
FederationClient::~FederationClient() = default;

absl::Status FederationClient::Configure(const pb::ConfigureFederationRequest& request,
                                         pb::ConfigureFederationResponse* response) {
  return Unary(name_, "Configure", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->Configure(c, request, response); });
}

absl::Status FederationClient::Join(const pb::JoinRequest& request, pb::JoinResponse* response) {
  return Unary(name_, "Join", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->Join(c, request, response); });
}

absl::Status FederationClient::MergeRewardStats(const pb::MergeRewardStatsRequest& request,
                                                pb::MergeRewardStatsResponse* response) {
  return Unary(name_, "MergeRewardStats", timeouts_, [&](grpc::ClientContext* c) {
    return stub_->MergeRewardStats(c, request, response);
  });
}

absl::Status FederationClient::ComputeAdvantages(const pb::ComputeAdvantagesRequest& request,
                                                 pb::ComputeAdvantagesResponse* response) {
  return Unary(name_, "ComputeAdvantages", timeouts_, [&](grpc::ClientContext* c) {
    return stub_->ComputeAdvantages(c, request, response);
  });
}

absl::Status FederationClient::SubmitGradients(const pb::SubmitGradientsRequest& request,
                                               pb::SubmitGradientsResponse* response) {
  return Unary(name_, "SubmitGradients", timeouts_, [&](grpc::ClientContext* c) {
    return stub_->SubmitGradients(c, request, response);
  });
}

absl::Status FederationClient::EndTask(const pb::EndTaskRequest& request,
                                       pb::EndTaskResponse* response) {
  return Unary(name_, "EndTask", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->EndTask(c, request, response); });
}

absl::Status FederationClient::CentralAct(const pb::CentralActRequest& request,
                                          pb::CentralActResponse* response) {
  if (!central_) {
    central_ = std::make_unique<StreamCall<pb::CentralActRequest, pb::CentralActResponse>>(
        [this](grpc::ClientContext* c) { return stub_->CentralAct(c); }, timeouts_.stream);
  }
  absl::Status s = central_->Call(request, response);
  // One stream per episode: the feedback-only message closes an episode.
  if (s.ok() && request.feedback_only()) s = central_->Close();
  return Wrap(s, name_, "CentralAct");
}

absl::Status FederationClient::Checkpoint(const pb::CheckpointRequest& request,
                                          pb::CheckpointResponse* response) {
  return Unary(name_, "Checkpoint", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->Checkpoint(c, request, response); });
}

absl::Status FederationClient::Restore(const pb::RestoreRequest& request,
                                       pb::RestoreResponse* response) {
  return Unary(name_, "Restore", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->Restore(c, request, response); });
}

absl::Status FederationClient::GetStatus(const pb::GetFederationStatusRequest& request,
                                         pb::FederationStatus* response) {
  return Unary(name_, "GetStatus", timeouts_,
               [&](grpc::ClientContext* c) { return stub_->GetStatus(c, request, response); });
}

}  // namespace scfl::services
