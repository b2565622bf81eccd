// Starts a service binary as a child process on a loopback port and reads the port it chose from
// its "NAME listening on HOST:PORT metrics on PORT" line (services/common/server.h). The child gets
// SIGTERM when the launching process dies (PR_SET_PDEATHSIG), and on Terminate() / destruction
// (then SIGKILL after a grace period). Its stderr is inherited; its further stdout is forwarded to
// our stderr.
#ifndef SCFL_SERVICES_PLATFORM_LAUNCHER_H_
#define SCFL_SERVICES_PLATFORM_LAUNCHER_H_

#include <sys/types.h>

#include <chrono>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"

namespace scfl::services {

class ServiceProcess {
 public:
  // Runs `binary args...` and waits up to `startup_timeout` for its listening line. Errors name
  // the binary and what went wrong (not found, exited early with its code, no line in time).
  static absl::StatusOr<std::unique_ptr<ServiceProcess>> Start(
      const std::string& name, const std::string& binary, const std::vector<std::string>& args,
      std::chrono::milliseconds startup_timeout = std::chrono::milliseconds(20'000));
  ~ServiceProcess();
  ServiceProcess(const ServiceProcess&) = delete;
  ServiceProcess& operator=(const ServiceProcess&) = delete;

  const std::string& name() const { return name_; }
  const std::string& address() const { return address_; }  // host:port
  int metrics_port() const { return metrics_port_; }       // -1 when it exposes none
  pid_t pid() const { return pid_; }

  // Returns "" while the process runs, else how it ended ("exited with code 1", "was killed by
  // signal 9 (Killed)").
  std::string ExitDescription();

  // SIGTERM, up to `grace` for it to exit, then SIGKILL. Idempotent.
  void Terminate(std::chrono::milliseconds grace = std::chrono::milliseconds(5'000));

 private:
  ServiceProcess() = default;

  std::string name_;
  std::string address_;
  int metrics_port_ = -1;
  pid_t pid_ = -1;
  int out_fd_ = -1;
  bool reaped_ = false;
  int wait_status_ = 0;
  std::thread drain_;
};

// The folder of the running executable (where scfl-env & co. are built).
std::string ExecutableDir();

}  // namespace scfl::services

#endif  // SCFL_SERVICES_PLATFORM_LAUNCHER_H_
