#include "core/experiment/uav_learner.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/experiment/networks.h"
#include "core/nn/categorical.h"
#include "core/nn/fast_math.h"
#include "core/nn/serialize.h"
#include "core/rl/ppo.h"

namespace scfl::experiment {
namespace {

constexpr std::string_view kCheckpointTag = "scfl.experiment.UavLearner.v1";
constexpr int kFisherChunk = 64;  // samples per batched backward pass of FisherContribution

absl::Status CheckParams(const nn::Mlp& actor, const nn::Vector& params, const char* field) {
  if (params.size() != actor.num_params()) {
    return absl::InvalidArgumentError(absl::StrFormat("%s: %d parameters, the actor has %d", field,
                                                      params.size(), actor.num_params()));
  }
  if (!nn::AllFinite(params)) {
    return absl::InvalidArgumentError(absl::StrFormat("%s: has a NaN/Inf entry", field));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status Validate(const UavLearnerOptions& options) {
  if (options.obs_dim <= 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("UavLearnerOptions.obs_dim: %d, must be > 0", options.obs_dim));
  }
  if (options.num_actions <= 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("UavLearnerOptions.num_actions: %d, must be > 0", options.num_actions));
  }
  if (options.num_objectives <= 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "UavLearnerOptions.num_objectives: %d, must be > 0", options.num_objectives));
  }
  for (int h : options.actor_hidden) {
    if (h <= 0) {
      return absl::InvalidArgumentError("UavLearnerOptions.actor_hidden: widths must be > 0");
    }
  }
  return absl::OkStatus();
}

UavLearner::UavLearner(int id, const UavLearnerOptions& options, const MethodSpec& method,
                       nn::Mlp actor)
    : id_(id),
      options_(options),
      method_(method),
      actor_(std::move(actor)),
      buffer_(options.obs_dim, options.num_objectives) {}

absl::StatusOr<UavLearner> UavLearner::Create(int id, const UavLearnerOptions& options,
                                              const MethodSpec& method,
                                              const nn::Vector& actor_params) {
  if (id < 0) return absl::InvalidArgumentError(absl::StrFormat("UavLearner: id %d < 0", id));
  if (absl::Status s = Validate(options); !s.ok()) return s;
  if (method.learner != LearnerKind::kMappo) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "UavLearner: method '%s' has learner kind '%s'; UavLearner is the MAPPO learner",
        method.name, ToString(method.learner)));
  }
  Rng unused(0);  // the initial weights are overwritten by the global actor below
  nn::Mlp actor(ActorSpec(options.obs_dim, options.num_actions, options.actor_hidden), unused);
  if (absl::Status s = CheckParams(actor, actor_params, "UavLearner.actor_params"); !s.ok()) {
    return s;
  }
  actor.set_params(actor_params);
  return UavLearner(id, options, method, std::move(actor));
}

absl::StatusOr<Action> UavLearner::Act(const Eigen::Ref<const nn::Vector>& obs, bool greedy,
                                       Rng& rng) const {
  if (obs.size() != options_.obs_dim) {
    return absl::InvalidArgumentError(absl::StrFormat("UavLearner::Act: obs has %d entries, not %d",
                                                      obs.size(), options_.obs_dim));
  }
  if (!nn::AllFinite(obs)) return absl::InvalidArgumentError("UavLearner::Act: obs has a NaN/Inf");
  act_.obs = obs;
  Action a;
  ActOnBuffer(greedy, rng, &a);
  return a;
}

absl::Status UavLearner::ActBatch(const Eigen::Ref<const nn::Matrix>& obs, bool greedy, Rng& rng,
                                  std::vector<Action>* actions) const {
  if (obs.rows() != options_.obs_dim || obs.cols() < 1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("UavLearner::Act: obs is %d x %d, not %d x (>= 1)", obs.rows(),
                        obs.cols(), options_.obs_dim));
  }
  if (!nn::AllFinite(obs)) return absl::InvalidArgumentError("UavLearner::Act: obs has a NaN/Inf");
  act_.obs = obs;
  actions->resize(obs.cols());
  ActOnBuffer(greedy, rng, actions->data());
  return absl::OkStatus();
}

void UavLearner::ActOnBuffer(bool greedy, Rng& rng, Action* out) const {
  // Through the learner's act_* buffers: nothing is allocated per step.
  const nn::Matrix& logits = actor_.Forward(act_.obs, &act_.cache);
  nn::LogSoftmax(logits, &act_.log_p, &act_.scratch);
  for (Eigen::Index c = 0; c < logits.cols(); ++c) {
    Action& a = out[c];
    a.action = greedy ? nn::Greedy(logits.col(c)) : nn::Sample(logits.col(c), rng, &act_.p);
    a.log_prob = act_.log_p(a.action, c);
  }
}

absl::Status UavLearner::Store(const Eigen::Ref<const nn::Vector>& obs, int action,
                               nn::Scalar log_prob, const Eigen::Ref<const nn::Vector>& raw_reward,
                               bool done) {
  if (action < 0 || action >= options_.num_actions) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "UavLearner::Store: action %d outside [0, %d)", action, options_.num_actions));
  }
  if (absl::Status s = buffer_.Add(obs, action, log_prob, raw_reward, done); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("UavLearner::Store: ", s.message()));
  }
  return absl::OkStatus();
}

align::RewardStats UavLearner::LocalRewardStats() const {
  align::RewardStats stats(options_.num_objectives);
  // Cannot fail: the buffer holds T x K finite rewards.
  stats.Update(buffer_.Rewards().cast<double>()).IgnoreError();
  return stats;
}

absl::StatusOr<nn::Matrix> UavLearner::NormalisedRewards(const align::RewardStats& global) const {
  if (global.num_objectives() != options_.num_objectives) {
    return absl::InvalidArgumentError(
        absl::StrFormat("UavLearner::NormalisedRewards: global statistics have %d objectives, not %d",
                        global.num_objectives(), options_.num_objectives));
  }
  if (buffer_.empty()) {
    return absl::FailedPreconditionError("UavLearner::NormalisedRewards: no step stored");
  }
  if (global.count() == 0) {
    return absl::FailedPreconditionError(
        "UavLearner::NormalisedRewards: global statistics are empty");
  }
  absl::StatusOr<Eigen::MatrixXd> z = global.Normalize(buffer_.Rewards().cast<double>());  // eq. 17
  if (!z.ok()) return z.status();
  return nn::Matrix(z->cast<nn::Scalar>());
}

absl::StatusOr<LearnerUpdate> UavLearner::ComputeUpdate(const nn::Matrix& advantages,
                                                        const std::vector<int>& minibatch,
                                                        const UpdateOptions& options,
                                                        Rng& rng) const {
  const int t_count = buffer_.size();
  const int k_count = options_.num_objectives;
  if (t_count == 0) {
    return absl::FailedPreconditionError("UavLearner::ComputeUpdate: no step stored");
  }
  if (advantages.rows() != t_count || advantages.cols() != k_count) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "UavLearner::ComputeUpdate: advantages is %d x %d, expected T x K = %d x %d",
        advantages.rows(), advantages.cols(), t_count, k_count));
  }
  if (!nn::AllFinite(advantages)) {
    return absl::InvalidArgumentError("UavLearner::ComputeUpdate: advantages has a NaN/Inf entry");
  }
  if (options.weights.size() != k_count || !nn::AllFinite(options.weights)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "UavLearner::ComputeUpdate: weights must be %d finite values (got %d)", k_count,
        options.weights.size()));
  }
  if (!(options.clip_epsilon >= 0.0 && options.clip_epsilon < 1.0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "UavLearner::ComputeUpdate: clip_epsilon %g outside [0, 1)", options.clip_epsilon));
  }
  if (!std::isfinite(options.entropy_coef)) {
    return absl::InvalidArgumentError("UavLearner::ComputeUpdate: entropy_coef is not finite");
  }
  // An empty minibatch means every step of the interval (kept storage: nothing allocated).
  if (minibatch.empty()) {
    update_.all_steps.resize(t_count);
    for (int t = 0; t < t_count; ++t) update_.all_steps[t] = t;
  }
  const std::vector<int>& indices = minibatch.empty() ? update_.all_steps : minibatch;
  for (int t : indices) {
    if (t < 0 || t >= t_count) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "UavLearner::ComputeUpdate: minibatch index %d outside [0, %d)", t, t_count));
    }
  }

  // Vector methods keep one advantage per objective and scale L_k by w_k inside the PPO loss;
  // scalarised methods fold the weights into one advantage sum_k w_k A_k (K = 1).
  const bool scalarised = method_.advantages == AdvantageMode::kScalarised;
  if (scalarised) {
    update_.scalarised.noalias() = advantages * options.weights;
    update_.one.setOnes(1);
  }
  const nn::Matrix& used_advantages = scalarised ? update_.scalarised : advantages;
  const nn::Vector& ppo_weights = scalarised ? update_.one : options.weights;

  rl::PpoMinibatch* batch = &update_.batch;
  if (absl::Status s = buffer_.Minibatch(indices, used_advantages, batch); !s.ok()) return s;
  rl::PpoOptions ppo;
  ppo.clip_epsilon = options.clip_epsilon;
  ppo.entropy_coef = options.entropy_coef;
  ppo.normalize_advantages = options.normalize_advantages;
  rl::PpoDiagnostics& ppo_diag = update_.ppo_diag;
  // Stage 1 never forms the K objective gradients: PPO gives their K x K Gram matrix, the
  // pairwise projections (eq. 18) run on coefficients, and one backward pass forms
  // g_i = sum_k c_k g_{i,k} + the entropy gradient (added once).
  if (absl::Status s = rl::ObjectiveGram(actor_, *batch, ppo_weights, ppo, &ppo_workspace_,
                                         &objective_gram_, &ppo_diag);
      !s.ok()) {
    return s;
  }
  align::ConflictOptions conflict;
  conflict.resolve_conflicts = method_.local == LocalMode::kPairwiseProjection;
  align::ConflictSummary* stage1 = &update_.stage1;
  if (absl::Status s = align::ResolveConflictsInGramSpace(objective_gram_, rng, conflict, stage1);
      !s.ok()) {
    return s;
  }

  LearnerUpdate out;
  out.upload.client_id = id_;
  rl::CombinedGradient(actor_, stage1->coefficients, &ppo_workspace_, &out.upload.g);
  out.upload.num_samples = static_cast<int64_t>(indices.size());
  if (!nn::AllFinite(out.upload.g)) {
    return absl::InternalError("UavLearner::ComputeUpdate: the gradient is not finite");
  }
  LocalDiagnostics& d = out.diagnostics;
  d.client_id = id_;
  d.conflicting_pairs = stage1->num_conflicting_pairs;
  d.conflicts_resolved = stage1->num_projections;
  d.grad_norm = out.upload.g.norm();
  d.objective_grad_norms = objective_gram_.diagonal().cwiseSqrt().cast<double>();
  d.entropy = ppo_diag.entropy;
  d.approx_kl = ppo_diag.approx_kl;
  d.clip_fraction = ppo_diag.clip_fraction;
  d.num_samples = static_cast<int>(indices.size());
  return out;
}

absl::StatusOr<align::DiagonalFisher> UavLearner::FisherContribution() const {
  const int t_count = buffer_.size();
  if (t_count == 0) {
    return absl::FailedPreconditionError("UavLearner::FisherContribution: no step stored");
  }
  align::DiagonalFisher fisher(actor_.num_params());
  const nn::Matrix obs = buffer_.Observations();
  nn::MlpCache cache;
  for (int start = 0; start < t_count; start += kFisherChunk) {
    const int b = std::min(kFisherChunk, t_count - start);
    const std::vector<int> actions(buffer_.actions().begin() + start,
                                   buffer_.actions().begin() + start + b);
    const nn::Matrix logits = actor_.Forward(obs.middleCols(start, b), &cache);
    const nn::Matrix dy = nn::DLogProbDLogits(logits, actions);
    // Column j of `per_sample` = d log pi(a_j | o_j) / d theta: the identity weights pick one
    // sample per column in one batched backward pass.
    nn::Matrix per_sample = nn::Matrix::Zero(actor_.num_params(), b);
    actor_.BackwardWeighted(cache, dy, nn::Matrix::Identity(b, b), &per_sample);
    if (absl::Status s = fisher.AddSamples(per_sample); !s.ok()) return s;
  }
  return fisher;
}

absl::Status UavLearner::SetActor(const nn::Vector& params) {
  if (absl::Status s = CheckParams(actor_, params, "UavLearner::SetActor: params"); !s.ok()) {
    return s;
  }
  actor_.set_params(params);
  return absl::OkStatus();
}

std::string UavLearner::Save() const {
  std::string out;
  nn::AppendString(&out, kCheckpointTag);
  nn::AppendInt(&out, id_);
  nn::AppendInt(&out, options_.obs_dim);
  nn::AppendInt(&out, options_.num_actions);
  nn::AppendInt(&out, options_.num_objectives);
  nn::AppendVector(&out, actor_.params());
  const int t_count = buffer_.size();
  nn::AppendInt(&out, t_count);
  const nn::Matrix obs = buffer_.Observations();
  nn::AppendVector(&out, obs.reshaped());
  nn::Vector actions(t_count), dones(t_count);
  for (int t = 0; t < t_count; ++t) {
    actions[t] = buffer_.actions()[t];
    dones[t] = buffer_.dones()[t] ? 1.0 : 0.0;
  }
  nn::AppendVector(&out, actions);
  nn::AppendVector(&out, buffer_.LogProbs());
  const nn::Matrix rewards = buffer_.Rewards();
  nn::AppendVector(&out, rewards.reshaped());
  nn::AppendVector(&out, dones);
  return out;
}

absl::Status UavLearner::Restore(std::string_view data) {
  auto fail = [](absl::string_view why) {
    return absl::InvalidArgumentError(absl::StrCat("UavLearner::Restore: ", why));
  };
  std::string_view in = data;
  absl::StatusOr<std::string> tag = nn::ReadString(&in);
  if (!tag.ok()) return fail(tag.status().message());
  if (*tag != kCheckpointTag) return fail("not a UavLearner checkpoint");
  int64_t header[4];
  for (int64_t& h : header) {
    absl::StatusOr<int64_t> v = nn::ReadInt(&in);
    if (!v.ok()) return fail(v.status().message());
    h = *v;
  }
  if (header[0] != id_ || header[1] != options_.obs_dim || header[2] != options_.num_actions ||
      header[3] != options_.num_objectives) {
    return fail(absl::StrFormat(
        "checkpoint of learner %d (obs %d, actions %d, K %d) does not match learner %d (obs %d, "
        "actions %d, K %d)",
        header[0], header[1], header[2], header[3], id_, options_.obs_dim, options_.num_actions,
        options_.num_objectives));
  }
  absl::StatusOr<nn::Vector> params = nn::ReadVector(&in);
  if (!params.ok()) return fail(params.status().message());
  if (absl::Status s = CheckParams(actor_, *params, "actor params"); !s.ok()) {
    return fail(s.message());
  }
  absl::StatusOr<int64_t> t_count = nn::ReadInt(&in);
  if (!t_count.ok()) return fail(t_count.status().message());
  if (*t_count < 0) return fail("negative step count");
  const int64_t t = *t_count;
  nn::Vector parts[5];  // obs, actions, log_probs, rewards, dones
  const int64_t sizes[5] = {t * options_.obs_dim, t, t, t * options_.num_objectives, t};
  for (int p = 0; p < 5; ++p) {
    absl::StatusOr<nn::Vector> v = nn::ReadVector(&in);
    if (!v.ok()) return fail(v.status().message());
    if (v->size() != sizes[p]) return fail("inconsistent interval sizes");
    parts[p] = std::move(*v);
  }
  if (!in.empty()) return fail("trailing bytes");
  rl::RolloutBuffer buffer(options_.obs_dim, options_.num_objectives);
  const Eigen::Map<const nn::Matrix> obs(parts[0].data(), options_.obs_dim, t);
  const Eigen::Map<const nn::Matrix> rewards(parts[3].data(), t, options_.num_objectives);
  for (int64_t s = 0; s < t; ++s) {
    const nn::Scalar action = parts[1][s];
    if (!(action >= 0 && action < options_.num_actions) || action != std::floor(action)) {
      return fail("an action is outside the action set");
    }
    const nn::Vector reward = rewards.row(s).transpose();
    if (absl::Status st = buffer.Add(obs.col(s), static_cast<int>(action), parts[2][s], reward,
                                     parts[4][s] != 0.0);
        !st.ok()) {
      return fail(st.message());
    }
  }
  actor_.set_params(*params);
  buffer_ = std::move(buffer);
  return absl::OkStatus();
}

}  // namespace scfl::experiment
