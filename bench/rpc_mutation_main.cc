// scfl-rpc-mutate: random and mutated requests to every RPC of the live services (issue 11,
// docs/reliability.md "Fuzzing"): scfl-env, scfl-federation and one scfl-learner started as
// processes over mutual TLS, configured from configs/smoke.yaml, then per RPC --requests requests:
// half mutated from a valid one (protobuf reflection: fields set to 0, -1, extremes, NaN, Inf,
// huge or empty strings, repeated fields shrunk, grown or emptied, sub-messages recursed), three
// in eight random messages built from nothing, one in eight raw bytes (a valid request's
// serialisation with bits flipped, bytes set, inserted or cut, or random bytes; sent through
// grpc::GenericStub, so that it need not parse); one in eight is sent with a learner's token
// instead of the driver's. Counted per RPC: requests, each status code, wrong codes (UNKNOWN,
// INTERNAL, UNIMPLEMENTED, DATA_LOSS, CANCELLED, UNAVAILABLE: a bug or a dead service; and a
// stream that ends OK without answering its message, counted as UNKNOWN: a message dropped),
// hangs (a call that reaches the client's 20 s deadline) and crashes (a service process that
// ended). Every 16 requests the service is configured afresh so that the state stays meaningful.
// At the end it prints each service's peak RSS (VmHWM) and peak threads (sampled every 10 ms).
//
//   scfl-rpc-mutate [--requests 200] [--seed 1] [--bin DIR]
// Exit 0 when there was no wrong code, no hang and no crash.
#include <chrono>
#include <cmath>
#include <fstream>
#include <functional>
#include <iostream>
#include <limits>
#include <map>
#include <random>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "bench/grpc_codes.h"
#include "bench/proc_sampler.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/message.h"
#include "google/protobuf/reflection.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "scfl/v1/env.grpc.pb.h"
#include "scfl/v1/federation.grpc.pb.h"
#include "scfl/v1/learner.grpc.pb.h"
#include "services/common/clients.h"
#include "services/common/security.h"
#include "services/common/server.h"
#include "services/platform/dev_credentials.h"
#include "services/platform/launcher.h"

namespace pb = ::scfl::v1;
namespace gp = ::google::protobuf;
using Clock = std::chrono::steady_clock;

namespace {

constexpr auto kDeadline = std::chrono::seconds(20);

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// --- mutation by reflection --------------------------------------------------------------------

class Mutator {
 public:
  explicit Mutator(uint64_t seed) : rng_(seed) {}
  bool Coin(int one_in) { return rng_() % one_in == 0; }

  int64_t Int() {
    static const int64_t kValues[] = {0, -1, 1, 2, 3, 4, 7, 63, 64, 65, 1000, 1 << 20,
                                      std::numeric_limits<int32_t>::max(),
                                      std::numeric_limits<int32_t>::min(),
                                      std::numeric_limits<int64_t>::max(),
                                      std::numeric_limits<int64_t>::min()};
    return Coin(3) ? static_cast<int64_t>(rng_() % 200) - 20 : kValues[rng_() % std::size(kValues)];
  }
  double Double() {
    static const double kValues[] = {0.0, -0.0, 1.0, -1.0, 1e308, -1e308, 1e-308,
                                     std::numeric_limits<double>::quiet_NaN(),
                                     std::numeric_limits<double>::infinity(),
                                     -std::numeric_limits<double>::infinity()};
    return Coin(2) ? std::normal_distribution<double>(0, 10)(rng_) : kValues[rng_() % std::size(kValues)];
  }
  std::string Bytes() {
    const size_t n = Coin(8) ? 65536 : rng_() % 64;
    std::string s(n, '\0');
    for (char& c : s) c = static_cast<char>(Coin(2) ? 'a' + rng_() % 26 : rng_());
    return s;
  }

  void SetScalar(gp::Message* m, const gp::FieldDescriptor* f) {
    const gp::Reflection* r = m->GetReflection();
    using FD = gp::FieldDescriptor;
    switch (f->cpp_type()) {
      case FD::CPPTYPE_INT32: r->SetInt32(m, f, static_cast<int32_t>(Int())); break;
      case FD::CPPTYPE_INT64: r->SetInt64(m, f, Int()); break;
      case FD::CPPTYPE_UINT32: r->SetUInt32(m, f, static_cast<uint32_t>(Int())); break;
      case FD::CPPTYPE_UINT64: r->SetUInt64(m, f, static_cast<uint64_t>(Int())); break;
      case FD::CPPTYPE_DOUBLE: r->SetDouble(m, f, Double()); break;
      case FD::CPPTYPE_FLOAT: r->SetFloat(m, f, static_cast<float>(Double())); break;
      case FD::CPPTYPE_BOOL: r->SetBool(m, f, Coin(2)); break;
      case FD::CPPTYPE_ENUM: r->SetEnumValue(m, f, static_cast<int>(Int())); break;
      case FD::CPPTYPE_STRING: {
        std::string s = Bytes();
        if (f->type() == FD::TYPE_STRING) {  // proto3 strings must be UTF-8
          for (char& c : s) c = static_cast<char>(static_cast<unsigned char>(c) & 0x7f);
        }
        r->SetString(m, f, s);
        break;
      }
      case FD::CPPTYPE_MESSAGE: Mutate(r->MutableMessage(m, f), 1); break;
    }
  }

  void AddScalar(gp::Message* m, const gp::FieldDescriptor* f) {
    const gp::Reflection* r = m->GetReflection();
    using FD = gp::FieldDescriptor;
    switch (f->cpp_type()) {
      case FD::CPPTYPE_INT32: r->AddInt32(m, f, static_cast<int32_t>(Int())); break;
      case FD::CPPTYPE_INT64: r->AddInt64(m, f, Int()); break;
      case FD::CPPTYPE_UINT32: r->AddUInt32(m, f, static_cast<uint32_t>(Int())); break;
      case FD::CPPTYPE_UINT64: r->AddUInt64(m, f, static_cast<uint64_t>(Int())); break;
      case FD::CPPTYPE_DOUBLE: r->AddDouble(m, f, Double()); break;
      case FD::CPPTYPE_FLOAT: r->AddFloat(m, f, static_cast<float>(Double())); break;
      case FD::CPPTYPE_BOOL: r->AddBool(m, f, Coin(2)); break;
      case FD::CPPTYPE_ENUM: r->AddEnumValue(m, f, static_cast<int>(Int())); break;
      case FD::CPPTYPE_STRING: r->AddString(m, f, "x"); break;
      case FD::CPPTYPE_MESSAGE: Mutate(r->AddMessage(m, f), 1); break;
    }
  }

  // A few byte-level edits of `bytes` (or, one time in eight, random bytes instead).
  std::string MutateBytes(std::string bytes) {
    if (Coin(8) || bytes.empty()) {
      bytes.assign(1 + rng_() % 64, '\0');
      for (char& c : bytes) c = static_cast<char>(rng_());
      return bytes;
    }
    for (int k = 0, edits = 1 + static_cast<int>(rng_() % 4); k < edits && !bytes.empty(); ++k) {
      const size_t at = rng_() % bytes.size();
      switch (rng_() % 4) {
        case 0: bytes[at] = static_cast<char>(bytes[at] ^ (1 << (rng_() % 8))); break;
        case 1: bytes[at] = static_cast<char>(rng_()); break;
        case 2: bytes.insert(at, 1 + rng_() % 8, static_cast<char>(rng_())); break;
        default: bytes.resize(at); break;
      }
    }
    return bytes;
  }

  // Mutates some fields of `m` (every field with probability 1 / one_in).
  void Mutate(gp::Message* m, int one_in = 3) {
    const gp::Descriptor* d = m->GetDescriptor();
    const gp::Reflection* r = m->GetReflection();
    for (int i = 0; i < d->field_count(); ++i) {
      const gp::FieldDescriptor* f = d->field(i);
      if (!Coin(one_in)) continue;
      if (!f->is_repeated()) {
        SetScalar(m, f);
        continue;
      }
      const int n = r->FieldSize(*m, f);
      switch (rng_() % 5) {
        case 0: r->ClearField(m, f); break;
        case 1:  // drop the last few
          for (int k = 0, drop = 1 + static_cast<int>(rng_() % 4); k < drop && r->FieldSize(*m, f) > 0; ++k) {
            r->RemoveLast(m, f);
          }
          break;
        case 2:  // grow
          for (int k = 0, add = 1 + static_cast<int>(rng_() % (Coin(8) ? 5000 : 4)); k < add; ++k) {
            AddScalar(m, f);
          }
          break;
        case 3:  // one element changed
          if (n > 0 && f->cpp_type() == gp::FieldDescriptor::CPPTYPE_MESSAGE) {
            Mutate(r->MutableRepeatedMessage(m, f, static_cast<int>(rng_() % n)), 2);
          } else if (n > 0 && f->cpp_type() == gp::FieldDescriptor::CPPTYPE_DOUBLE) {
            r->SetRepeatedDouble(m, f, static_cast<int>(rng_() % n), Double());
          } else if (n > 0 && f->cpp_type() == gp::FieldDescriptor::CPPTYPE_INT32) {
            r->SetRepeatedInt32(m, f, static_cast<int>(rng_() % n), static_cast<int32_t>(Int()));
          } else {
            AddScalar(m, f);
          }
          break;
        default:  // swap two
          if (n > 1) r->SwapElements(m, f, static_cast<int>(rng_() % n), static_cast<int>(rng_() % n));
      }
    }
  }

 private:
  std::mt19937_64 rng_;
};

// --- the RPCs ----------------------------------------------------------------------------------

struct Stubs {
  std::unique_ptr<pb::EnvService::Stub> env;
  std::unique_ptr<pb::FederationService::Stub> fed;
  std::unique_ptr<pb::LearnerService::Stub> learner;
  std::map<std::string, std::shared_ptr<grpc::Channel>> channels;  // "env", ... (raw calls)
};

using Caller = std::function<grpc::Status(Stubs&, grpc::ClientContext*, const gp::Message&)>;

struct Rpc {
  std::string name;      // "EnvService.Step"
  std::string service;   // "env", "federation", "learner"
  std::unique_ptr<gp::Message> valid;  // a valid request (the mutation seed)
  Caller call;
};

grpc::Status DroppedMessage() {
  return grpc::Status(grpc::StatusCode::UNKNOWN, "the stream ended OK without answering its message");
}

grpc::ByteBuffer ToByteBuffer(const std::string& bytes) {
  grpc::Slice slice(bytes);
  return grpc::ByteBuffer(&slice, 1);
}

// `bytes` as the request of `rpc` ("EnvService.Step"), whatever they are: the one request of a
// unary call, or the one message of a stream (then half-closed and read to its end).
grpc::Status CallRaw(const Rpc& rpc, Stubs& s, grpc::ClientContext* c, const std::string& bytes) {
  std::string method = "/scfl.v1." + rpc.name;
  method[method.rfind('.')] = '/';
  const gp::MethodDescriptor* m =
      gp::DescriptorPool::generated_pool()->FindMethodByName("scfl.v1." + rpc.name);
  grpc::GenericStub stub(s.channels.at(rpc.service));
  grpc::CompletionQueue cq;
  void* tag = nullptr;
  bool ok = false;
  grpc::Status status;
  if (m == nullptr || !m->client_streaming()) {
    auto call = stub.PrepareUnaryCall(c, method, ToByteBuffer(bytes), &cq);
    call->StartCall();
    grpc::ByteBuffer response;
    call->Finish(&response, &status, &tag);
    cq.Next(&tag, &ok);
  } else {
    auto call = stub.PrepareCall(c, method, &cq);
    call->StartCall(&tag);
    cq.Next(&tag, &ok);
    call->Write(ToByteBuffer(bytes), &tag);
    cq.Next(&tag, &ok);
    call->WritesDone(&tag);
    cq.Next(&tag, &ok);
    grpc::ByteBuffer response;
    int responses = 0;
    for (call->Read(&response, &tag); cq.Next(&tag, &ok) && ok; call->Read(&response, &tag)) {
      ++responses;
    }
    call->Finish(&status, &tag);
    cq.Next(&tag, &ok);
    if (status.ok() && responses == 0) status = DroppedMessage();
  }
  cq.Shutdown();
  while (cq.Next(&tag, &ok)) {
  }
  return status;
}

template <typename Req, typename Resp, typename StubT>
Caller Unary(std::unique_ptr<StubT> Stubs::*which,
             grpc::Status (StubT::*method)(grpc::ClientContext*, const Req&, Resp*)) {
  return [which, method](Stubs& s, grpc::ClientContext* c, const gp::Message& m) {
    Resp resp;
    return ((*(s.*which)).*method)(c, static_cast<const Req&>(m), &resp);
  };
}

template <typename Req, typename Resp, typename StubT, typename Open>
Caller Stream(std::unique_ptr<StubT> Stubs::*which, Open open) {
  return [which, open](Stubs& s, grpc::ClientContext* c, const gp::Message& m) {
    auto stream = open(*(s.*which), c);
    stream->Write(static_cast<const Req&>(m));
    stream->WritesDone();
    Resp resp;
    int responses = 0;
    while (stream->Read(&resp)) ++responses;
    const grpc::Status status = stream->Finish();
    return status.ok() && responses == 0 ? DroppedMessage() : status;
  };
}

bool WrongCode(grpc::StatusCode c) {
  switch (c) {
    case grpc::StatusCode::UNKNOWN:
    case grpc::StatusCode::INTERNAL:
    case grpc::StatusCode::UNIMPLEMENTED:
    case grpc::StatusCode::DATA_LOSS:
    case grpc::StatusCode::CANCELLED:
    case grpc::StatusCode::UNAVAILABLE:
      return true;
    default:
      return false;
  }
}

using ::scfl::bench::CodeName;

}  // namespace

int main(int argc, char** argv) {
  int requests = 200;
  uint64_t seed = 1;
  std::string bin_dir = scfl::services::ExecutableDir();
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--requests") requests = std::stoi(argv[i + 1]);
    else if (a == "--seed") seed = std::stoull(argv[i + 1]);
    else if (a == "--bin") bin_dir = argv[i + 1];
    else {
      std::cerr << "scfl-rpc-mutate: unknown option " << a << "\n";
      return 2;
    }
  }
  auto creds = scfl::services::DevCredentials::Create(4);
  if (!creds.ok()) {
    std::cerr << creds.status().message() << "\n";
    return 1;
  }
  const scfl::services::TlsFiles& tls = (*creds)->tls();
  const std::vector<std::string> tls_args = {"--tls-cert", tls.cert, "--tls-key", tls.key,
                                             "--tls-ca", tls.ca, "--tokens", (*creds)->tokens_path()};
  std::map<std::string, std::unique_ptr<scfl::services::ServiceProcess>> procs;
  auto start = [&](const std::string& name, const std::string& bin, std::vector<std::string> extra) {
    std::vector<std::string> args = tls_args;
    args.insert(args.end(), extra.begin(), extra.end());
    auto p = scfl::services::ServiceProcess::Start(name, bin_dir + "/" + bin, args);
    if (!p.ok()) {
      std::cerr << "scfl-rpc-mutate: " << p.status().message() << "\n";
      std::exit(1);
    }
    procs[name] = *std::move(p);
  };
  start("env", "scfl-env", {"--step-timeout", "0.05"});
  start("federation", "scfl-federation", {});
  start("learner", "scfl-learner", {"--token-file", (*creds)->learner_token_path(0)});

  auto channel = [&](const std::string& address, const std::string& token) {
    scfl::services::ChannelConfig config;
    config.credentials =
        *scfl::services::MakeChannelCredentials(scfl::services::MutualTlsClient(tls, token));
    return scfl::services::MakeChannel(address, config);
  };
  auto stubs_for = [&](const std::string& token) {
    Stubs s;
    s.env = pb::EnvService::NewStub(channel(procs["env"]->address(), token));
    s.fed = pb::FederationService::NewStub(channel(procs["federation"]->address(), token));
    s.learner = pb::LearnerService::NewStub(channel(procs["learner"]->address(), token));
    for (const char* name : {"env", "federation", "learner"}) {
      s.channels[name] = channel(procs[name]->address(), token);
    }
    return s;
  };
  Stubs driver = stubs_for((*creds)->driver_token());
  Stubs learner1 = stubs_for(*scfl::services::ReadTokenFile((*creds)->learner_token_path(1)));

  // The valid requests.
  const std::string yaml = ReadAll(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml");
  pb::ConfigureEnvRequest env_cfg;
  env_cfg.mutable_config()->set_yaml(yaml);
  pb::ConfigureFederationRequest fed_cfg;
  fed_cfg.mutable_config()->set_yaml(yaml);
  pb::JoinResponse joined;
  auto configure = [&]() -> bool {
    grpc::ClientContext c1, c2, c3, c4, c5;
    for (grpc::ClientContext* c : {&c1, &c2, &c3, &c4, &c5}) {
      c->set_deadline(std::chrono::system_clock::now() + kDeadline);
    }
    pb::ConfigureEnvResponse r1;
    pb::ConfigureFederationResponse r2;
    pb::ResetResponse r3;
    pb::ConfigureLearnerResponse r4;
    pb::JoinRequest join;
    join.set_uav_id(0);
    bool ok = driver.env->Configure(&c1, env_cfg, &r1).ok() &&
              driver.fed->Configure(&c2, fed_cfg, &r2).ok() &&
              driver.env->Reset(&c3, {}, &r3).ok() && driver.fed->Join(&c4, join, &joined).ok();
    pb::ConfigureLearnerRequest learner_cfg;
    learner_cfg.mutable_config()->set_yaml(yaml);
    learner_cfg.set_uav_id(0);
    *learner_cfg.mutable_actor_params() = joined.actor_params();
    learner_cfg.set_env_address(procs["env"]->address());
    return ok && driver.learner->Configure(&c5, learner_cfg, &r4).ok();
  };
  if (!configure()) {
    std::cerr << "scfl-rpc-mutate: configuring the services failed\n";
    return 1;
  }
  std::vector<Rpc> rpcs;
  auto add = [&](std::string name, std::string service, std::unique_ptr<gp::Message> valid, Caller call) {
    rpcs.push_back({std::move(name), std::move(service), std::move(valid), std::move(call)});
  };
  using E = pb::EnvService::Stub;
  using F = pb::FederationService::Stub;
  using L = pb::LearnerService::Stub;
  add("EnvService.Configure", "env", std::make_unique<pb::ConfigureEnvRequest>(env_cfg),
      Unary(&Stubs::env, &E::Configure));
  add("EnvService.Reset", "env", std::make_unique<pb::ResetRequest>(), Unary(&Stubs::env, &E::Reset));
  {
    auto step = std::make_unique<pb::StepRequest>();
    for (int i = 0; i < 4; ++i) {
      pb::UavAction* a = step->add_actions();
      a->set_uav_id(i);
      a->set_action(i);
    }
    add("EnvService.Step", "env", std::move(step),
        Stream<pb::StepRequest, pb::StepResponse>(&Stubs::env, [](E& s, grpc::ClientContext* c) { return s.Step(c); }));
  }
  {
    auto absent = std::make_unique<pb::SetAbsentRequest>();
    absent->add_uav_ids(1);
    add("EnvService.SetAbsent", "env", std::move(absent), Unary(&Stubs::env, &E::SetAbsent));
  }
  add("EnvService.GetState", "env", std::make_unique<pb::GetStateRequest>(), Unary(&Stubs::env, &E::GetState));
  add("EnvService.GetSteps", "env", std::make_unique<pb::GetStepsRequest>(), Unary(&Stubs::env, &E::GetSteps));
  {
    auto eval = std::make_unique<pb::EvaluateDeploymentRequest>();
    eval->set_scenario_json(R"({"environment": "urban", "uavs": [[600, 1000, 100]], "users": [[600, 1000], [1000, 1300]]})");
    add("EnvService.EvaluateDeployment", "env", std::move(eval), Unary(&Stubs::env, &E::EvaluateDeployment));
  }
  add("FederationService.Configure", "federation", std::make_unique<pb::ConfigureFederationRequest>(fed_cfg),
      Unary(&Stubs::fed, &F::Configure));
  {
    auto join = std::make_unique<pb::JoinRequest>();
    join->set_uav_id(1);
    add("FederationService.Join", "federation", std::move(join), Unary(&Stubs::fed, &F::Join));
    auto merge = std::make_unique<pb::MergeRewardStatsRequest>();
    for (int i = 0; i < 4; ++i) {
      pb::ClientRewardStats* c = merge->add_clients();
      c->set_uav_id(i);
      c->mutable_stats()->set_count(10);
      for (int k = 0; k < 5; ++k) {
        c->mutable_stats()->add_mean(0.1 * k);
        c->mutable_stats()->add_m2(1);
      }
    }
    add("FederationService.MergeRewardStats", "federation", std::move(merge), Unary(&Stubs::fed, &F::MergeRewardStats));
    auto adv = std::make_unique<pb::ComputeAdvantagesRequest>();
    adv->mutable_states()->set_rows(1);
    adv->mutable_states()->set_cols(3);
    for (int i = 0; i < 3; ++i) adv->mutable_states()->add_data(0.5);
    for (int i = 0; i < 4; ++i) {
      pb::ClientRewards* c = adv->add_clients();
      c->set_uav_id(i);
      c->mutable_rewards()->set_rows(2);
      c->mutable_rewards()->set_cols(5);
      for (int k = 0; k < 10; ++k) c->mutable_rewards()->add_data(0.1 * k);
    }
    add("FederationService.ComputeAdvantages", "federation", std::move(adv), Unary(&Stubs::fed, &F::ComputeAdvantages));
    auto grads = std::make_unique<pb::SubmitGradientsRequest>();
    pb::ClientGradient* g = grads->add_clients();
    g->set_uav_id(0);
    g->set_num_samples(10);
    for (int i = 0; i < joined.actor_params_size(); ++i) g->add_gradient(1e-4 * ((i % 5) - 2));
    add("FederationService.SubmitGradients", "federation", std::move(grads), Unary(&Stubs::fed, &F::SubmitGradients));
    auto end = std::make_unique<pb::EndTaskRequest>();
    end->set_task("urban");
    add("FederationService.EndTask", "federation", std::move(end), Unary(&Stubs::fed, &F::EndTask));
    auto act = std::make_unique<pb::CentralActRequest>();
    act->set_t(0);
    add("FederationService.CentralAct", "federation", std::move(act),
        Stream<pb::CentralActRequest, pb::CentralActResponse>(&Stubs::fed, [](F& s, grpc::ClientContext* c) { return s.CentralAct(c); }));
    add("FederationService.Checkpoint", "federation", std::make_unique<pb::CheckpointRequest>(), Unary(&Stubs::fed, &F::Checkpoint));
    grpc::ClientContext c;
    c.set_deadline(std::chrono::system_clock::now() + kDeadline);
    pb::CheckpointResponse ckpt;
    driver.fed->Checkpoint(&c, {}, &ckpt);
    auto restore = std::make_unique<pb::RestoreRequest>();
    restore->set_state(ckpt.state());
    add("FederationService.Restore", "federation", std::move(restore), Unary(&Stubs::fed, &F::Restore));
    add("FederationService.GetStatus", "federation", std::make_unique<pb::GetFederationStatusRequest>(), Unary(&Stubs::fed, &F::GetStatus));
  }
  {
    pb::ConfigureLearnerRequest cfg;
    cfg.mutable_config()->set_yaml(yaml);
    *cfg.mutable_actor_params() = joined.actor_params();
    cfg.set_env_address(procs["env"]->address());
    add("LearnerService.Configure", "learner", std::make_unique<pb::ConfigureLearnerRequest>(cfg), Unary(&Stubs::learner, &L::Configure));
    auto act = std::make_unique<pb::ActRequest>();
    for (int i = 0; i < 8; ++i) act->add_observation(0.1 * i);
    add("LearnerService.Act", "learner", std::move(act),
        Stream<pb::ActRequest, pb::ActResponse>(&Stubs::learner, [](L& s, grpc::ClientContext* c) { return s.Act(c); }));
    auto run = std::make_unique<pb::RunStepsRequest>();
    run->set_max_steps(1);
    add("LearnerService.RunSteps", "learner", std::move(run), Unary(&Stubs::learner, &L::RunSteps));
    add("LearnerService.GetRewardStats", "learner", std::make_unique<pb::GetRewardStatsRequest>(), Unary(&Stubs::learner, &L::GetRewardStats));
    auto norm = std::make_unique<pb::NormaliseRewardsRequest>();
    norm->mutable_global()->set_count(10);
    for (int k = 0; k < 5; ++k) {
      norm->mutable_global()->add_mean(0);
      norm->mutable_global()->add_m2(1);
    }
    add("LearnerService.NormaliseRewards", "learner", std::move(norm), Unary(&Stubs::learner, &L::NormaliseRewards));
    auto adv = std::make_unique<pb::SetAdvantagesRequest>();
    adv->mutable_advantages()->set_rows(1);
    adv->mutable_advantages()->set_cols(5);
    for (int k = 0; k < 5; ++k) adv->mutable_advantages()->add_data(0.1);
    adv->set_clip_epsilon(0.2);
    adv->set_minibatch(64);
    add("LearnerService.SetAdvantages", "learner", std::move(adv), Unary(&Stubs::learner, &L::SetAdvantages));
    add("LearnerService.ComputeUpdate", "learner", std::make_unique<pb::ComputeUpdateRequest>(), Unary(&Stubs::learner, &L::ComputeUpdate));
    auto set = std::make_unique<pb::SetActorRequest>();
    *set->mutable_actor_params() = joined.actor_params();
    add("LearnerService.SetActor", "learner", std::move(set), Unary(&Stubs::learner, &L::SetActor));
    add("LearnerService.GetFisher", "learner", std::make_unique<pb::GetFisherRequest>(), Unary(&Stubs::learner, &L::GetFisher));
    add("LearnerService.EndInterval", "learner", std::make_unique<pb::EndIntervalRequest>(), Unary(&Stubs::learner, &L::EndInterval));
    add("LearnerService.GetStatus", "learner", std::make_unique<pb::GetLearnerStatusRequest>(), Unary(&Stubs::learner, &L::GetStatus));
    add("LearnerService.SaveState", "learner", std::make_unique<pb::SaveLearnerStateRequest>(),
        Unary(&Stubs::learner, &L::SaveState));
    grpc::ClientContext c;
    c.set_deadline(std::chrono::system_clock::now() + kDeadline);
    auto state = std::make_unique<pb::LearnerState>();
    driver.learner->SaveState(&c, {}, state.get());
    add("LearnerService.RestoreState", "learner", std::move(state), Unary(&Stubs::learner, &L::RestoreState));
  }

  Mutator mutate(seed);
  scfl::bench::ProcSampler sampler(
      {procs["env"]->pid(), procs["federation"]->pid(), procs["learner"]->pid()});
  std::map<std::string, long> rss_start;
  for (auto& [name, p] : procs) rss_start[name] = scfl::bench::ProcStatus(p->pid(), "VmRSS");
  int wrong_total = 0, hangs_total = 0, crashes = 0;
  long sent_total = 0;
  std::cout << "| RPC | requests | codes | wrong codes | hangs |\n|---|---|---|---|---|\n";
  for (Rpc& rpc : rpcs) {
    std::map<std::string, int> codes;
    int wrong = 0, hangs = 0;
    for (int n = 0; n < requests; ++n) {
      if (n % 16 == 0 && !configure()) {
        ++crashes;
        std::cerr << rpc.name << ": the services could not be configured again\n";
        break;
      }
      std::unique_ptr<gp::Message> req(rpc.valid->New());
      const bool raw = n % 8 == 5;
      if (n % 2 == 0) {
        req->CopyFrom(*rpc.valid);
        mutate.Mutate(req.get());
      } else if (!raw) {
        mutate.Mutate(req.get(), 2);  // a random message from nothing
      }
      Stubs& who = n % 8 == 7 ? learner1 : driver;
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + kDeadline);
      const Clock::time_point t0 = Clock::now();
      const grpc::Status s =
          raw ? CallRaw(rpc, who, &context, mutate.MutateBytes(rpc.valid->SerializeAsString()))
              : rpc.call(who, &context, *req);
      const bool hang = Clock::now() - t0 >= kDeadline;
      ++codes[CodeName(s.error_code())];
      if (hang) {
        ++hangs;
      } else if (WrongCode(s.error_code())) {
        ++wrong;
        if (wrong <= 3) {
          std::cerr << rpc.name << ": " << CodeName(s.error_code()) << ": " << s.error_message() << "\n";
        }
      }
    }
    std::string code_list;
    for (const auto& [c, k] : codes) absl::StrAppend(&code_list, code_list.empty() ? "" : ", ", c, " ", k);
    std::cout << "| " << rpc.name << " | " << requests << " | " << code_list << " | " << wrong
              << " | " << hangs << " |\n";
    wrong_total += wrong;
    hangs_total += hangs;
    sent_total += requests;
  }
  for (auto& [name, p] : procs) {
    const scfl::bench::ProcSampler::Peak peak = sampler.Get(p->pid());
    std::cout << absl::StrFormat("%s: RSS %.1f MiB at start, %.1f MiB peak (VmHWM), %.1f MiB at end; "
                                 "threads %d peak, %d at end\n",
                                 name, rss_start[name] / 1024.0, peak.hwm_kb / 1024.0,
                                 scfl::bench::ProcStatus(p->pid(), "VmRSS") / 1024.0, peak.threads,
                                 scfl::bench::ProcStatus(p->pid(), "Threads"));
    const std::string how = p->ExitDescription();
    if (!how.empty()) {
      ++crashes;
      std::cerr << name << " " << how << "\n";
      continue;
    }
    const scfl::services::ClientSecurity cert = scfl::services::MutualTlsClient(tls);
    const auto health = scfl::services::CheckHealth(p->address(), "", std::chrono::seconds(10),
                                                     *scfl::services::MakeChannelCredentials(cert));
    if (!health.ok() || *health != "SERVING") {
      ++crashes;
      std::cerr << name << " does not answer its health check\n";
    }
  }
  std::cout << absl::StrFormat("\n%d RPCs, %d requests: %d wrong codes, %d hangs, %d crashes\n",
                               rpcs.size(), sent_total, wrong_total, hangs_total, crashes);
  return wrong_total == 0 && hangs_total == 0 && crashes == 0 ? 0 : 1;
}
