// Security of the service binaries over loopback (issue 11): mutual TLS, per-learner tokens,
// administrative calls reserved to the driver, loopback binding by default, fail-closed start.
#include <arpa/inet.h>
#include <ifaddrs.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <memory>
#include <optional>
#include <string>

#include "gmock/gmock.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "scfl/v1/env.grpc.pb.h"
#include "scfl/v1/federation.grpc.pb.h"
#include "services/common/clients.h"
#include "services/common/security.h"
#include "services/common/server.h"
#include "services/platform/dev_credentials.h"
#include "services/platform/launcher.h"
#include "tests/integration/process_util.h"

namespace scfl {
namespace {

using ::testing::HasSubstr;
using namespace testing_util;
namespace pb = ::scfl::v1;

std::vector<std::string> TlsArgs(const services::DevCredentials& c) {
  return {"--tls-cert", c.tls().cert, "--tls-key", c.tls().key, "--tls-ca", c.tls().ca,
          "--tokens", c.tokens_path()};
}

// A channel to `address` over mutual TLS with `token` ("" = none), or plaintext.
std::shared_ptr<grpc::Channel> Channel(const std::string& address, const services::TlsFiles* tls,
                                       const std::string& token) {
  services::ClientSecurity security;  // plaintext unless tls is given
  if (tls != nullptr) security = services::MutualTlsClient(*tls, token);
  security.token = token;
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> creds =
      services::MakeChannelCredentials(security);
  EXPECT_TRUE(creds.ok()) << creds.status();
  services::ChannelConfig config;
  config.credentials = *creds;
  return services::MakeChannel(address, config);
}

template <typename Fn>
grpc::Status Call(Fn fn) {
  grpc::ClientContext c;
  c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  return fn(&c);
}

std::string LearnerToken(const services::DevCredentials& c, int i) {
  return ReadFile(c.learner_token_path(i)).substr(0, 64);
}

// This machine's first non-loopback IPv4 address, if it has one.
std::optional<std::string> NonLoopbackAddress() {
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) return std::nullopt;
  std::optional<std::string> found;
  for (ifaddrs* a = list; a != nullptr && !found; a = a->ifa_next) {
    if (a->ifa_addr == nullptr || a->ifa_addr->sa_family != AF_INET) continue;
    char buf[INET_ADDRSTRLEN];
    const auto* in = reinterpret_cast<const sockaddr_in*>(a->ifa_addr);
    inet_ntop(AF_INET, &in->sin_addr, buf, sizeof(buf));
    if (std::string(buf).rfind("127.", 0) != 0) found = buf;
  }
  freeifaddrs(list);
  return found;
}

bool TcpConnects(const std::string& ip, int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  inet_pton(AF_INET, ip.c_str(), &addr.sin_addr);
  const bool ok = connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0;
  close(fd);
  return ok;
}

int PortOf(const std::string& address) { return std::stoi(address.substr(address.rfind(':') + 1)); }

class SecurityTest : public ::testing::Test {
 protected:
  void SetUp() override {
    absl::StatusOr<std::unique_ptr<services::DevCredentials>> c =
        services::DevCredentials::Create(4);
    ASSERT_TRUE(c.ok()) << c.status();
    creds_ = *std::move(c);
    std::vector<std::string> args = TlsArgs(*creds_);
    args.insert(args.end(), {"--config", Source("configs/smoke.yaml")});
    absl::StatusOr<std::unique_ptr<services::ServiceProcess>> fed =
        services::ServiceProcess::Start("federation", Bin("scfl-federation"), args);
    ASSERT_TRUE(fed.ok()) << fed.status();
    fed_ = *std::move(fed);
    driver_ = pb::FederationService::NewStub(Channel(fed_->address(), &creds_->tls(),
                                                     creds_->driver_token()));
  }

  // An scfl-env over the same credentials, on the smoke config.
  absl::StatusOr<std::unique_ptr<services::ServiceProcess>> StartEnv() {
    std::vector<std::string> args = TlsArgs(*creds_);
    args.insert(args.end(), {"--config", Source("configs/smoke.yaml")});
    return services::ServiceProcess::Start("env", Bin("scfl-env"), args);
  }

  std::string CheckpointBytes() {
    pb::CheckpointResponse r;
    const grpc::Status s =
        Call([&](grpc::ClientContext* c) { return driver_->Checkpoint(c, {}, &r); });
    EXPECT_TRUE(s.ok()) << s.error_message();
    return r.state();
  }

  std::unique_ptr<services::DevCredentials> creds_;
  std::unique_ptr<services::ServiceProcess> fed_;
  std::unique_ptr<pb::FederationService::Stub> driver_;
};

TEST_F(SecurityTest, NoTokenOrAnotherLearnersTokenIsRefusedAndTheCheckpointIsUnchanged) {
  // The state before the attacks: one legitimate round applied by the driver.
  const std::string initial = CheckpointBytes();
  pb::JoinResponse joined;
  ASSERT_TRUE(Call([&](grpc::ClientContext* c) {
                pb::JoinRequest j;
                j.set_uav_id(0);
                return driver_->Join(c, j, &joined);
              }).ok());
  pb::SubmitGradientsRequest round;
  round.set_round(joined.round());  // the round's id (issue 10): the next one
  pb::ClientGradient* g = round.add_clients();
  g->set_uav_id(0);
  g->set_num_samples(8);
  for (int i = 0; i < joined.actor_params_size(); ++i) g->add_gradient(1e-3 * ((i % 7) - 3));
  pb::SubmitGradientsResponse applied;
  const grpc::Status ok =
      Call([&](grpc::ClientContext* c) { return driver_->SubmitGradients(c, round, &applied); });
  ASSERT_TRUE(ok.ok()) << ok.error_message();
  const std::string before = CheckpointBytes();
  ASSERT_NE(before, initial);

  pb::RestoreRequest restore;
  restore.set_state(initial);
  pb::ConfigureFederationRequest configure;
  configure.mutable_config()->set_yaml(ReadFile(Source("configs/smoke.yaml")) +
                                       "\nrun: {method: fed_mappo}\n");
  auto attack = [&](pb::FederationService::Stub* stub) {
    pb::RestoreResponse r1;
    pb::ConfigureFederationResponse r2;
    pb::SubmitGradientsResponse r3;
    pb::CheckpointResponse r4;
    return std::vector<grpc::Status>{
        Call([&](grpc::ClientContext* c) { return stub->Restore(c, restore, &r1); }),
        Call([&](grpc::ClientContext* c) { return stub->Configure(c, configure, &r2); }),
        Call([&](grpc::ClientContext* c) { return stub->SubmitGradients(c, round, &r3); }),
        Call([&](grpc::ClientContext* c) { return stub->Checkpoint(c, {}, &r4); })};
  };
  // A client with a valid certificate but no token, and one with a made-up token.
  for (const std::string token : {std::string(), std::string(64, 'a')}) {
    auto stub = pb::FederationService::NewStub(Channel(fed_->address(), &creds_->tls(), token));
    for (const grpc::Status& s : attack(stub.get())) {
      EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAUTHENTICATED) << s.error_message();
    }
  }
  // Learner 1's token: it may not restore, configure, checkpoint, nor speak for UAV 0.
  auto learner1 = pb::FederationService::NewStub(
      Channel(fed_->address(), &creds_->tls(), LearnerToken(*creds_, 1)));
  for (const grpc::Status& s : attack(learner1.get())) {
    EXPECT_EQ(s.error_code(), grpc::StatusCode::PERMISSION_DENIED) << s.error_message();
  }
  pb::JoinResponse j;
  pb::JoinRequest join0;
  join0.set_uav_id(0);
  const grpc::Status foreign_join =
      Call([&](grpc::ClientContext* c) { return learner1->Join(c, join0, &j); });
  EXPECT_EQ(foreign_join.error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_THAT(foreign_join.error_message(), HasSubstr("learner-1 may only speak for UAV 1"));
  EXPECT_EQ(CheckpointBytes(), before);

  // Learner 1 speaking for itself is let through (the rule is not "deny all").
  pb::JoinRequest join1;
  join1.set_uav_id(1);
  EXPECT_TRUE(Call([&](grpc::ClientContext* c) { return learner1->Join(c, join1, &j); }).ok());
  EXPECT_EQ(j.actor_params_size(), joined.actor_params_size());
  // The driver's Restore does what the attackers' could not.
  pb::RestoreResponse restored;
  EXPECT_TRUE(
      Call([&](grpc::ClientContext* c) { return driver_->Restore(c, restore, &restored); }).ok());
  EXPECT_EQ(CheckpointBytes(), initial);
}

TEST_F(SecurityTest, PlaintextClientsAndClientsWithoutACertificateAreRefused) {
  auto plain = pb::FederationService::NewStub(Channel(fed_->address(), nullptr, ""));
  pb::FederationStatus status;
  const grpc::Status s =
      Call([&](grpc::ClientContext* c) { return plain->GetStatus(c, {}, &status); });
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
  EXPECT_FALSE(services::CheckHealth(fed_->address(), "", std::chrono::seconds(3)).ok());

  // TLS that trusts the CA but presents no client certificate: the handshake fails.
  grpc::SslCredentialsOptions no_cert;
  no_cert.pem_root_certs = ReadFile(creds_->tls().ca);
  auto anonymous = pb::FederationService::NewStub(grpc::CreateChannel(
      fed_->address(), grpc::CompositeChannelCredentials(
                           grpc::SslCredentials(no_cert),
                           grpc::AccessTokenCredentials(creds_->driver_token()))));
  const grpc::Status a =
      Call([&](grpc::ClientContext* c) { return anonymous->GetStatus(c, {}, &status); });
  EXPECT_EQ(a.error_code(), grpc::StatusCode::UNAVAILABLE) << a.error_message();

  // With the certificate, health checking needs no token; a service RPC does.
  services::ClientSecurity cert_only;
  cert_only.insecure = false;
  cert_only.tls = creds_->tls();
  EXPECT_EQ(services::CheckHealth(fed_->address(), "scfl.v1.FederationService",
                                  std::chrono::seconds(10),
                                  *services::MakeChannelCredentials(cert_only))
                .value_or("error"),
            "SERVING");
  EXPECT_TRUE(Call([&](grpc::ClientContext* c) { return driver_->GetStatus(c, {}, &status); }).ok());
  EXPECT_TRUE(status.configured());
}

TEST_F(SecurityTest, ALearnerMayOnlyStepItsOwnUav) {
  absl::StatusOr<std::unique_ptr<services::ServiceProcess>> env = StartEnv();
  ASSERT_TRUE(env.ok()) << env.status();
  auto learner2 = pb::EnvService::NewStub(
      Channel((*env)->address(), &creds_->tls(), LearnerToken(*creds_, 2)));
  pb::ResetRequest reset;
  pb::ResetResponse reset_response;
  EXPECT_EQ(Call([&](grpc::ClientContext* c) { return learner2->Reset(c, reset, &reset_response); })
                .error_code(),
            grpc::StatusCode::PERMISSION_DENIED);
  grpc::ClientContext c;
  c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  auto stream = learner2->Step(&c);
  pb::StepRequest step;
  step.set_t(0);
  pb::UavAction* a = step.add_actions();
  a->set_uav_id(0);
  a->set_action(1);
  stream->Write(step);
  stream->WritesDone();
  const grpc::Status s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::PERMISSION_DENIED) << s.error_message();
  EXPECT_THAT(s.error_message(), HasSubstr("not UAV 0"));
}

// Issue 24 item 1: identity is decided per call, from that call's token. One connection carries a
// driver call, then a learner call, then a driver call again: the learner's is denied and the
// driver's are not (gRPC's auth context is the connection's; the old code took its first value).
TEST_F(SecurityTest, EachCallIsAuthorisedByItsOwnTokenOnASharedConnection) {
  auto shared = pb::FederationService::NewStub(Channel(fed_->address(), &creds_->tls(), ""));
  auto call = [&](const std::string& token) {
    grpc::ClientContext c;
    c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    c.set_credentials(grpc::AccessTokenCredentials(token));
    pb::CheckpointResponse r;
    return shared->Checkpoint(&c, {}, &r);
  };
  const std::string before = CheckpointBytes();
  EXPECT_TRUE(call(creds_->driver_token()).ok());
  const grpc::Status learner = call(LearnerToken(*creds_, 1));
  EXPECT_EQ(learner.error_code(), grpc::StatusCode::PERMISSION_DENIED) << learner.error_message();
  EXPECT_THAT(learner.error_message(), HasSubstr("caller learner-1"));
  EXPECT_TRUE(call(creds_->driver_token()).ok());
  // And the other order on a fresh connection: a learner first does not make the driver a learner.
  auto fresh = pb::FederationService::NewStub(Channel(fed_->address(), &creds_->tls(), ""));
  grpc::ClientContext c1, c2;
  for (grpc::ClientContext* c : {&c1, &c2}) {
    c->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  }
  c1.set_credentials(grpc::AccessTokenCredentials(LearnerToken(*creds_, 2)));
  c2.set_credentials(grpc::AccessTokenCredentials(creds_->driver_token()));
  pb::CheckpointResponse r1, r2;
  EXPECT_EQ(fresh->Checkpoint(&c1, {}, &r1).error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_TRUE(fresh->Checkpoint(&c2, {}, &r2).ok());
  EXPECT_EQ(CheckpointBytes(), before);  // nothing changed
}

// Issue 24 item 2: GetSteps hands the steps over once, so a learner that could read them would
// take them from the driver; it is the driver's only.
TEST_F(SecurityTest, GetStepsIsTheDriversOnly) {
  absl::StatusOr<std::unique_ptr<services::ServiceProcess>> env = StartEnv();
  ASSERT_TRUE(env.ok()) << env.status();
  auto learner1 = pb::EnvService::NewStub(
      Channel((*env)->address(), &creds_->tls(), LearnerToken(*creds_, 1)));
  pb::GetStepsResponse steps;
  const grpc::Status s =
      Call([&](grpc::ClientContext* c) { return learner1->GetSteps(c, {}, &steps); });
  EXPECT_EQ(s.error_code(), grpc::StatusCode::PERMISSION_DENIED) << s.error_message();
  EXPECT_THAT(s.error_message(), HasSubstr("GetSteps: needs the driver's credential"));
  auto driver = pb::EnvService::NewStub(
      Channel((*env)->address(), &creds_->tls(), creds_->driver_token()));
  // The driver passes the permission check (no episode yet: FAILED_PRECONDITION, not DENIED).
  EXPECT_EQ(Call([&](grpc::ClientContext* c) { return driver->GetSteps(c, {}, &steps); })
                .error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);
}

TEST(SecurityStartTest, WithoutTlsOrInsecureAServiceRefusesToStart) {
  const std::string dir = TempDir("failclosed");
  std::string out, err;
  EXPECT_EQ(RunToEnd({Bin("scfl-federation")}, dir, &out, &err), 2);
  EXPECT_THAT(err, HasSubstr("--tls-cert is required"));
  EXPECT_THAT(err, HasSubstr("--insecure"));
  // A token table with a short token is refused naming its line (and never printing it).
  absl::StatusOr<std::unique_ptr<services::DevCredentials>> c = services::DevCredentials::Create(1);
  ASSERT_TRUE(c.ok());
  WritePrivateFile(dir + "/tokens", "driver shorttoken\n");
  EXPECT_EQ(RunToEnd({Bin("scfl-env"), "--tls-cert", (*c)->tls().cert, "--tls-key",
                      (*c)->tls().key, "--tls-ca", (*c)->tls().ca, "--tokens", dir + "/tokens"},
                     dir, &out, &err),
            2);
  EXPECT_THAT(err, HasSubstr("tokens line 1"));
  EXPECT_THAT(err, ::testing::Not(HasSubstr("shorttoken")));
}

TEST(SecurityStartTest, WithoutListenServicesServeOnLoopbackOnly) {
  absl::StatusOr<std::unique_ptr<services::DevCredentials>> c = services::DevCredentials::Create(1);
  ASSERT_TRUE(c.ok());
  std::vector<std::string> args = TlsArgs(**c);
  args.insert(args.end(), {"--metrics-port", "0"});
  absl::StatusOr<std::unique_ptr<services::ServiceProcess>> env =
      services::ServiceProcess::Start("env", Bin("scfl-env"), args);
  ASSERT_TRUE(env.ok()) << env.status();
  EXPECT_THAT((*env)->address(), ::testing::StartsWith("127.0.0.1:"));
  const int port = PortOf((*env)->address());
  EXPECT_TRUE(TcpConnects("127.0.0.1", port));
  EXPECT_TRUE(TcpConnects("127.0.0.1", (*env)->metrics_port()));
  const std::optional<std::string> other = NonLoopbackAddress();
  if (!other) GTEST_SKIP() << "no non-loopback IPv4 address on this machine";
  EXPECT_FALSE(TcpConnects(*other, port)) << *other;
  EXPECT_FALSE(TcpConnects(*other, (*env)->metrics_port())) << *other;
}

}  // namespace
}  // namespace scfl
