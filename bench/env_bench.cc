// EnvStep/M: one full environment step (moves, mobility, association, SINR, rates, KPIs, rewards,
// observations and the global state) with N = 4 UAVs and M users, random actions, under the default
// reward scheme (local). EnvStepTeam/M and EnvStepDifference/M: the same under the team and
// difference schemes of SPEC 6 (difference adds the N counterfactual networks without each UAV);
// EnvStepGlobalGrid/M: the difference scheme with the GBS's 4 x 4 user map in the observation.
#include <benchmark/benchmark.h>

#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"

namespace {

void RunSteps(benchmark::State& state, scfl::env::RewardScheme scheme, int global_grid) {
  const int m = static_cast<int>(state.range(0));
  scfl::env::SwarmConfig config;
  config.horizon = 1 << 30;  // never ends inside the benchmark
  config.reward.scheme = scheme;
  config.obs_global_grid = global_grid;
  scfl::env::SwarmEnv env(config);
  if (!env.Reset(1, scfl::env::UrbanPhase(m, 1)).ok()) state.SkipWithError("reset failed");
  scfl::Rng rng(7);
  std::vector<int> actions(config.num_uavs);
  for (auto _ : state) {
    for (auto& a : actions) a = static_cast<int>(rng.UniformInt(scfl::env::kNumActions));
    auto r = env.Step(actions);
    benchmark::DoNotOptimize(r);
  }
  state.SetItemsProcessed(state.iterations());
}

void EnvStep(benchmark::State& state) { RunSteps(state, scfl::env::RewardScheme::kLocal, 0); }
void EnvStepTeam(benchmark::State& state) { RunSteps(state, scfl::env::RewardScheme::kTeam, 0); }
void EnvStepDifference(benchmark::State& state) {
  RunSteps(state, scfl::env::RewardScheme::kDifference, 0);
}
void EnvStepGlobalGrid(benchmark::State& state) {
  RunSteps(state, scfl::env::RewardScheme::kDifference, 4);
}
BENCHMARK(EnvStep)->Arg(40)->Arg(60)->Arg(80)->Arg(100)->Arg(120)->Arg(140);
BENCHMARK(EnvStepTeam)->Arg(40)->Arg(100)->Arg(140);
BENCHMARK(EnvStepDifference)->Arg(40)->Arg(60)->Arg(80)->Arg(100)->Arg(120)->Arg(140);
BENCHMARK(EnvStepGlobalGrid)->Arg(100)->Arg(140);

}  // namespace
