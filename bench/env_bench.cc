// EnvStep/M: one full environment step (moves, mobility, association, SINR, rates, KPIs, rewards,
// observations and the global state) with N = 4 UAVs and M users, random actions, under the default
// reward scheme (difference: the N counterfactual networks without each UAV; the issue that chose
// it asks for EnvStep/140 >= 50,000 steps/s). EnvStepLocal/M and EnvStepTeam/M: the same under the
// local and team schemes of SPEC 6; EnvStepGlobalGrid/M: the default with the GBS's 4 x 4 user map
// in the observation.
#include <benchmark/benchmark.h>

#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"

namespace {

void RunSteps(benchmark::State& state, scfl::env::RewardScheme scheme, int global_grid = 0) {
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

void EnvStep(benchmark::State& state) { RunSteps(state, scfl::env::RewardParams{}.scheme); }
void EnvStepLocal(benchmark::State& state) { RunSteps(state, scfl::env::RewardScheme::kLocal); }
void EnvStepTeam(benchmark::State& state) { RunSteps(state, scfl::env::RewardScheme::kTeam); }
void EnvStepGlobalGrid(benchmark::State& state) {
  RunSteps(state, scfl::env::RewardParams{}.scheme, 4);
}
BENCHMARK(EnvStep)->Arg(40)->Arg(60)->Arg(80)->Arg(100)->Arg(120)->Arg(140);
BENCHMARK(EnvStepLocal)->Arg(40)->Arg(100)->Arg(140);
BENCHMARK(EnvStepTeam)->Arg(40)->Arg(100)->Arg(140);
BENCHMARK(EnvStepGlobalGrid)->Arg(100)->Arg(140);

}  // namespace
