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

// theta' <- (1 - tau) theta' + tau theta, in place (elementwise, so the same bits as forming the
// new vector first; nothing is allocated).
void Polyak(const Mlp& online, Scalar tau, Mlp* target) {
  target->mutable_params() = (1.0 - tau) * target->params() + tau * online.params();
}

// Fills *g column by column with standard Gumbel draws (SampleGumbel's order).
void FillGumbel(Matrix* g, Rng& rng) {
  for (Eigen::Index j = 0; j < g->cols(); ++j) {
    for (Eigen::Index i = 0; i < g->rows(); ++i) {
      double u = rng.Uniform();  // in [0, 1 - 2^-53]
      while (u == 0.0) u = rng.Uniform();  // (0, 1): -log(-log u) finite
      (*g)(i, j) = GumbelNoise(u);
    }
  }
}

// Where layer l's W_l (out x in) and b_l start in an Mlp's params() (the layout of core/nn/mlp.h).
struct LayerLayout {
  int in = 0, out = 0;
  Eigen::Index w = 0, b = 0;
};
std::vector<LayerLayout> Layout(const Mlp& net) {
  std::vector<int> dims = {net.spec().input};
  dims.insert(dims.end(), net.spec().hidden.begin(), net.spec().hidden.end());
  dims.push_back(net.spec().output);
  std::vector<LayerLayout> layers;
  Eigen::Index offset = 0;
  for (size_t l = 0; l + 1 < dims.size(); ++l) {
    LayerLayout layer{.in = dims[l], .out = dims[l + 1], .w = offset, .b = 0};
    offset += static_cast<Eigen::Index>(layer.out) * layer.in;
    layer.b = offset;
    offset += layer.out;
    layers.push_back(layer);
  }
  SCFL_NN_CHECK(offset == net.num_params(), "Layout: the Mlp's parameter layout changed");
  return layers;
}

// Accumulates (+=) into *grad the parameter gradient of columns [col0, col0 + cols) alone, from the
// activations and the deltas (dL/dz_l, Mlp::BackwardDeltas) of a pass over more columns: the
// products Mlp::Backward forms, restricted to those columns.
void AccumulateBlockGradient(const Mlp& net, const MlpCache& cache, Eigen::Index col0,
                             Eigen::Index cols, Vector* grad) {
  const std::vector<LayerLayout> layers = Layout(net);
  for (int l = static_cast<int>(layers.size()) - 1; l >= 0; --l) {
    const auto delta = cache.delta[l].middleCols(col0, cols);
    Eigen::Map<Matrix> dw(grad->data() + layers[l].w, layers[l].out, layers[l].in);
    dw.noalias() += delta * cache.a[l].middleCols(col0, cols).transpose();
    Eigen::Map<Vector>(grad->data() + layers[l].b, layers[l].out) += delta.rowwise().sum();
  }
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
  FillGumbel(&g, rng);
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

void FedMaddpg::GradientsPerAgent(const MaddpgBatch& batch, Rng& rng, Vector* y,
                                  LossAndGradient* critic, Scalar* actor_loss,
                                  std::vector<align::ClientUpdate>* uploads) {
  *y = CriticTargets(target_actor_, target_critic_, batch, options_.gamma);
  *critic = CriticLoss(critic_, batch, *y);
  uploads->resize(options_.num_agents);
  *actor_loss = 0.0;
  for (int i = 0; i < options_.num_agents; ++i) {
    const Matrix g = SampleGumbel(options_.num_actions, batch.size(), rng);
    LossAndGradient local = ActorLoss(actor_, critic_, batch, i, g, options_.temperature,
                                      options_.logit_l2);
    *actor_loss += local.loss / options_.num_agents;
    (*uploads)[i] = align::ClientUpdate{.client_id = i, .g = std::move(local.gradient)};
  }
}

// Every expression below is the one of CriticTargets, CriticLoss or ActorLoss (same types, same
// operands per column); only the column range a product runs over differs.
void FedMaddpg::GradientsBatched(const MaddpgBatch& batch, Rng& rng, Vector* y,
                                 LossAndGradient* critic, Scalar* actor_loss,
                                 std::vector<align::ClientUpdate>* uploads) {
  Workspace& ws = workspace_;
  const int n = options_.num_agents;
  const int num_actions = options_.num_actions;
  const Eigen::Index bsz = batch.size();
  const Eigen::Index state_dim = batch.state.rows();
  const Eigen::Index critic_in = critic_.spec().input;
  const Scalar b = static_cast<Scalar>(batch.size());
  const Scalar temperature = static_cast<Scalar>(options_.temperature);
  const Scalar logit_l2 = static_cast<Scalar>(options_.logit_l2);
  SCFL_NN_CHECK(batched_update(), "GradientsBatched: B or a layer too small for the batched path");

  // Critic inputs with one-hot actions: [s ; onehot(a_1) ; .. ; onehot(a_N)] (CriticInput).
  auto fill_one_hot_input = [&](const Matrix& state, auto&& action_of, Eigen::Ref<Matrix> x) {
    x.topRows(state_dim) = state;
    x.bottomRows(critic_in - state_dim).setZero();
    for (int j = 0; j < n; ++j) {
      for (Eigen::Index c = 0; c < bsz; ++c) {
        const int a = action_of(j, c);
        SCFL_NN_CHECK(a >= 0 && a < num_actions, "OneHot: action out of range");
        x(state_dim + static_cast<Eigen::Index>(j) * num_actions + a, c) = 1.0;
      }
    }
  };

  // Targets (CriticTargets): the target actor over all next observations at once.
  ws.next_obs.resize(options_.obs_dim, n * bsz);
  ws.obs.resize(options_.obs_dim, n * bsz);
  for (int j = 0; j < n; ++j) {
    ws.next_obs.middleCols(j * bsz, bsz) = batch.next_obs[j];
    ws.obs.middleCols(j * bsz, bsz) = batch.obs[j];
  }
  const Matrix& z_next = target_actor_.Forward(ws.next_obs, &ws.target_actor_cache);
  ws.target_input.resize(critic_in, bsz);
  fill_one_hot_input(
      batch.next_state,
      [&](int j, Eigen::Index c) { return nn::Greedy(z_next.col(j * bsz + c)); },
      ws.target_input);
  const Matrix& q_next = target_critic_.Forward(ws.target_input, &ws.target_critic_cache);
  const Scalar gamma = static_cast<Scalar>(options_.gamma);
  *y = batch.reward.array() +
       gamma * (1.0 - batch.done.array()) * q_next.row(0).transpose().array();

  // The agents' relaxed actions (ActorLoss): the actor over all observations at once, the Gumbel
  // draws in agent order (agent i's |A| x B block is what SampleGumbel returned for it).
  ws.gumbel.resize(num_actions, n * bsz);
  FillGumbel(&ws.gumbel, rng);
  const Matrix& z = actor_.Forward(ws.obs, &ws.actor_cache);
  ws.critic_input.resize(critic_in, (n + 1) * bsz);
  fill_one_hot_input(
      batch.state, [&](int j, Eigen::Index c) { return batch.actions[j][c]; },
      ws.critic_input.leftCols(bsz));
  std::vector<Matrix> relaxed(n);  // y_i, |A| x B
  for (int i = 0; i < n; ++i) {
    ws.logits_i = z.middleCols(i * bsz, bsz);
    const Matrix gumbel_i = ws.gumbel.middleCols(i * bsz, bsz);
    relaxed[i] = GumbelSoftmax(ws.logits_i, gumbel_i, temperature);
    auto block = ws.critic_input.middleCols((i + 1) * bsz, bsz);
    block = ws.critic_input.leftCols(bsz);
    block.middleRows(state_dim + static_cast<Eigen::Index>(i) * num_actions, num_actions) =
        relaxed[i];
  }

  // One critic pass over [stored | relaxed_1 | .. | relaxed_N], one backward pass of its deltas.
  const Matrix& q = critic_.Forward(ws.critic_input, &ws.critic_cache);
  const Matrix q_stored = q.leftCols(bsz);
  const nn::RowVector td = q_stored.row(0) - y->transpose();  // Q - y
  critic->loss = 0.5 * td.squaredNorm() / b;
  critic->q_mean = q_stored.mean();
  ws.critic_dy.resize(1, (n + 1) * bsz);
  ws.critic_dy.leftCols(bsz) = td / b;                           // dL/dQ = (Q - y) / B
  ws.critic_dy.rightCols(n * bsz).setConstant(-1.0 / b);         // dL_i/dQ = -1 / B
  critic_.BackwardDeltas(ws.critic_dy, &ws.critic_cache);
  critic->gradient = Vector::Zero(critic_.num_params());
  AccumulateBlockGradient(critic_, ws.critic_cache, 0, bsz, &critic->gradient);
  const LayerLayout first = Layout(critic_).front();
  const Eigen::Map<const Matrix> w0(critic_.params().data() + first.w, first.out, first.in);
  ws.critic_dx.noalias() = w0.transpose() * ws.critic_cache.delta[0].rightCols(n * bsz);

  // Back through the relaxations to the logits, then one backward pass of the actor's deltas and
  // each agent's parameter gradient from its own columns.
  const Scalar penalty_scale = logit_l2 / (static_cast<Scalar>(num_actions) * b);
  ws.dz.resize(num_actions, n * bsz);
  *actor_loss = 0.0;
  for (int i = 0; i < n; ++i) {
    ws.logits_i = z.middleCols(i * bsz, bsz);
    const Matrix q_i = q.middleCols((i + 1) * bsz, bsz);
    const double q_mean = q_i.mean();
    const double loss = -q_mean + penalty_scale * ws.logits_i.squaredNorm();
    *actor_loss += loss / options_.num_agents;
    const Matrix dy = ws.critic_dx.block(state_dim + static_cast<Eigen::Index>(i) * num_actions,
                                         i * bsz, num_actions, bsz);
    ws.dz.middleCols(i * bsz, bsz) =
        GumbelSoftmaxBackward(relaxed[i], dy, temperature) + 2.0 * penalty_scale * ws.logits_i;
  }
  actor_.BackwardDeltas(ws.dz, &ws.actor_cache);
  uploads->resize(n);
  for (int i = 0; i < n; ++i) {
    Vector g = Vector::Zero(actor_.num_params());
    AccumulateBlockGradient(actor_, ws.actor_cache, i * bsz, bsz, &g);
    (*uploads)[i] = align::ClientUpdate{.client_id = i, .g = std::move(g)};
  }
}

bool FedMaddpg::batched_update() const {
  const int bsz = options_.batch_size;
  if (bsz % 8 != 0) return false;
  for (const Mlp* net : {&actor_, &critic_}) {
    for (const LayerLayout& layer : Layout(*net)) {
      if (layer.in + layer.out + bsz < 20) return false;  // EIGEN_GEMM_TO_COEFFBASED_THRESHOLD
    }
  }
  return true;
}

absl::StatusOr<MaddpgDiagnostics> FedMaddpg::Update(Rng& rng) {
  MaddpgDiagnostics d;
  if (replay_.size() < std::max(options_.warmup, options_.batch_size)) return d;
  MaddpgBatch& batch = workspace_.batch;
  replay_.SampleInto(options_.batch_size, rng, &batch);

  // Both gradients at the current networks, so a failure below leaves everything untouched.
  Vector y;
  LossAndGradient critic;
  std::vector<align::ClientUpdate>& uploads = workspace_.uploads;
  Scalar actor_loss = 0.0;
  if (batched_update()) {
    GradientsBatched(batch, rng, &y, &critic, &actor_loss, &uploads);
  } else {
    GradientsPerAgent(batch, rng, &y, &critic, &actor_loss, &uploads);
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
  // One allocation: networks, targets and Adam moments (4 vectors of each shape, 8 bytes a
  // number), the replay buffer, and the tags and headers within the 1024 spare bytes.
  out.reserve(8 * 4 * static_cast<size_t>(actor_.num_params() + critic_.num_params()) + 1024 +
              replay_.AppendedBytesBound());
  AppendWithoutReplay(&out);
  replay_.AppendTo(&out);
  return out;
}

std::string FedMaddpg::SaveWithoutReplay() const {
  std::string out;
  out.reserve(8 * 4 * static_cast<size_t>(actor_.num_params() + critic_.num_params()) + 1024);
  AppendWithoutReplay(&out);
  return out;
}

void FedMaddpg::AppendWithoutReplay(std::string* out_ptr) const {
  std::string& out = *out_ptr;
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
