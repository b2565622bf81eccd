#include "core/baselines/planners.h"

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
