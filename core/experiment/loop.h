// The training loop: one method on one task chain (paper Algorithm 1; SPEC section 8), written
// once over the ports of core/experiment/ports.h. `scfl run` runs it in every mode: embedded (the
// ports bound to the core objects, core/experiment/embedded.h) and distributed / remote (bound to
// the gRPC clients of the services, services/platform/remote_ports.h).
//
// G-MAPPO methods (ports.agents and ports.server): every `interval` steps (and at an episode end)
// the agents report their interval reward statistics, the GBS merges them, the agents z-score
// their rewards with the global statistics (eq. 17), the GBS fits the critic and returns the
// vector advantages; then `epochs` passes, each over a fresh permutation of the interval cut into
// minibatches of `minibatch`: every (epoch, minibatch) is one federated round (upload g_i, Stage 2,
// Stage 3, update, broadcast; the broadcast travels with the next call to the agents). The clip
// range and the entropy weight follow ScheduleAt. At the last interval of every phase the GBS
// closes the task (anchor for Stage 3, Fisher for EWC) and is checkpointed. Episode ends are time
// limits: the critic bootstraps from the final state.
// Central planners (ports.planner: Fed-MADDPG, K-means): the planner picks the N actions at every
// step from the swarm and the previous step's rewards, and sees the last step's outcome.
//
// Quorum and rejoin (core/experiment/roster.h, docs/reliability.md): the loop calls the present
// agents only. An agent the port drops (its call failed) is absent for the rest of the interval:
// its UAV hovers, the merges are over the agents that answered; at every interval's start an
// absent agent the port says may be back rejoins with the current global actor
// (ServerPort::Join, AgentsPort::Rejoin). Below options.quorum present agents the loop stops with
// QuorumLost. With every agent present (always, embedded) the calls are exactly those of a loop
// without quorum.
//
// Determinism: the order of every component's calls and draws is fixed (each agent and the GBS
// own their random streams), so two runs with the same config give identical rows in every mode.
#ifndef SCFL_CORE_EXPERIMENT_LOOP_H_
#define SCFL_CORE_EXPERIMENT_LOOP_H_

#include <functional>
#include <string>

#include "absl/status/status.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/method.h"
#include "core/experiment/ports.h"
#include "core/experiment/results.h"
#include "core/experiment/run_options.h"

namespace scfl::experiment {

// Quorum and rejoin (core/experiment/roster.h): an agent dropped out or rejoined.
struct MembershipEvent {
  int episode = 0;        // the chain episode
  int id = 0;             // the agent (UAV)
  bool joined = false;    // rejoined (else dropped out)
  std::string call;       // the loop's call that lost it ("rollout", "learner update", ...)
  absl::Status why;       // the error that dropped it (OK for a rejoin)
  int present = 0;        // agents present afterwards
  int quorum = 0;         // federation.quorum
};

struct LoopHooks {
  // After every episode, with its row.
  std::function<absl::Status(const EpisodeRow&)> on_episode;
  // After every federated round, with the chain episode and its phase.
  std::function<absl::Status(int episode, const std::string& phase, const RoundSummary&)> on_round;
  // After every critic fit (G-MAPPO).
  std::function<void(const AdvantageSummary&)> on_advantages;
  // At every task end, with the GBS's summary (nullptr for a planner) and the checkpoint of the
  // learnt state (empty for a method that learns nothing).
  std::function<absl::Status(const std::string& task, const TaskEndSummary* summary,
                             const std::string& checkpoint)>
      on_task_end;
  // After every env step.
  std::function<void(int episode, int t)> on_step;
  // When an agent drops out or rejoins (G-MAPPO; quorum and rejoin).
  std::function<void(const MembershipEvent&)> on_membership;
};

// Where the loop starts: chain episode `first_episode` with `steps_done` env steps behind it (a
// resumed run, core/experiment/resume.h, whose ports hold the state saved after episode
// first_episode - 1). The default is the chain's start.
struct LoopStart {
  int first_episode = 0;
  int64_t steps_done = 0;
};

// Runs the chain of `options` for `method` on `ports` (the env, and the agents and server of a
// G-MAPPO method or the planner of a baseline), from `start` to its end. Errors: the first failing
// call, with what failed; QuorumLost (IsQuorumLost) when fewer than the quorum of agents are
// present; InvalidArgument for ports that do not fit the method or a start outside the chain.
absl::Status RunLoop(const RunOptions& options, const MethodSpec& method, const LoopPorts& ports,
                     const LoopHooks& hooks, const LoopStart& start = {});

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_LOOP_H_
