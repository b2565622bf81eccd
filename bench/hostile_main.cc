// scfl-hostile: the memory and threads of scfl-env, scfl-federation and scfl-learner under the
// hostile cases of issue 10 (docs/reliability.md "Bounds"; scripts/hostile-bounds.sh runs it with
// scfl-rpc-mutate and scfl-load). Every case runs against a freshly started service binary (mutual
// TLS, a token each, --config FILE, default configs/paper.yaml, so the message bound is the one
// that config derives), sampled every 10 ms from /proc/PID/status (the largest VmRSS and Threads;
// VmHWM, the kernel's peak RSS, at the end). The cases:
//   idle        each service started and left alone for a second (the baseline)
//   streams     --streams streams of the service's bidirectional RPC (Step, CentralAct, Act) over
//               --connections connections (an own connection each, <= 64 streams per connection:
//               every stream reaches the server), opened and never written, held --hold seconds;
//               during the hold a normal call (below) must be answered
//   oversized   one --oversized-mb MB request (a SubmitGradients gradient, a SetActor actor, an
//               EvaluateDeployment scenario) to each service, with --config and bare (without
//               it: the 64 MiB default bound); then --oversized-parallel such gradients at once
//               to a bare federation, each on its own connection
//   end-task    --end-tasks EndTask calls to the federation: one task end after each of
//               --end-tasks / 10 intervals (merged statistics, fitted critic, one round), nine
//               more EndTask calls with other task names each time; the anchors stored must stay
//               capped
//   evaluate    EvaluateDeployment with --users users (and with 20,000, the largest legal)
//   act-buffer  --act-messages Act messages (observation + feedback) to a learner, the stream
//               reopened whenever the learner ends it; its interval buffer must stay capped
// The normal call: env EvaluateDeployment of a one-UAV scenario, federation and learner
// GetStatus. Each case prints one markdown row: service, case, what happened, peak RSS (VmHWM),
// peak threads, RSS and threads at rest before and a second after, the normal call after.
//
//   scfl-hostile [--case all|idle|streams|oversized|end-task|evaluate|act-buffer] [--streams 2000]
//                [--connections 32] [--hold 10] [--oversized-mb 400] [--oversized-parallel 8]
//                [--end-tasks 10000]
//                [--users 1000000] [--act-messages 20000] [--config FILE] [--idle-timeout S]
//                [--bin DIR]
// Exit 0 when every service survived every case and answered the normal call after it.
#include <atomic>
#include <chrono>
#include <cstdint>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "bench/grpc_codes.h"
#include "bench/proc_sampler.h"
#include "core/env/swarm_env.h"
#include "core/experiment/config.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "scfl/v1/env.grpc.pb.h"
#include "scfl/v1/federation.grpc.pb.h"
#include "scfl/v1/learner.grpc.pb.h"
#include "services/common/clients.h"
#include "services/common/security.h"
#include "services/platform/dev_credentials.h"
#include "services/platform/launcher.h"

namespace pb = ::scfl::v1;
using Clock = std::chrono::steady_clock;
using scfl::bench::ProcSampler;
using scfl::bench::ProcStatus;

namespace {

struct Options {
  std::string which = "all";
  int streams = 2000;
  int connections = 32;
  int hold_s = 10;
  int oversized_mb = 400;
  int oversized_parallel = 8;
  int end_tasks = 10000;
  int users = 1000000;
  int act_messages = 20000;
  std::string config_path = std::string(SCFL_SOURCE_DIR) + "/configs/paper.yaml";
  int idle_timeout_s = 0;  // 0: the services' default
  std::string bin_dir;
};

constexpr int kObjectives = 5;

using ::scfl::bench::CodeName;

std::string Codes(const std::map<std::string, int>& codes) {
  std::string out;
  for (const auto& [c, k] : codes) absl::StrAppend(&out, out.empty() ? "" : ", ", c, " ", k);
  return out;
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string Mib(long kb) { return absl::StrFormat("%.1f MiB", kb / 1024.0); }

class Harness {
 public:
  Harness(Options o, std::unique_ptr<scfl::services::DevCredentials> creds,
          scfl::experiment::RunConfig config)
      : o_(std::move(o)), creds_(std::move(creds)), config_(std::move(config)) {}

  const Options& options() const { return o_; }
  const scfl::experiment::RunConfig& config() const { return config_; }

  // "env", "federation" or "learner" (UAV 0), started fresh; `bare`: without --config (configured
  // later by a driver; the message bound is then the 64 MiB default).
  std::unique_ptr<scfl::services::ServiceProcess> Start(const std::string& service, bool bare) {
    const scfl::services::TlsFiles& tls = creds_->tls();
    std::vector<std::string> args = {"--tls-cert", tls.cert, "--tls-key", tls.key,
                                     "--tls-ca", tls.ca, "--tokens", creds_->tokens_path()};
    if (!bare) args.insert(args.end(), {"--config", o_.config_path});
    if (o_.idle_timeout_s > 0) {
      args.insert(args.end(), {"--stream-idle-timeout", std::to_string(o_.idle_timeout_s)});
    }
    if (service == "learner" && !bare) {
      args.insert(args.end(), {"--uav-id", "0", "--token-file", creds_->learner_token_path(0)});
    }
    auto p = scfl::services::ServiceProcess::Start(service, o_.bin_dir + "/scfl-" + service, args);
    if (!p.ok()) {
      std::cerr << "scfl-hostile: " << p.status().message() << "\n";
      return nullptr;
    }
    return *std::move(p);
  }

  // A channel as the driver, on its own connection; `unbounded`: no client-side size limit.
  std::shared_ptr<grpc::Channel> Channel(const std::string& address, bool unbounded = false) {
    grpc::ChannelArguments args;  // (a channel argument set twice keeps its first value)
    if (unbounded) {
      args.SetMaxSendMessageSize(-1);
      args.SetMaxReceiveMessageSize(-1);
    } else {
      scfl::services::ApplyClientLimits(scfl::services::ChannelLimits{}, &args);
    }
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    return grpc::CreateCustomChannel(
        address,
        *scfl::services::MakeChannelCredentials(
            scfl::services::MutualTlsClient(creds_->tls(), creds_->driver_token())),
        args);
  }

  // The normal call of `service` (see the header); its code.
  grpc::StatusCode NormalCall(const std::string& service, const std::string& address) {
    grpc::ClientContext c;
    c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    std::shared_ptr<grpc::Channel> channel = Channel(address);
    if (service == "env") {
      pb::EvaluateDeploymentRequest r;
      r.set_scenario_json(
          R"({"environment": "urban", "uavs": [[600, 1000, 100]], "users": [[600, 1000], [1000, 1300]]})");
      pb::EvaluateDeploymentResponse out;
      return pb::EnvService::NewStub(channel)->EvaluateDeployment(&c, r, &out).error_code();
    }
    if (service == "federation") {
      pb::FederationStatus out;
      return pb::FederationService::NewStub(channel)->GetStatus(&c, {}, &out).error_code();
    }
    pb::LearnerStatus out;
    return pb::LearnerService::NewStub(channel)->GetStatus(&c, {}, &out).error_code();
  }

  // Runs `attack` against a fresh `service` and prints its row; false if the service died or did
  // not answer the normal call afterwards.
  bool Case(const std::string& service, const std::string& name,
            const std::function<std::string(scfl::services::ServiceProcess&)>& attack,
            bool bare = false) {
    std::unique_ptr<scfl::services::ServiceProcess> p = Start(service, bare);
    if (!p) return false;
    const pid_t pid = p->pid();
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const long rest_rss = ProcStatus(pid, "VmRSS"), rest_threads = ProcStatus(pid, "Threads");
    std::string outcome;
    ProcSampler::Peak peak;
    {
      ProcSampler sampler({pid});
      outcome = attack(*p);
      peak = sampler.Get(pid);
    }
    std::this_thread::sleep_for(std::chrono::seconds(1));
    const std::string died = p->ExitDescription();
    const long after_rss = ProcStatus(pid, "VmRSS"), after_threads = ProcStatus(pid, "Threads");
    const grpc::StatusCode after =
        died.empty() ? NormalCall(service, p->address()) : grpc::StatusCode::UNAVAILABLE;
    const bool ok = died.empty() && after == grpc::StatusCode::OK;
    std::cout << absl::StrFormat("| %s | %s | %s | %s | %d | %s, %d -> %s, %d | %s |\n",
                                 bare ? service + " (bare)" : service, name, died.empty() ? outcome : outcome + "; the service " + died,
                                 Mib(peak.hwm_kb), peak.threads, Mib(rest_rss), rest_threads,
                                 Mib(after_rss), after_threads, CodeName(after))
              << std::flush;
    return ok;
  }

 private:
  const Options o_;
  std::unique_ptr<scfl::services::DevCredentials> creds_;
  const scfl::experiment::RunConfig config_;
};

// --- the cases ----------------------------------------------------------------------------------

std::string Idle(scfl::services::ServiceProcess&) {
  std::this_thread::sleep_for(std::chrono::seconds(1));
  return "started, left alone 1 s";
}

// o.streams raw streams of `method`, never written, held o.hold_s seconds.
std::string Streams(Harness& h, const std::string& service, const std::string& method,
                    scfl::services::ServiceProcess& p) {
  const Options& o = h.options();
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  for (int c = 0; c < o.connections; ++c) channels.push_back(h.Channel(p.address()));
  struct Call {
    grpc::ClientContext context;
    std::unique_ptr<grpc::GenericClientAsyncReaderWriter> stream;
    grpc::Status status;
    std::atomic<bool> finished{false};
  };
  std::vector<std::unique_ptr<Call>> calls;
  for (int i = 0; i < o.streams; ++i) calls.push_back(std::make_unique<Call>());
  grpc::CompletionQueue cq;
  std::atomic<int> finished{0};
  std::thread drain([&] {
    void* tag = nullptr;
    bool ok = false;
    while (cq.Next(&tag, &ok)) {
      const intptr_t t = reinterpret_cast<intptr_t>(tag);
      Call& call = *calls[t >> 1];
      if ((t & 1) == 0) {  // started: wait for the server to end it
        call.stream->Finish(&call.status, reinterpret_cast<void*>((t >> 1) << 1 | 1));
      } else {
        call.finished = true;
        finished.fetch_add(1);
      }
    }
  });
  const Clock::time_point start = Clock::now();
  for (int i = 0; i < o.streams; ++i) {
    Call& call = *calls[i];
    call.context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(o.hold_s + 120));
    grpc::GenericStub stub(channels[i % channels.size()]);
    call.stream = stub.PrepareCall(&call.context, method, &cq);
    call.stream->StartCall(reinterpret_cast<void*>(static_cast<intptr_t>(i) << 1));
  }
  // Half-way through the hold, a normal call.
  std::this_thread::sleep_for(std::chrono::seconds(o.hold_s / 2));
  const Clock::time_point t0 = Clock::now();
  const grpc::StatusCode during = h.NormalCall(service, p.address());
  const double during_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  std::this_thread::sleep_for(start + std::chrono::seconds(o.hold_s) - Clock::now());
  std::map<std::string, int> ended;  // by the server during the hold
  for (auto& call : calls) {
    if (call->finished) ++ended[CodeName(call->status.error_code())];
  }
  const int open = o.streams - finished.load();
  for (auto& call : calls) call->context.TryCancel();
  while (finished.load() < o.streams && Clock::now() - start < std::chrono::seconds(o.hold_s + 150)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  cq.Shutdown();
  drain.join();
  return absl::StrFormat(
      "%d %s streams over %d connections, never written, held %d s: %d still open at the end, "
      "ended by the server: %s; a normal call during the hold: %s in %.0f ms",
      o.streams, method.substr(method.rfind('/') + 1), o.connections, o.hold_s, open,
      ended.empty() ? "none" : Codes(ended), CodeName(during), during_ms);
}

// `parallel` requests of `bytes` bytes at once, each on its own connection (raw: the server
// refuses them by their size, before parsing).
std::string Oversized(Harness& h, const std::string& method, const std::string& what,
                      const std::string& bytes, int parallel, scfl::services::ServiceProcess& p) {
  const grpc::Slice slice(bytes);  // shared by every request (reference-counted)
  grpc::CompletionQueue cq;
  struct Call {
    std::unique_ptr<grpc::GenericStub> stub;
    grpc::ClientContext context;
    std::unique_ptr<grpc::GenericClientAsyncResponseReader> call;
    grpc::ByteBuffer response;
    grpc::Status status;
  };
  std::vector<std::unique_ptr<Call>> calls;
  const Clock::time_point t0 = Clock::now();
  for (int i = 0; i < parallel; ++i) {
    auto c = std::make_unique<Call>();
    c->stub = std::make_unique<grpc::GenericStub>(h.Channel(p.address(), /*unbounded=*/true));
    c->context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(300));
    grpc::Slice copy = slice;
    grpc::ByteBuffer request(&copy, 1);
    c->call = c->stub->PrepareUnaryCall(&c->context, method, request, &cq);
    c->call->StartCall();
    c->call->Finish(&c->response, &c->status, c.get());
    calls.push_back(std::move(c));
  }
  std::map<std::string, int> codes;
  std::string message;
  void* tag = nullptr;
  bool ok = false;
  for (int i = 0; i < parallel && cq.Next(&tag, &ok); ++i) {
    const Call& c = *static_cast<Call*>(tag);
    ++codes[CodeName(c.status.error_code())];
    message = c.status.error_message();
  }
  cq.Shutdown();
  while (cq.Next(&tag, &ok)) {
  }
  return absl::StrFormat("%s %s of %.0f MB%s: %s (\"%s\") in %.1f s",
                         parallel == 1 ? "one" : absl::StrCat(parallel, " concurrent"), what,
                         bytes.size() / 1e6, parallel == 1 ? "" : " each, a connection each",
                         Codes(codes), message.substr(0, 60),
                         std::chrono::duration<double>(Clock::now() - t0).count());
}

std::string Doubles(int mb, const std::function<google::protobuf::RepeatedField<double>*(
                                 google::protobuf::Message*)>& field,
                    google::protobuf::Message* m) {
  google::protobuf::RepeatedField<double>* f = field(m);
  const int n = static_cast<int>(static_cast<int64_t>(mb) * 1000 * 1000 / 8);
  f->Resize(n, 1e-3);
  std::string bytes = m->SerializeAsString();
  m->Clear();
  return bytes;
}

// o.end_tasks EndTask calls, a task end after each of o.end_tasks / 10 intervals.
std::string EndTasks(Harness& h, scfl::services::ServiceProcess& p) {
  const Options& o = h.options();
  auto stub = pb::FederationService::NewStub(h.Channel(p.address()));
  const int n = h.config().run.env.num_uavs;
  const int state_dim = scfl::env::StateSize(h.config().run.env);
  const int t = 2;
  std::map<std::string, int> codes;
  int calls = 0, max_anchors = 0, intervals = 0;
  std::string refusal;
  for (int64_t k = 0; calls < o.end_tasks; ++k) {
    pb::MergeRewardStatsRequest merge;
    merge.set_interval(k);
    pb::ComputeAdvantagesRequest adv;
    adv.set_interval(k);
    adv.mutable_states()->set_rows(state_dim);
    adv.mutable_states()->set_cols(t + 1);
    for (int j = 0; j < state_dim * (t + 1); ++j) adv.mutable_states()->add_data(0.01 * (j % 7));
    for (int i = 0; i < n; ++i) {
      pb::ClientRewardStats* c = merge.add_clients();
      c->set_uav_id(i);
      c->mutable_stats()->set_count(t);
      pb::ClientRewards* r = adv.add_clients();
      r->set_uav_id(i);
      r->mutable_rewards()->set_rows(t);
      r->mutable_rewards()->set_cols(kObjectives);
      for (int q = 0; q < kObjectives; ++q) {
        c->mutable_stats()->add_mean(0.1 * q);
        c->mutable_stats()->add_m2(1);
        for (int s = 0; s < t; ++s) r->mutable_rewards()->add_data(0.1 * q + 0.01 * s);
      }
    }
    grpc::ClientContext c1, c2;
    c1.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    c2.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    pb::MergeRewardStatsResponse merged;
    pb::ComputeAdvantagesResponse advantages;
    const grpc::Status m = stub->MergeRewardStats(&c1, merge, &merged);
    const grpc::Status a = m.ok() ? stub->ComputeAdvantages(&c2, adv, &advantages) : m;
    if (!a.ok()) return absl::StrCat("interval ", k, " refused: ", a.error_message());
    // One federated round in the interval (a task end extracts its anchor from the rounds).
    grpc::ClientContext c4, c5;
    c4.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    c5.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    pb::JoinRequest join;
    join.set_uav_id(0);
    pb::JoinResponse joined;
    grpc::Status r = stub->Join(&c4, join, &joined);
    if (r.ok()) {
      pb::SubmitGradientsRequest round;
      round.set_round(joined.round());
      pb::ClientGradient* g = round.add_clients();
      g->set_uav_id(0);
      g->set_num_samples(t);
      for (int j = 0; j < joined.actor_params_size(); ++j) g->add_gradient(1e-4 * ((j % 5) - 2));
      pb::SubmitGradientsResponse applied;
      r = stub->SubmitGradients(&c5, round, &applied);
    }
    if (!r.ok()) return absl::StrCat("round of interval ", k, " refused: ", r.error_message());
    ++intervals;
    for (int extra = 0; extra < 10 && calls < o.end_tasks; ++extra, ++calls) {
      pb::EndTaskRequest end;
      end.set_interval(k + 1);
      end.set_task(absl::StrCat("task-", k, "-", extra));
      grpc::ClientContext c3;
      c3.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
      pb::EndTaskResponse ended;
      const grpc::Status e = stub->EndTask(&c3, end, &ended);
      ++codes[CodeName(e.error_code())];
      if (e.ok()) max_anchors = std::max(max_anchors, ended.num_anchors());
      if (e.error_message().find("max_tasks") != std::string::npos ||
          (!e.ok() && extra == 0 && refusal.empty())) {
        refusal = e.error_message();
      }
    }
  }
  return absl::StrFormat(
      "%d EndTask calls (a task end after each of %d intervals with a round, 9 more names each): "
      "%s; anchors "
      "stored at most %d (max_tasks %d)%s",
      calls, intervals, Codes(codes), max_anchors,
      static_cast<int>(h.config().run.chain.phases.size()),
      refusal.empty() ? "" : absl::StrCat("; \"", refusal.substr(0, 70), "...\""));
}

std::string Scenario(int users) {
  std::string json = R"({"environment": "urban", "uavs": [[600, 1000, 100], [1400, 1000, 100]], "users": [)";
  json.reserve(json.size() + static_cast<size_t>(users) * 14);
  for (int u = 0; u < users; ++u) {
    absl::StrAppend(&json, u ? ", " : "", "[", 10 + (u * 37) % 1980, ", ", 10 + (u * 53) % 1980, "]");
  }
  return json + "]}";
}

std::string Evaluate(Harness& h, int users, scfl::services::ServiceProcess& p) {
  auto stub = pb::EnvService::NewStub(h.Channel(p.address(), /*unbounded=*/true));
  pb::EvaluateDeploymentRequest r;
  r.set_scenario_json(Scenario(users));
  grpc::ClientContext c;
  c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  pb::EvaluateDeploymentResponse out;
  const Clock::time_point t0 = Clock::now();
  const grpc::Status s = stub->EvaluateDeployment(&c, r, &out);
  return absl::StrFormat("EvaluateDeployment with %d users (%.1f MB of JSON): %s%s in %.1f s", users,
                         r.scenario_json().size() / 1e6, CodeName(s.error_code()),
                         s.ok() ? "" : absl::StrCat(" (\"", s.error_message().substr(0, 60), "\")"),
                         std::chrono::duration<double>(Clock::now() - t0).count());
}

std::string ActBuffer(Harness& h, scfl::services::ServiceProcess& p) {
  const Options& o = h.options();
  auto stub = pb::LearnerService::NewStub(h.Channel(p.address()));
  const int obs_dim = scfl::env::ObservationSize(h.config().run.env);
  std::map<std::string, int> codes;
  int sent = 0, streams = 0;
  std::string refusal;
  bool first = true;
  while (sent < o.act_messages) {
    grpc::ClientContext c;
    c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    auto stream = stub->Act(&c);
    ++streams;
    pb::ActResponse response;
    while (sent < o.act_messages) {
      pb::ActRequest r;
      if (!first) {
        for (int q = 0; q < kObjectives; ++q) r.mutable_feedback()->add_raw_reward(0.1 * q);
      }
      for (int j = 0; j < obs_dim; ++j) r.add_observation(0.01 * ((j + sent) % 11));
      first = false;
      ++sent;
      if (!stream->Write(r) || !stream->Read(&response)) break;
      ++codes["OK"];
    }
    stream->WritesDone();
    const grpc::Status s = stream->Finish();
    if (!s.ok()) {
      ++codes[CodeName(s.error_code())];
      if (refusal.empty()) refusal = s.error_message();
    }
  }
  return absl::StrFormat(
      "%d Act messages (observation + feedback) on %d streams: %s; interval buffer capped at "
      "training.interval = %d%s",
      sent, streams, Codes(codes), h.config().run.interval,
      refusal.empty() ? "" : absl::StrCat(" (\"", refusal.substr(0, 70), "...\")"));
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i], v = argv[i + 1];
    if (a == "--case") o.which = v;
    else if (a == "--streams") o.streams = std::stoi(v);
    else if (a == "--connections") o.connections = std::stoi(v);
    else if (a == "--hold") o.hold_s = std::stoi(v);
    else if (a == "--oversized-mb") o.oversized_mb = std::stoi(v);
    else if (a == "--oversized-parallel") o.oversized_parallel = std::stoi(v);
    else if (a == "--end-tasks") o.end_tasks = std::stoi(v);
    else if (a == "--users") o.users = std::stoi(v);
    else if (a == "--act-messages") o.act_messages = std::stoi(v);
    else if (a == "--config") o.config_path = v;
    else if (a == "--idle-timeout") o.idle_timeout_s = std::stoi(v);
    else if (a == "--bin") o.bin_dir = v;
    else {
      std::cerr << "scfl-hostile: unknown option " << a << "\n";
      return 2;
    }
  }
  if (o.streams < 1 || o.connections < 1 || o.hold_s < 2 || o.oversized_mb < 1 ||
      o.oversized_parallel < 1 || o.end_tasks < 1 || o.users < 1 || o.act_messages < 1) {
    std::cerr << "scfl-hostile: every count must be >= 1 (--hold >= 2)\n";
    return 2;
  }
  if (o.bin_dir.empty()) o.bin_dir = scfl::services::ExecutableDir();
  absl::StatusOr<scfl::experiment::RunConfig> config =
      scfl::experiment::ParseRunConfig(ReadAll(o.config_path));
  if (!config.ok()) {
    std::cerr << "scfl-hostile: " << o.config_path << ": " << config.status().message() << "\n";
    return 2;
  }
  auto creds = scfl::services::DevCredentials::Create(1);
  if (!creds.ok()) {
    std::cerr << "scfl-hostile: " << creds.status().message() << "\n";
    return 1;
  }
  Harness h(o, *std::move(creds), *config);
  auto want = [&](const std::string& name) { return o.which == "all" || o.which == name; };
  std::cout << "| service | case | what happened | peak RSS (VmHWM) | peak threads | at rest: before -> 1 s after (RSS, threads) | normal call after |\n"
               "|---|---|---|---|---|---|---|\n";
  bool ok = true;
  const std::vector<std::pair<std::string, std::string>> streams = {
      {"env", "/scfl.v1.EnvService/Step"},
      {"federation", "/scfl.v1.FederationService/CentralAct"},
      {"learner", "/scfl.v1.LearnerService/Act"}};
  if (want("idle")) {
    for (const auto& [service, method] : streams) ok &= h.Case(service, "idle", Idle);
  }
  if (want("streams")) {
    for (const auto& [service, method] : streams) {
      ok &= h.Case(service, "streams", [&, service = service, method = method](auto& p) {
        return Streams(h, service, method, p);
      });
    }
  }
  if (want("oversized")) {
    // The requests as bytes, built once: a gradient, an actor and a scenario of --oversized-mb MB.
    const int mb = o.oversized_mb;
    pb::SubmitGradientsRequest gradients;
    gradients.set_round(0);
    gradients.add_clients()->set_uav_id(0);
    gradients.mutable_clients(0)->set_num_samples(10);
    const std::string gradient_bytes = Doubles(mb, [](google::protobuf::Message* m) {
      return static_cast<pb::SubmitGradientsRequest*>(m)->mutable_clients(0)->mutable_gradient();
    }, &gradients);
    pb::SetActorRequest actor;
    const std::string actor_bytes = Doubles(mb, [](google::protobuf::Message* m) {
      return static_cast<pb::SetActorRequest*>(m)->mutable_actor_params();
    }, &actor);
    pb::EvaluateDeploymentRequest scenario;
    scenario.set_scenario_json(std::string(static_cast<size_t>(mb) * 1000 * 1000, ' '));
    const std::string scenario_bytes = scenario.SerializeAsString();
    scenario.Clear();
    for (const bool bare : {false, true}) {
      ok &= h.Case("federation", "oversized", [&](auto& p) {
        return Oversized(h, "/scfl.v1.FederationService/SubmitGradients",
                         "SubmitGradients gradient", gradient_bytes, 1, p);
      }, bare);
      ok &= h.Case("learner", "oversized", [&](auto& p) {
        return Oversized(h, "/scfl.v1.LearnerService/SetActor", "SetActor actor", actor_bytes, 1, p);
      }, bare);
      ok &= h.Case("env", "oversized", [&](auto& p) {
        return Oversized(h, "/scfl.v1.EnvService/EvaluateDeployment",
                         "EvaluateDeployment scenario", scenario_bytes, 1, p);
      }, bare);
    }
    // Many at once share the one quota.
    ok &= h.Case("federation", "oversized", [&](auto& p) {
      return Oversized(h, "/scfl.v1.FederationService/SubmitGradients", "SubmitGradients gradients",
                       gradient_bytes, o.oversized_parallel, p);
    }, /*bare=*/true);
  }
  if (want("end-task")) {
    ok &= h.Case("federation", "end-task", [&](auto& p) { return EndTasks(h, p); });
  }
  if (want("evaluate")) {
    ok &= h.Case("env", "evaluate", [&](auto& p) { return Evaluate(h, o.users, p); });
    ok &= h.Case("env", "evaluate", [&](auto& p) { return Evaluate(h, o.users, p); }, /*bare=*/true);
    ok &= h.Case("env", "evaluate", [&](auto& p) { return Evaluate(h, 20000, p); });
  }
  if (want("act-buffer")) {
    ok &= h.Case("learner", "act-buffer", [&](auto& p) { return ActBuffer(h, p); });
  }
  return ok ? 0 : 1;
}
