// Bootstrap shared by the service binaries and helpers shared by servers and clients.
#ifndef SCFL_SERVICES_COMMON_SERVER_H_
#define SCFL_SERVICES_COMMON_SERVER_H_

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "grpcpp/grpcpp.h"
#include "services/common/metrics.h"

namespace scfl::services {

// absl::Status <-> grpc::Status (same code, same message).
grpc::Status ToGrpc(const absl::Status& status);
absl::Status FromGrpc(const grpc::Status& status);

// Sets a deadline of `timeout` from now on a client call (every client call has one).
void SetDeadline(grpc::ClientContext* context, std::chrono::milliseconds timeout);

struct ServeOptions {
  std::string name;          // "scfl-env", ... (logs)
  std::string listen;        // host:port; port 0 picks a free one
  int metrics_port = -1;     // -1: no exposer; 0: a free port; else that port
};

// Serves `services` (plus gRPC health checking, status SERVING, and server reflection) and the
// metrics registry on metrics_port until SIGTERM or SIGINT, then shuts down gracefully (in-flight
// calls get up to 5 s). Prints one line "NAME listening on HOST:PORT metrics on PORT" to stdout
// (flushed) once serving, so a launcher can read the ports chosen. Returns the process exit code
// (0 after a clean shutdown, 1 if it could not listen, with the reason on stderr).
int ServeUntilSignal(const ServeOptions& options, const std::vector<grpc::Service*>& services,
                     Metrics* metrics);

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_SERVER_H_
