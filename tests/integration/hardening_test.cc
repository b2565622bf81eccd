// Issue 24 (items 3 and 5) on the service binaries over loopback: one listening port per service,
// the one announced; connections capped per service, so a flood of raw TCP connections never
// exhausts the file descriptors and the service serves the driver again once it stops; bidirectional
// streams counted per principal, so a learner holding many never starves the driver's; failed
// authentications counted and rate-limited per peer.
#include <arpa/inet.h>
#include <dirent.h>
#include <netinet/in.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <map>
#include <memory>
#include <thread>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "scfl/v1/env.grpc.pb.h"
#include "scfl/v1/federation.grpc.pb.h"
#include "services/common/clients.h"
#include "services/common/security.h"
#include "services/platform/dev_credentials.h"
#include "services/platform/launcher.h"
#include "tests/integration/process_util.h"

namespace scfl {
namespace {

using ::testing::HasSubstr;
using namespace testing_util;
namespace pb = ::scfl::v1;

int PortOf(const std::string& address) { return std::stoi(address.substr(address.rfind(':') + 1)); }

// The TCP ports process `pid` listens on: its sockets (/proc/PID/fd) in state LISTEN in
// /proc/PID/net/tcp and tcp6.
std::set<int> ListeningTcpPorts(pid_t pid) {
  std::set<std::string> inodes;
  const std::string fd_dir = "/proc/" + std::to_string(pid) + "/fd";
  if (DIR* d = opendir(fd_dir.c_str())) {
    while (dirent* e = readdir(d)) {
      char target[256];
      const ssize_t n = readlink((fd_dir + "/" + e->d_name).c_str(), target, sizeof(target) - 1);
      if (n <= 0) continue;
      const std::string t(target, static_cast<size_t>(n));
      if (t.rfind("socket:[", 0) == 0) inodes.insert(t.substr(8, t.size() - 9));
    }
    closedir(d);
  }
  std::set<int> ports;
  for (const char* table : {"tcp", "tcp6"}) {
    std::istringstream in(ReadFile("/proc/" + std::to_string(pid) + "/net/" + table));
    std::string line;
    std::getline(in, line);  // header
    while (std::getline(in, line)) {
      std::istringstream f(line);
      std::string sl, local, remote, state, queues, timer, retr, uid, timeout, inode;
      f >> sl >> local >> remote >> state >> queues >> timer >> retr >> uid >> timeout >> inode;
      if (state != "0A" || inodes.count(inode) == 0) continue;  // 0A: LISTEN
      ports.insert(std::stoi(local.substr(local.rfind(':') + 1), nullptr, 16));
    }
  }
  return ports;
}

TEST(OnePortTest, EachServiceListensOnTheAnnouncedPortsOnly) {
  // With port 0 each service used to bind a second, unannounced gRPC port: gRPC 1.51 clones a
  // listener per poller with SO_REUSEPORT from the address it was given, port 0 included.
  absl::StatusOr<std::unique_ptr<services::DevCredentials>> c = services::DevCredentials::Create(1);
  ASSERT_TRUE(c.ok()) << c.status();
  for (const std::string binary : {"scfl-env", "scfl-federation", "scfl-learner"}) {
    SCOPED_TRACE(binary);
    std::vector<std::string> args = {"--insecure", "--listen", "127.0.0.1:0", "--metrics-port", "0"};
    absl::StatusOr<std::unique_ptr<services::ServiceProcess>> p =
        services::ServiceProcess::Start(binary, Bin(binary), args);
    ASSERT_TRUE(p.ok()) << p.status();
    const std::set<int> expected = {PortOf((*p)->address()), (*p)->metrics_port()};
    EXPECT_EQ(ListeningTcpPorts((*p)->pid()), expected);
  }
}

// A channel of its own (its own connection: no subchannel shared with other channels) over mutual
// TLS with `tls` and `token`.
std::shared_ptr<grpc::Channel> OwnChannel(const std::string& address,
                                          const services::TlsFiles& tls,
                                          const std::string& token) {
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> creds =
      services::MakeChannelCredentials(services::MutualTlsClient(tls, token));
  EXPECT_TRUE(creds.ok()) << creds.status();
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  args.SetInt(GRPC_ARG_MAX_RECEIVE_MESSAGE_LENGTH, 64 << 20);
  return grpc::CreateCustomChannel(address, *creds, args);
}

std::string Token(const services::DevCredentials& c, const std::string& principal) {
  return ReadFile(c.folder(principal) + "/token").substr(0, 64);
}

grpc::Status FederationStatus(pb::FederationService::Stub* stub, std::chrono::milliseconds timeout) {
  grpc::ClientContext c;
  c.set_deadline(std::chrono::system_clock::now() + timeout);
  pb::FederationStatus r;
  return stub->GetStatus(&c, {}, &r);
}

// A service binary over its own credentials, started with this process's soft open-file limit set
// to `soft_fd_limit` (0: unchanged) for the child to inherit.
std::unique_ptr<services::ServiceProcess> StartService(const services::DevCredentials& c,
                                                       const std::string& principal,
                                                       std::vector<std::string> extra,
                                                       rlim_t soft_fd_limit = 0) {
  std::vector<std::string> args = c.ServiceArgs(principal);
  args.insert(args.end(), extra.begin(), extra.end());
  rlimit old{};
  getrlimit(RLIMIT_NOFILE, &old);
  if (soft_fd_limit > 0) {
    rlimit low = old;
    low.rlim_cur = std::min(soft_fd_limit, old.rlim_max);
    setrlimit(RLIMIT_NOFILE, &low);
  }
  absl::StatusOr<std::unique_ptr<services::ServiceProcess>> p =
      services::ServiceProcess::Start(principal, Bin("scfl-" + principal), args);
  setrlimit(RLIMIT_NOFILE, &old);
  EXPECT_TRUE(p.ok()) << p.status();
  return p.ok() ? *std::move(p) : nullptr;
}

// Opens `n` TCP connections to 127.0.0.1:port without sending anything (non-blocking connects;
// those beyond the server's backlog simply stay pending). Returns their fds.
std::vector<int> OpenRawConnections(int port, int n) {
  std::vector<int> fds;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
  for (int i = 0; i < n; ++i) {
    const int fd = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK, 0);
    if (fd < 0) break;
    connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr));
    fds.push_back(fd);
  }
  return fds;
}

// Seconds until the driver's GetStatus is answered OK (each try with a 2 s deadline), or -1 after
// `limit`.
double SecondsUntilServed(pb::FederationService::Stub* driver, std::chrono::seconds limit) {
  const auto start = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() - start < limit) {
    if (FederationStatus(driver, std::chrono::milliseconds(2000)).ok()) {
      return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return -1;
}

// Issue 24 item 3: 20,400 raw connects exhausted the fd limit ("Failed accept4: Too many open
// files") and the service never accepted again. Started here with a soft limit of 1,024 (which it
// now raises to the hard limit, and caps its connections below it): flooded with thousands of raw
// connections, without any certificate, held and then released, it serves the driver again
// within seconds.
TEST(ConnectionCapTest, AFloodOfRawConnectionsLeavesTheServiceServingTheDriver) {
  rlimit lim{};
  getrlimit(RLIMIT_NOFILE, &lim);
  if (lim.rlim_max != RLIM_INFINITY && lim.rlim_max < 8192) {
    GTEST_SKIP() << "needs a hard open-file limit of at least 8192 (the test holds 5,000 sockets)";
  }
  if (lim.rlim_cur != RLIM_INFINITY && lim.rlim_cur < 8192) {
    rlimit raised = lim;
    raised.rlim_cur = std::min<rlim_t>(lim.rlim_max, 16384);
    setrlimit(RLIMIT_NOFILE, &raised);
  }
  absl::StatusOr<std::unique_ptr<services::DevCredentials>> c = services::DevCredentials::Create(1);
  ASSERT_TRUE(c.ok()) << c.status();
  std::unique_ptr<services::ServiceProcess> fed =
      StartService(**c, "federation", {"--config", Source("configs/smoke.yaml")}, 1024);
  ASSERT_NE(fed, nullptr);
  auto driver = pb::FederationService::NewStub(
      OwnChannel(fed->address(), (*c)->tls(), (*c)->driver_token()));
  ASSERT_TRUE(FederationStatus(driver.get(), std::chrono::seconds(10)).ok());
  const int port = PortOf(fed->address());

  // 5,000 connections held for 2 s, then released.
  std::vector<int> held = OpenRawConnections(port, 5000);
  EXPECT_EQ(held.size(), 5000u);
  std::this_thread::sleep_for(std::chrono::seconds(2));
  for (int fd : held) close(fd);
  const double first = SecondsUntilServed(driver.get(), std::chrono::seconds(60));
  EXPECT_GE(first, 0) << "the driver was not served within 60 s of the flood";
  EXPECT_LT(first, 30);

  // 20,000 more, opened and released 2,000 at a time.
  for (int batch = 0; batch < 10; ++batch) {
    for (int fd : OpenRawConnections(port, 2000)) close(fd);
  }
  const double second = SecondsUntilServed(driver.get(), std::chrono::seconds(60));
  EXPECT_GE(second, 0) << "the driver was not served within 60 s of the second flood";
  EXPECT_LT(second, 30);
  EXPECT_EQ(fed->ExitDescription(), "");
  std::cerr << "served again " << first << " s after 5,000 held connections, " << second
            << " s after 20,000 opened and released\n";
}

// Issue 24 item 3: any token could fill the stream cap (4 connections x 50 idle streams) and the
// driver got RESOURCE_EXHAUSTED; CentralAct worked for it too, though learners may not call it,
// because the slot was taken before the permission check. Streams are now counted per principal
// and a learner's CentralAct is refused before it takes a slot.
TEST(StreamQuotaTest, LearnersHoldingManyStreamsDoNotStarveTheDriver) {
  absl::StatusOr<std::unique_ptr<services::DevCredentials>> c = services::DevCredentials::Create(4);
  ASSERT_TRUE(c.ok()) << c.status();
  std::unique_ptr<services::ServiceProcess> env =
      StartService(**c, "env", {"--config", Source("configs/smoke.yaml")});
  std::unique_ptr<services::ServiceProcess> fed =
      StartService(**c, "federation", {"--config", Source("configs/smoke.yaml")});
  ASSERT_NE(env, nullptr);
  ASSERT_NE(fed, nullptr);

  struct Open {
    std::unique_ptr<grpc::ClientContext> context;
    std::unique_ptr<grpc::ClientReaderWriter<pb::StepRequest, pb::StepResponse>> step;
    std::unique_ptr<grpc::ClientReaderWriter<pb::CentralActRequest, pb::CentralActResponse>> act;
  };
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  std::map<std::string, std::vector<Open>> held;  // principal -> its streams
  for (int l = 1; l <= 3; ++l) {
    const std::string p = "learner-" + std::to_string(l);
    const services::TlsFiles tls = (*c)->tls_of(p);
    for (int k = 0; k < 2; ++k) {  // 2 connections x 40 idle streams each, on both services
      channels.push_back(OwnChannel(env->address(), tls, Token(**c, p)));
      auto env_stub = pb::EnvService::NewStub(channels.back());
      channels.push_back(OwnChannel(fed->address(), tls, Token(**c, p)));
      auto fed_stub = pb::FederationService::NewStub(channels.back());
      for (int i = 0; i < 40; ++i) {
        Open o;
        o.context = std::make_unique<grpc::ClientContext>();
        o.step = env_stub->Step(o.context.get());
        held[p].push_back(std::move(o));
        Open a;
        a.context = std::make_unique<grpc::ClientContext>();
        a.act = fed_stub->CentralAct(a.context.get());
        held[p].push_back(std::move(a));
      }
    }
  }
  std::this_thread::sleep_for(std::chrono::seconds(2));  // every stream reached its server

  // The driver opens streams on both services: every one gets a slot (closed normally: OK).
  auto driver_env =
      pb::EnvService::NewStub(OwnChannel(env->address(), (*c)->tls(), (*c)->driver_token()));
  auto driver_fed =
      pb::FederationService::NewStub(OwnChannel(fed->address(), (*c)->tls(), (*c)->driver_token()));
  for (int i = 0; i < 20; ++i) {
    grpc::ClientContext ce, cf;
    ce.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    cf.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    auto s = driver_env->Step(&ce);
    auto a = driver_fed->CentralAct(&cf);
    s->WritesDone();
    a->WritesDone();
    const grpc::Status se = s->Finish(), sa = a->Finish();
    EXPECT_TRUE(se.ok()) << i << ": " << se.error_code() << " " << se.error_message();
    EXPECT_TRUE(sa.ok()) << i << ": " << sa.error_code() << " " << sa.error_message();
  }
  // What the learners got: at most 16 Step streams each (128 / 8), none of CentralAct.
  for (auto& [p, streams] : held) {
    int steps_ok = 0, steps_exhausted = 0, acts_denied = 0;
    for (Open& o : streams) {
      if (o.step) {
        o.step->WritesDone();
        const grpc::Status s = o.step->Finish();
        steps_ok += s.ok() ? 1 : 0;
        steps_exhausted += s.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED ? 1 : 0;
        if (s.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED) {
          EXPECT_THAT(s.error_message(), HasSubstr(p + " holds 16 streams"));
        }
      } else {
        o.act->WritesDone();
        const grpc::Status s = o.act->Finish();
        acts_denied += s.error_code() == grpc::StatusCode::PERMISSION_DENIED ? 1 : 0;
      }
    }
    EXPECT_EQ(steps_ok, 16) << p;
    EXPECT_EQ(steps_exhausted, 80 - 16) << p;
    EXPECT_EQ(acts_denied, 80) << p;
  }
}

// Issue 24 item 8: token guessing ran at 6,900/s, unthrottled and uncounted. Failures are now
// counted (scfl_auth_failures_total) and limited per client certificate: after the burst every
// call of the guessing certificate is refused, its own valid token included (so a guess cannot
// succeed), while the driver (its own certificate) is served; the guesser's bucket refills.
TEST(AuthFailureTest, FailuresAreCountedAndAGuesserIsHeldBackNotTheDriver) {
  absl::StatusOr<std::unique_ptr<services::DevCredentials>> c = services::DevCredentials::Create(2);
  ASSERT_TRUE(c.ok()) << c.status();
  std::unique_ptr<services::ServiceProcess> fed = StartService(
      **c, "federation", {"--config", Source("configs/smoke.yaml"), "--metrics-port", "0"});
  ASSERT_NE(fed, nullptr);
  const services::TlsFiles learner_tls = (*c)->tls_of("learner-1");
  int unknown = 0, limited = 0;
  for (int i = 0; i < 60; ++i) {
    std::string guess = std::string(63, 'a') + static_cast<char>('a' + i % 26);
    auto stub = pb::FederationService::NewStub(OwnChannel(fed->address(), learner_tls, guess));
    const grpc::Status s = FederationStatus(stub.get(), std::chrono::seconds(10));
    ASSERT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED) << s.error_message();
    unknown += s.error_message() == "unknown token" ? 1 : 0;
    limited += s.error_message().find("too many failed authentications") != std::string::npos;
  }
  EXPECT_GE(unknown, 20);
  EXPECT_LE(unknown, 30);  // the burst, plus what refilled (2 a second) while the test ran
  EXPECT_GE(limited, 30);
  // While limited, learner-1's own token is refused from its certificate too.
  auto learner = pb::FederationService::NewStub(
      OwnChannel(fed->address(), learner_tls, Token(**c, "learner-1")));
  EXPECT_EQ(FederationStatus(learner.get(), std::chrono::seconds(10)).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  auto driver = pb::FederationService::NewStub(
      OwnChannel(fed->address(), (*c)->tls(), (*c)->driver_token()));
  EXPECT_TRUE(FederationStatus(driver.get(), std::chrono::seconds(10)).ok());
  // The counts, by reason.
  const std::string metrics = HttpGet(fed->metrics_port(), "/metrics");
  EXPECT_THAT(metrics, HasSubstr("scfl_auth_failures_total{reason=\"unknown_token\"} " +
                                 std::to_string(unknown)))
      << metrics;
  EXPECT_THAT(metrics, ::testing::ContainsRegex("scfl_auth_failures_total\\{reason=\"rate_limited\"\\} [1-9]"));
  // The bucket refills (2 a second): learner-1 is served again.
  EXPECT_TRUE(WaitFor([&] { return FederationStatus(learner.get(), std::chrono::seconds(5)).ok(); },
                      std::chrono::seconds(10)));
}

}  // namespace
}  // namespace scfl
