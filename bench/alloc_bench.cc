// Heap allocations on the hot path of a paper-size embedded run (issue 13 item 4: "nothing
// allocated per round or step"; bench/hot_path_allocations.h): configs/paper.yaml's sizes
// (N = 4, M = 100 urban users, actor 36 -> 128 -> 128 -> 7, critic 92 -> 128 -> 128 -> 5,
// interval 50, 10 epochs), two episodes of 200 steps and 40 rounds, the first one a warm-up.
// Counters: allocations and bytes per step and per round (mean), and the worst step and round.
#include <benchmark/benchmark.h>

#include <string>

#include "bench/hot_path_allocations.h"
#include "core/env/task_chain.h"

namespace scfl::bench {
namespace {

void EmbeddedAllocations(benchmark::State& state, const char* method) {
  experiment::RunOptions o;
  o.chain.phases = {env::UrbanPhase(100, 2)};
  o.seed = 1;
  HotPathAllocations a;
  for (auto _ : state) {
    absl::StatusOr<HotPathAllocations> counted =
        CountHotPathAllocations(o, *experiment::FindMethod(method));
    if (!counted.ok()) {
      state.SkipWithError(std::string(counted.status().message()).c_str());
      return;
    }
    a = *counted;
  }
  state.counters["steps"] = a.steps.segments;
  state.counters["allocs_per_step"] = a.steps.CallsPer();
  state.counters["bytes_per_step"] = a.steps.BytesPer();
  state.counters["max_allocs_step"] = static_cast<double>(a.steps.max_calls);
  state.counters["rounds"] = a.rounds.segments;
  state.counters["allocs_per_round"] = a.rounds.CallsPer();
  state.counters["bytes_per_round"] = a.rounds.BytesPer();
  state.counters["max_allocs_round"] = static_cast<double>(a.rounds.max_calls);
}
BENCHMARK_CAPTURE(EmbeddedAllocations, scfl, "scfl")->Iterations(1)->Unit(benchmark::kSecond);
BENCHMARK_CAPTURE(EmbeddedAllocations, fed_mappo, "fed_mappo")
    ->Iterations(1)
    ->Unit(benchmark::kSecond);

}  // namespace
}  // namespace scfl::bench
