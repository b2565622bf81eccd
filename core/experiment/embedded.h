// The embedded binding of the loop's ports (core/experiment/ports.h): the core objects of one run
// in this process, called directly (no proto, no serialisation, no config re-parse) — the
// embedded default of `scfl run`, and what tests and tools use to train in-process.
//   env     env::SwarmEnv, started with StartEpisode (core/experiment/evaluation.h);
//   agents  N UavAgent (core/experiment/agent.h), called in UAV order;
//   server  GbsServer;
//   planner the method's central planner (MakePlanner, core/experiment/strategy.h).
#ifndef SCFL_CORE_EXPERIMENT_EMBEDDED_H_
#define SCFL_CORE_EXPERIMENT_EMBEDDED_H_

#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/baselines/planners.h"
#include "core/env/swarm_env.h"
#include "core/experiment/agent.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/loop.h"
#include "core/experiment/method.h"
#include "core/experiment/ports.h"
#include "core/experiment/results.h"
#include "core/experiment/run_options.h"

namespace scfl::experiment {

class EmbeddedRun {
 public:
  // The run's objects, built as every mode builds them (seeded by options.seed). Errors:
  // InvalidArgument for bad options.
  static absl::StatusOr<std::unique_ptr<EmbeddedRun>> Create(const RunOptions& options,
                                                            const MethodSpec& method);
  ~EmbeddedRun();

  // Runs the chain (RunLoop) once, from `start` (the chain's start by default).
  absl::Status Run(const LoopHooks& hooks, const LoopStart& start = {});

  // The state of every component between two episodes, for a resumed run
  // (core/experiment/resume.h): the GBS (GbsServer::Save) and every agent (UavAgent::SaveState)
  // of a G-MAPPO method, or the planner (CentralPlanner::SaveState). The env carries nothing
  // from one episode to the next (every Reset re-seeds it from EpisodeSeed). FailedPrecondition
  // mid-episode.
  absl::StatusOr<std::string> SaveState() const;
  // What SaveState(log, update) adds to the run folder's replay log.
  struct ReplayLogUpdate {
    bool start = false;  // start the log of generation (*log)->generation with `bytes`
    std::string bytes;   // else: append them (records) to the open one; none: nothing to do
  };
  // SaveState for a run folder that keeps Fed-MADDPG's replay transitions in a log
  // (core/experiment/resume.h): for Fed-MADDPG, the state without the transitions
  // (FedMaddpgPlanner::SaveLoggedState) and in *update what to write to the log so that it holds
  // them; *log (nullopt: no log yet) is where the log stands, and is advanced. The log starts
  // afresh, at the next generation, with the buffer's transitions when there is none, when it
  // misses transitions that are no longer stored, or when it would reach twice the buffer's
  // capacity. Every other method: SaveState()'s bytes, *update empty, *log untouched.
  absl::StatusOr<std::string> SaveState(std::optional<ReplayLogPosition>* log,
                                        ReplayLogUpdate* update) const;
  // Restores a SaveState of a run with the same options and method, so that Run from the next
  // episode continues exactly as the saved run would have. InvalidArgument on malformed or
  // mismatching bytes (a component may then be left restored: discard the run).
  absl::Status RestoreState(std::string_view data);

  const LoopPorts& ports() const { return ports_; }
  const RunOptions& options() const { return options_; }
  const MethodSpec& method() const { return method_; }
  // The GBS of a G-MAPPO method, nullptr otherwise.
  const GbsServer* server() const;
  // The planner of a baseline, nullptr otherwise.
  const baselines::CentralPlanner* planner() const { return planner_.get(); }

 private:
  class Env;
  class Agents;
  class Server;
  EmbeddedRun(const RunOptions& options, const MethodSpec& method);

  RunOptions options_;
  MethodSpec method_;
  std::unique_ptr<Env> env_;
  std::unique_ptr<Agents> agents_;
  std::unique_ptr<Server> server_;
  std::unique_ptr<baselines::CentralPlanner> planner_;
  LoopPorts ports_;
};

// Trains `method` on options.chain embedded and returns one row per episode (hooks.on_episode,
// if set, is called too).
absl::StatusOr<std::vector<EpisodeRow>> RunEmbedded(const RunOptions& options,
                                                    const MethodSpec& method,
                                                    LoopHooks hooks = {});

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_EMBEDDED_H_
