// A small learning task that must learn (SPEC 9's question "does it learn?", in about a second):
// two UAVs, one hotspot of 100 users that stays the same in every episode (PhaseSpec::users_seed),
// SCFL trained on coverage for 60 episodes; its frozen policy must cover more users than its own
// untrained actor on the same evaluation episodes, greedy and sampled.
//
// Layouts: users_seed 1, 2 and 4. Seed 3 puts the hotspot next to the GBS, where the untrained
// swarm already covers 0.90 of the users and there is nothing to learn (measured: +0.003). Measured
// gains (coverage, trained - untrained, greedy / sampled): seed 1 +0.095 / +0.052, seed 2
// +0.025 / +0.064, seed 4 +0.111 / +0.117. The assertions leave room below these numbers; a policy
// that does not learn (or an actor update that never reaches the learners) gives about 0.
#include <string>
#include <vector>

#include "core/experiment/evaluation.h"
#include "core/experiment/embedded.h"
#include "core/experiment/run_options.h"
#include "gtest/gtest.h"

namespace scfl::experiment {
namespace {

RunOptions HotspotTask(uint64_t users_seed) {
  RunOptions o;
  o.env.num_uavs = 2;
  o.env.initial_xy = {{300, 300}, {1700, 300}};
  o.env.horizon = 80;
  o.env.reward.scheme = env::RewardScheme::kTeam;
  o.env.reward.weights << 0, 0, 0, 1, 0;  // coverage only: the task is "cover the hotspot"
  o.env.obs_global_grid = 4;
  env::PhaseSpec phase = env::UrbanPhase(100, 60);
  phase.users.num_hotspots = 1;
  phase.users_seed = users_seed;  // the same hotspot in every episode
  o.chain.phases = {phase};
  o.seed = 1;
  o.interval = 40;
  o.epochs = 4;
  o.minibatch = 40;
  o.actor_hidden = {32, 32};
  o.critic_hidden = {32, 32};
  o.critic_epochs = 4;
  o.critic_minibatch = 40;
  o.actor_lr = 3e-3;
  return o;
}

double MeanCoverage(const std::vector<EvaluationRow>& rows) {
  double sum = 0;
  for (const EvaluationRow& r : rows) sum += r.episode.kpis.coverage;
  return rows.empty() ? 0.0 : sum / rows.size();
}

TEST(SmallLearningTaskTest, TrainedPolicyCoversTheHotspotBetterThanItsUntrainedActor) {
  const MethodSpec scfl = *FindMethod("scfl");
  double total_gain[2] = {0, 0};
  const std::vector<uint64_t> layouts = {1, 2, 4};
  for (uint64_t layout : layouts) {
    SCOPED_TRACE(layout);
    const RunOptions o = HotspotTask(layout);
    absl::StatusOr<std::unique_ptr<EmbeddedRun>> run = EmbeddedRun::Create(o, scfl);
    ASSERT_TRUE(run.ok()) << run.status();
    ASSERT_TRUE((*run)->Run({}).ok());
    const std::string trained = (*run)->server()->Save();
    for (int sampled = 0; sampled < 2; ++sampled) {
      SCOPED_TRACE(sampled ? "sampled" : "greedy");
      auto after = LoadPolicy(o, scfl, {.checkpoint = trained, .sampled = sampled == 1});
      auto before = LoadPolicy(o, scfl, {.checkpoint = std::nullopt, .sampled = sampled == 1});
      ASSERT_TRUE(after.ok() && before.ok());
      auto a = EvaluatePolicy(o, scfl, 0, 5, "urban", **after);
      auto b = EvaluatePolicy(o, scfl, 0, 5, "urban", **before);
      ASSERT_TRUE(a.ok() && b.ok());
      const double gain = MeanCoverage(*a) - MeanCoverage(*b);
      EXPECT_GT(gain, 0.01) << "untrained " << MeanCoverage(*b) << " trained " << MeanCoverage(*a);
      total_gain[sampled] += gain;
    }
  }
  EXPECT_GT(total_gain[0] / layouts.size(), 0.05);  // greedy: measured +0.077
  EXPECT_GT(total_gain[1] / layouts.size(), 0.05);  // sampled: measured +0.078
}

}  // namespace
}  // namespace scfl::experiment
