// PPO kernel benchmarks (SPEC section 8 sizes): one client's objective-wise gradients for a
// 64-sample minibatch with K = 5 objectives, actor 36 -> 128 -> 128 -> 7 (tanh).
#include <benchmark/benchmark.h>

#include <cmath>

#include "core/common/random.h"
#include "core/nn/adam.h"
#include "core/nn/categorical.h"
#include "core/nn/mlp.h"
#include "core/rl/ppo.h"

namespace scfl::rl {
namespace {

constexpr int kObsDim = 36, kActions = 7, kObjectives = 5;

nn::Mlp MakeActor(Rng& rng) {
  return nn::Mlp({.input = kObsDim, .hidden = {128, 128}, .output = kActions,
                  .activation = nn::Activation::kTanh, .output_gain = 0.01},
                 rng);
}

nn::Matrix RandomMatrix(Eigen::Index rows, Eigen::Index cols, Rng& rng) {
  nn::Matrix m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m(i) = rng.Normal();
  return m;
}

// A minibatch with ratios spread around 1 (some clipped) and K advantage columns.
PpoMinibatch MakeMinibatch(const nn::Mlp& actor, int batch, Rng& rng) {
  PpoMinibatch mb;
  mb.obs = RandomMatrix(kObsDim, batch, rng);
  for (int b = 0; b < batch; ++b) mb.actions.push_back(static_cast<int>(rng.UniformInt(kActions)));
  mb.old_log_probs = nn::LogProb(actor.Forward(mb.obs), mb.actions);
  for (int b = 0; b < batch; ++b) mb.old_log_probs(b) += 0.3 * rng.Normal();
  mb.advantages = RandomMatrix(batch, kObjectives, rng);
  return mb;
}

void PpoRound(benchmark::State& state) {
  Rng rng(1);
  const nn::Mlp actor = MakeActor(rng);
  const PpoMinibatch mb = MakeMinibatch(actor, 64, rng);
  const nn::Vector w = nn::Vector::Constant(kObjectives, 1.0 / kObjectives);
  const PpoOptions options;
  PpoWorkspace workspace;
  PpoGradients out;
  for (auto _ : state) {
    const absl::Status s = ObjectiveWiseGradients(actor, mb, w, options, &workspace, &out);
    benchmark::DoNotOptimize(out.objective_grads.data());
    if (!s.ok()) state.SkipWithError(std::string(s.message()).c_str());
  }
  state.counters["params"] = static_cast<double>(actor.num_params());
  state.counters["clip_frac"] = out.diagnostics.clip_fraction;
}
BENCHMARK(PpoRound)->Unit(benchmark::kMicrosecond);

// Reference for PpoRound: the same K gradients from K separate Mlp::Backward passes.
void PpoRoundKBackwardPasses(benchmark::State& state) {
  Rng rng(1);
  const nn::Mlp actor = MakeActor(rng);
  const PpoMinibatch mb = MakeMinibatch(actor, 64, rng);
  const nn::Matrix coeffs = RandomMatrix(64, kObjectives, rng);
  nn::MlpCache cache;
  nn::Matrix grads(actor.num_params(), kObjectives);
  nn::Vector g(actor.num_params());
  for (auto _ : state) {
    const nn::Matrix logits = actor.Forward(mb.obs, &cache);
    const nn::Matrix upstream = nn::DLogProbDLogits(logits, mb.actions);
    for (int k = 0; k < kObjectives; ++k) {
      g.setZero();
      actor.Backward(cache, upstream * coeffs.col(k).asDiagonal(), &g);
      grads.col(k) = g;
    }
    benchmark::DoNotOptimize(grads.data());
  }
}
BENCHMARK(PpoRoundKBackwardPasses)->Unit(benchmark::kMicrosecond);

void MlpForward(benchmark::State& state) {
  Rng rng(2);
  const nn::Mlp actor = MakeActor(rng);
  const nn::Matrix x = RandomMatrix(kObsDim, state.range(0), rng);
  for (auto _ : state) {
    nn::Matrix y = actor.Forward(x);
    benchmark::DoNotOptimize(y.data());
  }
}
BENCHMARK(MlpForward)->Arg(1)->Arg(64)->Unit(benchmark::kMicrosecond);

// One in-place Adam step over P parameters: the actor (22,151) and paper.yaml's critic (92 -> 128
// -> 128 -> 5, 29,061), which takes 20 such steps per interval.
void AdamStepInPlace(benchmark::State& state) {
  Rng rng(3);
  const nn::Vector grad = RandomMatrix(state.range(0), 1, rng);
  nn::Vector theta = RandomMatrix(state.range(0), 1, rng);
  nn::Adam adam(state.range(0), {.lr = 1e-3});
  for (auto _ : state) {
    adam.StepInPlace(grad, theta);
    benchmark::DoNotOptimize(theta.data());
  }
}
BENCHMARK(AdamStepInPlace)->Arg(22151)->Arg(29061)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace scfl::rl
