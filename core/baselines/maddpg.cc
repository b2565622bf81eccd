#include "core/baselines/maddpg.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_format.h"
#include "core/align/fedavg.h"
#include "core/nn/categorical.h"
#include "core/nn/check.h"
#include "core/nn/serialize.h"

namespace scfl::baselines {
namespace {

using nn::Matrix;
using nn::Mlp;
using nn::MlpCache;
using nn::Scalar;
using nn::Vector;

constexpr std::string_view kCheckpointTag = "scfl.FedMaddpg.v1";

nn::MlpSpec ActorSpec(const FedMaddpgOptions& o) {
  return nn::MlpSpec{.input = o.obs_dim,
                     .hidden = o.actor_hidden,
                     .output = o.num_actions,
                     .activation = o.activation,
                     .output_gain = 0.01};  // near-uniform initial policy
}

nn::MlpSpec CriticSpec(const FedMaddpgOptions& o) {
  return nn::MlpSpec{.input = o.state_dim + o.num_agents * o.num_actions,
                     .hidden = o.critic_hidden,
                     .output = 1,
                     .activation = o.activation,
                     .output_gain = 1.0};
}

// theta' <- (1 - tau) theta' + tau theta.
void Polyak(const Mlp& online, Scalar tau, Mlp* target) {
  target->set_params((1.0 - tau) * target->params() + tau * online.params());
}

// Reads an Adam state (m, v, t) into a copy of `adam`.
absl::StatusOr<nn::Adam> ReadAdam(std::string_view* in, const nn::Adam& adam,
                                  std::string_view what) {
  absl::StatusOr<Vector> m =
      nn::ReadVectorOfSize(in, adam.size(), "FedMaddpg checkpoint: " + std::string(what));
  if (!m.ok()) return m.status();
  absl::StatusOr<Vector> v =
      nn::ReadVectorOfSize(in, adam.size(), "FedMaddpg checkpoint: " + std::string(what));
  if (!v.ok()) return v.status();
  absl::StatusOr<int64_t> t = nn::ReadInt(in);
  if (!t.ok()) return t.status();
  nn::Adam restored = adam;
  if (absl::Status s = restored.Restore(*m, *v, *t); !s.ok()) return s;
  return restored;
}

void AppendAdam(std::string* out, const nn::Adam& adam) {
  nn::AppendVector(out, adam.m());
  nn::AppendVector(out, adam.v());
  nn::AppendInt(out, adam.t());
}

}  // namespace

absl::Status Validate(const FedMaddpgOptions& o) {
  auto bad = [](std::string_view field, std::string_view why) {
    return absl::InvalidArgumentError(absl::StrFormat("FedMaddpgOptions.%s: %s", field, why));
  };
  if (o.num_agents < 1) return bad("num_agents", "must be >= 1");
  if (o.obs_dim < 1) return bad("obs_dim", "must be >= 1");
  if (o.state_dim < 1) return bad("state_dim", "must be >= 1");
  if (o.num_actions < 2) return bad("num_actions", "must be >= 2");
  for (int h : o.actor_hidden) {
    if (h < 1) return bad("actor_hidden", "widths must be >= 1");
  }
  for (int h : o.critic_hidden) {
    if (h < 1) return bad("critic_hidden", "widths must be >= 1");
  }
  if (!(o.actor_lr > 0.0 && std::isfinite(o.actor_lr))) return bad("actor_lr", "must be > 0");
  if (!(o.critic_lr > 0.0 && std::isfinite(o.critic_lr))) return bad("critic_lr", "must be > 0");
  if (!(o.gamma >= 0.0 && o.gamma <= 1.0)) return bad("gamma", "must be in [0, 1]");
  if (!(o.tau_polyak > 0.0 && o.tau_polyak <= 1.0)) return bad("tau_polyak", "must be in (0, 1]");
  if (!(o.temperature > 0.0 && std::isfinite(o.temperature))) {
    return bad("temperature", "must be > 0");
  }
  if (!(o.logit_l2 >= 0.0 && std::isfinite(o.logit_l2))) return bad("logit_l2", "must be >= 0");
  if (o.batch_size < 1) return bad("batch_size", "must be >= 1");
  if (o.replay_capacity < o.batch_size) return bad("replay_capacity", "must be >= batch_size");
  if (o.warmup < 0 || o.warmup > o.replay_capacity) {
    return bad("warmup", "must be in [0, replay_capacity]");
  }
  return absl::OkStatus();
}

Matrix OneHot(const std::vector<int>& actions, int num_actions) {
  Matrix y = Matrix::Zero(num_actions, static_cast<Eigen::Index>(actions.size()));
  for (size_t b = 0; b < actions.size(); ++b) {
    SCFL_NN_CHECK(actions[b] >= 0 && actions[b] < num_actions, "OneHot: action out of range");
    y(actions[b], static_cast<Eigen::Index>(b)) = 1.0;
  }
  return y;
}

Scalar GumbelNoise(double u) { return static_cast<Scalar>(-std::log(-std::log(u))); }

Matrix SampleGumbel(int rows, int cols, Rng& rng) {
  Matrix g(rows, cols);
  for (Eigen::Index j = 0; j < g.cols(); ++j) {
    for (Eigen::Index i = 0; i < g.rows(); ++i) {
      double u = rng.Uniform();  // in [0, 1 - 2^-53]
      while (u == 0.0) u = rng.Uniform();  // (0, 1): -log(-log u) finite
      g(i, j) = GumbelNoise(u);
    }
  }
  return g;
}

Matrix GumbelSoftmax(const Matrix& logits, const Matrix& gumbel, Scalar temperature) {
  SCFL_NN_CHECK(logits.rows() == gumbel.rows() && logits.cols() == gumbel.cols(),
                "GumbelSoftmax: logits and noise differ in shape");
  Matrix y = (logits + gumbel) / temperature;
  for (Eigen::Index b = 0; b < y.cols(); ++b) {
    y.col(b).array() = (y.col(b).array() - y.col(b).maxCoeff()).exp();
    y.col(b) /= y.col(b).sum();
  }
  return y;
}

Matrix GumbelSoftmaxBackward(const Matrix& y, const Matrix& dy, Scalar temperature) {
  const nn::RowVector ydy = (y.array() * dy.array()).colwise().sum();
  return (y.array() * (dy.rowwise() - ydy).array()).matrix() / temperature;
}

Matrix CriticInput(const Matrix& state, const std::vector<Matrix>& actions) {
  SCFL_NN_CHECK(!actions.empty(), "CriticInput: no agents");
  const Eigen::Index a = actions.front().rows();
  Matrix x(state.rows() + static_cast<Eigen::Index>(actions.size()) * a, state.cols());
  x.topRows(state.rows()) = state;
  for (size_t j = 0; j < actions.size(); ++j) {
    SCFL_NN_CHECK(actions[j].rows() == a && actions[j].cols() == state.cols(),
                  "CriticInput: action block shape");
    x.middleRows(state.rows() + static_cast<Eigen::Index>(j) * a, a) = actions[j];
  }
  return x;
}

Vector CriticTargets(const Mlp& target_actor, const Mlp& target_critic, const MaddpgBatch& batch,
                     Scalar gamma) {
  const int num_actions = target_actor.spec().output;
  std::vector<Matrix> next_actions(batch.next_obs.size());
  for (size_t j = 0; j < batch.next_obs.size(); ++j) {
    const Matrix z = target_actor.Forward(batch.next_obs[j]);
    std::vector<int> greedy(z.cols());
    for (Eigen::Index b = 0; b < z.cols(); ++b) greedy[b] = nn::Greedy(z.col(b));
    next_actions[j] = OneHot(greedy, num_actions);
  }
  const Matrix q_next = target_critic.Forward(CriticInput(batch.next_state, next_actions));
  // y = r + gamma (1 - done) Q'(s', a')
  return batch.reward.array() +
         gamma * (1.0 - batch.done.array()) * q_next.row(0).transpose().array();
}

LossAndGradient CriticLoss(const Mlp& critic, const MaddpgBatch& batch, const Vector& targets) {
  SCFL_NN_CHECK(targets.size() == batch.size(), "CriticLoss: one target per sample");
  const int num_actions = (critic.spec().input - static_cast<int>(batch.state.rows())) /
                          static_cast<int>(batch.actions.size());
  std::vector<Matrix> actions(batch.actions.size());
  for (size_t j = 0; j < actions.size(); ++j) actions[j] = OneHot(batch.actions[j], num_actions);
  MlpCache cache;
  const Matrix q = critic.Forward(CriticInput(batch.state, actions), &cache);
  const nn::RowVector td = q.row(0) - targets.transpose();  // Q - y
  const Scalar b = static_cast<Scalar>(batch.size());
  LossAndGradient out;
  out.loss = 0.5 * td.squaredNorm() / b;  // 1/2 mean (Q - y)^2
  out.q_mean = q.mean();
  out.gradient = Vector::Zero(critic.num_params());
  critic.Backward(cache, td / b, &out.gradient);  // dL/dQ = (Q - y) / B
  return out;
}

LossAndGradient ActorLoss(const Mlp& actor, const Mlp& critic, const MaddpgBatch& batch, int agent,
                          const Matrix& gumbel, Scalar temperature, Scalar logit_l2) {
  const int n = static_cast<int>(batch.obs.size());
  SCFL_NN_CHECK(agent >= 0 && agent < n, "ActorLoss: agent out of range");
  const int num_actions = actor.spec().output;
  const Eigen::Index state_dim = batch.state.rows();
  const Scalar b = static_cast<Scalar>(batch.size());

  MlpCache actor_cache;
  const Matrix z = actor.Forward(batch.obs[agent], &actor_cache);  // logits z_i
  const Matrix y = GumbelSoftmax(z, gumbel, temperature);         // relaxed a_i
  std::vector<Matrix> actions(n);
  for (int j = 0; j < n; ++j) {
    actions[j] = j == agent ? y : OneHot(batch.actions[j], num_actions);
  }
  MlpCache critic_cache;
  const Matrix q = critic.Forward(CriticInput(batch.state, actions), &critic_cache);

  const Scalar penalty_scale = logit_l2 / (static_cast<Scalar>(num_actions) * b);
  LossAndGradient out;
  out.q_mean = q.mean();
  out.loss = -out.q_mean + penalty_scale * z.squaredNorm();  // -mean Q + l2 mean(z^2)

  // dL/dQ = -1/B, back through the critic to its input, then the relaxation, then the actor.
  Vector critic_grad = Vector::Zero(critic.num_params());  // unused: the critic is held fixed
  Matrix dx;
  critic.Backward(critic_cache, Matrix::Constant(1, q.cols(), -1.0 / b), &critic_grad, &dx);
  const Matrix dy = dx.middleRows(state_dim + static_cast<Eigen::Index>(agent) * num_actions,
                                  num_actions);
  const Matrix dz = GumbelSoftmaxBackward(y, dy, temperature) + 2.0 * penalty_scale * z;
  out.gradient = Vector::Zero(actor.num_params());
  actor.Backward(actor_cache, dz, &out.gradient);
  return out;
}

FedMaddpg::FedMaddpg(const FedMaddpgOptions& options, Mlp actor, Mlp critic,
                     MaddpgReplayBuffer replay)
    : options_(options),
      actor_(actor),
      critic_(critic),
      target_actor_(std::move(actor)),
      target_critic_(std::move(critic)),
      actor_adam_(actor_.num_params(), nn::AdamOptions{.lr = options.actor_lr}),
      critic_adam_(critic_.num_params(), nn::AdamOptions{.lr = options.critic_lr}),
      replay_(std::move(replay)) {}

absl::StatusOr<FedMaddpg> FedMaddpg::Create(const FedMaddpgOptions& options, Rng& rng) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  absl::StatusOr<MaddpgReplayBuffer> replay =
      MaddpgReplayBuffer::Create(options.replay_capacity, options.num_agents, options.obs_dim,
                                 options.state_dim, options.num_actions);
  if (!replay.ok()) return replay.status();
  Mlp actor(ActorSpec(options), rng);
  Mlp critic(CriticSpec(options), rng);
  return FedMaddpg(options, std::move(actor), std::move(critic), *std::move(replay));
}

int FedMaddpg::Act(const Eigen::Ref<const Vector>& obs, bool explore, Rng& rng) const {
  SCFL_NN_CHECK(obs.size() == options_.obs_dim, "Act: observation size != obs_dim");
  const Matrix z = actor_.Forward(Matrix(obs));
  return explore ? nn::Sample(z.col(0), rng) : nn::Greedy(z.col(0));
}

std::vector<int> FedMaddpg::ActAll(const Matrix& obs, bool explore, Rng& rng) const {
  std::vector<int> actions(obs.cols());
  for (Eigen::Index i = 0; i < obs.cols(); ++i) actions[i] = Act(obs.col(i), explore, rng);
  return actions;
}

absl::Status FedMaddpg::Store(const MaddpgTransition& t) { return replay_.Add(t); }

absl::StatusOr<MaddpgDiagnostics> FedMaddpg::Update(Rng& rng) {
  MaddpgDiagnostics d;
  if (replay_.size() < std::max(options_.warmup, options_.batch_size)) return d;
  const MaddpgBatch batch = replay_.Sample(options_.batch_size, rng);

  // Both gradients at the current networks, so a failure below leaves everything untouched.
  const Vector y = CriticTargets(target_actor_, target_critic_, batch, options_.gamma);
  const LossAndGradient critic = CriticLoss(critic_, batch, y);
  std::vector<align::ClientUpdate> uploads(options_.num_agents);
  Scalar actor_loss = 0.0;
  for (int i = 0; i < options_.num_agents; ++i) {
    const Matrix g = SampleGumbel(options_.num_actions, batch.size(), rng);
    LossAndGradient local = ActorLoss(actor_, critic_, batch, i, g, options_.temperature,
                                      options_.logit_l2);
    actor_loss += local.loss / options_.num_agents;
    uploads[i] = align::ClientUpdate{.client_id = i, .g = std::move(local.gradient)};
  }
  if (!critic.gradient.allFinite() || !std::isfinite(critic.loss)) {
    return absl::InternalError("FedMaddpg::Update: non-finite critic loss or gradient");
  }
  absl::StatusOr<align::Aggregate> actor_grad = align::FedAvg(uploads);  // the GBS's FedAvg
  if (!actor_grad.ok()) {
    return absl::InternalError(
        absl::StrFormat("FedMaddpg::Update: actor aggregation failed: %s",
                        actor_grad.status().message()));
  }

  critic_adam_.StepInPlace(critic.gradient, critic_.mutable_params());
  actor_adam_.StepInPlace(actor_grad->g_agg, actor_.mutable_params());
  Polyak(actor_, options_.tau_polyak, &target_actor_);
  Polyak(critic_, options_.tau_polyak, &target_critic_);
  ++num_updates_;

  d.updated = true;
  d.critic_loss = critic.loss;
  d.actor_loss = actor_loss;
  d.q_mean = critic.q_mean;
  d.target_mean = y.mean();
  d.critic_grad_norm = critic.gradient.norm();
  d.actor_grad_norm = actor_grad->g_agg.norm();
  return d;
}

std::string FedMaddpg::Save() const {
  std::string out;
  nn::AppendString(&out, kCheckpointTag);
  for (int64_t v : {static_cast<int64_t>(options_.num_agents), int64_t{options_.obs_dim},
                    int64_t{options_.state_dim}, int64_t{options_.num_actions},
                    static_cast<int64_t>(actor_.num_params()),
                    static_cast<int64_t>(critic_.num_params())}) {
    nn::AppendInt(&out, v);
  }
  nn::AppendVector(&out, actor_.params());
  nn::AppendVector(&out, critic_.params());
  nn::AppendVector(&out, target_actor_.params());
  nn::AppendVector(&out, target_critic_.params());
  AppendAdam(&out, actor_adam_);
  AppendAdam(&out, critic_adam_);
  nn::AppendInt(&out, num_updates_);
  replay_.AppendTo(&out);
  return out;
}

absl::Status FedMaddpg::Restore(std::string_view data) {
  absl::StatusOr<std::string> tag = nn::ReadString(&data);
  if (!tag.ok()) return tag.status();
  if (*tag != kCheckpointTag) {
    return absl::InvalidArgumentError(
        absl::StrFormat("FedMaddpg checkpoint: tag '%s', expected '%s'", *tag, kCheckpointTag));
  }
  const int64_t expected[6] = {options_.num_agents, options_.obs_dim, options_.state_dim,
                               options_.num_actions, actor_.num_params(), critic_.num_params()};
  constexpr const char* kNames[6] = {"num_agents", "obs_dim", "state_dim",
                                     "num_actions", "actor params", "critic params"};
  for (int k = 0; k < 6; ++k) {
    absl::StatusOr<int64_t> v = nn::ReadInt(&data);
    if (!v.ok()) return v.status();
    if (*v != expected[k]) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "FedMaddpg checkpoint: %s = %d, this learner has %d", kNames[k], *v, expected[k]));
    }
  }
  absl::StatusOr<Vector> actor =
      nn::ReadVectorOfSize(&data, actor_.num_params(), "FedMaddpg checkpoint: actor");
  if (!actor.ok()) return actor.status();
  absl::StatusOr<Vector> critic =
      nn::ReadVectorOfSize(&data, critic_.num_params(), "FedMaddpg checkpoint: critic");
  if (!critic.ok()) return critic.status();
  absl::StatusOr<Vector> target_actor =
      nn::ReadVectorOfSize(&data, actor_.num_params(), "FedMaddpg checkpoint: target actor");
  if (!target_actor.ok()) return target_actor.status();
  absl::StatusOr<Vector> target_critic =
      nn::ReadVectorOfSize(&data, critic_.num_params(), "FedMaddpg checkpoint: target critic");
  if (!target_critic.ok()) return target_critic.status();
  absl::StatusOr<nn::Adam> actor_adam = ReadAdam(&data, actor_adam_, "actor Adam");
  if (!actor_adam.ok()) return actor_adam.status();
  absl::StatusOr<nn::Adam> critic_adam = ReadAdam(&data, critic_adam_, "critic Adam");
  if (!critic_adam.ok()) return critic_adam.status();
  absl::StatusOr<int64_t> num_updates = nn::ReadInt(&data);
  if (!num_updates.ok()) return num_updates.status();
  MaddpgReplayBuffer replay = replay_;
  if (absl::Status s = replay.ReadFrom(&data); !s.ok()) return s;
  if (!data.empty()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("FedMaddpg checkpoint: %d trailing bytes", data.size()));
  }

  actor_.set_params(*actor);
  critic_.set_params(*critic);
  target_actor_.set_params(*target_actor);
  target_critic_.set_params(*target_critic);
  actor_adam_ = *std::move(actor_adam);
  critic_adam_ = *std::move(critic_adam);
  num_updates_ = *num_updates;
  replay_ = std::move(replay);
  return absl::OkStatus();
}

}  // namespace scfl::baselines
