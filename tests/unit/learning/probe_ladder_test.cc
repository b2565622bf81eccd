// The probe ladder (issue 25 item 2): three small tasks of rising difficulty, each trained through
// the real learner and server (RunLoop over the agents and the GBS of an EmbeddedRun, method
// "scfl"), with fixed seeds and about a second each, so that a broken stage shows at the rung where
// it breaks. Every rung uses the recipe under test: federated running observation normalisation
// (normalize_observations), ValueNorm in the GBS critic (normalize_values), gradient-norm clipping
// (actor and critic 0.5) and a constant clip range (clip_floor = 0.2; entropy_floor 0). Every
// assertion is on the FROZEN policy: the GBS actor after training with the GBS's observation
// statistics applied (ObsNormalizer, as evaluation.cc's SharedActorPolicy; rungs 2 and 3 use
// LoadPolicy itself).
//
// Rung 1, contextual bandit (BanditEnv below, the loop's EnvPort): 2 UAVs, each observing a one-hot
// of a context c in [0, 7) (entries 0..6 of its observation, the rest 0), drawn afresh at every step
// from a seeded stream; the reward is 1 in the coverage component when the action is c (weights
// [0, 0, 0, 1, 0]), gamma = 0, horizon = interval = 50, 30 episodes (3,000 pulls), nets 32-32, actor
// lr 3e-3. Measured: greedy accuracy 1.000 over 700 fresh contexts, mean probability of the named
// action 0.993. Greedy accuracy alone is a weak check (it is already 1.000 after ONE training
// episode, where p(named) is 0.170), so the rung also asserts p(named) >= 0.9. Non-learner checks:
// 1 episode fails on p(named) (0.170); actor_lr 1e-7 gives greedy 0.273, p(named) 0.143 (both fail).
//
// Rungs 2 and 3, find the hotspot: 1 UAV starting at the centre of a 1000 x 1000 m area, one Urban
// hotspot (Thomas, 20 users, sigma_pop 100 m) REDRAWN every episode (users_seed 0), the GBS weakened
// (at the corner (0, 0), -10 dBm) and the noise figure raised to 22 dB, so that the UAV serves the
// users and coverage falls with its distance to the hotspot over the whole area (probe: 1.0 within
// ~150 m, ~0.5 at 350 m, ~0 beyond 500 m). Team reward, coverage only; horizon = interval = 60,
// epochs 4, minibatch 60, nets 64-64, actor lr 3e-3, critic 10 epochs of minibatch 15 at lr 3e-3,
// gamma 0.99, 600 episodes (36,000 env steps). Asserted on 40 evaluation episodes
// (EvaluationEpisodeSeed), PAIRED: per episode, the frozen policy's final distance to the hotspot
// centre minus a uniformly random policy's on the same users; the mean must lie below a margin,
// greedy and sampled. (Random ends about 240 m from the hotspot on these episodes.)
//   Rung 2, hotspot inside the window (obs 5 x 5 cells of 240 m: 1200 m wide). Measured (training
//   seed 1, the one used): greedy -99.2 m (se 14.3, closer in 36/40), sampled -115.6 m (se 14.1);
//   training seeds 2 and 3: greedy -86.2 / -95.5, sampled -117.2 / -94.9. Asserted: < -40 m.
//   Non-learner checks (both fail): 1 training episode gives greedy +5.8, sampled -3.9; actor_lr
//   1e-7 gives greedy +43.9, sampled +0.1.
//   Rung 3, hotspot beyond the window (obs 3 x 3 cells of 50 m: 150 m wide; the hotspot centre
//   starts outside it in 37 of the 40 episodes; >= 80 % asserted) with obs_global_grid 4 (the GBS's
//   4 x 4 user map). Measured (seed 1): greedy -79.9 m (se 20.5, closer in 27/40), sampled -79.0 m
//   (se 18.2); seeds 2 and 3: greedy -72.3 / -53.8, sampled -72.6 / -68.6. Asserted: < -35 m.
//   The same task WITHOUT the global grid (obs_global_grid 0: the hotspot invisible) gives greedy
//   -3.6 / -23.7 / +0.8, sampled -6.4 / -16.4 / +8.3 over seeds 1-3 (fails), so the rung measures
//   the use of the map. Non-learner checks (fail): 1 episode greedy +39.2, sampled -0.3; actor_lr
//   1e-7 greedy +105.0, sampled +1.6.
// Runtime (2 cores, Release): rung 1 ~0.03 s, rungs 2 and 3 ~1 s each.
// Not a rung (measured while tuning, for the record): the same task on a 1500 m area (window
// 300 m, global grid 4, horizon 80) does not beat random reliably in 600-1500 episodes (1500
// episodes at actor lr 1e-3: greedy -37, +68, -152 m over seeds 1-3), nor on 2000 m even with the
// window covering the area; and the critic's explained variance of the coverage head before each
// fit stays negative through rung 2's training (about -1 to -3 with ValueNorm, -0.1 to -1.2
// without, at 4 critic epochs of one 60-sample minibatch); more critic steps per interval (10
// epochs of minibatch 15 here) made rung 2 markedly more reliable while tuning.
#include <cmath>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include "core/experiment/embedded.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/loop.h"
#include "core/experiment/obs_norm.h"
#include "core/experiment/ports.h"
#include "core/experiment/run_options.h"
#include "core/nn/categorical.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

// The recipe under test, in every rung.
void Recipe(RunOptions* o) {
  o->normalize_observations = true;
  o->normalize_values = true;
  o->actor_max_grad_norm = 0.5;
  o->critic_max_grad_norm = 0.5;
  o->clip_floor = 0.2;  // = rl::kInitialClipEpsilon: the clip stays 0.2
  o->entropy_floor = 0;
}

// ---- Rung 1: a one-step contextual bandit. ----

constexpr int kContexts = 7;
constexpr int kCoverage = 3;  // the reward component of a hit

int BanditContext(uint64_t seed, int episode, int t, int uav) {
  return static_cast<int>(Rng::Stream(seed, "probe/bandit")
                              .Child(static_cast<uint64_t>(episode))
                              .Child(static_cast<uint64_t>(t))
                              .Child(static_cast<uint64_t>(uav))
                              .UniformInt(kContexts));
}

// Every UAV sees a one-hot of its context in its first 7 observation entries; the state holds
// every UAV's one-hot; the reward is 1 in the coverage component when the action names the context.
class BanditEnv final : public EnvPort {
 public:
  BanditEnv(const RunOptions& o, uint64_t seed)
      : n_(o.env.num_uavs), horizon_(o.env.horizon), seed_(seed), context_(n_, 0) {
    view_.last.observations.setZero(env::ObservationSize(o.env), n_);
    view_.last.state.setZero(env::StateSize(o.env));
    view_.last.rewards.setZero(env::kNumObjectives, n_);
    view_.last.energy_j.setZero(n_);
    view_.uav_positions.setZero(3, n_);
    view_.user_positions.setZero(2, 0);
  }
  absl::Status Reset(int episode) override {
    episode_ = episode;
    view_.last.rewards.setZero();
    view_.last.total_reward = 0;
    view_.last.done = false;
    Observe(0);
    return absl::OkStatus();
  }
  absl::Status Step(int t, const std::vector<int>& actions) override {
    if (static_cast<int>(actions.size()) != n_) return absl::InvalidArgumentError("actions");
    view_.last.rewards.setZero();
    view_.last.total_reward = 0;
    for (int i = 0; i < n_; ++i) {
      const double hit = actions[i] == context_[i] ? 1.0 : 0.0;
      view_.last.rewards(kCoverage, i) = hit;
      view_.last.total_reward += hit;
    }
    view_.last.done = t + 1 >= horizon_;
    Observe(t + 1);
    return absl::OkStatus();
  }
  int copies() const override { return 1; }
  const EnvView& view(int) const override { return view_; }

 private:
  void Observe(int t) {
    view_.last.observations.setZero();
    view_.last.state.setZero();
    for (int i = 0; i < n_; ++i) {
      context_[i] = BanditContext(seed_, episode_, t, i);
      view_.last.observations(context_[i], i) = 1.0;
      view_.last.state(kContexts * i + context_[i]) = 1.0;
    }
  }

  int n_, horizon_;
  uint64_t seed_;
  int episode_ = 0;
  std::vector<int> context_;
  EnvView view_;
};

TEST(ProbeLadderTest, Rung1FrozenPolicyNamesTheBanditContext) {
  const MethodSpec scfl = *FindMethod("scfl");
  RunOptions o;
  o.env.num_uavs = 2;
  o.env.initial_xy = {{500, 500}, {1500, 500}};
  o.env.horizon = 50;
  o.env.reward.scheme = env::RewardScheme::kTeam;
  o.env.reward.weights << 0, 0, 0, 1, 0;
  o.chain.phases = {env::UrbanPhase(10, 30)};  // only its episode count matters
  o.seed = 1;
  o.interval = 50;
  o.epochs = 4;
  o.minibatch = 50;
  o.actor_hidden = {32, 32};
  o.critic_hidden = {32, 32};
  o.critic_epochs = 4;
  o.critic_minibatch = 50;
  o.actor_lr = 3e-3;
  o.gamma = 0;
  Recipe(&o);
  ASSERT_TRUE(Validate(o).ok()) << Validate(o);
  absl::StatusOr<std::unique_ptr<EmbeddedRun>> run = EmbeddedRun::Create(o, scfl);
  ASSERT_TRUE(run.ok()) << run.status();
  BanditEnv bandit(o, 7);
  LoopPorts ports = (*run)->ports();
  ports.env = &bandit;
  const absl::Status trained = RunLoop(o, scfl, ports, {});
  ASSERT_TRUE(trained.ok()) << trained;

  // The frozen policy: the GBS actor with the GBS's observation statistics.
  const GbsServer& server = *(*run)->server();
  ASSERT_GT(server.observation_stats().count(), 0);
  ObsNormalizer norm(server.options().obs_dim, o.obs_clip);
  ASSERT_TRUE(norm.SetStats(server.observation_stats()).ok());
  Rng rng = Rng::Stream(o.seed, "probe/bandit_eval");
  constexpr int kTrials = 700;
  int correct = 0;
  double p_named = 0;
  nn::Vector raw(server.options().obs_dim), normed;
  for (int k = 0; k < kTrials; ++k) {
    const int c = static_cast<int>(rng.UniformInt(kContexts));
    raw.setZero();
    raw(c) = 1;
    norm.Apply(raw, &normed);
    const nn::Matrix logits = server.actor().Forward(nn::Matrix(normed));
    correct += nn::Greedy(logits.col(0)) == c ? 1 : 0;
    const nn::Vector p = (logits.col(0).array() - logits.col(0).maxCoeff()).exp().matrix();
    p_named += p(c) / p.sum() / kTrials;
  }
  EXPECT_GE(correct, 0.95 * kTrials) << "greedy accuracy " << correct / double(kTrials);
  EXPECT_GE(p_named, 0.9);  // measured 0.994
}

// ---- Rungs 2 and 3: one UAV finds one hotspot, redrawn every episode. ----

RunOptions HotspotTask(bool beyond_window) {
  RunOptions o;
  o.env.num_uavs = 1;
  o.env.area = env::Area{0, 1000, 0, 1000};
  o.env.initial_xy = {{500, 500}};
  o.env.gbs_position = {0, 0, 25};       // a weak GBS in the corner: the UAV serves the users
  o.env.channel.gbs_tx_dbm = -10;
  o.env.channel.noise_figure_db = 22;    // coverage falls with the distance over the whole area
  o.env.horizon = 60;
  o.env.reward.scheme = env::RewardScheme::kTeam;
  o.env.reward.weights << 0, 0, 0, 1, 0;  // coverage only
  if (beyond_window) {
    o.env.obs_grid = 3;
    o.env.obs_cell_m = 50;  // a 150 m window
    o.env.obs_global_grid = 4;
  } else {
    o.env.obs_grid = 5;
    o.env.obs_cell_m = 240;  // a 1200 m window: the whole area from the centre
    o.env.obs_global_grid = 0;
  }
  env::PhaseSpec phase = env::UrbanPhase(20, 600);
  phase.users.num_hotspots = 1;
  phase.users.sigma_pop_m = 100;
  phase.users_seed = 0;  // a new hotspot every episode
  o.chain.phases = {phase};
  o.seed = 1;
  o.interval = 60;
  o.epochs = 4;
  o.minibatch = 60;
  o.actor_hidden = {64, 64};
  o.critic_hidden = {64, 64};
  o.critic_epochs = 10;
  o.critic_minibatch = 15;
  o.critic_lr = 3e-3;
  o.actor_lr = 3e-3;
  o.gamma = 0.99;
  Recipe(&o);
  return o;
}

struct PairedDistances {
  std::vector<double> diffs;  // per episode: policy's final distance - random policy's
  double policy_m = 0, random_m = 0;  // means
  int started_beyond_window = 0;      // episodes whose hotspot centre starts outside the window
};

// The frozen `policy` and a uniformly random policy on the same `episodes` evaluation episodes:
// the distance of the UAV to the hotspot centre at the episode's end.
PairedDistances EvaluatePaired(const RunOptions& o, const MethodSpec& m, FrozenPolicy& policy,
                               int episodes) {
  PairedDistances out;
  absl::StatusOr<env::SwarmEnv> env = env::SwarmEnv::Create(o.env);
  EXPECT_TRUE(env.ok()) << env.status();
  if (!env.ok()) return out;
  const env::PhaseSpec& phase = o.chain.phases[0];
  const double half_window = 0.5 * o.env.obs_grid * o.env.obs_cell_m;
  std::vector<int> actions;
  for (int e = 0; e < episodes; ++e) {
    double d[2];
    for (int who = 0; who < 2; ++who) {  // 0 the policy, 1 random
      EXPECT_TRUE(StartEpisode(o, m, EvaluationEpisodeSeed(o.seed, 0, e), phase, *env).ok());
      if (who == 0) {
        const Eigen::Vector2d offset = env->users().reference_points().col(0) -
                                       env->uav_positions().col(0).head<2>();
        out.started_beyond_window += offset.cwiseAbs().maxCoeff() > half_window ? 1 : 0;
      }
      Rng rng = Rng::Stream(o.seed, "probe/actions").Child(static_cast<uint64_t>(e));
      EXPECT_TRUE(policy.Begin(*env, rng).ok());
      for (int t = 0; t < o.env.horizon; ++t) {
        if (who == 0) {
          EXPECT_TRUE(policy.Act(*env, &actions).ok());
        } else {
          actions.assign(1, static_cast<int>(rng.UniformInt(env::kNumActions)));
        }
        absl::StatusOr<const env::StepResult*> step = env->Step(actions);
        EXPECT_TRUE(step.ok()) << step.status();
        if (!step.ok() || (*step)->done) break;
      }
      d[who] = (env->uav_positions().col(0).head<2>() - env->users().reference_points().col(0))
                   .norm();
    }
    out.diffs.push_back(d[0] - d[1]);
    out.policy_m += d[0] / episodes;
    out.random_m += d[1] / episodes;
  }
  return out;
}

void ExpectFindsTheHotspot(bool beyond_window, double margin_m) {
  const MethodSpec scfl = *FindMethod("scfl");
  const RunOptions o = HotspotTask(beyond_window);
  ASSERT_TRUE(Validate(o).ok()) << Validate(o);
  absl::StatusOr<std::unique_ptr<EmbeddedRun>> run = EmbeddedRun::Create(o, scfl);
  ASSERT_TRUE(run.ok()) << run.status();
  const absl::Status trained = RunLoop(o, scfl, (*run)->ports(), {});
  ASSERT_TRUE(trained.ok()) << trained;
  const std::string checkpoint = (*run)->server()->Save();
  constexpr int kEpisodes = 40;
  for (int sampled = 0; sampled < 2; ++sampled) {
    SCOPED_TRACE(sampled ? "sampled" : "greedy");
    absl::StatusOr<std::unique_ptr<FrozenPolicy>> policy =
        LoadPolicy(o, scfl, {.checkpoint = checkpoint, .sampled = sampled == 1});
    ASSERT_TRUE(policy.ok()) << policy.status();
    const PairedDistances r = EvaluatePaired(o, scfl, **policy, kEpisodes);
    ASSERT_EQ(r.diffs.size(), static_cast<size_t>(kEpisodes));
    double mean = 0;
    for (double x : r.diffs) mean += x / kEpisodes;
    EXPECT_LT(mean, margin_m) << "final distance to the hotspot: policy " << r.policy_m
                              << " m, random " << r.random_m << " m";
    if (beyond_window) {
      EXPECT_GE(r.started_beyond_window, 0.8 * kEpisodes);
    }
  }
}

TEST(ProbeLadderTest, Rung2FrozenPolicyEndsCloserToAHotspotInsideTheWindow) {
  ExpectFindsTheHotspot(/*beyond_window=*/false, -40.0);  // measured -99.4 / -115.7
}

TEST(ProbeLadderTest, Rung3FrozenPolicyEndsCloserToAHotspotBeyondTheWindow) {
  ExpectFindsTheHotspot(/*beyond_window=*/true, -35.0);  // measured -80.1 / -81.2
}

}  // namespace
}  // namespace scfl::experiment
