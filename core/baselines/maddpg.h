// Fed-MADDPG, the off-policy baseline of the paper (Section VI; SPEC 8): MADDPG (Lowe et al., 2017,
// "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive Environments") with discrete actions
// through Gumbel-softmax actors, one actor shared by all N UAVs and federated by FedAvg, and a
// centralised critic Q(s, a_1..a_N) at the GBS.
//
//   actor  pi_theta: o_i -> [128, 128] -> |A| logits z_i (shared by every agent)
//   critic Q_phi:    [s ; a_1 ; .. ; a_N] -> [128, 128] -> 1, actions one-hot (or relaxed) vectors
//   targets theta', phi' follow by Polyak averaging: theta' <- (1 - tau) theta' + tau theta.
//
// Losses (B = minibatch size, all gradients analytic through nn::Mlp::Backward):
//   critic: L(phi) = 1/2 mean_b (Q_phi(s, a_1..a_N) - y)^2,
//           y = r + gamma (1 - done) Q_phi'(s', a'_1..a'_N), a'_j = onehot(argmax pi_theta'(o'_j))
//           (the target actor's greedy action: a deterministic target policy, as in DDPG, fed to
//           the critic in the same one-hot form as the stored actions it is trained on).
//   actor (agent i): L_i(theta) = -mean_b Q_phi(s, a_1..y_i..a_N) + logit_l2 mean(z_i^2),
//           y_i = softmax((z_i + g_i) / temperature), g_i ~ Gumbel(0, 1) i.i.d. (the SOFT
//           Gumbel-softmax relaxation, not straight-through: the loss is then a smooth function of
//           theta for fixed noise, so its gradient is exact and finite-difference checkable); the
//           other agents' actions are the stored ones, and the logit penalty is the one of Lowe et
//           al.'s reference code, keeping the logits bounded.
// Federation: every agent i computes grad L_i locally (its own o_i, with dQ/da_i from the GBS); the
// GBS averages them (FedAvg, core/align/fedavg.h: the plain mean, summed in agent order) and takes
// one Adam step on the shared actor.
//
// Exploration: Act(.., explore = true) samples a ~ softmax(z), which is exactly
// argmax(z + Gumbel noise), i.e. the hard Gumbel-max sample of the relaxed policy.
//
// Thread safety: none; one owner (the federation process) drives it.
#ifndef SCFL_CORE_BASELINES_MADDPG_H_
#define SCFL_CORE_BASELINES_MADDPG_H_

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/align/fedavg.h"
#include "core/baselines/maddpg_replay.h"
#include "core/common/random.h"
#include "core/nn/adam.h"
#include "core/nn/mlp.h"
#include "core/nn/types.h"

namespace scfl::baselines {

struct FedMaddpgOptions {
  int num_agents = 4;                            // N UAVs
  int obs_dim = 0;                               // |o_i|
  int state_dim = 0;                             // |s|
  int num_actions = 7;                           // |A| (SPEC 5)
  std::vector<int> actor_hidden = {128, 128};    // SPEC 8
  std::vector<int> critic_hidden = {128, 128};   // SPEC 8
  nn::Activation activation = nn::Activation::kTanh;
  double actor_lr = 1e-4;                    // Adam, shared actor
  double critic_lr = 1e-3;                   // Adam, critic
  double gamma = 0.99;                       // discount
  double tau_polyak = 0.01;                  // target update rate
  double temperature = 1.0;                  // Gumbel-softmax temperature of the relaxation
  double logit_l2 = 1e-3;                        // weight of mean(z^2) in the actor loss
  int batch_size = 64;                           // B
  int replay_capacity = 20000;                   // transitions (100 episodes of 200 steps)
  int warmup = 1000;                             // Update waits for max(warmup, B) transitions
};

// Returns OK, or InvalidArgument naming the first bad field.
absl::Status Validate(const FedMaddpgOptions& options);

// A loss and its gradient with respect to one network's flat parameters.
struct LossAndGradient {
  double loss = 0.0;
  nn::Vector gradient;    // layout of the network's params()
  double q_mean = 0;  // mean_b Q of the critic evaluations behind the loss
};

// Returns the one-hot matrix (num_actions x B) of actions. REQUIRES: each in [0, num_actions).
nn::Matrix OneHot(const std::vector<int>& actions, int num_actions);

// Returns rows x cols i.i.d. standard Gumbel draws g = -log(-log u), u uniform in (0, 1).
nn::Matrix SampleGumbel(int rows, int cols, Rng& rng);
// -log(-log u) for u in (0, 1), computed in double and then rounded to Scalar: in float32, u
// within 2^-25 of 1 rounds to 1.0f, and -log(-log 1) = +inf made the relaxed action NaN
// (Fed-MADDPG stopped at episode 87 of paper.yaml). Finite for every double u in (0, 1).
nn::Scalar GumbelNoise(double u);

// Returns y = softmax((logits + gumbel) / temperature), column-wise. REQUIRES: equal shapes,
// temperature > 0.
nn::Matrix GumbelSoftmax(const nn::Matrix& logits, const nn::Matrix& gumbel,
                         nn::Scalar temperature);

// Returns dL/dlogits given dL/dy for y = GumbelSoftmax(logits, gumbel, temperature):
// (1 / temperature) y .* (dy - 1 (y^T dy)) per column.
nn::Matrix GumbelSoftmaxBackward(const nn::Matrix& y, const nn::Matrix& dy,
                                 nn::Scalar temperature);

// Returns the critic input [s ; a_1 ; .. ; a_N] ((state_dim + N |A|) x B) for action vectors a_j
// (|A| x B each: one-hot or relaxed). REQUIRES: every a_j has state.cols() columns and equal rows.
nn::Matrix CriticInput(const nn::Matrix& state, const std::vector<nn::Matrix>& actions);

// Returns the TD targets y = r + gamma (1 - done) Q'(s', onehot(argmax pi'(o'_1)), ..) (B).
// REQUIRES: batch dimensions match the networks.
nn::Vector CriticTargets(const nn::Mlp& target_actor, const nn::Mlp& target_critic,
                         const MaddpgBatch& batch, nn::Scalar gamma);

// Returns L(phi) = 1/2 mean_b (Q_phi(s, a) - y_b)^2 with the stored one-hot actions, its gradient
// with respect to critic.params() and mean Q. REQUIRES: targets.size() == batch.size().
LossAndGradient CriticLoss(const nn::Mlp& critic, const MaddpgBatch& batch,
                           const nn::Vector& targets);

// Returns agent i's actor loss L_i(theta) = -mean_b Q(s, a_1..y_i..a_N) + logit_l2 mean(z_i^2) with
// y_i = GumbelSoftmax(pi_theta(o_i), gumbel, temperature), its gradient with respect to
// actor.params() (through the critic's input and the relaxation) and mean Q.
// REQUIRES: 0 <= agent < N, gumbel is |A| x B, temperature > 0.
LossAndGradient ActorLoss(const nn::Mlp& actor, const nn::Mlp& critic, const MaddpgBatch& batch,
                          int agent, const nn::Matrix& gumbel, nn::Scalar temperature,
                          nn::Scalar logit_l2);

// What one Update did; losses are those of the minibatch before the corresponding step.
struct MaddpgDiagnostics {
  bool updated = false;             // false while the buffer holds fewer than max(warmup, B)
  double critic_loss = 0.0;     // 1/2 mean (Q - y)^2
  double actor_loss = 0.0;      // mean_i L_i
  double q_mean = 0.0;          // mean_b Q(s, a) at the stored actions
  double target_mean = 0.0;     // mean_b y
  double critic_grad_norm = 0.0;
  double actor_grad_norm = 0.0;  // |FedAvg of the agents' gradients|
};

class FedMaddpg {
 public:
  // Returns a learner with networks initialised from rng (actor first, then critic; targets are
  // copies), zero Adam moments and an empty buffer, or InvalidArgument if Validate(options) fails.
  static absl::StatusOr<FedMaddpg> Create(const FedMaddpgOptions& options, Rng& rng);

  // Returns agent's action for observation o_i: a sample of softmax(pi(o_i)) (one rng.Uniform()
  // draw) when explore, else argmax (no draw). REQUIRES: obs.size() == obs_dim.
  int Act(const Eigen::Ref<const nn::Vector>& obs, bool explore, Rng& rng) const;
  // Returns the actions of all agents, obs is obs_dim x N (column i = o_i); identical to calling Act
  // for i = 0..N-1 in order. REQUIRES: obs.rows() == obs_dim.
  std::vector<int> ActAll(const nn::Matrix& obs, bool explore, Rng& rng) const;

  // Stores a transition in the replay buffer; InvalidArgument (nothing stored) if it is malformed.
  absl::Status Store(const MaddpgTransition& t);

  // One MADDPG iteration once the buffer holds max(warmup, B) transitions (before that a no-op
  // returning updated = false): sample B transitions; compute the critic gradient and every agent's
  // actor gradient (fresh Gumbel noise per agent) at the current networks; take one Adam step of the
  // critic and one Adam step of the shared actor along the FedAvg of the agents' gradients; Polyak
  // update both targets. Randomness: the B sample indices, then N |A| B Gumbel draws, from rng.
  // Returns Internal (and changes nothing) if a loss or gradient is not finite.
  //
  // Evaluation: when batched_update() (the paper's B = 64), each network runs ONCE over all the
  // columns it sees in the iteration, into buffers reused across calls: the target actor over the N
  // agents' next observations (N B columns), the actor over their observations (N B), the critic
  // over [stored actions | agent 1's relaxed action | .. | agent N's] ((N + 1) B), with one backward
  // pass through the critic that forms the parameter gradient on the first B columns only and the
  // input gradient on the others (ActorLoss forms the critic's parameter gradient and drops it).
  // Per column this is the arithmetic of CriticTargets, CriticLoss and ActorLoss for i = 0..N-1
  // (Eigen's GEMM computes each column of a product by the same operations whatever the number of
  // columns, when every block starts at a multiple of its 4-column panel), so the result is bit for
  // bit the per-agent definition's (FedMaddpgTest.BatchedUpdateIsBitIdenticalToThePerAgentDefinition).
  // Otherwise those functions are evaluated one agent at a time.
  absl::StatusOr<MaddpgDiagnostics> Update(Rng& rng);

  // True when Update takes the batched evaluation: B % 8 == 0 (Eigen's 4-column GEMM panels and
  // 32-byte aligned blocks) and in + out + B >= 20 for every layer of both networks (below that
  // Eigen evaluates a product coefficient by coefficient, whose rounding differs from its GEMM's).
  bool batched_update() const;

  // Returns the whole learner state: networks, targets, both Adam states, the replay buffer and the
  // update count, in the core/nn/serialize.h format.
  std::string Save() const;
  // Save() up to its replay buffer: Save() == SaveWithoutReplay() followed by replay().AppendTo's
  // bytes (a run folder keeps the transitions in a log of their own, core/experiment/resume.h).
  std::string SaveWithoutReplay() const;
  // Restores a state written by Save of a learner with the same dimensions and network shapes.
  // Returns InvalidArgument on a malformed or mismatching checkpoint; nothing changes then.
  absl::Status Restore(std::string_view data);

  const FedMaddpgOptions& options() const { return options_; }
  const nn::Mlp& actor() const { return actor_; }
  const nn::Mlp& critic() const { return critic_; }
  const nn::Mlp& target_actor() const { return target_actor_; }
  const nn::Mlp& target_critic() const { return target_critic_; }
  const nn::Adam& actor_adam() const { return actor_adam_; }
  const nn::Adam& critic_adam() const { return critic_adam_; }
  const MaddpgReplayBuffer& replay() const { return replay_; }
  int64_t num_updates() const { return num_updates_; }

 private:
  FedMaddpg(const FedMaddpgOptions& options, nn::Mlp actor, nn::Mlp critic,
            MaddpgReplayBuffer replay);
  void AppendWithoutReplay(std::string* out) const;

  // Update's buffers, kept across calls (shapes fixed by the options, so after the first call an
  // iteration allocates only FedAvg's aggregate). Column blocks of B: agent j's in block j (actors),
  // the stored actions in block 0 and agent i's relaxed action in block 1 + i (critic).
  struct Workspace {
    MaddpgBatch batch;
    nn::Matrix next_obs, obs;          // obs_dim x N B
    nn::Matrix target_input;           // critic input at (s', greedy target actions), .. x B
    nn::Matrix critic_input;           // .. x (N + 1) B
    nn::Matrix gumbel;                 // |A| x N B, agent i's draws in block i
    nn::Matrix logits_i, y_i, dz;      // |A| x B (one agent), |A| x N B (dz)
    nn::Matrix critic_dy, critic_dx;   // 1 x (N + 1) B, (critic input) x N B
    std::vector<nn::Matrix> critic_delta, actor_delta;  // dL/dz_l per layer
    nn::MlpCache target_actor_cache, target_critic_cache, actor_cache, critic_cache;
    std::vector<align::ClientUpdate> uploads;
    nn::Vector critic_grad;
  };
  // The per-agent evaluation (any B): CriticTargets, CriticLoss, then ActorLoss for each agent.
  void GradientsPerAgent(const MaddpgBatch& batch, Rng& rng, nn::Vector* y,
                         LossAndGradient* critic, nn::Scalar* actor_loss,
                         std::vector<align::ClientUpdate>* uploads);
  // The batched evaluation of the same quantities (REQUIRES: batched_update()), into workspace_.
  void GradientsBatched(const MaddpgBatch& batch, Rng& rng, nn::Vector* y,
                        LossAndGradient* critic, nn::Scalar* actor_loss,
                        std::vector<align::ClientUpdate>* uploads);

  FedMaddpgOptions options_;
  nn::Mlp actor_, critic_;
  nn::Mlp target_actor_, target_critic_;
  nn::Adam actor_adam_, critic_adam_;
  MaddpgReplayBuffer replay_;
  int64_t num_updates_ = 0;
  Workspace workspace_;  // scratch only, no state: never saved or restored
};

}  // namespace scfl::baselines

#endif  // SCFL_CORE_BASELINES_MADDPG_H_
