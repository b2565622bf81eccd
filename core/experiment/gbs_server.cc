#include "core/experiment/gbs_server.h"

#include "core/experiment/bounds.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/align/cosine_aggregation.h"
#include "core/align/fedavg.h"
#include "core/align/temporal_projection.h"
#include "core/experiment/networks.h"
#include "core/experiment/obs_norm.h"
#include "core/nn/fast_math.h"
#include "core/nn/serialize.h"
#include "core/nn/value_loss.h"
#include "core/rl/gae.h"
#include "core/rl/rollout_buffer.h"

namespace scfl::experiment {
namespace {

// v2 appends the observation and value statistics; a v1 checkpoint reads with both empty.
constexpr std::string_view kCheckpointTag = "scfl.experiment.GbsServer.v2";
constexpr std::string_view kCheckpointTagV1 = "scfl.experiment.GbsServer.v1";
constexpr double kValueNormEpsilon = 1e-5;  // added to ValueNorm's sigma (MAPPO's epsilon)

absl::Status Invalid(const std::string& message) {
  return absl::InvalidArgumentError(message);
}

align::ProjectionOptions ProjectionOf(const MethodSpec& method, const GbsServerOptions& options) {
  align::ProjectionOptions p;
  switch (method.temporal) {
    case TemporalMode::kNone:
    case TemporalMode::kSequential: p.mode = align::ProjectionMode::kSequential; break;
    case TemporalMode::kExact: p.mode = align::ProjectionMode::kExact; break;
    case TemporalMode::kSoft:
      p.mode = align::ProjectionMode::kSoft;
      p.beta = options.soft_beta;
      break;
  }
  return p;
}

// A client's moments before a merge: finite but huge moments overflow it (a mean of 1e308 gives
// Inf), so they are bounded.
absl::Status CheckClientMoments(const align::RewardStats& c, size_t j, const char* where) {
  if (!(c.count() <= kMaxMagnitude)) {
    return Invalid(absl::StrFormat("%s: clients[%d].count %g above the bound %g", where, j,
                                   c.count(), kMaxMagnitude));
  }
  if (absl::Status s =
          CheckBounded(c.Mean(), kMaxMagnitude, absl::StrFormat("%s: clients[%d].mean", where, j));
      !s.ok()) {
    return s;
  }
  return CheckBounded(c.M2(), kMaxMagnitude * kMaxMagnitude,
                      absl::StrFormat("%s: clients[%d].m2", where, j));
}

// ValueNorm's per-head scale of statistics with count > 0: the population standard deviation plus
// kValueNormEpsilon.
Eigen::VectorXd ValueNormSigma(const align::RewardStats& stats) {
  return (stats.M2() / stats.count()).array().sqrt() + kValueNormEpsilon;
}

// Scales *g to norm max_norm when it is longer (gradient-norm clipping); max_norm 0 = off.
void ClipNorm(double max_norm, nn::Vector* g) {
  if (max_norm <= 0) return;
  const double norm = g->norm();
  if (norm > max_norm) *g *= static_cast<nn::Scalar>(max_norm / norm);
}

// The critic's fit: epochs x minibatches of Adam steps on the vector value loss.
struct CriticFit {
  nn::Scalar loss_before = 0;
  nn::Scalar loss_after = 0;
  int steps = 0;
};

// An interval's states: state_dim x E (T + 1) for E copies, T >= 1, finite and bounded.
absl::Status CheckIntervalStates(const nn::Matrix& states, int state_dim, int copies) {
  if (states.rows() != state_dim || states.cols() < 2 * copies || states.cols() % copies != 0) {
    return Invalid(absl::StrFormat(
        "GbsServer::ComputeAdvantages: states is %d x %d, expected state_dim x E (T + 1) = %d x "
        "%d (T + 1) with T >= 1",
        states.rows(), states.cols(), state_dim, copies));
  }
  return CheckFiniteAndBounded(
      states, kMaxMagnitude, [] { return "GbsServer::ComputeAdvantages: states has a NaN/Inf"; },
      [] { return "GbsServer::ComputeAdvantages: states"; });
}

}  // namespace

std::string_view ToString(GdpoMemory memory) {
  switch (memory) {
    case GdpoMemory::kRunning: return "running";
    case GdpoMemory::kPerTask: return "per_task";
    case GdpoMemory::kEma: return "ema";
  }
  return "?";
}

nn::Vector ExplainedVariance(const nn::Matrix& returns, const nn::Matrix& values) {
  nn::Vector out = nn::Vector::Zero(returns.rows());
  const Eigen::Index s = returns.cols();
  if (s == 0) return out;
  // Population variance, two-pass (mean first).
  auto var = [s](const nn::Vector& x) {
    const nn::Scalar mean = x.sum() / static_cast<nn::Scalar>(s);
    return (x.array() - mean).square().sum() / static_cast<nn::Scalar>(s);
  };
  for (Eigen::Index k = 0; k < returns.rows(); ++k) {
    const nn::Vector r = returns.row(k).transpose();
    const nn::Vector v = values.row(k).transpose();
    // Var(returns) == 0 -> 0: all-equal returns, or a spread no larger than the rounding of
    // returns computed as advantage + value (a constant reward with gamma = 0 gives returns
    // (r - V) + V that differ in the last bits), which would otherwise divide by ~1e-34.
    if (r.maxCoeff() == r.minCoeff()) continue;
    const nn::Scalar var_r = var(r);
    const nn::Scalar noise = 16 * std::numeric_limits<nn::Scalar>::epsilon() *
                             std::max(r.cwiseAbs().maxCoeff(), v.cwiseAbs().maxCoeff());
    if (!(var_r > noise * noise)) continue;
    out[k] = 1 - var(r - v) / var_r;
  }
  return out;
}

absl::Status Validate(const GbsServerOptions& o) {
  if (o.num_agents <= 0) return Invalid("GbsServerOptions.num_agents: must be > 0");
  if (o.obs_dim <= 0) return Invalid("GbsServerOptions.obs_dim: must be > 0");
  if (o.state_dim <= 0) return Invalid("GbsServerOptions.state_dim: must be > 0");
  if (o.num_actions <= 0) return Invalid("GbsServerOptions.num_actions: must be > 0");
  if (o.num_objectives <= 0) return Invalid("GbsServerOptions.num_objectives: must be > 0");
  for (int h : o.actor_hidden)
    if (h <= 0) return Invalid("GbsServerOptions.actor_hidden: widths must be > 0");
  for (int h : o.critic_hidden)
    if (h <= 0) return Invalid("GbsServerOptions.critic_hidden: widths must be > 0");
  if (!(o.actor_lr > 0) || !std::isfinite(o.actor_lr))
    return Invalid("GbsServerOptions.actor_lr: must be finite and > 0");
  if (!(o.critic_lr > 0) || !std::isfinite(o.critic_lr))
    return Invalid("GbsServerOptions.critic_lr: must be finite and > 0");
  if (!(o.gamma >= 0 && o.gamma <= 1)) return Invalid("GbsServerOptions.gamma: must be in [0, 1]");
  if (!(o.gae_lambda >= 0 && o.gae_lambda <= 1))
    return Invalid("GbsServerOptions.gae_lambda: must be in [0, 1]");
  if (o.critic_epochs < 0) return Invalid("GbsServerOptions.critic_epochs: must be >= 0");
  if (o.critic_minibatch <= 0) return Invalid("GbsServerOptions.critic_minibatch: must be > 0");
  if (!(o.cosine_delta > 0 && o.cosine_delta <= 1))
    return Invalid("GbsServerOptions.cosine_delta: must be in (0, 1]");
  if (o.gdpo_memory != GdpoMemory::kRunning && o.gdpo_memory != GdpoMemory::kPerTask &&
      o.gdpo_memory != GdpoMemory::kEma) {
    return Invalid("GbsServerOptions.gdpo_memory: unknown value");
  }
  if (!(o.gdpo_ema_decay > 0 && o.gdpo_ema_decay <= 1))
    return Invalid("GbsServerOptions.gdpo_ema_decay: must be in (0, 1]");
  if (!(o.obs_clip > 0) || !std::isfinite(o.obs_clip))
    return Invalid("GbsServerOptions.obs_clip: must be finite and > 0");
  if (!(o.actor_max_grad_norm >= 0) || !std::isfinite(o.actor_max_grad_norm))
    return Invalid("GbsServerOptions.actor_max_grad_norm: must be finite and >= 0");
  if (!(o.critic_max_grad_norm >= 0) || !std::isfinite(o.critic_max_grad_norm))
    return Invalid("GbsServerOptions.critic_max_grad_norm: must be finite and >= 0");
  if (o.rollout_envs < 1) return Invalid("GbsServerOptions.rollout_envs: must be >= 1");
  return absl::OkStatus();
}

GbsServer::GbsServer(const GbsServerOptions& options, const MethodSpec& method, nn::Mlp actor,
                     nn::Mlp critic)
    : options_(options),
      method_(method),
      actor_(std::move(actor)),
      critic_(std::move(critic)),
      actor_adam_(actor_.num_params(), nn::AdamOptions{.lr = options.actor_lr}),
      critic_adam_(critic_.num_params(), nn::AdamOptions{.lr = options.critic_lr}),
      global_stats_(options.num_objectives),
      obs_stats_(options.normalize_observations ? options.obs_dim : 0),
      value_stats_(options.normalize_values ? options.num_objectives : 0),
      ewc_(align::EwcOptions{.lambda = method.ewc_lambda}),
      interval_g_sum_(nn::Vector::Zero(actor_.num_params())),
      round_adam_(actor_adam_) {}

absl::StatusOr<GbsServer> GbsServer::Create(const GbsServerOptions& options,
                                            const MethodSpec& method) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  if (method.learner != LearnerKind::kMappo) {
    return Invalid(absl::StrFormat(
        "GbsServer: method '%s' has learner kind '%s'; GbsServer is the G-MAPPO server",
        method.name, ToString(method.learner)));
  }
  if (!(options.soft_beta >= 0 && options.soft_beta <= 1)) {
    return Invalid("GbsServerOptions.soft_beta: must be in [0, 1]");
  }
  if (method.ewc && !(method.ewc_lambda >= 0 && std::isfinite(method.ewc_lambda))) {
    return Invalid("GbsServer: method.ewc_lambda must be finite and >= 0");
  }
  Rng actor_rng = Rng::Stream(options.seed, "actor");
  Rng critic_rng = Rng::Stream(options.seed, "critic");
  nn::Mlp actor(ActorSpec(options.obs_dim, options.num_actions, options.actor_hidden), actor_rng);
  nn::Mlp critic(CriticSpec(options.state_dim, options.num_agents, options.num_objectives,
                            options.critic_hidden),
                 critic_rng);
  return GbsServer(options, method, std::move(actor), std::move(critic));
}

absl::StatusOr<align::RewardStats> GbsServer::MergeStats(
    const std::vector<align::RewardStats>& clients) {
  align::RewardStats merged = global_stats_;
  if (options_.gdpo_memory == GdpoMemory::kEma) {
    if (absl::Status s = merged.Decay(options_.gdpo_ema_decay); !s.ok()) return s;
  }
  for (size_t j = 0; j < clients.size(); ++j) {
    if (clients[j].num_objectives() != options_.num_objectives) {
      return Invalid(absl::StrFormat("GbsServer::MergeStats: clients[%d] has %d objectives, not %d",
                                     j, clients[j].num_objectives(), options_.num_objectives));
    }
    const align::RewardStats& c = clients[j];
    if (absl::Status s = CheckClientMoments(c, j, "GbsServer::MergeStats"); !s.ok()) return s;
    if (absl::Status s = merged.Merge(c); !s.ok()) return s;  // parallel Welford
  }
  if (!nn::AllFinite(merged.Mean()) || !nn::AllFinite(merged.M2()) ||
      !std::isfinite(merged.count())) {
    return Invalid("GbsServer::MergeStats: the merged statistics overflow; nothing applied");
  }
  global_stats_ = std::move(merged);
  return global_stats_;
}

absl::StatusOr<align::RewardStats> GbsServer::MergeObservationStats(
    const std::vector<align::RewardStats>& clients) {
  if (!options_.normalize_observations) {
    return absl::FailedPreconditionError(
        "GbsServer::MergeObservationStats: observation normalisation is off "
        "(training.normalize_observations)");
  }
  align::RewardStats merged = obs_stats_;
  for (size_t j = 0; j < clients.size(); ++j) {
    const align::RewardStats& c = clients[j];
    if (c.num_objectives() != options_.obs_dim) {
      return Invalid(absl::StrFormat(
          "GbsServer::MergeObservationStats: clients[%d] has %d features, the observation %d", j,
          c.num_objectives(), options_.obs_dim));
    }
    if (absl::Status s = CheckClientMoments(c, j, "GbsServer::MergeObservationStats"); !s.ok()) {
      return s;
    }
    if (absl::Status s = merged.Merge(c); !s.ok()) return s;  // parallel Welford
  }
  if (!nn::AllFinite(merged.Mean()) || !nn::AllFinite(merged.M2()) ||
      !std::isfinite(merged.count())) {
    return Invalid("GbsServer::MergeObservationStats: the merged statistics overflow; nothing applied");
  }
  obs_stats_ = std::move(merged);
  return obs_stats_;
}

absl::StatusOr<IntervalStats> GbsServer::MergeInterval(const std::vector<IntervalStats>& clients) {
  std::vector<align::RewardStats> rewards, observations;
  for (size_t j = 0; j < clients.size(); ++j) {
    rewards.push_back(clients[j].rewards);
    if (options_.normalize_observations) {
      observations.push_back(clients[j].observations);
    } else if (clients[j].observations.num_objectives() != 0) {
      return Invalid(absl::StrFormat(
          "GbsServer::MergeInterval: clients[%d] sent observation statistics, but observation "
          "normalisation is off (training.normalize_observations)",
          j));
    }
  }
  const align::RewardStats obs_before = obs_stats_;
  IntervalStats global;
  if (options_.normalize_observations) {
    absl::StatusOr<align::RewardStats> obs = MergeObservationStats(observations);
    if (!obs.ok()) return obs.status();
    global.observations = *std::move(obs);
  }
  absl::StatusOr<align::RewardStats> r = MergeStats(rewards);
  if (!r.ok()) {
    obs_stats_ = obs_before;  // nothing half-applied
    return r.status();
  }
  global.rewards = *std::move(r);
  return global;
}

nn::Matrix GbsServer::CriticInput(const nn::Matrix& states, int agent) const {
  nn::Matrix x = nn::Matrix::Zero(options_.state_dim + options_.num_agents, states.cols());
  x.topRows(options_.state_dim) = states;
  x.row(options_.state_dim + agent).setOnes();
  return x;
}

absl::StatusOr<AdvantageSummary> GbsServer::ComputeAdvantages(
    const nn::Matrix& states, const std::vector<nn::Matrix>& rewards, bool done) {
  const int n = options_.num_agents;
  if (absl::Status s = CheckIntervalStates(states, options_.state_dim, options_.rollout_envs);
      !s.ok()) {
    return s;
  }
  if (static_cast<int>(rewards.size()) != n) {
    return Invalid(absl::StrFormat(
        "GbsServer::ComputeAdvantages: rewards has %d agents, expected %d", rewards.size(), n));
  }
  std::vector<int> ids(n);
  for (int i = 0; i < n; ++i) ids[i] = i;
  return ComputeAdvantages(states, ids, rewards, done);
}

absl::StatusOr<AdvantageSummary> GbsServer::ComputeAdvantages(
    const nn::Matrix& states, const std::vector<int>& ids, const std::vector<nn::Matrix>& rewards,
    bool done) {
  const int n = options_.num_agents;
  const int k_count = options_.num_objectives;
  const int copies = options_.rollout_envs;
  if (absl::Status s = CheckIntervalStates(states, options_.state_dim, copies); !s.ok()) return s;
  const int t_count = static_cast<int>(states.cols()) / copies - 1;  // steps per copy
  const int rows = copies * t_count;                                 // an agent's samples
  if (ids.empty()) return Invalid("GbsServer::ComputeAdvantages: ids is empty");
  for (size_t j = 0; j < ids.size(); ++j) {
    if (ids[j] < 0 || ids[j] >= n || (j > 0 && ids[j] <= ids[j - 1])) {
      return Invalid(absl::StrFormat(
          "GbsServer::ComputeAdvantages: ids[%d] = %d: ids must be ascending, distinct, in [0, %d)",
          j, ids[j], n));
    }
  }
  if (rewards.size() != ids.size()) {
    return Invalid(absl::StrFormat(
        "GbsServer::ComputeAdvantages: rewards has %d agents for %d ids", rewards.size(),
        ids.size()));
  }
  const int present = static_cast<int>(ids.size());
  for (int j = 0; j < present; ++j) {
    const int i = ids[j];
    if (rewards[j].rows() != rows || rewards[j].cols() != k_count) {
      return Invalid(absl::StrFormat(
          "GbsServer::ComputeAdvantages: rewards[%d] is %d x %d, expected E T x K = %d x %d", i,
          rewards[j].rows(), rewards[j].cols(), rows, k_count));
    }
    if (absl::Status s = CheckFiniteAndBounded(
            rewards[j], kMaxMagnitude,
            [i] {
              return absl::StrFormat("GbsServer::ComputeAdvantages: rewards[%d] has a NaN/Inf", i);
            },
            [i] { return absl::StrFormat("GbsServer::ComputeAdvantages: rewards[%d]", i); });
        !s.ok()) {
      return s;
    }
  }

  // Values of V_phi before the fit, GAE per agent and copy, and the regression targets.
  const int samples = present * rows;
  nn::Matrix inputs(options_.state_dim + n, samples);  // the present agents' E T samples each
  nn::Matrix targets(k_count, samples);
  nn::Matrix values_before(k_count, samples);  // V_phi(s_t) before the fit, for explained variance
  std::vector<bool> dones(t_count, false);
  dones.back() = done;
  // ValueNorm: the critic's outputs are standardised values; V = out * sigma + mu per head, with
  // the target statistics before this interval (the identity until there are any).
  const bool value_norm = options_.normalize_values && value_stats_.count() > 0;
  const Eigen::VectorXd value_mu = value_norm ? value_stats_.Mean() : Eigen::VectorXd();
  const Eigen::VectorXd value_sigma =
      value_norm ? ValueNormSigma(value_stats_) : Eigen::VectorXd();
  rl::GaeOptions gae_options{.gamma = options_.gamma, .lambda = options_.gae_lambda};
  AdvantageSummary out;
  out.advantages.reserve(present);
  nn::Matrix copy_rewards;  // copy c's T x K rewards (with copies)
  for (int j = 0; j < present; ++j) {
    const nn::Matrix x = CriticInput(states, ids[j]);
    nn::Matrix values = critic_.Forward(x).transpose();  // E (T + 1) x K
    if (value_norm) {
      values = (values.array().rowwise() * value_sigma.transpose().cast<nn::Scalar>().array())
                   .rowwise() +
               value_mu.transpose().cast<nn::Scalar>().array();
    }
    nn::Matrix advantages(rows, k_count);
    for (int c = 0; c < copies; ++c) {
      // Copy c's steps are rows c, c + E, ... of the agent's rewards (one copy: all of them).
      const nn::Matrix* r = &rewards[j];
      if (copies > 1) {
        copy_rewards.resize(t_count, k_count);
        for (int t = 0; t < t_count; ++t) copy_rewards.row(t) = rewards[j].row(t * copies + c);
        r = &copy_rewards;
      }
      const int first = c * (t_count + 1);  // copy c's first column of states / row of values
      absl::StatusOr<rl::GaeResult> gae =
          rl::VectorGae(*r, values.middleRows(first, t_count + 1), dones, gae_options);
      if (!gae.ok()) return gae.status();
      if (copies > 1) {
        for (int t = 0; t < t_count; ++t) {
          advantages.row(t * copies + c) = gae->advantages.row(t);
        }
      } else {
        advantages = std::move(gae->advantages);
      }
      const int col = j * rows + c * t_count;
      inputs.middleCols(col, t_count) = x.middleCols(first, t_count);
      targets.middleCols(col, t_count) = gae->returns.transpose();
      values_before.middleCols(col, t_count) = values.middleRows(first, t_count).transpose();
    }
    out.advantages.push_back(std::move(advantages));
  }
  out.explained_variance = ExplainedVariance(targets, values_before);
  // ValueNorm: the targets' statistics take this interval's returns, and the critic regresses the
  // returns standardised with them.
  align::RewardStats value_stats = value_stats_;
  if (options_.normalize_values) {
    if (absl::Status s = value_stats.Update(targets.transpose().cast<double>()); !s.ok()) return s;
    const Eigen::VectorXd mu = value_stats.Mean();
    const Eigen::VectorXd sigma = ValueNormSigma(value_stats);
    targets = ((targets.cast<double>().colwise() - mu).array().colwise() / sigma.array())
                  .matrix()
                  .cast<nn::Scalar>();
  }

  // Fit a copy of the critic; commit only when everything succeeded.
  nn::Mlp critic = critic_;
  nn::Adam adam = critic_adam_;
  Rng rng = Rng::Stream(options_.seed, "critic_minibatches").Child(num_critic_fits_);
  out.value_loss_before = nn::ValueLoss(critic.Forward(inputs), targets, nullptr);
  nn::MlpCache cache;
  nn::Matrix dv;
  nn::Vector grad(critic.num_params());
  for (int epoch = 0; epoch < options_.critic_epochs; ++epoch) {
    for (const std::vector<int>& mb :
         rl::MinibatchIndices(samples, options_.critic_minibatch, rng)) {
      nn::Matrix xb(inputs.rows(), mb.size()), yb(k_count, mb.size());
      for (size_t b = 0; b < mb.size(); ++b) {
        xb.col(b) = inputs.col(mb[b]);
        yb.col(b) = targets.col(mb[b]);
      }
      const nn::Matrix& v = critic.Forward(xb, &cache);
      nn::ValueLoss(v, yb, &dv);
      grad.setZero();
      critic.Backward(cache, dv, &grad);
      ClipNorm(options_.critic_max_grad_norm, &grad);
      adam.StepInPlace(grad, critic.mutable_params());
      ++out.critic_steps;
    }
  }
  out.value_loss_after = nn::ValueLoss(critic.Forward(inputs), targets, nullptr);
  if (!nn::AllFinite(critic.params())) {
    // Bounded inputs keep Adam's steps finite; if the critic still diverges, the interval's
    // inputs did it (nothing is applied): the caller's condition, not a server fault.
    return absl::FailedPreconditionError(
        "GbsServer::ComputeAdvantages: the interval's states and rewards made the critic diverge "
        "(NaN/Inf); nothing applied");
  }
  critic_ = std::move(critic);
  critic_adam_ = std::move(adam);
  value_stats_ = std::move(value_stats);
  ++num_critic_fits_;
  interval_reset_pending_ = true;
  return out;
}

absl::StatusOr<RoundResult> GbsServer::ApplyRound(const std::vector<align::ClientUpdate>& updates,
                                                  const std::vector<LocalDiagnostics>& diagnostics) {
  const Eigen::Index p = actor_.num_params();
  if (updates.empty()) return Invalid("GbsServer::ApplyRound: updates is empty");
  for (size_t j = 0; j < updates.size(); ++j) {
    const align::ClientUpdate& u = updates[j];
    if (u.client_id < 0 || u.client_id >= options_.num_agents) {
      return Invalid(absl::StrFormat("GbsServer::ApplyRound: updates[%d].client_id %d outside [0, %d)",
                                     j, u.client_id, options_.num_agents));
    }
    if (u.g.size() != p) {
      return Invalid(absl::StrFormat(
          "GbsServer::ApplyRound: updates[%d].g (client %d) has %d entries, the actor has %d", j,
          u.client_id, u.g.size(), p));
    }
    if (absl::Status s = CheckFiniteAndBounded(
            u.g, kMaxMagnitude,
            [&] {
              return absl::StrFormat("GbsServer::ApplyRound: updates[%d].g (client %d) has a NaN/Inf",
                                     j, u.client_id);
            },
            [&] {
              return absl::StrFormat("GbsServer::ApplyRound: updates[%d].g (client %d)", j,
                                     u.client_id);
            });
        !s.ok()) {
      return s;
    }
  }
  // The uploads' sizes and values are checked above: only their ids' order is left to find.
  absl::StatusOr<std::vector<int>> order = align::OrderByClientId(updates);
  if (!order.ok()) return Invalid(absl::StrCat("GbsServer::ApplyRound: updates: ", order.status().message()));
  std::vector<const LocalDiagnostics*> diag_of(options_.num_agents, nullptr);
  if (!diagnostics.empty()) {
    if (diagnostics.size() != updates.size()) {
      return Invalid("GbsServer::ApplyRound: diagnostics must be empty or one per update");
    }
    for (const LocalDiagnostics& d : diagnostics) {
      if (d.client_id < 0 || d.client_id >= options_.num_agents || diag_of[d.client_id] != nullptr) {
        return Invalid(absl::StrFormat("GbsServer::ApplyRound: diagnostics.client_id %d is invalid",
                                       d.client_id));
      }
      diag_of[d.client_id] = &d;
    }
    for (const align::ClientUpdate& u : updates) {
      if (diag_of[u.client_id] == nullptr) {
        return Invalid(absl::StrFormat(
            "GbsServer::ApplyRound: diagnostics has no entry for client %d", u.client_id));
      }
    }
  }

  // Stage 2: spatial aggregation (eqs. 19-21) or FedAvg, clients in id order.
  absl::StatusOr<align::Aggregate> agg =
      method_.aggregation == AggregationMode::kCosine
          ? align::CosineAggregate(updates, {.delta = options_.cosine_delta})
          : align::FedAvg(updates);
  if (!agg.ok()) return agg.status();

  RoundResult result;
  RoundSummary& s = result.summary;
  s.round = num_rounds_;
  s.client_ids = agg->client_ids;
  s.weights.assign(agg->weights.begin(), agg->weights.end());
  s.cosines.assign(agg->cosines.begin(), agg->cosines.end());
  for (int j : *order) {
    s.client_grad_norms.push_back(updates[j].g.norm());
    if (!diagnostics.empty()) {
      const LocalDiagnostics& d = *diag_of[updates[j].client_id];
      s.conflicting_pairs.push_back(d.conflicting_pairs);
      s.conflicts_resolved.push_back(d.conflicts_resolved);
      s.entropies.push_back(d.entropy);
      s.approx_kls.push_back(d.approx_kl);
      s.clip_fractions.push_back(d.clip_fraction);
      s.objective_grad_norms.emplace_back(
          d.objective_grad_norms.data(),
          d.objective_grad_norms.data() + d.objective_grad_norms.size());
    }
  }
  s.g_agg_norm = agg->g_agg.norm();

  // The loss gradient the optimiser sees: g_agg plus the EWC penalty gradient.
  const nn::Vector* g = &agg->g_agg;
  const nn::Vector& theta = actor_.params();
  if (method_.ewc && ewc_.num_tasks() > 0) {
    absl::StatusOr<nn::Vector> ewc_grad = ewc_.Gradient(theta);
    absl::StatusOr<nn::Scalar> penalty = ewc_.Penalty(theta);
    if (!ewc_grad.ok()) return ewc_grad.status();
    if (!penalty.ok()) return penalty.status();
    s.ewc_penalty = *penalty;
    s.ewc_grad_norm = ewc_grad->norm();
    round_g_ = agg->g_agg + *ewc_grad;
    g = &round_g_;
  }
  // Gradient-norm clipping of the loss gradient the optimiser sees (training.actor_max_grad_norm).
  if (options_.actor_max_grad_norm > 0 && g->norm() > options_.actor_max_grad_norm) {
    if (g != &round_g_) round_g_ = *g;
    ClipNorm(options_.actor_max_grad_norm, &round_g_);
    g = &round_g_;
  }

  // The Adam step, then Stage 3 on the step actually taken (SPEC 8): u = -dtheta / lr, project
  // (eq. 22), dtheta = -lr u.
  // On a copy of the optimiser (copied into kept storage); committed by a swap.
  round_adam_ = actor_adam_;
  round_adam_.Step(*g, &round_dtheta_);
  nn::Vector& dtheta = round_dtheta_;
  const nn::Scalar lr = options_.actor_lr;
  s.update_norm_before = dtheta.norm() / lr;
  s.update_norm_after = s.update_norm_before;
  if (method_.temporal != TemporalMode::kNone && !anchors_.empty()) {
    const nn::Vector u = -dtheta / lr;
    absl::StatusOr<align::ProjectionSummary> proj =
        align::ProjectUpdate(anchors_, u, ProjectionOf(method_, options_));
    if (!proj.ok()) return proj.status();
    dtheta = -lr * proj->u;
    s.update_norm_after = proj->u.norm();
    s.anchor_dot_before.assign(proj->dot_before.begin(), proj->dot_before.end());
    s.anchor_dot_after.assign(proj->dot_after.begin(), proj->dot_after.end());
    s.num_projections = proj->num_projections;
    for (int j = 0; j < anchors_.size(); ++j) {
      s.anchor_norms.push_back(std::sqrt(anchors_.SquaredNorms()[j]));
    }
  }
  s.step_norm = dtheta.norm();
  nn::Vector theta_new = theta + dtheta;
  if (!nn::AllFinite(theta_new)) {
    return absl::FailedPreconditionError(
        "GbsServer::ApplyRound: the round's gradients give a non-finite actor step; nothing applied");
  }

  // Commit.
  actor_.set_params(theta_new);
  std::swap(actor_adam_, round_adam_);
  ++num_rounds_;
  if (interval_reset_pending_) {
    interval_g_sum_.setZero();
    interval_rounds_ = 0;
    interval_reset_pending_ = false;
  }
  interval_g_sum_ += agg->g_agg;
  ++interval_rounds_;
  result.actor_params = std::move(theta_new);
  return result;
}

absl::StatusOr<TaskEndSummary> GbsServer::EndTask(std::string_view task,
                                                  const std::vector<align::DiagonalFisher>& fishers) {
  if (task.empty()) return Invalid("GbsServer::EndTask: task name is empty");
  // The memory holds at most one anchor / EWC task per task of the chain (max_tasks).
  const int stored = std::max(method_.temporal != TemporalMode::kNone ? anchors_.size() : 0,
                              method_.ewc ? ewc_.num_tasks() : 0);
  if (options_.max_tasks > 0 && stored >= options_.max_tasks) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "GbsServer::EndTask: task \"%s\": %d tasks already closed, the chain has %d (max_tasks)",
        std::string(task), stored, options_.max_tasks));
  }
  const Eigen::Index p = actor_.num_params();
  TaskEndSummary out;
  out.task = std::string(task);

  align::AnchorMemory anchors = anchors_;
  if (method_.temporal != TemporalMode::kNone) {
    if (interval_rounds_ == 0) {
      return absl::FailedPreconditionError(
          "GbsServer::EndTask: no federated round to extract the anchor from");
    }
    const nn::Vector anchor = interval_g_sum_ / static_cast<nn::Scalar>(interval_rounds_);
    if (absl::Status st = anchors.Add(task, anchor); !st.ok()) {
      return Invalid(absl::StrCat("GbsServer::EndTask: anchor: ", st.message()));
    }
    out.anchor_stored = true;
    out.anchor_norm = std::sqrt(anchors.SquaredNorms()[anchors.size() - 1]);
    out.anchor_rounds = static_cast<int>(interval_rounds_);
  }
  out.num_anchors = anchors.size();

  align::Ewc ewc = ewc_;
  if (method_.ewc) {
    align::DiagonalFisher merged(p);
    for (size_t j = 0; j < fishers.size(); ++j) {
      if (fishers[j].num_params() != p) {
        return Invalid(absl::StrFormat("GbsServer::EndTask: fishers[%d] has %d parameters, not %d",
                                       j, fishers[j].num_params(), p));
      }
      if (absl::Status st = merged.Merge(fishers[j]); !st.ok()) return st;
    }
    if (merged.count() == 0) {
      return absl::FailedPreconditionError("GbsServer::EndTask: EWC needs Fisher samples");
    }
    absl::StatusOr<nn::Vector> f = merged.Mean();
    if (!f.ok()) return f.status();
    if (absl::Status st = ewc.Consolidate(task, actor_.params(), *f); !st.ok()) {
      return Invalid(absl::StrCat("GbsServer::EndTask: ewc: ", st.message()));
    }
    out.ewc_consolidated = true;
    out.fisher_samples = merged.count();
  }
  out.ewc_tasks = ewc.num_tasks();
  anchors_ = std::move(anchors);
  ewc_ = std::move(ewc);
  if (options_.gdpo_memory == GdpoMemory::kPerTask) {
    global_stats_ = align::RewardStats(options_.num_objectives);
  }
  return out;
}

std::string GbsServer::Save() const {
  std::string out;
  nn::AppendString(&out, kCheckpointTag);
  nn::AppendString(&out, method_.name);
  for (int64_t v : {int64_t{options_.num_agents}, int64_t{options_.obs_dim},
                    int64_t{options_.state_dim}, int64_t{options_.num_actions},
                    int64_t{options_.num_objectives}}) {
    nn::AppendInt(&out, v);
  }
  nn::AppendInt(&out, static_cast<int64_t>(options_.seed));
  nn::AppendVector(&out, actor_.params());
  nn::AppendVector(&out, actor_adam_.m());
  nn::AppendVector(&out, actor_adam_.v());
  nn::AppendInt(&out, actor_adam_.t());
  nn::AppendVector(&out, critic_.params());
  nn::AppendVector(&out, critic_adam_.m());
  nn::AppendVector(&out, critic_adam_.v());
  nn::AppendInt(&out, critic_adam_.t());
  global_stats_.AppendTo(&out);
  anchors_.AppendTo(&out);
  ewc_.AppendTo(&out);
  nn::AppendInt(&out, num_rounds_);
  nn::AppendInt(&out, num_critic_fits_);
  nn::AppendVector(&out, interval_g_sum_);
  nn::AppendInt(&out, interval_rounds_);
  nn::AppendInt(&out, interval_reset_pending_ ? 1 : 0);
  AppendOptionalStats(obs_stats_, &out);
  AppendOptionalStats(value_stats_, &out);
  return out;
}

absl::Status GbsServer::Restore(std::string_view data) {
  auto fail = [](absl::string_view why) {
    return absl::InvalidArgumentError(absl::StrCat("GbsServer::Restore: ", why));
  };
  std::string_view in = data;
  absl::StatusOr<std::string> tag = nn::ReadString(&in);
  if (!tag.ok()) return fail(tag.status().message());
  if (*tag != kCheckpointTag && *tag != kCheckpointTagV1) return fail("not a GbsServer checkpoint");
  const bool v1 = *tag == kCheckpointTagV1;
  absl::StatusOr<std::string> name = nn::ReadString(&in);
  if (!name.ok()) return fail(name.status().message());
  if (*name != method_.name) {
    return fail(absl::StrFormat("checkpoint of method '%s', this server runs '%s'", *name,
                                method_.name));
  }
  const int64_t expected[5] = {options_.num_agents, options_.obs_dim, options_.state_dim,
                               options_.num_actions, options_.num_objectives};
  constexpr const char* kShapeNames[5] = {"number of agents", "observation size", "state size",
                                           "number of actions", "number of objectives"};
  for (int k = 0; k < 5; ++k) {
    absl::StatusOr<int64_t> v = nn::ReadInt(&in);
    if (!v.ok()) return fail(v.status().message());
    if (*v != expected[k]) {
      return fail(absl::StrFormat("the checkpoint's %s is %d, this server's is %d", kShapeNames[k],
                                  *v, expected[k]));
    }
  }
  absl::StatusOr<int64_t> seed = nn::ReadInt(&in);
  if (!seed.ok()) return fail(seed.status().message());
  // Reads one network and its Adam state into copies.
  auto read_net = [&](const nn::Mlp& net, const nn::Adam& adam, nn::Mlp* net_out,
                      nn::Adam* adam_out) -> absl::Status {
    absl::StatusOr<nn::Vector> params = nn::ReadVector(&in);
    if (!params.ok()) return fail(params.status().message());
    absl::StatusOr<nn::Vector> m = nn::ReadVector(&in);
    if (!m.ok()) return fail(m.status().message());
    absl::StatusOr<nn::Vector> v = nn::ReadVector(&in);
    if (!v.ok()) return fail(v.status().message());
    absl::StatusOr<int64_t> t = nn::ReadInt(&in);
    if (!t.ok()) return fail(t.status().message());
    if (params->size() != net.num_params() || !nn::AllFinite(*params)) {
      return fail("network parameters of the wrong size or not finite");
    }
    nn::Adam restored(adam.size(), adam.options());
    if (absl::Status s = restored.Restore(*m, *v, *t); !s.ok()) return fail(s.message());
    *net_out = net;
    net_out->set_params(*params);
    *adam_out = std::move(restored);
    return absl::OkStatus();
  };
  nn::Mlp actor = actor_, critic = critic_;
  nn::Adam actor_adam = actor_adam_, critic_adam = critic_adam_;
  if (absl::Status s = read_net(actor_, actor_adam_, &actor, &actor_adam); !s.ok()) return s;
  if (absl::Status s = read_net(critic_, critic_adam_, &critic, &critic_adam); !s.ok()) return s;
  absl::StatusOr<align::RewardStats> stats = align::RewardStats::Parse(&in);
  if (!stats.ok()) return fail(stats.status().message());
  if (stats->num_objectives() != options_.num_objectives) return fail("statistics of the wrong K");
  absl::StatusOr<align::AnchorMemory> anchors = align::AnchorMemory::Parse(&in);
  if (!anchors.ok()) return fail(anchors.status().message());
  if (!anchors->empty() && anchors->dimension() != actor_.num_params()) {
    return fail("anchors of the wrong dimension");
  }
  absl::StatusOr<align::Ewc> ewc = align::Ewc::Parse(&in);
  if (!ewc.ok()) return fail(ewc.status().message());
  if (ewc->num_tasks() > 0 && ewc->num_params() != actor_.num_params()) {
    return fail("EWC tasks of the wrong dimension");
  }
  int64_t counters[2];
  for (int64_t& c : counters) {
    absl::StatusOr<int64_t> v = nn::ReadInt(&in);
    if (!v.ok()) return fail(v.status().message());
    if (*v < 0) return fail("negative counter");
    c = *v;
  }
  absl::StatusOr<nn::Vector> g_sum = nn::ReadVector(&in);
  if (!g_sum.ok()) return fail(g_sum.status().message());
  if (g_sum->size() != actor_.num_params() || !nn::AllFinite(*g_sum)) {
    return fail("anchor accumulator of the wrong size or not finite");
  }
  absl::StatusOr<int64_t> rounds = nn::ReadInt(&in);
  if (!rounds.ok()) return fail(rounds.status().message());
  absl::StatusOr<int64_t> pending = nn::ReadInt(&in);
  if (!pending.ok()) return fail(pending.status().message());
  if (*rounds < 0 || (*pending != 0 && *pending != 1)) return fail("bad interval counters");
  align::RewardStats obs_stats(obs_stats_.num_objectives());
  align::RewardStats value_stats(value_stats_.num_objectives());
  if (!v1) {
    for (align::RewardStats* st : {&obs_stats, &value_stats}) {
      absl::StatusOr<align::RewardStats> read = ParseOptionalStats(&in);
      if (!read.ok()) return fail(read.status().message());
      // Kept whatever its size: a size other than this server's is refused below, naming the key
      // (nothing is committed before).
      *st = std::move(*read);
    }
  }
  // A checkpoint written with the other training.normalize_observations / normalize_values (or a
  // v1 one, which has neither) would run its actor or critic on inputs of another scale.
  if (obs_stats.num_objectives() != obs_stats_.num_objectives() ||
      (v1 && options_.normalize_observations)) {
    return fail(absl::StrFormat(
        "the checkpoint was written with training.normalize_observations %s, this server has it %s",
        options_.normalize_observations ? "off" : "on",
        options_.normalize_observations ? "on" : "off"));
  }
  if (value_stats.num_objectives() != value_stats_.num_objectives() ||
      (v1 && options_.normalize_values)) {
    return fail(absl::StrFormat(
        "the checkpoint was written with training.normalize_values %s, this server has it %s",
        options_.normalize_values ? "off" : "on", options_.normalize_values ? "on" : "off"));
  }
  if (!in.empty()) return fail("trailing bytes");

  options_.seed = static_cast<uint64_t>(*seed);  // the run's streams continue, whatever seed built us
  actor_ = std::move(actor);
  critic_ = std::move(critic);
  actor_adam_ = std::move(actor_adam);
  critic_adam_ = std::move(critic_adam);
  global_stats_ = std::move(*stats);
  obs_stats_ = std::move(obs_stats);
  value_stats_ = std::move(value_stats);
  anchors_ = std::move(*anchors);
  ewc_ = std::move(*ewc);
  num_rounds_ = counters[0];
  num_critic_fits_ = counters[1];
  interval_g_sum_ = std::move(*g_sum);
  interval_rounds_ = *rounds;
  interval_reset_pending_ = *pending == 1;
  return absl::OkStatus();
}

}  // namespace scfl::experiment
