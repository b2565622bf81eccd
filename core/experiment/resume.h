// Resuming a run (`scfl run --resume DIR`): what a run folder records after an episode so that a
// run killed at any instant continues from its last complete episode and writes exactly the bytes
// an uninterrupted run writes.
//
// After every `checkpoint.every_episodes` episodes (and the chain's last) the run writes
// DIR/checkpoints/resume.state atomically (core/common/atomic_file.h), after fsync'ing its logs:
//   - the next chain episode and the env steps done (the loop's position, LoopStart);
//   - the lengths of episodes.csv, rounds.jsonl and evaluations.csv at that instant: a resumed
//     run cuts each log back to its length (whatever a killed run appended after the state was
//     written is redone, bit for bit);
//   - the resolved config (ToYaml), so a resume with another config is refused;
//   - the state of every component (EmbeddedRun::SaveState: GBS with actor, critic, both Adam
//     states, GDPO statistics, anchors, EWC tasks and counters; every agent's actor and random
//     streams; Fed-MADDPG's networks, replay buffer, statistics and stream; K-means' stream).
// The env needs nothing: each episode re-seeds it from EpisodeSeed(run seed, episode).
//
// Fed-MADDPG's replay buffer (76 MB at paper sizes when full, 200 new transitions an episode) is
// not written into the state by an embedded run: its transitions go to an append-only log,
// DIR/replay.<generation>.log (the format: core/baselines/planners.h, "the replay log"), fsynced
// with the other logs before the state, and the state holds the planner without them
// (FedMaddpgPlanner::SaveLoggedState: ~1.7 MB) and the number of records it covers. Resuming,
// ParseResumeState(bytes, dir) rebuilds the planner's full state (SaveState's exact bytes) from
// the log's first records, and the run folder cuts the log back to them, as it cuts the other
// logs. When the log reaches twice the buffer's capacity the next state starts a new generation
// with just the buffer's transitions; the older file is removed once that state is on disk. A
// state of the distributed mode holds the whole buffer, as before, and needs no log.
// (EmbeddedRun::SaveState(log, update); scfl run's on_episode hook.)
#ifndef SCFL_CORE_EXPERIMENT_RESUME_H_
#define SCFL_CORE_EXPERIMENT_RESUME_H_

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace scfl::experiment {

// The file, relative to the run folder.
inline constexpr char kResumeStateFile[] = "checkpoints/resume.state";
// Fed-MADDPG's replay log of generation `generation`, relative to the run folder:
// "replay.<generation>.log".
std::string ReplayLogFile(int64_t generation);

// The lengths of a run folder's logs, in bytes.
struct LogLengths {
  int64_t episodes = 0;     // episodes.csv
  int64_t rounds = 0;       // rounds.jsonl
  int64_t evaluations = 0;  // evaluations.csv
  // Fed-MADDPG's replay log, -1: none. Not part of SerializeResumeState's record (a logged
  // Fed-MADDPG state records it; ParseResumeState(bytes, dir) sets it).
  int64_t replay = -1;
  int64_t replay_generation = 0;  // the replay log's file (ReplayLogFile)
};

// Where a replay log stands: its generation, the records it holds, and the number the planner's
// replay buffer gives the transition after the last of them (MaddpgReplayBuffer::added()).
struct ReplayLogPosition {
  int64_t generation = 0;
  int64_t records = 0;
  int64_t end = 0;
};

struct ResumeState {
  int next_episode = 0;     // the first chain episode the resumed run takes
  int64_t steps_done = 0;   // env steps over the chain before it
  LogLengths logs;
  std::string config_yaml;  // ToYaml of the run's config
  std::string components;   // SerializeComponents: EmbeddedRun::SaveState / RemotePorts::SaveState
  // Set by ParseResumeState(bytes, dir) for a logged Fed-MADDPG state (then `components` is the
  // rebuilt full state): where the log stands for the restored planner. Not serialised.
  std::optional<ReplayLogPosition> replay_log;
};

// The components' state in a resume state, one format for every mode (a run saved in one mode
// resumes in any): a G-MAPPO run's GBS and agents, or a baseline's planner.
struct ComponentStates {
  bool planner = false;             // a baseline: `planner_state` only
  std::string planner_state;        // CentralPlanner::SaveState (with its random stream)
  std::string server;               // GbsServer::Save()
  // UavAgent::SaveState of each agent, by id; "" for an agent that was absent when the state was
  // written (quorum and rejoin): on resume it starts afresh with the GBS's actor, as a rejoin.
  std::vector<std::string> agents;
};

std::string SerializeComponents(const ComponentStates& states);
// Errors: InvalidArgument "run state: ..." (another record, a truncated one, trailing bytes, a
// number of agents other than `num_agents`, 0 for a planner).
absl::StatusOr<ComponentStates> ParseComponents(std::string_view bytes, int num_agents);

std::string SerializeResumeState(const ResumeState& state);
// Errors: InvalidArgument naming what is wrong (another format, a truncated record, a negative
// episode, step count or length, trailing bytes).
absl::StatusOr<ResumeState> ParseResumeState(std::string_view bytes);
// ParseResumeState, then, when the components are a logged Fed-MADDPG state, the full state
// rebuilt from the first logs.replay bytes of DIR/<ReplayLogFile> (see the top of this file):
// components becomes what EmbeddedRun::SaveState() returns at that instant (every mode restores
// it), logs.replay and replay_log are set. Errors: ParseResumeState's, and InvalidArgument naming
// the log file when it is missing, shorter than the state records, or malformed (header, record).
absl::StatusOr<ResumeState> ParseResumeState(std::string_view bytes, const std::string& dir);

// Whether `dir` holds (part of) a run: any of config.yaml, run.json, episodes.csv, rounds.jsonl,
// evaluations.csv or checkpoints/ in it. A missing or empty folder holds none. `what` (optional)
// gets the first entry found.
bool HoldsRun(const std::string& dir, std::string* what = nullptr);

}  // namespace scfl::experiment

#endif  // SCFL_CORE_EXPERIMENT_RESUME_H_
