// The gRPC binding of the loop's ports (core/experiment/ports.h): the clients of the three
// services (services/common/clients.h), for the distributed and remote modes of `scfl run`.
// Each port converts the domain values to the service's messages and back; the agents port fans
// out to the present learners concurrently (a small thread pool). A learner whose call fails (it
// died, stopped answering for the keepalive's ~10 s, or missed its deadline,
// federation.learner_deadline_s, the LearnerClient's) drops out (quorum and rejoin,
// core/experiment/roster.h): the env is told at once (EnvService.SetAbsent) so the others' steps
// go on with its UAV hovering; a learner whose channel is connected again rejoins with a
// Configure. Per step there is one hop: every learner submits its action to the env's Step
// barrier itself (RunSteps, for a whole interval), and the driver reads the interval's steps back
// from the env (GetSteps). The new global actor of a round travels with the next call to the learners
// (ComputeUpdate, GetFisher or EndInterval), so a round costs two hops: ComputeUpdate and
// SubmitGradients.
#ifndef SCFL_SERVICES_PLATFORM_REMOTE_PORTS_H_
#define SCFL_SERVICES_PLATFORM_REMOTE_PORTS_H_

#include <functional>
#include <memory>
#include <string>
#include <string_view>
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
  // Rejoin: whether learner i, absent, may be back (LearnerClient::Ready: its channel is
  // connected); never blocks. Empty: always tried (in-process services).
  std::function<bool(int)> learner_ready;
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

  // The resume state of the services between two episodes (core/experiment/resume.h, the format
  // of every mode): the federation's GBS (Checkpoint) and the agent state of every learner
  // present[i] (LearnerService.SaveState; "" for an absent one), or a baseline's planner with its
  // random stream (Checkpoint with resume). Errors: the first failing call.
  absl::StatusOr<std::string> SaveState(const std::vector<bool>& present) const;
  // Restores a resume state (of any mode) into the services as Configure left them: the
  // federation (Restore; the round ids continue from its counters), every learner with a state
  // (RestoreState), every other one afresh with the restored global actor, as a rejoin.
  // InvalidArgument for bytes of another run; the first failing call otherwise (the services may
  // then be partly restored: discard the run).
  absl::Status RestoreState(std::string_view data);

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
  FederationApi* federation_ = nullptr;
  int num_learners_ = 0;
  experiment::LoopPorts ports_;
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_PLATFORM_REMOTE_PORTS_H_
