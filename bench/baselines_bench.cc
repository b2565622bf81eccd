// Baselines: KMeans/M (k-means++ and Lloyd, k = 4, M users in 4 blobs, as at an episode reset of
// Static K-means); FedMaddpgUpdate/R (one Fed-MADDPG iteration at the paper's sizes: N = 4, obs 35,
// state 88, 128-128 networks, B = 64, from a replay buffer holding R transitions: 20,000 is
// paper.yaml's full buffer, whose sampled columns miss the caches); FedMaddpgActAll (the per-step
// action of all N UAVs); FedMaddpgSave/R (FedMaddpg::Save with R stored transitions: the learner
// part of the resume state written after every episode until the replay log); FedMaddpgSaveForReplayLog/R
// (what replaced it: SaveWithoutReplay and the episode's 200 transitions as replay-log records).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <string>

#include "core/baselines/kmeans.h"
#include "core/baselines/maddpg.h"
#include "core/common/random.h"

namespace {

using scfl::Rng;
using scfl::nn::Matrix;

void KMeans(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0));
  Rng data(1);
  Eigen::MatrixXd users(2, m);
  for (int u = 0; u < m; ++u) {
    const int c = u % 4;
    users(0, u) = data.Normal(400.0 + 1200.0 * (c % 2), 100.0);
    users(1, u) = data.Normal(400.0 + 1200.0 * (c / 2), 100.0);
  }
  Rng rng(2);
  for (auto _ : state) {
    auto result = scfl::baselines::KMeans(users, 4, rng);
    benchmark::DoNotOptimize(result);
  }
}
BENCHMARK(KMeans)->Arg(40)->Arg(100)->Arg(140);

scfl::baselines::FedMaddpgOptions PaperSizes() {
  scfl::baselines::FedMaddpgOptions o;
  o.num_agents = 4;
  o.obs_dim = 35;
  o.state_dim = 88;
  o.replay_capacity = 2000;
  o.warmup = 64;
  return o;
}

scfl::baselines::MaddpgTransition RandomTransition(const scfl::baselines::FedMaddpgOptions& o,
                                                   Rng& rng) {
  scfl::baselines::MaddpgTransition t;
  t.state = Matrix::NullaryExpr(o.state_dim, 1, [&] { return rng.Uniform(); });
  t.next_state = Matrix::NullaryExpr(o.state_dim, 1, [&] { return rng.Uniform(); });
  t.obs = Matrix::NullaryExpr(o.obs_dim, o.num_agents, [&] { return rng.Uniform(-1, 1); });
  t.next_obs = Matrix::NullaryExpr(o.obs_dim, o.num_agents, [&] { return rng.Uniform(-1, 1); });
  for (int i = 0; i < o.num_agents; ++i) {
    t.actions.push_back(static_cast<int>(rng.UniformInt(o.num_actions)));
  }
  t.reward = rng.Normal();
  return t;
}

void FedMaddpgUpdate(benchmark::State& state) {
  auto o = PaperSizes();
  const int stored = static_cast<int>(state.range(0));
  o.replay_capacity = std::max(o.replay_capacity, stored);
  Rng rng(3);
  auto learner = scfl::baselines::FedMaddpg::Create(o, rng);
  if (!learner.ok()) state.SkipWithError("create failed");
  for (int k = 0; k < stored; ++k) (void)learner->Store(RandomTransition(o, rng));
  for (auto _ : state) {
    auto d = learner->Update(rng);
    benchmark::DoNotOptimize(d);
  }
}
BENCHMARK(FedMaddpgUpdate)->Arg(500)->Arg(20000)->Unit(benchmark::kMillisecond);

void FedMaddpgSave(benchmark::State& state) {
  auto o = PaperSizes();
  const int stored = static_cast<int>(state.range(0));
  o.replay_capacity = stored;
  Rng rng(5);
  auto learner = scfl::baselines::FedMaddpg::Create(o, rng);
  if (!learner.ok()) state.SkipWithError("create failed");
  for (int k = 0; k < stored; ++k) (void)learner->Store(RandomTransition(o, rng));
  for (auto _ : state) {
    std::string bytes = learner->Save();
    benchmark::DoNotOptimize(bytes);
  }
}
BENCHMARK(FedMaddpgSave)->Arg(20000)->Unit(benchmark::kMillisecond);

// What an embedded run writes per episode instead (core/experiment/resume.h): the learner without
// its buffer, and the episode's 200 transitions as replay-log records.
void FedMaddpgSaveForReplayLog(benchmark::State& state) {
  auto o = PaperSizes();
  const int stored = static_cast<int>(state.range(0));
  o.replay_capacity = stored;
  Rng rng(5);
  auto learner = scfl::baselines::FedMaddpg::Create(o, rng);
  if (!learner.ok()) state.SkipWithError("create failed");
  for (int k = 0; k < stored; ++k) (void)learner->Store(RandomTransition(o, rng));
  for (auto _ : state) {
    std::string bytes = learner->SaveWithoutReplay();
    learner->replay().AppendRecords(learner->replay().added() - 200, &bytes);
    benchmark::DoNotOptimize(bytes);
  }
}
BENCHMARK(FedMaddpgSaveForReplayLog)->Arg(20000)->Unit(benchmark::kMillisecond);

void FedMaddpgActAll(benchmark::State& state) {
  const auto o = PaperSizes();
  Rng rng(4);
  auto learner = scfl::baselines::FedMaddpg::Create(o, rng);
  if (!learner.ok()) state.SkipWithError("create failed");
  const Matrix obs = Matrix::NullaryExpr(o.obs_dim, o.num_agents, [&] { return rng.Uniform(); });
  for (auto _ : state) {
    auto a = learner->ActAll(obs, true, rng);
    benchmark::DoNotOptimize(a);
  }
}
BENCHMARK(FedMaddpgActAll)->Unit(benchmark::kMicrosecond);

}  // namespace
