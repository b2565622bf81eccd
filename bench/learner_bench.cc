// One client's local update as the loop calls it (SPEC section 8 sizes): UavLearner::ComputeUpdate
// for the scfl method on an interval of T = 50 steps (36 -> 128 -> 128 -> 7 tanh actor, K = 5):
// the PPO objective-wise gradients, Stage 1's pairwise projection and the entropy gradient.
#include <benchmark/benchmark.h>

#include <string>
#include <vector>

#include "absl/strings/str_cat.h"

#include "core/common/random.h"
#include "core/experiment/config.h"
#include "core/experiment/embedded.h"
#include "core/experiment/method.h"
#include "core/experiment/networks.h"
#include "core/experiment/uav_learner.h"

namespace scfl::experiment {
namespace {

constexpr int kObsDim = 36, kActions = 7, kObjectives = 5, kSteps = 50;

void UavLearnerComputeUpdate(benchmark::State& state, const char* method_name) {
  Rng rng(3);
  const UavLearnerOptions options{.obs_dim = kObsDim, .num_actions = kActions,
                                  .num_objectives = kObjectives};
  const nn::Mlp actor(ActorSpec(kObsDim, kActions, options.actor_hidden), rng);
  absl::StatusOr<UavLearner> learner =
      UavLearner::Create(0, options, *FindMethod(method_name), actor.params());
  if (!learner.ok()) {
    state.SkipWithError(std::string(learner.status().message()).c_str());
    return;
  }
  nn::Matrix advantages(kSteps, kObjectives);
  for (int t = 0; t < kSteps; ++t) {
    nn::Vector obs(kObsDim), reward(kObjectives);
    for (auto& x : obs) x = rng.Normal();
    for (auto& x : reward) x = rng.Normal();
    const Action a = *learner->Act(obs, /*greedy=*/false, rng);
    // Old log-probabilities off the current actor, so some ratios are clipped.
    (void)learner->Store(obs, a.action, a.log_prob + 0.3 * rng.Normal(), reward);
    for (int k = 0; k < kObjectives; ++k) advantages(t, k) = rng.Normal();
  }
  UpdateOptions update;
  update.weights = nn::Vector::Constant(kObjectives, 1.0 / kObjectives);
  for (auto _ : state) {
    absl::StatusOr<LearnerUpdate> u = learner->ComputeUpdate(advantages, {}, update, rng);
    if (!u.ok()) {
      state.SkipWithError(std::string(u.status().message()).c_str());
      return;
    }
    benchmark::DoNotOptimize(u->upload.g.data());
  }
}
BENCHMARK_CAPTURE(UavLearnerComputeUpdate, scfl, "scfl")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(UavLearnerComputeUpdate, fed_mappo, "fed_mappo")->Unit(benchmark::kMicrosecond);

// The acting of one UAV in E env copies (training.rollout_envs): one batched forward of the
// E observations and E draws (UavLearner::ActBatch); items = samples, so the per-sample cost is
// comparable across E.
void UavLearnerActBatch(benchmark::State& state) {
  const int copies = static_cast<int>(state.range(0));
  Rng rng(5);
  const UavLearnerOptions options{.obs_dim = kObsDim, .num_actions = kActions,
                                  .num_objectives = kObjectives};
  const nn::Mlp actor(ActorSpec(kObsDim, kActions, options.actor_hidden), rng);
  absl::StatusOr<UavLearner> learner =
      UavLearner::Create(0, options, *FindMethod("scfl"), actor.params());
  nn::Matrix obs(kObsDim, copies);
  for (Eigen::Index j = 0; j < obs.size(); ++j) obs.data()[j] = static_cast<nn::Scalar>(rng.Normal());
  std::vector<Action> actions;
  for (auto _ : state) {
    if (absl::Status s = learner->ActBatch(obs, /*greedy=*/false, rng, &actions); !s.ok()) {
      state.SkipWithError(std::string(s.message()).c_str());
      return;
    }
    benchmark::DoNotOptimize(actions.data());
  }
  state.SetItemsProcessed(state.iterations() * copies);
}
BENCHMARK(UavLearnerActBatch)->Arg(1)->Arg(4)->Arg(16)->Unit(benchmark::kMicrosecond);

// One Urban phase of 4 episodes (8 with 8 copies) of configs/tuned.yaml's learning (Table II
// sizes, M = 100, 4 UAVs, 200 steps), embedded, with E env copies: the whole of Algorithm 1 per
// env step (acting, env, federation, rounds); items = env steps, so items/s is the embedded run's
// sample rate.
void EmbeddedTunedPhase(benchmark::State& state) {
  const int copies = static_cast<int>(state.range(0));
  const int episodes = copies > 4 ? copies : 4;
  absl::StatusOr<RunConfig> c = LoadRunConfig(
      "configs/tuned.yaml",
      {absl::StrCat("training.rollout_envs=", copies),
       absl::StrCat("checkpoint.every_episodes=", copies), "chain=[{preset: urban, episodes: " +
                                                               std::to_string(episodes) + "}]"});
  if (!c.ok()) {
    state.SkipWithError(std::string(c.status().message()).c_str());
    return;
  }
  const MethodSpec method = *FindMethod("scfl");
  for (auto _ : state) {
    absl::StatusOr<std::vector<EpisodeRow>> rows = RunEmbedded(c->run, method, {});
    if (!rows.ok()) {
      state.SkipWithError(std::string(rows.status().message()).c_str());
      return;
    }
    benchmark::DoNotOptimize(rows->data());
  }
  state.SetItemsProcessed(state.iterations() * episodes * c->run.env.horizon);
}
BENCHMARK(EmbeddedTunedPhase)->Arg(1)->Arg(4)->Arg(8)->Unit(benchmark::kMillisecond)->Iterations(2);

}  // namespace
}  // namespace scfl::experiment
