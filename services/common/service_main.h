// The one main of the three service binaries (scfl-env, scfl-learner, scfl-federation):
//   NAME (--tls-cert F --tls-key F --tls-ca F --tokens F | --insecure) [--listen HOST:PORT]
//        [--metrics-port P] [--metrics-host H] [--config FILE] [--max-message-bytes B]
//        [--stream-idle-timeout S] [--max-streams N] [--max-open-streams N]
//        [--max-buffered-bytes B] [--max-connections N] [--reflection] [--version]
//        [the binary's own]
// Security fails closed (services/common/security.h): a service starts only with the TLS files
// and a token table, or with an explicit --insecure (plaintext, no authentication; a warning on
// stderr). --listen defaults to 127.0.0.1:0 (loopback; port 0: a free port); --metrics-port -1
// (the default) serves no metrics, 0 a free port, on --metrics-host (default 127.0.0.1).
// --max-message-bytes defaults to MaxMessageBytes of --config's run when given, else
// kDefaultMaxMessageBytes (channel_options.h; the stream and memory bounds are explained there).
// --config configures the service from that YAML run
// config before serving. A usage error, a missing or unreadable TLS / token file, an unreadable
// config file or a refused config prints one line "NAME: problem" and exits 2. Once serving it prints "NAME listening on HOST:PORT metrics on
// PORT"; SIGTERM / SIGINT shut it down gracefully (exit 0). See ServeUntilSignal.
#ifndef SCFL_SERVICES_COMMON_SERVICE_MAIN_H_
#define SCFL_SERVICES_COMMON_SERVICE_MAIN_H_

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"
#include "services/common/clients.h"
#include "services/common/metrics.h"
#include "services/common/security.h"

namespace scfl::services {

// What a binary serves: the objects to keep alive while serving, and its gRPC services.
struct Served {
  std::vector<std::shared_ptr<void>> keep;
  std::vector<grpc::Service*> services;
};

struct ServiceMainSpec {
  std::string name;         // "scfl-env"
  std::string description;  // the help text's first line
  std::string config_help;  // what --config does for this service
  // Adds the binary's own options (may be empty).
  std::function<void(CLI::App& app)> add_options;
  // The service calls other services (the learner steps the env): adds --token-file, the bearer
  // token of its outgoing calls (its TLS files are its server's).
  bool makes_calls = false;
  // Builds the service once the options are parsed, configured from `config_yaml` (the text of
  // --config's file) when given; `outgoing` is how its own calls reach other services. An error is
  // a refused config: exit 2 with its message.
  std::function<absl::StatusOr<Served>(Metrics* metrics,
                                       const std::optional<std::string>& config_yaml,
                                       const ChannelConfig& outgoing)>
      start;
};

// Adds --tls-cert, --tls-key, --tls-ca and --insecure (the service binaries, `scfl run` and
// `scfl health` share them).
void AddSecurityOptions(CLI::App& app, TlsFiles* tls, bool* insecure);

// Returns the process exit code.
int ServiceMain(int argc, char** argv, const ServiceMainSpec& spec);

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_SERVICE_MAIN_H_
