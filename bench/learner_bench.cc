// One client's local update as the loop calls it (SPEC section 8 sizes): UavLearner::ComputeUpdate
// for the scfl method on an interval of T = 50 steps (36 -> 128 -> 128 -> 7 tanh actor, K = 5):
// the PPO objective-wise gradients, Stage 1's pairwise projection and the entropy gradient.
#include <benchmark/benchmark.h>

#include <string>

#include "core/common/random.h"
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

}  // namespace
}  // namespace scfl::experiment
