// scfl-env: the EnvService over gRPC (services/env/env_service.h).
//
//   scfl-env [--listen HOST:PORT] [--metrics-port P] [--config FILE] [--step-timeout SECONDS]
//
// The common options and behaviour: services/common/service_main.h. --config configures the env
// from that YAML run config before serving; --step-timeout is how long a Step waits for the other
// UAVs' actions (default: twice the configured run's federation.learner_deadline_s, 60 s).
#include "core/common/cpu_check.h"  // refuses a CPU without the build's instruction set
#include "absl/time/time.h"
#include "services/common/service_main.h"
#include "services/env/env_service.h"

int main(int argc, char** argv) {
  using namespace scfl::services;
  double step_timeout_s = 0;  // 0: from the configured run (EnvService)
  return ServiceMain(
      argc, argv,
      {.name = "scfl-env",
       .description = "scfl-env: the SCFL environment service (gRPC)",
       .config_help = "Run config YAML to configure the env with at start",
       .add_options =
           [&](CLI::App& app) {
             app.add_option("--step-timeout", step_timeout_s,
                            "Seconds a Step waits for the other UAVs' actions (default: twice "
                            "the run's federation.learner_deadline_s)")
                 ->check(CLI::PositiveNumber);
           },
       .start = [&](Metrics* metrics,
                    const std::optional<std::string>& yaml,
                    const ChannelConfig&) -> absl::StatusOr<Served> {
         auto service = std::make_shared<EnvService>(metrics, absl::Seconds(step_timeout_s));
         if (yaml.has_value()) {
           scfl::v1::ConfigureEnvRequest request;
           request.mutable_config()->set_yaml(*yaml);
           scfl::v1::ConfigureEnvResponse response;
           if (absl::Status s = service->Configure(request, &response); !s.ok()) return s;
         }
         auto adapter = std::make_shared<EnvGrpcService>(service.get(), metrics);
         return Served{.keep = {service, adapter}, .services = {adapter.get()}};
       }});
}
