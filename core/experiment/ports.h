// The ports of the training loop (core/experiment/loop.h): what Algorithm 1 needs of the env, of
// the N per-UAV agents, of the GBS and of a central planner, in domain types. Each port is bound
// twice (ARCHITECTURE principle 3):
//   embedded  core/experiment/embedded.h: the core objects themselves (SwarmEnv, UavAgent,
//             GbsServer, the planners), no proto, no serialisation;
//   gRPC      services/platform/remote_ports.h: the clients of the three services (the distributed
//             and remote modes).
// Every method returns OK or the error of the component (with the peer named over gRPC); on error
// the loop stops. The agents are one port for all N so that a binding may call them concurrently
// (each agent only touches its own state; results never depend on the order); an agent that fails
// on its own drops out instead (AgentsPort, core/experiment/roster.h: quorum and rejoin).
#ifndef SCFL_CORE_EXPERIMENT_PORTS_H_
#define SCFL_CORE_EXPERIMENT_PORTS_H_

#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/align/ewc.h"
#include "core/align/gdpo.h"
#include "core/baselines/planners.h"
#include "core/env/swarm_env.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/roster.h"
#include "core/experiment/uav_learner.h"
#include "core/nn/types.h"
#include "core/rl/schedules.h"

namespace scfl::experiment {

// One env copy as the loop sees it: after Reset or Step, `view(c)` holds copy c's swarm.
struct EnvView {
  env::StepResult last;        // after Reset: observations and state (rewards empty, kpis zero)
  Eigen::MatrixXd uav_positions;    // 3 x N
  Eigen::MatrixXd user_positions;   // 2 x M, valid after Reset
};

// The env: E = copies() env copies in lockstep (core/experiment/rollout_envs.h: RolloutCopies,
// training.rollout_envs for the G-MAPPO methods, 1 for the planners).
class EnvPort {
 public:
  virtual ~EnvPort() = default;
  // Starts the group of chain episodes episode .. episode + E - 1, copy c on episode + c
  // (StartEpisode: its users from EpisodeSeed, the static_kmeans placement); `episode` is a
  // multiple of E.
  virtual absl::Status Reset(int episode) = 0;
  // Takes step t of the episodes with one action per UAV and copy (copy c's N actions, in UAV
  // order, at [c N, (c + 1) N)).
  virtual absl::Status Step(int t, const std::vector<int>& actions) = 0;
  virtual int copies() const = 0;
  // Copy c's swarm, c in [0, copies()).
  virtual const EnvView& view(int copy) const = 0;
};

// What an agent (re)joining the run starts from (ServerPort::Join, AgentsPort::Rejoin): the current
// global actor and, with observation normalisation, the merged observation statistics the others
// normalise with (0 features when off), so that it acts as they do from its first step.
struct JoinState {
  nn::Vector actor;
  align::RewardStats observations{0};
};

// The N G-MAPPO agents (UavAgent each; agent i is UAV i). Every call goes to the agents `ids`
// (ascending: the loop's present agents, core/experiment/roster.h) and returns their values in
// that order, as PerAgent (ids, values). An agent whose call fails in a way that is its own (the
// gRPC binding: its learner died, stopped answering or missed federation.learner_deadline_s) is
// left out of the values and added to *dropped with the error: it drops out, the loop goes on with
// the others while the quorum holds. The embedded binding never drops an agent (its agents are
// objects of this process: an error of theirs is returned, and stops the run). A returned error is
// the call's, not one agent's.
class AgentsPort {
 public:
  virtual ~AgentsPort() = default;
  // l. 3-7 for up to `max_steps` steps from step t: every agent of `ids` samples a_i(t) on its
  // o_i(t) in every env copy (one batched forward for the E copies), the env steps once all their
  // actions are in (the UAVs of the agents not in `ids`, or dropped during the rollout, take the
  // hover action env::kHoverAction in every copy), every agent stores its E transitions with
  // r_i(t) (copy order); stops early at the episode end. `on_step` is called after each step, in
  // order, with env.view(c) holding copy c's result; afterwards env.view(c) is the last step's.
  // The embedded binding steps `env` itself; the gRPC binding's learners step the env service
  // directly (one hop per step for all E copies, in parallel) and its env port then reads the
  // steps back (EnvService.GetSteps). An agent that dropped during the rollout is in *dropped
  // (the steps are taken without it).
  virtual absl::Status Rollout(EnvPort& env, int t, int max_steps, const std::vector<int>& ids,
                               const std::function<absl::Status()>& on_step,
                               Dropouts* dropped) = 0;
  // The agents' interval statistics (GDPO's, eq. 17, and the observations' moments).
  virtual absl::StatusOr<PerAgent<IntervalStats>> RewardStats(const std::vector<int>& ids,
                                                              Dropouts* dropped) = 0;
  // Every agent's interval rewards z-scored with the global statistics, E T x K each (step t of
  // copy c in row t E + c); with
  // observation normalisation every agent also takes the merged observation statistics for its
  // next interval.
  virtual absl::StatusOr<PerAgent<nn::Matrix>> Normalise(const std::vector<int>& ids,
                                                         const IntervalStats& global,
                                                         Dropouts* dropped) = 0;
  // Hands agent advantages.ids[j] its advantages (E T x K) and the round hyperparameters; returns
  // num_batches (the same for every agent that answered).
  virtual absl::StatusOr<int> SetAdvantages(const PerAgent<nn::Matrix>& advantages,
                                            const rl::RoundSchedule& schedule, int minibatch,
                                            Dropouts* dropped) = 0;
  // One round's gradients g_i for (epoch, batch) and the agents' diagnostics, one per agent that
  // answered, in id order (ClientUpdate and LocalDiagnostics carry the id); with `actor`, every
  // agent first takes it (the previous round's broadcast).
  virtual absl::Status ComputeUpdates(const std::vector<int>& ids, int epoch, int batch,
                                      const nn::Vector* actor,
                                      std::vector<align::ClientUpdate>* uploads,
                                      std::vector<LocalDiagnostics>* diagnostics,
                                      Dropouts* dropped) = 0;
  // The agents' EWC Fisher contributions; with `actor`, taken first (as above).
  virtual absl::StatusOr<PerAgent<align::DiagonalFisher>> Fishers(const std::vector<int>& ids,
                                                                  const nn::Vector* actor,
                                                                  Dropouts* dropped) = 0;
  // Ends the interval; with `actor`, every agent first takes it (the last round's broadcast).
  virtual absl::Status EndInterval(const std::vector<int>& ids, const nn::Vector* actor,
                                   Dropouts* dropped) = 0;

  // Rejoin, at the start of an interval. Whether the absent agent `id` may be back (the gRPC
  // binding: its learner's channel is connected again); cheap, never blocks.
  virtual bool MayRejoin(int id) = 0;
  // Takes the absent agent `id` back as a fresh agent (empty interval, fresh random streams, zero
  // counters) holding `actor`, the current global actor. An error leaves it absent (it is tried
  // again at the next interval); nothing else changes.
  virtual absl::Status Rejoin(int id, const JoinState& join) = 0;
};

// The GBS of the G-MAPPO methods (GbsServer). The client lists are the agents that answered
// (ids ascending); an absent agent contributes nothing.
class ServerPort {
 public:
  virtual ~ServerPort() = default;
  // Merges the interval statistics (GbsServer::MergeStats, and MergeObservationStats with
  // observation normalisation) and returns the global ones.
  virtual absl::StatusOr<IntervalStats> MergeStats(const PerAgent<IntervalStats>& clients) = 0;
  // The advantages of rewards.ids, in that order (AdvantageSummary::advantages).
  virtual absl::StatusOr<AdvantageSummary> ComputeAdvantages(const nn::Matrix& states,
                                                             const PerAgent<nn::Matrix>& rewards,
                                                             bool done) = 0;
  virtual absl::StatusOr<RoundResult> ApplyRound(
      const std::vector<align::ClientUpdate>& uploads,
      const std::vector<LocalDiagnostics>& diagnostics) = 0;
  virtual absl::StatusOr<TaskEndSummary> EndTask(
      const std::string& task, const PerAgent<align::DiagonalFisher>& fishers) = 0;
  // GbsServer::Save().
  virtual absl::StatusOr<std::string> Checkpoint() = 0;
  // Rejoin: the current global actor, for agent `id` coming back (FederationService.Join).
  virtual absl::StatusOr<JoinState> Join(int id) = 0;
};

// The central planner of the baselines is baselines::CentralPlanner (core/baselines/planners.h).
using PlannerPort = baselines::CentralPlanner;

// What the loop runs on: the env, and either the agents and the server (G-MAPPO methods) or a
// planner (Fed-MADDPG, K-means), as the method's registry entry says (MakePorts / the services).
struct LoopPorts {
  EnvPort* env = nullptr;
  AgentsPort* agents = nullptr;
  ServerPort* server = nullptr;
  PlannerPort* planner = nullptr;
};

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_PORTS_H_
