#include <benchmark/benchmark.h>
static void Noop(benchmark::State& s) { for (auto _ : s) benchmark::DoNotOptimize(0); }
BENCHMARK(Noop);
