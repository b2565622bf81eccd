// scfl-env: the EnvService over gRPC (services/env/env_service.h).
//
//   scfl-env [--listen HOST:PORT] [--metrics-port P] [--config FILE] [--step-timeout SECONDS]
//
// --listen defaults to 127.0.0.1:0 (port 0: a free port); --metrics-port -1 (the default) serves no
// metrics, 0 a free port. --config configures the env from that YAML file before serving (a bad one
// exits 2 naming the key). Prints "scfl-env listening on HOST:PORT metrics on PORT" once serving;
// SIGTERM / SIGINT shut it down gracefully (exit 0).
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>

#include "CLI/CLI.hpp"
#include "absl/time/time.h"
#include "core/common/version.h"
#include "services/common/metrics.h"
#include "services/common/server.h"
#include "services/env/env_service.h"

int main(int argc, char** argv) {
  using namespace scfl::services;
  CLI::App app{"scfl-env: the SCFL environment service (gRPC)"};
  app.set_version_flag("--version", scfl::VersionLine("scfl-env"));
  ServeOptions options;
  options.name = "scfl-env";
  options.listen = "127.0.0.1:0";
  std::string config_path;
  double step_timeout_s = 30.0;
  app.add_option("--listen", options.listen, "HOST:PORT to serve on (port 0: a free port)");
  app.add_option("--metrics-port", options.metrics_port,
                 "Prometheus /metrics port (-1: none, 0: a free port)");
  app.add_option("--config", config_path, "Run config YAML to configure the env with at start");
  app.add_option("--step-timeout", step_timeout_s,
                 "Seconds a Step waits for the other UAVs' actions")
      ->check(CLI::PositiveNumber);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << "scfl-env: " << e.what() << "\n";
    return 2;
  }

  Metrics metrics;
  EnvService service(&metrics, absl::Seconds(step_timeout_s));
  if (!config_path.empty()) {
    std::ifstream in(config_path);
    if (!in) {
      std::cerr << "scfl-env: cannot read config file \"" << config_path << "\"\n";
      return 2;
    }
    scfl::v1::ConfigureEnvRequest request;
    request.mutable_config()->set_yaml(
        std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()));
    scfl::v1::ConfigureEnvResponse response;
    if (absl::Status s = service.Configure(request, &response); !s.ok()) {
      std::cerr << "scfl-env: " << s.message() << " (in " << config_path << ")\n";
      return 2;
    }
  }
  EnvGrpcService grpc_service(&service, &metrics);
  return ServeUntilSignal(options, {&grpc_service}, &metrics);
}
