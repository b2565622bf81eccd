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

#include <memory>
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

}  // namespace
}  // namespace scfl
