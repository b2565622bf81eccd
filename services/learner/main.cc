// scfl-learner: the LearnerService over gRPC (services/learner/learner_service.h), one UAV agent.
//
//   scfl-learner [--listen HOST:PORT] [--metrics-port P] [--env-address ADDR]
//                [--config FILE [--uav-id I]]
//
// --listen defaults to 127.0.0.1:0 (port 0: a free port); --metrics-port -1 (the default) serves no
// metrics, 0 a free port. --config configures the agent before serving as UAV --uav-id (default 0)
// of that YAML run config, with the run's initial global actor (what FederationService.Join returns
// before any round); a bad config, a method without learners or a bad id exits 2 with the reason
// (the key named). Without --config, the run driver configures it (Configure). Prints
// "scfl-learner listening on HOST:PORT metrics on PORT" once serving; SIGTERM / SIGINT shut it
// down gracefully (exit 0).
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>

#include "CLI/CLI.hpp"
#include "core/experiment/config.h"
#include "services/common/convert.h"
#include "core/common/version.h"
#include "services/common/metrics.h"
#include "services/common/server.h"
#include "services/learner/learner_service.h"

int main(int argc, char** argv) {
  using namespace scfl::services;
  CLI::App app{"scfl-learner: one SCFL UAV agent, the learner service (gRPC)"};
  app.set_version_flag("--version", scfl::VersionLine("scfl-learner"));
  ServeOptions options;
  options.name = "scfl-learner";
  options.listen = "127.0.0.1:0";
  std::string config_path;
  int uav_id = 0;
  app.add_option("--listen", options.listen, "HOST:PORT to serve on (port 0: a free port)");
  app.add_option("--metrics-port", options.metrics_port,
                 "Prometheus /metrics port (-1: none, 0: a free port)");
  app.add_option("--config", config_path,
                 "Run config YAML to configure the agent with at start (initial global actor)");
  app.add_option("--uav-id", uav_id, "The UAV this agent is, with --config");
  std::string env_address;
  app.add_option("--env-address", env_address,
                 "host:port of the run's scfl-env as this host reaches it (RunSteps); default: "
                 "the address the driver configures");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << "scfl-learner: " << e.what() << "\n";
    return 2;
  }

  Metrics metrics;
  LearnerService service(&metrics, {}, env_address);
  if (!config_path.empty()) {
    std::ifstream in(config_path);
    if (!in) {
      std::cerr << "scfl-learner: cannot read config file \"" << config_path << "\"\n";
      return 2;
    }
    const std::string yaml((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    absl::StatusOr<scfl::experiment::RunConfig> config = scfl::experiment::ParseRunConfig(yaml);
    absl::StatusOr<scfl::nn::Vector> actor =
        config.ok() ? InitialGlobalActor(*config) : absl::StatusOr<scfl::nn::Vector>(config.status());
    absl::Status s = actor.status();
    if (s.ok()) {
      scfl::v1::ConfigureLearnerRequest request;
      request.mutable_config()->set_yaml(yaml);
      request.set_uav_id(uav_id);
      ToProto(*actor, request.mutable_actor_params());
      scfl::v1::ConfigureLearnerResponse response;
      s = service.Configure(request, &response);
    }
    if (!s.ok()) {
      std::cerr << "scfl-learner: " << s.message() << " (in " << config_path << ")\n";
      return 2;
    }
  }
  LearnerGrpcService grpc_service(&service, &metrics);
  return ServeUntilSignal(options, {&grpc_service}, &metrics);
}
