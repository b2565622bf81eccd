// EnvStep/M: one full environment step (moves, mobility, association, SINR, rates, KPIs, rewards,
// observations and the global state) with N = 4 UAVs and M users, random actions, under the default
// reward scheme (difference: the N counterfactual networks without each UAV; the issue that chose
// it asks for EnvStep/140 >= 50,000 steps/s). EnvStepLocal/M and EnvStepTeam/M: the same under the
// local and team schemes of SPEC 6; EnvStepGlobalGrid/M: the default with the GBS's 4 x 4 user map
// in the observation.
// The parts of EnvStep/M, each on the state of an env stepped for a while (M users, N = 4):
// EnvPartNetwork/M (NetworkModel::Evaluate + ComputeKpis), EnvPartCounterfactuals/M (the N
// networks without each UAV), EnvPartRewards/M (RewardModel::Compute under difference, the
// counterfactuals included), EnvPartUsers/M (one mobility step of the M users). What EnvStep/M
// spends beyond their sum is the UAV moves, the observations and the state.
#include <benchmark/benchmark.h>

#include "core/common/random.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"
#include "core/env/rewards.h"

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
// An env after 50 random steps of the urban phase (the benchmarks of the parts start from it).
scfl::env::SwarmEnv SteppedEnv(int m) {
  scfl::env::SwarmConfig config;
  config.horizon = 1 << 30;
  scfl::env::SwarmEnv env(config);
  (void)env.Reset(1, scfl::env::UrbanPhase(m, 1));
  scfl::Rng rng(7);
  std::vector<int> actions(config.num_uavs);
  for (int t = 0; t < 50; ++t) {
    for (auto& a : actions) a = static_cast<int>(rng.UniformInt(scfl::env::kNumActions));
    (void)env.Step(actions);
  }
  return env;
}

void EnvPartNetwork(benchmark::State& state) {
  const scfl::env::SwarmEnv env = SteppedEnv(static_cast<int>(state.range(0)));
  scfl::env::NetworkSnapshot s;
  for (auto _ : state) {
    env.network().Evaluate(env.uav_positions(), env.users().positions(), env.shadowing_gain(), &s);
    scfl::env::Kpis k = env.network().ComputeKpis(s);
    benchmark::DoNotOptimize(k);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations());
}

void EnvPartCounterfactuals(benchmark::State& state) {
  const scfl::env::SwarmEnv env = SteppedEnv(static_cast<int>(state.range(0)));
  scfl::env::Counterfactuals cf;
  for (auto _ : state) {
    cf.Compute(env.snapshot(), env.config().channel);
    benchmark::DoNotOptimize(cf.min_rate_bps(0));
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations());
}

void EnvPartRewards(benchmark::State& state) {
  const scfl::env::SwarmEnv env = SteppedEnv(static_cast<int>(state.range(0)));
  scfl::env::RewardModel model;
  const int n = env.num_uavs();
  const Eigen::VectorXd power = Eigen::VectorXd::Constant(n, 100.0);
  const std::vector<int> hits(n, 0);
  Eigen::MatrixXd rewards;
  Eigen::VectorXd coverage;
  for (auto _ : state) {
    model.Compute(env.config().reward, env.config().channel, env.snapshot(), env.last().kpis, power,
                  hits, hits, &rewards, &coverage);
    benchmark::DoNotOptimize(rewards.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations());
}

void EnvPartUsers(benchmark::State& state) {
  const scfl::env::SwarmEnv env = SteppedEnv(static_cast<int>(state.range(0)));
  scfl::env::UserPopulation users = env.users();
  scfl::Rng rng(11);
  for (auto _ : state) {
    users.Step(1.0, rng);
    benchmark::DoNotOptimize(users.positions().data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations());
}

BENCHMARK(EnvStep)->Arg(40)->Arg(60)->Arg(80)->Arg(100)->Arg(120)->Arg(140);
BENCHMARK(EnvStepLocal)->Arg(40)->Arg(100)->Arg(140);
BENCHMARK(EnvStepTeam)->Arg(40)->Arg(100)->Arg(140);
BENCHMARK(EnvStepGlobalGrid)->Arg(100)->Arg(140);
BENCHMARK(EnvPartNetwork)->Arg(140);
BENCHMARK(EnvPartCounterfactuals)->Arg(140);
BENCHMARK(EnvPartRewards)->Arg(140);
BENCHMARK(EnvPartUsers)->Arg(140);

}  // namespace
