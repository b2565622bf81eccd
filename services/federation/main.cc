// scfl-federation: the FederationService over gRPC (services/federation/federation_service.h).
//
//   scfl-federation [--listen HOST:PORT] [--metrics-port P] [--config FILE]
//
// --listen defaults to 127.0.0.1:0 (port 0: a free port); --metrics-port -1 (the default) serves no
// metrics, 0 a free port. --config configures the GBS from that YAML file before serving (a bad one
// exits 2 naming the key). Prints "scfl-federation listening on HOST:PORT metrics on PORT" once
// serving; SIGTERM / SIGINT shut it down gracefully (exit 0).
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>

#include "CLI/CLI.hpp"
#include "core/common/version.h"
#include "services/common/metrics.h"
#include "services/common/server.h"
#include "services/federation/federation_service.h"

int main(int argc, char** argv) {
  using namespace scfl::services;
  CLI::App app{"scfl-federation: the SCFL federation service, the GBS (gRPC)"};
  app.set_version_flag("--version", scfl::VersionLine("scfl-federation"));
  ServeOptions options;
  options.name = "scfl-federation";
  options.listen = "127.0.0.1:0";
  std::string config_path;
  app.add_option("--listen", options.listen, "HOST:PORT to serve on (port 0: a free port)");
  app.add_option("--metrics-port", options.metrics_port,
                 "Prometheus /metrics port (-1: none, 0: a free port)");
  app.add_option("--config", config_path, "Run config YAML to configure the GBS with at start");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << "scfl-federation: " << e.what() << "\n";
    return 2;
  }

  Metrics metrics;
  FederationService service(&metrics);
  if (!config_path.empty()) {
    std::ifstream in(config_path);
    if (!in) {
      std::cerr << "scfl-federation: cannot read config file \"" << config_path << "\"\n";
      return 2;
    }
    scfl::v1::ConfigureFederationRequest request;
    request.mutable_config()->set_yaml(
        std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()));
    scfl::v1::ConfigureFederationResponse response;
    if (absl::Status s = service.Configure(request, &response); !s.ok()) {
      std::cerr << "scfl-federation: " << s.message() << " (in " << config_path << ")\n";
      return 2;
    }
  }
  FederationGrpcService grpc_service(&service, &metrics);
  return ServeUntilSignal(options, {&grpc_service}, &metrics);
}
