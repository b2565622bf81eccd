// The cost of one env step through the platform: the EnvService class called directly (the
// embedded mode) against the same class behind its gRPC adapter on a loopback port, driven by the
// EnvClient's Step stream (the distributed mode's per-step hop). Paper sizes: N = 4, M = 100.
#include <fstream>
#include <memory>
#include <sstream>
#include <string>

#include "benchmark/benchmark.h"
#include "services/common/server.h"
#include "services/env/env_service.h"
#include "services/common/clients.h"

namespace scfl::services {
namespace {

std::string PaperYaml() {
  std::ifstream in(std::string(SCFL_SOURCE_DIR) + "/configs/paper.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Steps `api` through episodes (reset at each end), all N actions in one request.
void StepLoop(benchmark::State& state, EnvApi& api) {
  pb::ConfigureEnvRequest config;
  config.mutable_config()->set_yaml(PaperYaml());
  pb::ConfigureEnvResponse dims;
  if (!api.Configure(config, &dims).ok()) {
    state.SkipWithError("Configure failed");
    return;
  }
  pb::ResetResponse reset;
  int episode = 0, t = 0;
  auto do_reset = [&] {
    pb::ResetRequest r;
    r.set_episode(episode++ % dims.total_episodes());
    t = 0;
    return api.Reset(r, &reset).ok();
  };
  if (!do_reset()) {
    state.SkipWithError("Reset failed");
    return;
  }
  pb::StepRequest step;
  for (int i = 0; i < dims.num_uavs(); ++i) step.add_actions()->set_uav_id(i);
  pb::StepResponse response;
  int a = 0;
  for (auto _ : state) {
    step.set_t(t);
    for (int i = 0; i < dims.num_uavs(); ++i) step.mutable_actions(i)->set_action((a++ / 3) % 7);
    if (!api.Step(step, &response).ok()) {
      state.SkipWithError("Step failed");
      return;
    }
    ++t;
    if (response.done()) {
      state.PauseTiming();
      do_reset();
      state.ResumeTiming();
    }
  }
  state.counters["steps/s"] = benchmark::Counter(static_cast<double>(state.iterations()),
                                                 benchmark::Counter::kIsRate);
}

void BM_PlatformEnvStepInProcess(benchmark::State& state) {
  EnvService env(nullptr);
  StepLoop(state, env);
}
BENCHMARK(BM_PlatformEnvStepInProcess)->UseRealTime();

void BM_PlatformEnvStepGrpcLoopback(benchmark::State& state) {
  EnvService env(nullptr);
  EnvGrpcService adapter(&env, nullptr);
  absl::StatusOr<std::unique_ptr<RunningServer>> server =
      StartServer({"bench", "127.0.0.1:0", -1}, {&adapter}, nullptr);
  if (!server.ok()) {
    state.SkipWithError("cannot serve");
    return;
  }
  EnvClient client(MakeChannel((*server)->address()), "env");
  StepLoop(state, client);
  (*server)->Shutdown();
}
BENCHMARK(BM_PlatformEnvStepGrpcLoopback)->UseRealTime();

}  // namespace
}  // namespace scfl::services
