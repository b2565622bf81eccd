// Channel bounds of the service binaries (issue 11, services/common/channel_options.h): the
// message-size bound derived from the config, a stopped peer detected by keepalive, an idle stream
// cancelled without blocking the other callers.
#include <signal.h>

#include <fstream>
#include <memory>
#include <string>
#include <thread>

#include "core/experiment/config.h"
#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "scfl/v1/federation.grpc.pb.h"
#include "services/common/channel_options.h"
#include "services/common/clients.h"
#include "services/platform/launcher.h"
#include "tests/integration/process_util.h"

namespace scfl {
namespace {

using namespace testing_util;
namespace pb = ::scfl::v1;

std::unique_ptr<services::ServiceProcess> StartFederation(std::vector<std::string> extra) {
  std::vector<std::string> args = {"--insecure", "--config", Source("configs/smoke.yaml")};
  args.insert(args.end(), extra.begin(), extra.end());
  absl::StatusOr<std::unique_ptr<services::ServiceProcess>> p =
      services::ServiceProcess::Start("federation", Bin("scfl-federation"), args);
  EXPECT_TRUE(p.ok()) << p.status();
  return p.ok() ? *std::move(p) : nullptr;
}

// A stub whose channel has no size limit of its own (to reach the server's).
std::unique_ptr<pb::FederationService::Stub> UnboundedStub(const std::string& address) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(-1);
  args.SetMaxSendMessageSize(-1);
  return pb::FederationService::NewStub(
      grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args));
}

template <typename Fn>
grpc::Status Call(Fn fn, std::chrono::seconds deadline = std::chrono::seconds(30)) {
  grpc::ClientContext c;
  c.set_deadline(std::chrono::system_clock::now() + deadline);
  return fn(&c);
}

TEST(BoundsTest, AMessageAboveTheConfigsBoundIsRefusedAndTheLargestLegalOnePasses) {
  absl::StatusOr<experiment::RunConfig> config =
      experiment::ParseRunConfig(ReadFile(Source("configs/smoke.yaml")));
  ASSERT_TRUE(config.ok());
  absl::StatusOr<int64_t> bound = services::MaxMessageBytes(*config);
  ASSERT_TRUE(bound.ok()) << bound.status();
  auto fed = StartFederation({});
  ASSERT_TRUE(fed);
  auto stub = UnboundedStub(fed->address());
  // The checkpoint (the largest message of the run) fits, and Restore of it is accepted.
  pb::CheckpointResponse ckpt;
  ASSERT_TRUE(Call([&](grpc::ClientContext* c) { return stub->Checkpoint(c, {}, &ckpt); }).ok());
  EXPECT_LT(static_cast<int64_t>(ckpt.state().size()), *bound);
  pb::RestoreRequest restore;
  restore.set_state(ckpt.state());
  pb::RestoreResponse restored;
  EXPECT_TRUE(Call([&](grpc::ClientContext* c) { return stub->Restore(c, restore, &restored); }).ok());
  // One byte-string larger than the bound is refused before it is parsed; the service goes on.
  restore.set_state(std::string(static_cast<size_t>(*bound) + 1, 'x'));
  const grpc::Status big =
      Call([&](grpc::ClientContext* c) { return stub->Restore(c, restore, &restored); });
  EXPECT_EQ(big.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << big.error_message();
  pb::FederationStatus status;
  EXPECT_TRUE(Call([&](grpc::ClientContext* c) { return stub->GetStatus(c, {}, &status); }).ok());
  // --max-message-bytes overrides the derived bound.
  auto small = StartFederation({"--max-message-bytes", "4096"});
  ASSERT_TRUE(small);
  auto small_stub = UnboundedStub(small->address());
  restore.set_state(std::string(8192, 'x'));
  EXPECT_EQ(Call([&](grpc::ClientContext* c) { return small_stub->Restore(c, restore, &restored); })
                .error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED);
}

// The kernel's peak RSS of a process (VmHWM, kB), -1 if unknown.
long PeakRssKb(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmHWM:", 0) == 0) return std::stol(line.substr(6));
  }
  return -1;
}

// gRPC 1.51 checks the message bound only once a message has fully arrived, so without a memory
// quota a 200 MB request to a 4 MB bound is buffered whole (the server's RSS grows by 200 MB)
// before it is refused. With the quota (here 32 MiB) the transport cancels the stream once the
// quota is full: refused with RESOURCE_EXHAUSTED, the server's peak RSS far below the message.
TEST(BoundsTest, AnOversizedRequestIsCancelledBeforeItIsBufferedWhole) {
  auto fed = StartFederation({"--max-buffered-bytes", std::to_string(32 << 20)});
  ASSERT_TRUE(fed);
  const long before_kb = PeakRssKb(fed->pid());
  ASSERT_GT(before_kb, 0);
  auto stub = UnboundedStub(fed->address());
  pb::SubmitGradientsRequest round;
  round.set_round(0);
  pb::ClientGradient* g = round.add_clients();
  g->set_uav_id(0);
  g->set_num_samples(10);
  g->mutable_gradient()->Resize(25'000'000, 1e-3);  // 200 MB
  pb::SubmitGradientsResponse applied;
  const grpc::Status s =
      Call([&](grpc::ClientContext* c) { return stub->SubmitGradients(c, round, &applied); },
           std::chrono::seconds(120));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  const long peak_kb = PeakRssKb(fed->pid());
  EXPECT_LT(peak_kb - before_kb, 100 * 1024)
      << "the federation's RSS grew from " << before_kb << " kB to " << peak_kb << " kB";
  pb::FederationStatus status;
  EXPECT_TRUE(Call([&](grpc::ClientContext* c) { return stub->GetStatus(c, {}, &status); }).ok());
  EXPECT_EQ(status.rounds(), 0);
}

TEST(BoundsTest, AStoppedServerFailsTheCallWellBeforeItsDeadline) {
  auto fed = StartFederation({});
  ASSERT_TRUE(fed);
  std::shared_ptr<grpc::Channel> channel = services::MakeChannel(fed->address());  // keepalive on
  auto stub = pb::FederationService::NewStub(channel);
  pb::FederationStatus status;
  ASSERT_TRUE(Call([&](grpc::ClientContext* c) { return stub->GetStatus(c, {}, &status); }).ok());
  ASSERT_EQ(kill(fed->pid(), SIGSTOP), 0);
  // SIGSTOP is delivered asynchronously: a call made at once could still be answered (seen once
  // in a full ctest run under load: OK after 61 ms). Wait until the process is stopped.
  ASSERT_TRUE(testing_util::WaitFor(
      [&] {
        const std::string stat =
            testing_util::ReadFile("/proc/" + std::to_string(fed->pid()) + "/stat");
        const size_t paren = stat.rfind(')');
        return paren != std::string::npos && paren + 2 < stat.size() && stat[paren + 2] == 'T';
      },
      std::chrono::seconds(10)));
  // A 120 s deadline: only keepalive (a ping unanswered for kKeepaliveTimeout) ends the call
  // early, with UNAVAILABLE rather than DEADLINE_EXCEEDED.
  const grpc::Status s = Call([&](grpc::ClientContext* c) { return stub->GetStatus(c, {}, &status); },
                              std::chrono::seconds(120));
  kill(fed->pid(), SIGCONT);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
}

TEST(BoundsTest, AStreamThatNeverSendsIsCancelledAndDoesNotBlockOthers) {
  auto fed = StartFederation({"--stream-idle-timeout", "1", "--max-streams", "4"});
  ASSERT_TRUE(fed);
  auto stub = UnboundedStub(fed->address());
  // A client opens a stream and never writes (nor closes) it.
  grpc::ClientContext idle;
  idle.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  auto stream = stub->CentralAct(&idle);
  // Meanwhile other callers are served.
  pb::FederationStatus status;
  for (int i = 0; i < 5; ++i) {
    EXPECT_TRUE(Call([&](grpc::ClientContext* c) { return stub->GetStatus(c, {}, &status); }).ok());
  }
  // The server cancels it (not the client's 120 s deadline).
  pb::CentralActResponse response;
  EXPECT_FALSE(stream->Read(&response));
  const grpc::Status s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::CANCELLED) << s.error_message();
  EXPECT_TRUE(Call([&](grpc::ClientContext* c) { return stub->GetStatus(c, {}, &status); }).ok());
}

}  // namespace
}  // namespace scfl
