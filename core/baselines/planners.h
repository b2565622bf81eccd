// The central planners: the baselines that choose all N actions in one place (the GBS) instead of
// per-UAV G-MAPPO agents. The embedded run calls them directly; the FederationService hosts the
// same classes behind its CentralAct RPC, so both modes take the same steps.
//   FedMaddpgPlanner  Fed-MADDPG (core/baselines/maddpg.h): one FedMaddpg update per step on the
//                     scalarised normalised team reward mean_i w . z_i (z: eq. 17 with the running
//                     statistics of the raw rewards, updated with each step's rewards first);
//   KmeansPlanner     static_kmeans / kmeans_flying (core/baselines/placement.h): the k-means++
//                     targets of the episode's users at t = 0 (PlanKmeans), then fly there / hover.
//
// Per episode: Act(t = 0, no rewards), Act(t = 1, rewards of step 0), ..., Act(t = T-1, ...), then
// Finish(the rewards of step T-1 and the final observations): the last outcome is learnt from and
// no action is taken. Randomness: Fed-MADDPG the streams "maddpg_init" (the networks) and "maddpg"
// (actions and updates) of the run seed, K-means "kmeans".
// Errors: InvalidArgument naming the field for a view of the wrong shape or an out-of-order step,
// FailedPrecondition for a call out of order; a refused call changes nothing.
#ifndef SCFL_CORE_BASELINES_PLANNERS_H_
#define SCFL_CORE_BASELINES_PLANNERS_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/align/gdpo.h"
#include "core/baselines/maddpg.h"
#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include "core/nn/types.h"

namespace scfl::baselines {

// What a planner sees of the swarm at step t of chain episode `episode` (every field but
// user_positions and rewards is required; the matrices are column-per-UAV).
struct SwarmView {
  int episode = 0;
  int t = 0;
  // The environment's values, in its double precision.
  const Eigen::MatrixXd* observations = nullptr;    // obs_dim x N, o_i(t)
  const Eigen::VectorXd* state = nullptr;           // s(t)
  const Eigen::MatrixXd* uav_positions = nullptr;   // 3 x N
  const Eigen::MatrixXd* user_positions = nullptr;  // 2 x M (x, y), at t = 0
  const Eigen::MatrixXd* rewards = nullptr;         // K x N raw rewards of step t - 1 (none at t = 0)
};

struct PlannerStep {
  std::vector<int> actions;  // N, empty after Finish
  bool updated = false;      // a learning update was taken (Fed-MADDPG)
};

class CentralPlanner {
 public:
  virtual ~CentralPlanner() = default;
  // The N actions of step view.t, after learning from view.rewards (the previous step's outcome).
  virtual absl::StatusOr<PlannerStep> Act(const SwarmView& view) = 0;
  // The outcome of the episode's last step (view.t = the horizon): learnt from, no action taken.
  virtual absl::StatusOr<PlannerStep> Finish(const SwarmView& view) = 0;
  // Whether the planner learns (has a checkpoint).
  virtual bool learns() const = 0;
  // The planner's learnt state; FailedPrecondition for a planner that learns nothing or mid-step.
  virtual absl::StatusOr<std::string> Save() const = 0;
  // Restores a Save of a planner with the same options; forgets any pending step.
  virtual absl::Status Restore(std::string_view data) = 0;
  // Updates taken so far (Fed-MADDPG), 0 otherwise.
  virtual int64_t num_updates() const = 0;
  // Everything a resumed run needs between two episodes (core/experiment/resume.h): the learnt
  // state (Save(), for a planner that learns) and the random stream. FailedPrecondition mid-episode
  // (a transition pending).
  virtual absl::StatusOr<std::string> SaveState() const = 0;
  // Restores a SaveState of a planner with the same options, so that it continues exactly as the
  // saved one would have. InvalidArgument on malformed bytes (nothing changes then).
  virtual absl::Status RestoreState(std::string_view data) = 0;
};

// The tag that opens a Fed-MADDPG checkpoint (then FedMaddpg::Save(), then the reward statistics).
inline constexpr std::string_view kFedMaddpgCheckpointTag =
    "scfl.services.FederationService.FedMaddpg.v1";

// A Fed-MADDPG checkpoint: the tag, FedMaddpg::Save(), the reward statistics.
struct FedMaddpgCheckpoint {
  std::string learner;       // FedMaddpg::Save()
  align::RewardStats stats;  // the scalarised reward's normalisation statistics (K objectives)
};
std::string SerializeFedMaddpgCheckpoint(const std::string& learner,
                                         const align::RewardStats& stats);
// Errors (InvalidArgument, naming what is wrong): another tag, a truncated record, statistics of
// another number of objectives than env::kNumObjectives, trailing bytes.
absl::StatusOr<FedMaddpgCheckpoint> ParseFedMaddpgCheckpoint(std::string_view bytes);

// Fed-MADDPG's resume state with the replay buffer's transitions kept in a log of their own (a run
// folder's replay.log, core/experiment/resume.h): the buffer is a ring of the transitions in the
// order they were added, so an append-only log of them, of which the ring is the last `capacity`,
// holds it, and the per-episode state shrinks from SaveState's whole buffer (76 MB at paper sizes,
// full) to the networks, optimisers, statistics and stream (~1.7 MB).
//
// The log: a header (a tag, the log's generation and the buffer's dimensions), then one record per
// transition (MaddpgReplayBuffer::AppendRecords), oldest first. A logged state
// (FedMaddpgPlanner::SaveLoggedState) records how many records of the log it covers and the
// buffer's added() count; ExpandFedMaddpgLoggedState turns it and those bytes of the log back into
// the exact bytes SaveState wrote at that instant, which every mode restores (RestoreState).
inline constexpr std::string_view kFedMaddpgLoggedStateTag =
    "scfl.baselines.FedMaddpgPlanner.logged_state.v1";
inline constexpr std::string_view kFedMaddpgReplayLogTag = "scfl.baselines.FedMaddpg.replay_log.v1";

// Whether `planner_state` (a CentralPlanner state) is a logged Fed-MADDPG state.
bool IsFedMaddpgLoggedState(std::string_view planner_state);

// What a logged state says of its log.
struct FedMaddpgReplayLogInfo {
  int64_t generation = 0;    // the log's (a run folder names the file after it)
  int64_t records = 0;       // the records of the log it covers (the first ones)
  int64_t header_bytes = 0;  // the log's header
  int64_t record_bytes = 0;  // one record
  // The MaddpgReplayBuffer::added() of the planner restored from the expanded state, i.e. the
  // number the planner gives the transition after the log's last (ReadFrom's numbering).
  int64_t end = 0;
  int64_t bytes() const { return header_bytes + records * record_bytes; }  // the log's length
};
// Errors (InvalidArgument, naming what is wrong): not a logged state, a truncated one.
absl::StatusOr<FedMaddpgReplayLogInfo> ParseFedMaddpgReplayLogInfo(std::string_view logged_state);

// The SaveState bytes of the logged state `logged_state` whose log begins with `log` (exactly
// info.bytes() bytes: the header, then the records). Errors (InvalidArgument, naming what is
// wrong): a malformed state, a log of another length, a header of another tag or dimensions, a
// malformed record, fewer records than the buffer holds.
absl::StatusOr<std::string> ExpandFedMaddpgLoggedState(std::string_view logged_state,
                                                       std::string_view log);

class FedMaddpgPlanner final : public CentralPlanner {
 public:
  // `options` with the swarm's sizes set, `weights` the K objective weights w, `seed` the run seed.
  static absl::StatusOr<std::unique_ptr<FedMaddpgPlanner>> Create(const FedMaddpgOptions& options,
                                                                  const Eigen::VectorXd& weights,
                                                                  uint64_t seed);
  absl::StatusOr<PlannerStep> Act(const SwarmView& view) override;
  absl::StatusOr<PlannerStep> Finish(const SwarmView& view) override;
  bool learns() const override { return true; }
  absl::StatusOr<std::string> Save() const override;
  absl::Status Restore(std::string_view data) override;
  int64_t num_updates() const override { return maddpg_.num_updates(); }
  absl::StatusOr<std::string> SaveState() const override;
  absl::Status RestoreState(std::string_view data) override;
  const FedMaddpg& maddpg() const { return maddpg_; }

  // The replay log (above). The header of this planner's log of generation `generation`.
  std::string ReplayLogHeader(int64_t generation) const;
  // Appends the records of the replay buffer's transitions [from, added()) (numbered as
  // MaddpgReplayBuffer::added() says). REQUIRES: added() - size() <= from <= added().
  void AppendReplayRecords(int64_t from, std::string* out) const;
  // The resume state of the log of generation `log_generation` that holds `log_records` records
  // whose last is the buffer's newest transition (log_records >= the buffer's size).
  // FailedPrecondition mid-episode (as SaveState), InvalidArgument for log_records < the buffer's
  // size or a negative generation. Expanded with the log's bytes it gives
  // SaveState()'s (FedMaddpgPlannerTest.LoggedStateExpandsToSaveState).
  absl::StatusOr<std::string> SaveLoggedState(int64_t log_generation, int64_t log_records) const;

 private:
  struct Transition {  // a step waiting for its rewards
    int episode = 0;
    int t = 0;
    nn::Vector state;
    nn::Matrix obs;
    std::vector<int> actions;
  };
  FedMaddpgPlanner(FedMaddpg maddpg, Eigen::VectorXd weights, uint64_t seed);
  absl::StatusOr<PlannerStep> Take(const SwarmView& view, bool finish);

  FedMaddpg maddpg_;
  Eigen::VectorXd weights_;
  align::RewardStats stats_;  // running statistics of the raw rewards (eq. 17)
  Rng rng_;
  std::optional<Transition> pending_;
  std::optional<std::pair<int, int>> finished_;  // (episode, t) of the last Finish
};

class KmeansPlanner final : public CentralPlanner {
 public:
  // `swarm` the env config, `altitude_m` the hover altitude, `place_at_reset` as MethodSpec says
  // (static_kmeans was placed by the env at its reset and hovers; kmeans_flying flies).
  KmeansPlanner(const env::SwarmConfig& swarm, double altitude_m, bool place_at_reset,
                uint64_t seed);
  absl::StatusOr<PlannerStep> Act(const SwarmView& view) override;
  absl::StatusOr<PlannerStep> Finish(const SwarmView& view) override;
  bool learns() const override { return false; }
  absl::StatusOr<std::string> Save() const override;
  absl::Status Restore(std::string_view data) override;
  int64_t num_updates() const override { return 0; }
  absl::StatusOr<std::string> SaveState() const override;
  absl::Status RestoreState(std::string_view data) override;

 private:
  struct Placement {  // the targets of one episode
    int episode = 0;
    Eigen::MatrixXd targets;  // 3 x N
    std::vector<int> target_of_uav;
  };
  env::SwarmConfig swarm_;
  double altitude_m_;
  bool place_at_reset_;
  Rng rng_;
  std::optional<Placement> placement_;
};

}  // namespace scfl::baselines

#endif  // SCFL_CORE_BASELINES_PLANNERS_H_
