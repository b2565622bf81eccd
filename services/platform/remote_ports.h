// The gRPC binding of the loop's ports (core/experiment/ports.h): the clients of the three
// services (services/common/clients.h), for the distributed and remote modes of `scfl run`.
// Each port converts the domain values to the service's messages and back; the agents port fans
// out to the N learners concurrently (a small thread pool; the first error in UAV order is
// returned). Per step there is one hop: every learner submits its action to the env's Step
// barrier itself (RunSteps, for a whole interval), and the driver reads the interval's steps back
// from the env (GetSteps). The new global actor of a round travels with the next call to the learners
// (ComputeUpdate, GetFisher or EndInterval), so a round costs two hops: ComputeUpdate and
// SubmitGradients.
#ifndef SCFL_SERVICES_PLATFORM_REMOTE_PORTS_H_
#define SCFL_SERVICES_PLATFORM_REMOTE_PORTS_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/experiment/config.h"
#include "core/experiment/method.h"
#include "core/experiment/ports.h"
#include "services/common/api.h"
#include "core/common/fan_out.h"

namespace scfl::services {

// The services of one run over gRPC (or any implementation of their interfaces).
struct ServiceSet {
  EnvApi* env = nullptr;
  FederationApi* federation = nullptr;
  std::vector<LearnerApi*> learners;  // N for a G-MAPPO method (index = UAV id), else empty
  // The env's address as the learners reach it (ConfigureLearnerRequest.env_address): the
  // learners step the env themselves (LearnerService.RunSteps).
  std::string env_address;
};

class RemotePorts {
 public:
  // Configures every service with the run's resolved config (`yaml`, whose parse is `config`):
  // the env, the federation, and every learner with the federation's initial actor (Join). Errors:
  // the first failing call, with the service named; a service whose answer does not fit the run
  // (episodes, horizon, number of learners).
  static absl::StatusOr<std::unique_ptr<RemotePorts>> Configure(
      const experiment::RunConfig& config, const std::string& yaml, const ServiceSet& services);
  ~RemotePorts();

  const experiment::LoopPorts& ports() const { return ports_; }

 private:
  class Env;
  class Agents;
  class Server;
  class Planner;
  RemotePorts();

  std::unique_ptr<Env> env_;
  std::unique_ptr<Agents> agents_;
  std::unique_ptr<Server> server_;
  std::unique_ptr<Planner> planner_;
  experiment::LoopPorts ports_;
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_PLATFORM_REMOTE_PORTS_H_
