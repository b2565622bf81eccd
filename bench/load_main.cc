// scfl-load: many concurrent learner clients against one scfl-federation on loopback, over mutual
// TLS with a token per learner (docs/reliability.md, "Load").
//
//   scfl-load [--learners 64] [--rounds 20] [--stalled 4] [--idle-timeout 5] [--bin DIR]
//
// Starts build/bin/scfl-federation (configs/smoke.yaml with env.num_uavs = --learners, the UAVs on a
// grid) with throw-away credentials, then opens --stalled "stuck" clients that never finish: half
// open a CentralAct stream and send nothing, half open a TCP connection and never even finish the
// TLS handshake. Meanwhile every learner i, on its own channel with its own token, does --rounds
// rounds of Join(i) -> SubmitGradients(its own gradient) (one federated round each). It prints
// every learner's completed rounds, p50 / p90 / p99 / max round latency, the federation's peak and
// final RSS (/proc/PID/status VmHWM / VmRSS) and threads (sampled every 10 ms), and whether the
// stuck streams were cancelled by the server's idle timeout. Exit 0 only when every round of every
// learner completed and every stuck stream ended with the server's CANCELLED.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "bench/proc_sampler.h"
#include "grpcpp/grpcpp.h"
#include "scfl/v1/federation.grpc.pb.h"
#include "services/common/clients.h"
#include "services/common/security.h"
#include "services/platform/dev_credentials.h"
#include "services/platform/launcher.h"

namespace pb = ::scfl::v1;
using Clock = std::chrono::steady_clock;

namespace {

struct Options {
  int learners = 64;
  int rounds = 20;
  int stalled = 4;
  int idle_timeout_s = 5;
  std::string bin_dir;
};

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// smoke.yaml with N UAVs spread on a grid over the 2 km area.
std::string Config(int n) {
  std::string yaml = ReadAll(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml");
  const size_t env = yaml.find("env:\n");
  std::string xy = "[";
  const int side = static_cast<int>(std::ceil(std::sqrt(n)));
  for (int i = 0; i < n; ++i) {
    absl::StrAppend(&xy, i ? ", " : "", "[", 100 + 1800 * (i % side) / std::max(1, side - 1), ", ",
                    100 + 1800 * (i / side) / std::max(1, side - 1), "]");
  }
  xy += "]";
  yaml.insert(env + 5, absl::StrCat("  num_uavs: ", n, "\n  initial_xy: ", xy, "\n"));
  return yaml;
}

std::shared_ptr<grpc::Channel> Channel(const std::string& address, const scfl::services::TlsFiles& tls,
                                       const std::string& token) {
  scfl::services::ChannelConfig config;
  config.credentials =
      *scfl::services::MakeChannelCredentials(scfl::services::MutualTlsClient(tls, token));
  // Each learner its own connection, as separate learner processes would have.
  grpc::ChannelArguments args;
  scfl::services::ApplyClientLimits(config.limits, &args);
  args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  return grpc::CreateCustomChannel(address, config.credentials, args);
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5));
  return v[i];
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--learners") o.learners = std::stoi(argv[i + 1]);
    else if (a == "--rounds") o.rounds = std::stoi(argv[i + 1]);
    else if (a == "--stalled") o.stalled = std::stoi(argv[i + 1]);
    else if (a == "--idle-timeout") o.idle_timeout_s = std::stoi(argv[i + 1]);
    else if (a == "--bin") o.bin_dir = argv[i + 1];
    else {
      std::cerr << "scfl-load: unknown option " << a << "\n";
      return 2;
    }
  }
  if (o.learners < 1 || o.learners > 64 || o.rounds < 1 || o.stalled < 0) {
    std::cerr << "scfl-load: --learners in [1, 64], --rounds >= 1, --stalled >= 0\n";
    return 2;
  }
  if (o.bin_dir.empty()) o.bin_dir = scfl::services::ExecutableDir();
  absl::StatusOr<std::unique_ptr<scfl::services::DevCredentials>> creds =
      scfl::services::DevCredentials::Create(o.learners);
  if (!creds.ok()) {
    std::cerr << "scfl-load: " << creds.status().message() << "\n";
    return 1;
  }
  const scfl::services::TlsFiles& tls = (*creds)->tls();
  const std::string config_path = (*creds)->dir() + "/load.yaml";
  std::ofstream(config_path) << Config(o.learners);
  absl::StatusOr<std::unique_ptr<scfl::services::ServiceProcess>> fed =
      scfl::services::ServiceProcess::Start(
          "federation", o.bin_dir + "/scfl-federation",
          {"--config", config_path, "--tls-cert", tls.cert, "--tls-key", tls.key, "--tls-ca",
           tls.ca, "--tokens", (*creds)->tokens_path(), "--stream-idle-timeout",
           std::to_string(o.idle_timeout_s)});
  if (!fed.ok()) {
    std::cerr << "scfl-load: " << fed.status().message() << "\n";
    return 1;
  }
  const std::string address = (*fed)->address();
  const pid_t pid = (*fed)->pid();
  const long rss_start_kb = scfl::bench::ProcStatus(pid, "VmRSS");
  const long threads_start = scfl::bench::ProcStatus(pid, "Threads");
  scfl::bench::ProcSampler sampler({pid});

  // The stuck clients.
  std::vector<std::unique_ptr<grpc::ClientContext>> stuck_contexts;
  std::vector<std::unique_ptr<grpc::ClientReaderWriter<pb::CentralActRequest, pb::CentralActResponse>>>
      stuck_streams;
  std::vector<std::unique_ptr<pb::FederationService::Stub>> stuck_stubs;
  std::vector<int> stuck_sockets;
  for (int s = 0; s < o.stalled; ++s) {
    if (s % 2 == 0) {
      stuck_stubs.push_back(pb::FederationService::NewStub(
          Channel(address, tls, (*creds)->driver_token())));
      stuck_contexts.push_back(std::make_unique<grpc::ClientContext>());
      stuck_contexts.back()->set_deadline(std::chrono::system_clock::now() + std::chrono::minutes(10));
      stuck_streams.push_back(stuck_stubs.back()->CentralAct(stuck_contexts.back().get()));
    } else {
      const int fd = socket(AF_INET, SOCK_STREAM, 0);
      sockaddr_in addr{};
      addr.sin_family = AF_INET;
      addr.sin_port = htons(static_cast<uint16_t>(std::stoi(address.substr(address.rfind(':') + 1))));
      inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
      if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0) {
        stuck_sockets.push_back(fd);
      } else {
        close(fd);
      }
    }
  }

  std::vector<std::vector<double>> latencies(o.learners);
  std::vector<int> completed(o.learners, 0);
  std::vector<std::string> errors(o.learners);
  std::vector<int> retries(o.learners, 0);  // stale round ids answered FAILED_PRECONDITION
  std::atomic<int> ready{0};
  const Clock::time_point start = Clock::now();
  std::vector<std::thread> threads;
  for (int i = 0; i < o.learners; ++i) {
    threads.emplace_back([&, i] {
      const std::string token = scfl::services::ReadTokenFile((*creds)->learner_token_path(i)).value_or("");
      auto stub = pb::FederationService::NewStub(Channel(address, tls, token));
      ready.fetch_add(1);
      for (int r = 0; r < o.rounds; ++r) {
        const Clock::time_point t0 = Clock::now();
        grpc::ClientContext join_ctx;
        join_ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
        pb::JoinRequest join;
        join.set_uav_id(i);
        pb::JoinResponse actor;
        grpc::Status s = stub->Join(&join_ctx, join, &actor);
        // Each learner's submission is a round of its own, numbered by the round id the
        // federation expects (issue 10); a learner that lost the race to another learner's round
        // (FAILED_PRECONDITION: stale id) joins again and retries, as an optimistic client would.
        for (int attempt = 0; s.ok() && attempt < 10000; ++attempt) {
          pb::SubmitGradientsRequest round;
          round.set_round(actor.round());
          pb::ClientGradient* g = round.add_clients();
          g->set_uav_id(i);
          g->set_num_samples(10);
          for (int p = 0; p < actor.actor_params_size(); ++p) {
            g->add_gradient(1e-4 * (((p + i + r) % 7) - 3));
          }
          grpc::ClientContext submit_ctx;
          submit_ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
          pb::SubmitGradientsResponse applied;
          s = stub->SubmitGradients(&submit_ctx, round, &applied);
          if (s.error_code() != grpc::StatusCode::FAILED_PRECONDITION) break;
          retries[i] += 1;
          grpc::ClientContext rejoin_ctx;
          rejoin_ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
          s = stub->Join(&rejoin_ctx, join, &actor);
        }
        if (!s.ok()) {
          errors[i] = absl::StrCat("round ", r, ": ", s.error_code(), " ", s.error_message());
          return;
        }
        latencies[i].push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
        ++completed[i];
      }
    });
  }
  for (std::thread& t : threads) t.join();
  const double wall_s = std::chrono::duration<double>(Clock::now() - start).count();
  const scfl::bench::ProcSampler::Peak peak = sampler.Get(pid);
  const long rss_peak_kb = peak.hwm_kb;
  const long rss_end_kb = scfl::bench::ProcStatus(pid, "VmRSS");
  const long threads_end = scfl::bench::ProcStatus(pid, "Threads");

  // The stuck streams end with the server's CANCELLED once idle for --idle-timeout.
  int cancelled = 0;
  for (auto& stream : stuck_streams) {
    const grpc::Status s = stream->Finish();
    if (s.error_code() == grpc::StatusCode::CANCELLED) ++cancelled;
  }
  for (int fd : stuck_sockets) close(fd);

  std::vector<double> all, warm;  // warm: without each learner's first round (TLS handshake)
  int total = 0, failed = 0, stale = 0;
  for (int i = 0; i < o.learners; ++i) {
    stale += retries[i];
    all.insert(all.end(), latencies[i].begin(), latencies[i].end());
    if (latencies[i].size() > 1) warm.insert(warm.end(), latencies[i].begin() + 1, latencies[i].end());
    total += completed[i];
    if (!errors[i].empty()) {
      ++failed;
      std::cerr << "learner " << i << ": " << errors[i] << "\n";
    }
  }
  std::cout << absl::StrFormat(
      "scfl-load: %d learners x %d rounds against one scfl-federation (TLS, a token each), "
      "%d stuck clients (%zu streams, %zu raw connections)\n"
      "rounds completed: %d / %d (%d learners failed) in %.1f s, %.1f rounds/s\n"
      "round latency (Join + SubmitGradients), ms: p50 %.1f  p90 %.1f  p99 %.1f  max %.1f\n"
      "  without each learner's first round (connection + TLS handshake): p50 %.1f  p99 %.1f\n"
      "federation RSS: %.1f MiB at start, %.1f MiB peak, %.1f MiB at end\n"
      "federation threads: %d at start, %d peak, %d at end\n"
      "stuck streams cancelled by the server's idle timeout (%d s): %d / %zu\n"
      "submissions retried after losing a round to another learner (stale round id): %d\n",
      o.learners, o.rounds, o.stalled, stuck_streams.size(), stuck_sockets.size(), total,
      o.learners * o.rounds, failed, wall_s, total / wall_s, Percentile(all, 0.5),
      Percentile(all, 0.9), Percentile(all, 0.99), Percentile(all, 1.0), Percentile(warm, 0.5),
      Percentile(warm, 0.99), rss_start_kb / 1024.0,
      rss_peak_kb / 1024.0, rss_end_kb / 1024.0, threads_start, peak.threads, threads_end,
      o.idle_timeout_s, cancelled, stuck_streams.size(), stale);
  const bool ok = total == o.learners * o.rounds && cancelled == static_cast<int>(stuck_streams.size());
  return ok ? 0 : 1;
}
