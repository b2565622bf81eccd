// Unparseable requests (issue 10): raw bytes that are no valid message of an RPC's request type,
// sent over a generic stub (grpc::GenericStub, so no client-side serialisation gets in the way) to
// every RPC of every service, unary and streaming, are refused with INVALID_ARGUMENT
// "scfl.v1.SERVICE/RPC: request is not a valid scfl.v1.TYPE" and nothing is applied: the env's
// state, the federation's checkpoint and status and the learner's status are the same bytes before
// and after, health stays SERVING, and the refusal is counted as that RPC's INVALID_ARGUMENT.
// Before the fix a unary call got INTERNAL with an empty message and a stream ended OK with no
// response.
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "google/protobuf/descriptor.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "services/common/convert.h"
#include "services/common/metrics.h"
#include "services/common/server.h"
#include "services/env/env_service.h"
#include "services/federation/federation_service.h"
#include "services/learner/learner_service.h"
#include "tests/integration/process_util.h"

namespace scfl::services {
namespace {

using ::testing::HasSubstr;
namespace pb = ::scfl::v1;

constexpr auto kTimeout = std::chrono::seconds(10);

// Byte strings that no message parses: a tag with the invalid wire type 7, a length-delimited
// field shorter than its length, a varint tag of eleven bytes.
const std::vector<std::string>& Garbage() {
  static const std::vector<std::string> garbage = {
      std::string("\x0f", 1), std::string("\x0a\x05" "ab", 4), std::string(11, '\xff')};
  return garbage;
}

grpc::ByteBuffer Bytes(const std::string& s) {
  grpc::Slice slice(s);
  return grpc::ByteBuffer(&slice, 1);
}

// What a raw call got back: its status and how many responses came before it.
struct RawResult {
  grpc::Status status;
  int responses = 0;
};

// Calls `method` ("/scfl.v1.EnvService/Reset") with `messages` as raw bytes: the one request of a
// unary call, or the messages of a stream (then half-closed, and every response read).
RawResult CallRaw(const std::shared_ptr<grpc::Channel>& channel, const std::string& method,
                  bool streaming, const std::vector<std::string>& messages) {
  grpc::GenericStub stub(channel);
  grpc::CompletionQueue cq;
  grpc::ClientContext context;
  SetDeadline(&context, kTimeout);
  RawResult result;
  void* tag = nullptr;
  bool ok = false;
  auto wait = [&] {
    EXPECT_TRUE(cq.Next(&tag, &ok));
    return ok;
  };
  if (!streaming) {
    EXPECT_EQ(messages.size(), 1u);
    std::unique_ptr<grpc::GenericClientAsyncResponseReader> call =
        stub.PrepareUnaryCall(&context, method, Bytes(messages.at(0)), &cq);
    call->StartCall();
    grpc::ByteBuffer response;
    call->Finish(&response, &result.status, &tag);
    wait();
    if (result.status.ok()) result.responses = 1;
  } else {
    std::unique_ptr<grpc::GenericClientAsyncReaderWriter> call =
        stub.PrepareCall(&context, method, &cq);
    call->StartCall(&tag);
    wait();
    for (const std::string& m : messages) {
      call->Write(Bytes(m), &tag);
      if (!wait()) break;  // the server ended the stream
    }
    call->WritesDone(&tag);
    wait();
    grpc::ByteBuffer response;
    while (true) {
      call->Read(&response, &tag);
      if (!wait()) break;
      ++result.responses;
    }
    call->Finish(&result.status, &tag);
    wait();
  }
  cq.Shutdown();
  while (cq.Next(&tag, &ok)) {
  }
  return result;
}

// Sends every garbage string to every RPC of `service_name` on `channel`: each is INVALID_ARGUMENT
// naming the RPC and its request type, with no response; `state()` (the service's observable
// state) is unchanged after each; the refusals are counted in `metrics` and leave health SERVING.
template <typename State>
void ExpectEveryRpcRefusesGarbage(const std::string& address, const std::string& service_name,
                                  const Metrics& metrics, State state) {
  const google::protobuf::ServiceDescriptor* service =
      google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(service_name);
  ASSERT_NE(service, nullptr) << service_name;
  std::shared_ptr<grpc::Channel> channel =
      grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
  const std::string before = state();
  ASSERT_FALSE(before.empty());
  int streams = 0;
  for (int i = 0; i < service->method_count(); ++i) {
    const google::protobuf::MethodDescriptor* m = service->method(i);
    const bool streaming = m->client_streaming() || m->server_streaming();
    streams += streaming;
    const std::string rpc = service->full_name() + "/" + m->name();
    for (const std::string& garbage : Garbage()) {
      SCOPED_TRACE(rpc + " with " + std::to_string(garbage.size()) + " bytes");
      const RawResult r = CallRaw(channel, "/" + rpc, streaming, {garbage});
      EXPECT_EQ(r.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << r.status.error_message();
      EXPECT_THAT(r.status.error_message(),
                  HasSubstr(rpc + ": request is not a valid " + m->input_type()->full_name()));
      EXPECT_EQ(r.responses, 0);
      EXPECT_EQ(state(), before) << "the refused call changed the service's state";
    }
  }
  EXPECT_GE(streams, 1) << service_name << " has a stream; it must be covered";
  EXPECT_EQ(CheckHealth(address, service_name, kTimeout).value_or("error"), "SERVING");
  EXPECT_EQ(CheckHealth(address, "", kTimeout).value_or("error"), "SERVING");
}

// The number of INVALID_ARGUMENT errors recorded for `rpc` of `service` ("EnvService").
double InvalidArgumentCount(const Metrics& metrics, const std::string& service,
                            const std::string& rpc) {
  double total = 0;
  for (const prometheus::MetricFamily& f : metrics.registry()->Collect()) {
    if (f.name != "scfl_rpc_errors_total") continue;
    for (const prometheus::ClientMetric& c : f.metric) {
      bool service_ok = false, rpc_ok = false, code_ok = false;
      for (const prometheus::ClientMetric::Label& l : c.label) {
        service_ok |= l.name == "service" && l.value.find(service) != std::string::npos;
        rpc_ok |= l.name == "rpc" && l.value == rpc;
        code_ok |= l.name == "code" && l.value == "INVALID_ARGUMENT";
      }
      if (service_ok && rpc_ok && code_ok) total += c.counter.value;
    }
  }
  return total;
}

std::string SmokeYaml() {
  const std::string text = testing_util::ReadFile(testing_util::Source("configs/smoke.yaml"));
  EXPECT_FALSE(text.empty()) << "configs/smoke.yaml is missing";
  return text;
}

std::unique_ptr<RunningServer> Serve(grpc::Service* service, Metrics* metrics) {
  ServeOptions options;
  options.name = "t";
  options.metrics_port = -1;
  absl::StatusOr<std::unique_ptr<RunningServer>> s = StartServer(options, {service}, metrics);
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? *std::move(s) : nullptr;
}

TEST(Unparseable, EveryEnvRpcRefusesGarbageAndTheEnvIsUnchanged) {
  Metrics metrics;
  EnvService env(&metrics);
  pb::ConfigureEnvRequest configure;
  configure.mutable_config()->set_yaml(SmokeYaml());
  pb::ConfigureEnvResponse configured;
  ASSERT_TRUE(env.Configure(configure, &configured).ok());
  pb::ResetRequest reset;
  reset.set_episode(1);
  pb::ResetResponse reset_response;
  ASSERT_TRUE(env.Reset(reset, &reset_response).ok());
  EnvGrpcService grpc_service(&env, &metrics);
  std::unique_ptr<RunningServer> server = Serve(&grpc_service, &metrics);
  ASSERT_TRUE(server);
  auto state = [&] {
    pb::GetStateResponse s;
    EXPECT_TRUE(env.GetState({}, &s).ok());
    return s.SerializeAsString();
  };
  ExpectEveryRpcRefusesGarbage(server->address(), "scfl.v1.EnvService", metrics, state);
  EXPECT_EQ(InvalidArgumentCount(metrics, "EnvService", "Reset"), Garbage().size());
  EXPECT_EQ(InvalidArgumentCount(metrics, "EnvService", "Step"), Garbage().size());

  // On a stream, the messages before the garbage are answered (and applied: one step), the
  // garbage ends the stream with INVALID_ARGUMENT naming it, and nothing after it is applied.
  pb::StepRequest step;
  step.set_t(0);
  for (int i = 0; i < configured.num_uavs(); ++i) {
    pb::UavAction* a = step.add_actions();
    a->set_uav_id(i);
    a->set_action(i % 7);
  }
  pb::StepRequest next = step;
  next.set_t(1);
  const RawResult r = CallRaw(
      grpc::CreateChannel(server->address(), grpc::InsecureChannelCredentials()),
      "/scfl.v1.EnvService/Step", true,
      {step.SerializeAsString(), Garbage()[1], next.SerializeAsString()});
  EXPECT_EQ(r.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << r.status.error_message();
  EXPECT_THAT(r.status.error_message(),
              HasSubstr("scfl.v1.EnvService/Step: request is not a valid scfl.v1.StepRequest"));
  EXPECT_THAT(r.status.error_message(), HasSubstr("message 2 of the stream"));
  EXPECT_EQ(r.responses, 1);
  pb::GetStateResponse after;
  ASSERT_TRUE(env.GetState({}, &after).ok());
  EXPECT_EQ(after.t(), 1);
}

TEST(Unparseable, EveryFederationRpcRefusesGarbageAndTheCheckpointIsUnchanged) {
  Metrics metrics;
  FederationService fed(&metrics);
  pb::ConfigureFederationRequest configure;
  configure.mutable_config()->set_yaml(SmokeYaml());
  pb::ConfigureFederationResponse configured;
  ASSERT_TRUE(fed.Configure(configure, &configured).ok());
  FederationGrpcService grpc_service(&fed, &metrics);
  std::unique_ptr<RunningServer> server = Serve(&grpc_service, &metrics);
  ASSERT_TRUE(server);
  auto state = [&] {
    pb::CheckpointResponse checkpoint;
    EXPECT_TRUE(fed.Checkpoint({}, &checkpoint).ok());
    pb::FederationStatus status;
    EXPECT_TRUE(fed.GetStatus({}, &status).ok());
    return checkpoint.SerializeAsString() + status.SerializeAsString();
  };
  ExpectEveryRpcRefusesGarbage(server->address(), "scfl.v1.FederationService", metrics, state);
  EXPECT_EQ(InvalidArgumentCount(metrics, "FederationService", "SubmitGradients"),
            Garbage().size());
  EXPECT_EQ(InvalidArgumentCount(metrics, "FederationService", "CentralAct"), Garbage().size());
}

TEST(Unparseable, EveryLearnerRpcRefusesGarbageAndTheLearnerIsUnchanged) {
  Metrics metrics;
  LearnerService learner(&metrics);
  absl::StatusOr<experiment::RunConfig> config = experiment::ParseRunConfig(SmokeYaml());
  ASSERT_TRUE(config.ok()) << config.status();
  absl::StatusOr<nn::Vector> actor = InitialGlobalActor(*config);
  ASSERT_TRUE(actor.ok()) << actor.status();
  pb::ConfigureLearnerRequest configure;
  configure.mutable_config()->set_yaml(SmokeYaml());
  configure.set_uav_id(1);
  ToProto(*actor, configure.mutable_actor_params());
  pb::ConfigureLearnerResponse configured;
  ASSERT_TRUE(learner.Configure(configure, &configured).ok());
  LearnerGrpcService grpc_service(&learner, &metrics);
  std::unique_ptr<RunningServer> server = Serve(&grpc_service, &metrics);
  ASSERT_TRUE(server);
  auto state = [&] {
    pb::LearnerStatus status;
    EXPECT_TRUE(learner.GetStatus({}, &status).ok());
    return status.SerializeAsString();
  };
  ExpectEveryRpcRefusesGarbage(server->address(), "scfl.v1.LearnerService", metrics, state);
  EXPECT_EQ(InvalidArgumentCount(metrics, "LearnerService", "RunSteps"), Garbage().size());
  EXPECT_EQ(InvalidArgumentCount(metrics, "LearnerService", "Act"), Garbage().size());
}

}  // namespace
}  // namespace scfl::services
