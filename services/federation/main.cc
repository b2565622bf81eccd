// scfl-federation: the FederationService over gRPC (services/federation/federation_service.h).
//
//   scfl-federation [--listen HOST:PORT] [--metrics-port P] [--config FILE]
//
// The common options and behaviour: services/common/service_main.h. --config configures the GBS
// (or the baseline's planner) from that YAML run config before serving.
#include "core/common/cpu_check.h"  // refuses a CPU without the build's instruction set
#include "services/common/service_main.h"
#include "services/federation/federation_service.h"

int main(int argc, char** argv) {
  using namespace scfl::services;
  return ServiceMain(
      argc, argv,
      {.name = "scfl-federation",
       .description = "scfl-federation: the SCFL federation service, the GBS (gRPC)",
       .config_help = "Run config YAML to configure the GBS with at start",
       .add_options = {},
       .start = [](Metrics* metrics,
                   const std::optional<std::string>& yaml,
                    const ChannelConfig&) -> absl::StatusOr<Served> {
         auto service = std::make_shared<FederationService>(metrics);
         if (yaml.has_value()) {
           scfl::v1::ConfigureFederationRequest request;
           request.mutable_config()->set_yaml(*yaml);
           scfl::v1::ConfigureFederationResponse response;
           if (absl::Status s = service->Configure(request, &response); !s.ok()) return s;
         }
         auto adapter = std::make_shared<FederationGrpcService>(service.get(), metrics);
         return Served{.keep = {service, adapter}, .services = {adapter.get()}};
       }});
}
