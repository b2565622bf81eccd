// scfl-learner: the LearnerService over gRPC (services/learner/learner_service.h), one UAV agent.
//
//   scfl-learner [--listen HOST:PORT] [--metrics-port P] [--env-address ADDR]
//                [--config FILE [--uav-id I]]
//
// The common options and behaviour: services/common/service_main.h. --config configures the agent
// before serving as UAV --uav-id (default 0) of that YAML run config, with the run's initial
// global actor (what FederationService.Join returns before any round); a method without learners
// or a bad id is a refused config. Without --config, the run's driver configures it (Configure).
// --env-address is the run's scfl-env as this host reaches it (RunSteps); default: the address
// the driver configures.
#include "core/common/cpu_check.h"  // refuses a CPU without the build's instruction set
#include "core/experiment/config.h"
#include "services/common/convert.h"
#include "services/common/service_main.h"
#include "services/learner/learner_service.h"

int main(int argc, char** argv) {
  using namespace scfl::services;
  int uav_id = 0;
  std::string env_address;
  return ServiceMain(
      argc, argv,
      {.name = "scfl-learner",
       .description = "scfl-learner: one SCFL UAV agent, the learner service (gRPC)",
       .config_help = "Run config YAML to configure the agent with at start (initial global actor)",
       .add_options =
           [&](CLI::App& app) {
             app.add_option("--uav-id", uav_id, "The UAV this agent is, with --config");
             app.add_option("--env-address", env_address,
                            "host:port of the run's scfl-env as this host reaches it (RunSteps); "
                            "default: the address the driver configures");
           },
       .makes_calls = true,
       .start = [&](Metrics* metrics, const std::optional<std::string>& yaml,
                    const ChannelConfig& outgoing) -> absl::StatusOr<Served> {
         // RunSteps reaches the env with this learner's certificate and token.
         LearnerService::EnvConnector connect =
             [outgoing](const std::string& address) -> absl::StatusOr<std::unique_ptr<EnvApi>> {
           if (absl::Status s = ValidateAddress(address, ""); !s.ok()) return s;
           return std::make_unique<EnvClient>(MakeChannel(address, outgoing), "env at " + address);
         };
         auto service = std::make_shared<LearnerService>(metrics, std::move(connect), env_address);
         if (yaml.has_value()) {
           absl::StatusOr<scfl::experiment::RunConfig> config =
               scfl::experiment::ParseRunConfig(*yaml);
           if (!config.ok()) return config.status();
           absl::StatusOr<scfl::nn::Vector> actor = InitialGlobalActor(*config);
           if (!actor.ok()) return actor.status();
           scfl::v1::ConfigureLearnerRequest request;
           request.mutable_config()->set_yaml(*yaml);
           request.set_uav_id(uav_id);
           ToProto(*actor, request.mutable_actor_params());
           scfl::v1::ConfigureLearnerResponse response;
           if (absl::Status s = service->Configure(request, &response); !s.ok()) return s;
         }
         auto adapter = std::make_shared<LearnerGrpcService>(service.get(), metrics);
         return Served{.keep = {service, adapter}, .services = {adapter.get()}};
       }});
}
