#include "core/experiment/agent.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/experiment/bounds.h"
#include "core/experiment/run_options.h"
#include "core/nn/serialize.h"
#include "core/rl/rollout_buffer.h"

namespace scfl::experiment {

UavAgent::UavAgent(UavLearner learner, nn::Vector weights, bool normalize_advantages,
                   uint64_t seed, int copies, int max_interval_steps, bool normalize_observations,
                   double obs_clip)
    : learner_(std::move(learner)),
      weights_(std::move(weights)),
      normalize_advantages_(normalize_advantages),
      copies_(copies),
      max_interval_steps_(max_interval_steps),
      normalize_observations_(normalize_observations),
      obs_norm_(normalize_observations ? learner_.options().obs_dim : 0, obs_clip),
      interval_raw_obs_(normalize_observations ? learner_.options().obs_dim : 0,
                        normalize_observations ? max_interval_steps : 0),
      act_rng_(Rng::Stream(seed, "agent").Child(static_cast<uint64_t>(learner_.id()))),
      stage1_rng_(Rng::Stream(seed, "stage1").Child(static_cast<uint64_t>(learner_.id()))),
      minibatch_rng_(Rng::Stream(seed, "minibatch").Child(static_cast<uint64_t>(learner_.id()))) {}

absl::StatusOr<UavAgent> UavAgent::Create(int id, const RunOptions& options,
                                          const MethodSpec& method,
                                          const nn::Vector& actor_params) {
  const int n = options.env.num_uavs;
  if (id < 0 || id >= n) {
    return absl::InvalidArgumentError(absl::StrFormat("uav_id: %d outside [0, %d)", id, n));
  }
  if (absl::Status s = CheckBounded(actor_params, kMaxActorParameter, "actor_params"); !s.ok()) {
    return s;
  }
  absl::StatusOr<UavLearner> learner =
      UavLearner::Create(id, LearnerOptionsOf(options), method, actor_params);
  if (!learner.ok()) return learner.status();
  return UavAgent(std::move(*learner), options.env.reward.weights.cast<nn::Scalar>(),
                  options.normalize_advantages, options.seed, options.rollout_envs,
                  options.rollout_envs * options.interval, options.normalize_observations,
                  options.obs_clip);
}

absl::StatusOr<std::optional<Action>> UavAgent::Step(const nn::Vector* raw_reward, bool done,
                                                     const nn::Vector* obs, bool greedy) {
  if (copies_ != 1) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "Step: the agent acts in %d env copies (training.rollout_envs); step all of them at once",
        copies_));
  }
  if (raw_reward != nullptr) one_reward_ = *raw_reward;  // into the kept storage
  if (obs != nullptr) one_obs_ = *obs;
  absl::StatusOr<const std::vector<Action>*> a =
      StepCopies(raw_reward != nullptr ? &one_reward_ : nullptr, done,
                 obs != nullptr ? &one_obs_ : nullptr, greedy);
  if (!a.ok()) return a.status();
  if (*a == nullptr) return std::nullopt;
  return (**a)[0];
}

absl::StatusOr<const std::vector<Action>*> UavAgent::StepCopies(const nn::Matrix* raw_reward,
                                                                bool done, const nn::Matrix* obs,
                                                                bool greedy) {
  // Validate the whole call before applying any of it.
  if (raw_reward == nullptr && obs == nullptr) {
    if (done) return absl::InvalidArgumentError("feedback.raw_reward: empty, but done is set");
    return absl::InvalidArgumentError(
        "observation: empty, and no feedback.raw_reward either (nothing to do)");
  }
  const int k = learner_.options().num_objectives;
  if (raw_reward != nullptr) {
    if (!has_pending_) {
      return absl::FailedPreconditionError("feedback: no action is pending (act first)");
    }
    if (round_.has_value()) {
      return absl::FailedPreconditionError(
          "feedback: the interval's advantages are set; call EndInterval before storing steps");
    }
    if (learner_.num_steps() + copies_ > max_interval_steps_) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "feedback: the interval already holds %d transitions (training.interval%s); federate "
          "it and call EndInterval first",
          learner_.num_steps(), copies_ > 1 ? " x training.rollout_envs" : ""));
    }
    if (raw_reward->rows() != k || raw_reward->cols() != copies_) {
      return absl::InvalidArgumentError(absl::StrFormat(
          copies_ == 1 ? "feedback.raw_reward: %d x %d values, expected %d"
                       : "feedback.raw_reward: %d x %d, expected K x E = %d x %d",
          raw_reward->rows(), raw_reward->cols(), k, copies_));
    }
    if (!nn::AllFinite(*raw_reward)) {
      return absl::InvalidArgumentError("feedback.raw_reward: has a NaN/Inf");
    }
  }
  if (obs != nullptr && has_pending_ && raw_reward == nullptr) {
    return absl::FailedPreconditionError(
        "observation: the previous action is still pending; send its feedback first");
  }
  if (obs != nullptr) {
    if (obs->rows() != obs_dim() || obs->cols() != copies_) {
      return absl::InvalidArgumentError(
          copies_ == 1
              ? absl::StrFormat("observation: %d entries, expected %d", obs->size(), obs_dim())
              : absl::StrFormat("observation: %d x %d, expected obs_dim x E = %d x %d",
                                obs->rows(), obs->cols(), obs_dim(), copies_));
    }
    if (!nn::AllFinite(*obs)) return absl::InvalidArgumentError("observation: has a NaN/Inf");
  }
  // With observation normalisation the actor acts on (and the interval stores) the normalised
  // observations.
  const nn::Matrix* actor_obs = obs;
  if (obs != nullptr && normalize_observations_) {
    obs_norm_.Apply(*obs, &normed_obs_);
    actor_obs = &normed_obs_;
  }
  // Act on a copy of the stream, then store and commit.
  Rng rng = act_rng_;
  if (obs != nullptr) {
    if (absl::Status s = learner_.ActBatch(*actor_obs, greedy, rng, &acted_); !s.ok()) return s;
  }
  if (raw_reward != nullptr) {
    for (int c = 0; c < copies_; ++c) {
      // Cannot fail on the values checked above (an error here would be a defect).
      if (absl::Status s = learner_.Store(pending_.obs.col(c), pending_.actions[c].action,
                                          pending_.actions[c].log_prob, raw_reward->col(c), done);
          !s.ok()) {
        return absl::InternalError(absl::StrCat("feedback: ", s.message()));
      }
    }
    has_pending_ = false;
  }
  if (obs == nullptr) return nullptr;
  act_rng_ = rng;
  pending_.obs = *actor_obs;  // into the kept storage
  std::swap(pending_.actions, acted_);
  if (normalize_observations_) {
    if (interval_obs_count_ + copies_ > interval_raw_obs_.cols()) {  // only beyond the interval
      interval_raw_obs_.conservativeResize(Eigen::NoChange,
                                           2 * interval_obs_count_ + copies_);
    }
    interval_raw_obs_.middleCols(interval_obs_count_, copies_) = obs->cast<double>();
    interval_obs_count_ += copies_;
  }
  has_pending_ = true;
  actions_ += copies_;
  return &pending_.actions;
}

absl::StatusOr<nn::Matrix> UavAgent::NormalisedRewards(const align::RewardStats& global) const {
  if (global.count() == 0) {
    return absl::InvalidArgumentError("global: empty statistics (count 0)");
  }
  if (learner_.num_steps() == 0) {
    return absl::FailedPreconditionError("NormaliseRewards: no step stored in the interval");
  }
  return learner_.NormalisedRewards(global);  // eq. 17
}

align::RewardStats UavAgent::LocalObservationStats() const {
  if (!normalize_observations_) return align::RewardStats(0);
  align::RewardStats stats(obs_dim());
  // Cannot fail: finite observations of obs_dim entries.
  stats.Update(interval_raw_obs_.leftCols(interval_obs_count_).transpose()).IgnoreError();
  return stats;
}

absl::Status UavAgent::SetObservationStats(const align::RewardStats& global) {
  if (!normalize_observations_) {
    return absl::FailedPreconditionError(
        "observation statistics: observation normalisation is off "
        "(training.normalize_observations)");
  }
  return obs_norm_.SetStats(global);
}

absl::StatusOr<int> UavAgent::SetAdvantages(const nn::Matrix& advantages,
                                            const rl::RoundSchedule& schedule, int minibatch) {
  const int t_count = learner_.num_steps();
  if (t_count == 0) {
    return absl::FailedPreconditionError("SetAdvantages: no step stored in the interval");
  }
  const int k = learner_.options().num_objectives;
  if (advantages.rows() != t_count || advantages.cols() != k) {
    return absl::InvalidArgumentError(
        absl::StrFormat("advantages: %d x %d, expected %d x %d (T x K)", advantages.rows(),
                        advantages.cols(), t_count, k));
  }
  if (absl::Status s = CheckFiniteAndBounded(
          advantages, kMaxMagnitude, [] { return "advantages: not finite"; },
          [] { return "advantages"; });
      !s.ok()) {
    return s;
  }
  if (!(schedule.clip_epsilon >= 0.0 && schedule.clip_epsilon < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("clip_epsilon: %g outside [0, 1)", schedule.clip_epsilon));
  }
  if (!std::isfinite(schedule.entropy_coef)) {
    return absl::InvalidArgumentError("entropy_coef: not finite");
  }
  if (minibatch <= 0) {
    return absl::InvalidArgumentError(absl::StrFormat("minibatch: %d, must be > 0", minibatch));
  }
  Round round;
  round.advantages = advantages;
  round.options.clip_epsilon = schedule.clip_epsilon;
  round.options.entropy_coef = schedule.entropy_coef;
  round.options.weights = weights_;
  round.options.normalize_advantages = normalize_advantages_;
  round.minibatch = minibatch;
  round.num_batches = (t_count + minibatch - 1) / minibatch;
  const int num_batches = round.num_batches;
  round_ = std::move(round);
  return num_batches;
}

absl::StatusOr<LearnerUpdate> UavAgent::ComputeUpdate(int epoch, int batch,
                                                      const nn::Vector* actor) {
  if (!round_.has_value()) {
    return absl::FailedPreconditionError("ComputeUpdate: no advantages (call SetAdvantages first)");
  }
  Round& round = *round_;
  const bool new_epoch = epoch == round.epoch + 1;
  if (new_epoch) {
    if (batch != 0) {
      return absl::InvalidArgumentError(
          absl::StrFormat("batch: %d; epoch %d starts at batch 0", batch, epoch));
    }
  } else if (round.epoch >= 0 && epoch == round.epoch) {  // the current epoch (one has started)
    if (batch < 0 || batch >= round.num_batches) {
      return absl::InvalidArgumentError(
          absl::StrFormat("batch: %d outside [0, %d)", batch, round.num_batches));
    }
  } else {
    return absl::InvalidArgumentError(absl::StrFormat(
        "epoch: %d; expected %d (a new epoch, from batch 0)%s", epoch, round.epoch + 1,
        round.epoch >= 0 ? absl::StrFormat(" or %d (the current one)", round.epoch) : ""));
  }
  // The previous round's broadcast first: a valid actor is applied on its own, even if the update
  // below then fails (SetActor changes nothing on a bad actor).
  if (actor != nullptr) {
    if (absl::Status s = SetActor(*actor); !s.ok()) return s;
  }
  // Draw on copies of the streams; commit them with the result.
  Rng minibatch_rng = minibatch_rng_;
  if (new_epoch) {
    rl::MinibatchIndices(num_steps(), round.minibatch, minibatch_rng, &perm_, &next_batches_);
  }
  const std::vector<std::vector<int>>& used = new_epoch ? next_batches_ : round.batches;
  Rng stage1_rng = stage1_rng_;
  absl::StatusOr<LearnerUpdate> update =
      learner_.ComputeUpdate(round.advantages, used[batch], round.options, stage1_rng);
  if (!update.ok()) return update.status();
  if (new_epoch) {
    minibatch_rng_ = minibatch_rng;
    std::swap(round.batches, next_batches_);  // the old epoch's storage is reused next time
    round.epoch = epoch;
  }
  stage1_rng_ = stage1_rng;
  ++updates_;
  return update;
}

absl::Status UavAgent::SetActor(const nn::Vector& actor) {
  // Finite but huge weights (1e308) make Act's log-probabilities NaN: bounded (bounds.h).
  if (absl::Status s = CheckBounded(actor, kMaxActorParameter, "actor_params"); !s.ok()) return s;
  return learner_.SetActor(actor);
}

absl::StatusOr<align::DiagonalFisher> UavAgent::FisherContribution() const {
  if (learner_.num_steps() == 0) {
    return absl::FailedPreconditionError("GetFisher: no step stored in the interval");
  }
  return learner_.FisherContribution();
}

void UavAgent::EndInterval() {
  learner_.ClearInterval();
  round_.reset();
  interval_obs_count_ = 0;
}

namespace {
// v2 appends the observation statistics the agent normalises with; v1 has none (normalisation off).
constexpr std::string_view kAgentStateTag = "scfl.experiment.UavAgent.state.v2";
constexpr std::string_view kAgentStateTagV1 = "scfl.experiment.UavAgent.state.v1";
}  // namespace

absl::StatusOr<std::string> UavAgent::SaveState() const {
  if (has_pending_ || round_.has_value() || interval_obs_count_ != 0) {
    return absl::FailedPreconditionError(
        "agent state: mid-interval (an action pending or advantages set)");
  }
  std::string out;
  nn::AppendString(&out, kAgentStateTag);
  nn::AppendString(&out, learner_.Save());
  for (const Rng* r : {&act_rng_, &stage1_rng_, &minibatch_rng_}) nn::AppendString(&out, r->Save());
  nn::AppendInt(&out, actions_);
  nn::AppendInt(&out, updates_);
  AppendOptionalStats(obs_norm_.stats(), &out);
  return out;
}

absl::Status UavAgent::RestoreState(std::string_view data) {
  std::string_view in = data;
  absl::StatusOr<std::string> tag = nn::ReadString(&in);
  if (!tag.ok()) return tag.status();
  const bool v1 = *tag == kAgentStateTagV1;
  if (*tag != kAgentStateTag && !v1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("agent state: a \"%s\" record, expected \"%s\"", *tag, std::string(kAgentStateTag)));
  }
  absl::StatusOr<std::string> learner = nn::ReadString(&in);
  if (!learner.ok()) return learner.status();
  Rng rngs[3];
  for (Rng& r : rngs) {
    absl::StatusOr<std::string> bytes = nn::ReadString(&in);
    if (!bytes.ok()) return bytes.status();
    std::optional<Rng> loaded = Rng::Load(*bytes);
    if (!loaded.has_value()) return absl::InvalidArgumentError("agent state: a malformed random stream");
    r = *loaded;
  }
  absl::StatusOr<int64_t> actions = nn::ReadInt(&in);
  if (!actions.ok()) return actions.status();
  absl::StatusOr<int64_t> updates = nn::ReadInt(&in);
  if (!updates.ok()) return updates.status();
  ObsNormalizer norm = obs_norm_;
  if (v1) {
    if (normalize_observations_) {
      return absl::InvalidArgumentError(
          "agent state: written without observation normalisation, this run has it on");
    }
  } else {
    absl::StatusOr<align::RewardStats> stats = ParseOptionalStats(&in);
    if (!stats.ok()) return stats.status();
    if (normalize_observations_ != (stats->num_objectives() != 0)) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "agent state: written with observation normalisation %s, this run has it %s",
          normalize_observations_ ? "off" : "on", normalize_observations_ ? "on" : "off"));
    }
    if (normalize_observations_) {
      if (absl::Status s = norm.SetStats(*stats); !s.ok()) {
        return absl::InvalidArgumentError(absl::StrCat("agent state: ", s.message()));
      }
    }
  }
  if (!in.empty()) return absl::InvalidArgumentError("agent state: trailing bytes");
  UavLearner restored = learner_;
  if (absl::Status s = restored.Restore(*learner); !s.ok()) return s;
  if (restored.num_steps() != 0) {
    return absl::InvalidArgumentError("agent state: the learner holds an interval's transitions");
  }
  learner_ = std::move(restored);
  act_rng_ = rngs[0];
  stage1_rng_ = rngs[1];
  minibatch_rng_ = rngs[2];
  actions_ = *actions;
  updates_ = *updates;
  obs_norm_ = std::move(norm);
  interval_obs_count_ = 0;
  has_pending_ = false;
  round_.reset();
  return absl::OkStatus();
}

}  // namespace scfl::experiment
