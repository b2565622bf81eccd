#include "cli/health.h"

#include <chrono>
#include <ostream>

#include "services/common/server.h"

namespace scfl::cli {

int RunHealth(const HealthOptions& options, std::ostream& out, std::ostream& err) {
  const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(options.timeout_s * 1000));
  std::shared_ptr<grpc::ChannelCredentials> credentials;
  if (!options.tls.empty()) {
    absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> c =
        services::MakeChannelCredentials(services::MutualTlsClient(options.tls));
    if (!c.ok()) {
      err << "scfl health: " << c.status().message() << "\n";
      return 2;
    }
    credentials = *c;
  }
  absl::StatusOr<std::string> status =
      services::CheckHealth(options.address, options.service, timeout, credentials);
  if (!status.ok()) {
    err << "scfl health: " << absl::StatusCodeToString(status.status().code()) << ": "
        << status.status().message() << "\n";
    return 1;
  }
  if (*status != "SERVING") {
    err << "scfl health: " << (options.service.empty() ? "" : options.service + " at ")
        << options.address << ": " << *status << "\n";
    return 1;
  }
  out << *status << "\n";
  return 0;
}

}  // namespace scfl::cli
