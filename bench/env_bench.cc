// EnvStep/M: one full environment step (moves, mobility, association, SINR, rates, KPIs, rewards,
// observations and the global state) with N = 4 UAVs and M users, random actions.
#include <benchmark/benchmark.h>

#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"

namespace {

void EnvStep(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  scfl::env::SwarmConfig config;
  config.horizon = 1 << 30;  // never ends inside the benchmark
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
BENCHMARK(EnvStep)->Arg(40)->Arg(60)->Arg(80)->Arg(100)->Arg(120)->Arg(140);

}  // namespace
