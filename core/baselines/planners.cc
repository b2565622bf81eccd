#include "core/baselines/planners.h"

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/baselines/placement.h"
#include "core/nn/serialize.h"

namespace scfl::baselines {
namespace {

absl::Status Prefixed(const absl::Status& s, const std::string& prefix) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(prefix, s.message()));
}

absl::Status CheckShape(const Eigen::MatrixXd* m, const char* name, int rows, int cols) {
  if (m == nullptr) return absl::InvalidArgumentError(absl::StrCat(name, ": missing"));
  if (m->rows() != rows || (cols >= 0 && m->cols() != cols)) {
    return absl::InvalidArgumentError(absl::StrFormat("%s: %d x %d, expected %d x %s", name,
                                                      m->rows(), m->cols(), rows,
                                                      cols >= 0 ? absl::StrCat(cols) : "M"));
  }
  if (!m->allFinite()) return absl::InvalidArgumentError(absl::StrCat(name, ": not finite"));
  return absl::OkStatus();
}

absl::Status CheckEpisodeStep(const SwarmView& view) {
  if (view.episode < 0) {
    return absl::InvalidArgumentError(absl::StrFormat("episode: %d, must be >= 0", view.episode));
  }
  if (view.t < 0) return absl::InvalidArgumentError(absl::StrFormat("t: %d, must be >= 0", view.t));
  return absl::OkStatus();
}

}  // namespace

std::string SerializeFedMaddpgCheckpoint(const std::string& learner,
                                         const align::RewardStats& stats) {
  std::string out;
  nn::AppendString(&out, kFedMaddpgCheckpointTag);
  nn::AppendString(&out, learner);
  stats.AppendTo(&out);
  return out;
}

absl::StatusOr<FedMaddpgCheckpoint> ParseFedMaddpgCheckpoint(std::string_view bytes) {
  std::string_view in = bytes;
  absl::StatusOr<std::string> tag = nn::ReadString(&in);
  if (!tag.ok()) return tag.status();
  if (*tag != kFedMaddpgCheckpointTag) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "a \"%s\" checkpoint, not a Fed-MADDPG federation's (\"%s\")", *tag,
        kFedMaddpgCheckpointTag));
  }
  absl::StatusOr<std::string> learner = nn::ReadString(&in);
  if (!learner.ok()) return learner.status();
  absl::StatusOr<align::RewardStats> stats = align::RewardStats::Parse(&in);
  if (!stats.ok()) return stats.status();
  if (stats->num_objectives() != env::kNumObjectives) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "reward statistics of %d objectives, not %d", stats->num_objectives(), env::kNumObjectives));
  }
  if (!in.empty()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%d trailing bytes after the checkpoint", in.size()));
  }
  return FedMaddpgCheckpoint{.learner = *std::move(learner), .stats = *std::move(stats)};
}

// ---------------------------------------------------------------------------------------------
// Fed-MADDPG.

FedMaddpgPlanner::FedMaddpgPlanner(FedMaddpg maddpg, Eigen::VectorXd weights, uint64_t seed)
    : maddpg_(std::move(maddpg)),
      weights_(std::move(weights)),
      stats_(env::kNumObjectives),
      rng_(Rng::Stream(seed, "maddpg")) {}

absl::StatusOr<std::unique_ptr<FedMaddpgPlanner>> FedMaddpgPlanner::Create(
    const FedMaddpgOptions& options, const Eigen::VectorXd& weights, uint64_t seed) {
  if (weights.size() != env::kNumObjectives || !weights.allFinite()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("weights: %d values, expected %d finite", weights.size(),
                        env::kNumObjectives));
  }
  Rng init = Rng::Stream(seed, "maddpg_init");
  absl::StatusOr<FedMaddpg> m = FedMaddpg::Create(options, init);
  if (!m.ok()) return m.status();
  return std::unique_ptr<FedMaddpgPlanner>(new FedMaddpgPlanner(std::move(*m), weights, seed));
}

absl::StatusOr<PlannerStep> FedMaddpgPlanner::Act(const SwarmView& view) {
  return Take(view, /*finish=*/false);
}

absl::StatusOr<PlannerStep> FedMaddpgPlanner::Finish(const SwarmView& view) {
  return Take(view, /*finish=*/true);
}

absl::StatusOr<PlannerStep> FedMaddpgPlanner::Take(const SwarmView& view, bool finish) {
  const FedMaddpgOptions& o = maddpg_.options();
  const int n = o.num_agents;
  // Validate everything first.
  if (absl::Status s = CheckEpisodeStep(view); !s.ok()) return s;
  if (absl::Status s = CheckShape(view.observations, "observations", o.obs_dim, n); !s.ok()) {
    return s;
  }
  if (view.state == nullptr) return absl::InvalidArgumentError("state: missing");
  if (view.state->size() != o.state_dim || !view.state->allFinite()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "state: %d values, expected %d finite", view.state->size(), o.state_dim));
  }
  const bool has_rewards = view.rewards != nullptr;
  if (has_rewards) {
    if (absl::Status s = CheckShape(view.rewards, "rewards", env::kNumObjectives, n); !s.ok()) {
      return s;
    }
  }
  if (pending_.has_value()) {
    const Transition& p = *pending_;
    if (!has_rewards) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "rewards: missing; the transition of episode %d t %d waits for them", p.episode, p.t));
    }
    if (view.episode != p.episode || view.t != p.t + 1) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "t: episode %d t %d, but the pending transition is episode %d t %d (expected t %d)",
          view.episode, view.t, p.episode, p.t, p.t + 1));
    }
  } else {
    if (has_rewards) return absl::FailedPreconditionError("rewards: no transition is pending");
    if (finish) {
      return absl::FailedPreconditionError(
          "feedback_only: no transition is pending (Finish follows an episode's last action)");
    }
    const bool resumes = finished_.has_value() && *finished_ == std::make_pair(view.episode, view.t);
    if (view.t != 0 && !resumes) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "t: %d with no transition pending; a step without rewards starts an episode (t = 0)",
          view.t));
    }
  }

  PlannerStep out;
  if (pending_.has_value()) {
    // The scalarised normalised team reward: z-score with the running statistics (eq. 17), updated
    // with these rewards first, then the mean over UAVs of w . z_i.
    const Eigen::MatrixXd raw = view.rewards->transpose();  // N x K
    align::RewardStats stats = stats_;
    if (absl::Status s = stats.Update(raw); !s.ok()) return Prefixed(s, "rewards: ");
    absl::StatusOr<Eigen::MatrixXd> z = stats.Normalize(raw);
    if (!z.ok()) return Prefixed(z.status(), "rewards: ");
    MaddpgTransition tr;
    tr.state = std::move(pending_->state);
    tr.obs = std::move(pending_->obs);
    tr.actions = std::move(pending_->actions);
    tr.reward = static_cast<nn::Scalar>((*z * weights_).mean());
    tr.next_state = view.state->cast<nn::Scalar>();
    tr.next_obs = view.observations->cast<nn::Scalar>();
    tr.done = false;  // time limit
    if (absl::Status s = maddpg_.Store(tr); !s.ok()) {
      pending_->state = std::move(tr.state);
      pending_->obs = std::move(tr.obs);
      pending_->actions = std::move(tr.actions);
      return s;
    }
    stats_ = std::move(stats);
    pending_.reset();
    absl::StatusOr<MaddpgDiagnostics> d = maddpg_.Update(rng_);
    if (!d.ok()) return d.status();
    out.updated = d->updated;
  }
  if (finish) {
    finished_ = std::make_pair(view.episode, view.t);
  } else {
    out.actions = maddpg_.ActAll(view.observations->cast<nn::Scalar>(), true, rng_);
    pending_ = Transition{.episode = view.episode, .t = view.t, .state = view.state->cast<nn::Scalar>(),
                          .obs = view.observations->cast<nn::Scalar>(), .actions = out.actions};
    finished_.reset();
  }
  return out;
}

absl::StatusOr<std::string> FedMaddpgPlanner::Save() const {
  if (pending_.has_value()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "Checkpoint: the transition of episode %d t %d is pending (send its rewards first)",
        pending_->episode, pending_->t));
  }
  return SerializeFedMaddpgCheckpoint(maddpg_.Save(), stats_);
}

absl::Status FedMaddpgPlanner::Restore(std::string_view data) {
  absl::StatusOr<FedMaddpgCheckpoint> ckpt = ParseFedMaddpgCheckpoint(data);
  if (!ckpt.ok()) return ckpt.status();
  if (absl::Status s = maddpg_.Restore(ckpt->learner); !s.ok()) return s;
  stats_ = std::move(ckpt->stats);
  pending_.reset();
  finished_.reset();
  return absl::OkStatus();
}

namespace {
constexpr std::string_view kFedMaddpgStateTag = "scfl.baselines.FedMaddpgPlanner.state.v1";
constexpr std::string_view kKmeansStateTag = "scfl.baselines.KmeansPlanner.state.v1";

// Reads the tag `tag` then the Rng, in the order SaveState writes them.
absl::StatusOr<Rng> ReadTaggedRng(std::string_view* in, std::string_view tag) {
  absl::StatusOr<std::string> t = nn::ReadString(in);
  if (!t.ok()) return t.status();
  if (*t != tag) {
    return absl::InvalidArgumentError(
        absl::StrFormat("planner state: a \"%s\" record, expected \"%s\"", *t, std::string(tag)));
  }
  absl::StatusOr<std::string> bytes = nn::ReadString(in);
  if (!bytes.ok()) return bytes.status();
  std::optional<Rng> rng = Rng::Load(*bytes);
  if (!rng.has_value()) return absl::InvalidArgumentError("planner state: a malformed random stream");
  return *rng;
}
}  // namespace

absl::StatusOr<std::string> FedMaddpgPlanner::SaveState() const {
  absl::StatusOr<std::string> learnt = Save();
  if (!learnt.ok()) return learnt.status();
  std::string out;
  nn::AppendString(&out, kFedMaddpgStateTag);
  nn::AppendString(&out, rng_.Save());
  nn::AppendString(&out, *learnt);
  return out;
}

absl::Status FedMaddpgPlanner::RestoreState(std::string_view data) {
  std::string_view in = data;
  absl::StatusOr<Rng> rng = ReadTaggedRng(&in, kFedMaddpgStateTag);
  if (!rng.ok()) return rng.status();
  absl::StatusOr<std::string> learnt = nn::ReadString(&in);
  if (!learnt.ok()) return learnt.status();
  if (!in.empty()) return absl::InvalidArgumentError("planner state: trailing bytes");
  if (absl::Status s = Restore(*learnt); !s.ok()) return s;
  rng_ = *rng;
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------------------------
// Fed-MADDPG's logged state and replay log.

namespace {

// A logged state, parsed.
struct LoggedState {
  std::string rng;         // Rng::Save()
  int64_t generation = 0;  // of the log
  int64_t records = 0;     // of the log
  int64_t added = 0;    // the buffer's added() when it was written
  int64_t capacity = 0, num_agents = 0, obs_dim = 0, state_dim = 0, num_actions = 0;
  std::string learner_head;  // FedMaddpg::SaveWithoutReplay()
  align::RewardStats stats{env::kNumObjectives};
};

std::string LogHeader(int64_t generation, int64_t num_agents, int64_t obs_dim, int64_t state_dim,
                      int64_t num_actions) {
  std::string out;
  nn::AppendString(&out, kFedMaddpgReplayLogTag);
  for (int64_t v : {generation, num_agents, obs_dim, state_dim, num_actions}) nn::AppendInt(&out, v);
  return out;
}

absl::StatusOr<LoggedState> ParseLogged(std::string_view bytes) {
  auto bad = [](absl::string_view what) {
    return absl::InvalidArgumentError(absl::StrCat("Fed-MADDPG logged state: ", what));
  };
  std::string_view in = bytes;
  absl::StatusOr<std::string> tag = nn::ReadString(&in);
  if (!tag.ok()) return bad(tag.status().message());
  if (*tag != kFedMaddpgLoggedStateTag) {
    return bad(absl::StrFormat("a \"%s\" record, expected \"%s\"", *tag,
                               std::string(kFedMaddpgLoggedStateTag)));
  }
  LoggedState s;
  absl::StatusOr<std::string> rng = nn::ReadString(&in);
  if (!rng.ok()) return bad(rng.status().message());
  s.rng = *std::move(rng);
  for (int64_t* v : {&s.generation, &s.records, &s.added, &s.capacity, &s.num_agents, &s.obs_dim, &s.state_dim,
                     &s.num_actions}) {
    absl::StatusOr<int64_t> i = nn::ReadInt(&in);
    if (!i.ok()) return bad(i.status().message());
    *v = *i;
  }
  if (s.capacity < 1 || s.capacity > (int64_t{1} << 30) || s.num_agents < 1 ||
      s.num_agents > 4096 || s.obs_dim < 1 || s.obs_dim > (1 << 20) || s.state_dim < 1 ||
      s.state_dim > (1 << 20) || s.num_actions < 1 || s.num_actions > (1 << 20)) {
    return bad(absl::StrFormat("replay dimensions (capacity %d, N %d, obs %d, state %d, actions %d) "
                               "out of range",
                               s.capacity, s.num_agents, s.obs_dim, s.state_dim, s.num_actions));
  }
  // (The records may outnumber `added`: a resumed planner numbers its ring afresh, ReadFrom.)
  if (s.generation < 0) return bad(absl::StrFormat("a negative log generation (%d)", s.generation));
  if (s.added < 0 || s.records < std::min(s.added, s.capacity)) {
    return bad(absl::StrFormat("a log of %d records cannot hold a buffer of %d transitions "
                               "(capacity %d)",
                               s.records, s.added, s.capacity));
  }
  absl::StatusOr<std::string> head = nn::ReadString(&in);
  if (!head.ok()) return bad(head.status().message());
  s.learner_head = *std::move(head);
  absl::StatusOr<align::RewardStats> stats = align::RewardStats::Parse(&in);
  if (!stats.ok()) return bad(stats.status().message());
  s.stats = *std::move(stats);
  if (!in.empty()) return bad(absl::StrFormat("%d trailing bytes", in.size()));
  return s;
}

}  // namespace

bool IsFedMaddpgLoggedState(std::string_view planner_state) {
  std::string_view in = planner_state;
  absl::StatusOr<std::string> tag = nn::ReadString(&in);
  return tag.ok() && *tag == kFedMaddpgLoggedStateTag;
}

absl::StatusOr<FedMaddpgReplayLogInfo> ParseFedMaddpgReplayLogInfo(std::string_view logged_state) {
  absl::StatusOr<LoggedState> s = ParseLogged(logged_state);
  if (!s.ok()) return s.status();
  FedMaddpgReplayLogInfo info;
  info.generation = s->generation;
  info.records = s->records;
  info.header_bytes = static_cast<int64_t>(
      LogHeader(s->generation, s->num_agents, s->obs_dim, s->state_dim, s->num_actions).size());
  info.record_bytes = 8 * (2 * s->state_dim + 2 * s->num_agents * s->obs_dim + s->num_agents + 2);
  // MaddpgReplayBuffer::ReadFrom's numbering of the ring the state holds.
  info.end = s->added < s->capacity ? s->added : s->capacity + s->added % s->capacity;
  return info;
}

absl::StatusOr<std::string> ExpandFedMaddpgLoggedState(std::string_view logged_state,
                                                       std::string_view log) {
  absl::StatusOr<LoggedState> s = ParseLogged(logged_state);
  if (!s.ok()) return s.status();
  absl::StatusOr<FedMaddpgReplayLogInfo> info = ParseFedMaddpgReplayLogInfo(logged_state);
  if (!info.ok()) return info.status();
  const std::string header = LogHeader(s->generation, s->num_agents, s->obs_dim, s->state_dim, s->num_actions);
  if (static_cast<int64_t>(log.size()) != info->bytes()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "replay log: %d bytes, the state covers %d (a header of %d and %d records of %d)",
        log.size(), info->bytes(), info->header_bytes, info->records, info->record_bytes));
  }
  if (log.substr(0, header.size()) != header) {
    std::string_view in = log;
    absl::StatusOr<std::string> tag = nn::ReadString(&in);
    return absl::InvalidArgumentError(
        tag.ok() && *tag == kFedMaddpgReplayLogTag
            ? std::string("replay log: its header's generation or dimensions differ from the "
                          "state's")
            : absl::StrFormat("replay log: not a \"%s\" file",
                              std::string(kFedMaddpgReplayLogTag)));
  }
  absl::StatusOr<MaddpgReplayBuffer> replay = MaddpgReplayBuffer::Create(
      static_cast<int>(s->capacity), static_cast<int>(s->num_agents), static_cast<int>(s->obs_dim),
      static_cast<int>(s->state_dim), static_cast<int>(s->num_actions));
  if (!replay.ok()) return replay.status();
  if (absl::Status r = replay->ReadRecords(log.substr(header.size()), s->added); !r.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("replay log: ", r.message()));
  }
  // SaveState's bytes: the tag, the stream, then Save() (SerializeFedMaddpgCheckpoint of
  // FedMaddpg::Save(), i.e. the learner without its buffer, then the buffer).
  std::string learner = std::move(s->learner_head);
  replay->AppendTo(&learner);
  const std::string learnt = SerializeFedMaddpgCheckpoint(learner, s->stats);
  learner = std::string();
  std::string out;
  out.reserve(learnt.size() + s->rng.size() + 256);
  nn::AppendString(&out, kFedMaddpgStateTag);
  nn::AppendString(&out, s->rng);
  nn::AppendString(&out, learnt);
  return out;
}

std::string FedMaddpgPlanner::ReplayLogHeader(int64_t generation) const {
  const FedMaddpgOptions& o = maddpg_.options();
  return LogHeader(generation, o.num_agents, o.obs_dim, o.state_dim, o.num_actions);
}

void FedMaddpgPlanner::AppendReplayRecords(int64_t from, std::string* out) const {
  maddpg_.replay().AppendRecords(from, out);
}

absl::StatusOr<std::string> FedMaddpgPlanner::SaveLoggedState(int64_t log_generation,
                                                              int64_t log_records) const {
  if (pending_.has_value()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "Checkpoint: the transition of episode %d t %d is pending (send its rewards first)",
        pending_->episode, pending_->t));
  }
  const MaddpgReplayBuffer& replay = maddpg_.replay();
  if (log_records < replay.size() || log_generation < 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "SaveLoggedState: a log (generation %d) of %d records cannot hold the %d stored "
        "transitions",
        log_generation, log_records, replay.size()));
  }
  const FedMaddpgOptions& o = maddpg_.options();
  std::string out;
  nn::AppendString(&out, kFedMaddpgLoggedStateTag);
  nn::AppendString(&out, rng_.Save());
  for (int64_t v : {log_generation, log_records, replay.added(), int64_t{replay.capacity()}, int64_t{o.num_agents},
                    int64_t{o.obs_dim}, int64_t{o.state_dim}, int64_t{o.num_actions}}) {
    nn::AppendInt(&out, v);
  }
  nn::AppendString(&out, maddpg_.SaveWithoutReplay());
  stats_.AppendTo(&out);
  return out;
}

// ---------------------------------------------------------------------------------------------
// K-means.

KmeansPlanner::KmeansPlanner(const env::SwarmConfig& swarm, double altitude_m,
                             bool place_at_reset, uint64_t seed)
    : swarm_(swarm),
      altitude_m_(altitude_m),
      place_at_reset_(place_at_reset),
      rng_(Rng::Stream(seed, "kmeans")) {}

absl::StatusOr<PlannerStep> KmeansPlanner::Act(const SwarmView& view) {
  const int n = swarm_.num_uavs;
  if (absl::Status s = CheckEpisodeStep(view); !s.ok()) return s;
  if (view.rewards != nullptr) {  // checked, not used: K-means does not learn
    if (absl::Status s = CheckShape(view.rewards, "rewards", env::kNumObjectives, n); !s.ok()) {
      return s;
    }
  }
  if (absl::Status s = CheckShape(view.uav_positions, "uav_positions", 3, n); !s.ok()) return s;
  if (view.t == 0) {
    if (absl::Status s = CheckShape(view.user_positions, "user_positions", 2, -1); !s.ok()) {
      return s;
    }
    Rng rng = rng_;
    absl::StatusOr<KmeansPlan> plan = PlanKmeans(swarm_, *view.uav_positions, *view.user_positions,
                                                 altitude_m_, place_at_reset_, rng);
    if (!plan.ok()) return Prefixed(plan.status(), "user_positions: ");
    rng_ = rng;
    placement_ = Placement{.episode = view.episode, .targets = std::move(plan->targets),
                           .target_of_uav = std::move(plan->target_of_uav)};
  } else {
    if (!placement_.has_value()) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "t: %d, but no K-means placement yet (send t = 0 with user_positions first)", view.t));
    }
    if (view.episode != placement_->episode) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "episode: %d at t %d, but the K-means targets are those of episode %d (t = 0 places "
          "an episode's targets)",
          view.episode, view.t, placement_->episode));
    }
  }
  PlannerStep out;
  out.actions = StaticKMeansActions(*view.uav_positions, placement_->targets,
                                    placement_->target_of_uav, StepsOf(swarm_));
  return out;
}

absl::StatusOr<PlannerStep> KmeansPlanner::Finish(const SwarmView& view) {
  const int n = swarm_.num_uavs;
  if (absl::Status s = CheckEpisodeStep(view); !s.ok()) return s;
  if (view.rewards != nullptr) {
    if (absl::Status s = CheckShape(view.rewards, "rewards", env::kNumObjectives, n); !s.ok()) {
      return s;
    }
  }
  return PlannerStep{};
}

absl::StatusOr<std::string> KmeansPlanner::Save() const {
  return absl::FailedPreconditionError("K-means learns nothing: it has no state to checkpoint");
}

absl::Status KmeansPlanner::Restore(std::string_view) {
  return absl::FailedPreconditionError("K-means learns nothing: it has no state to restore");
}

absl::StatusOr<std::string> KmeansPlanner::SaveState() const {
  std::string out;
  nn::AppendString(&out, kKmeansStateTag);
  nn::AppendString(&out, rng_.Save());
  return out;
}

absl::Status KmeansPlanner::RestoreState(std::string_view data) {
  std::string_view in = data;
  absl::StatusOr<Rng> rng = ReadTaggedRng(&in, kKmeansStateTag);
  if (!rng.ok()) return rng.status();
  if (!in.empty()) return absl::InvalidArgumentError("planner state: trailing bytes");
  rng_ = *rng;
  placement_.reset();  // the next episode places its own targets at t = 0
  return absl::OkStatus();
}

}  // namespace scfl::baselines
