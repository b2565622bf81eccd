// The YAML run config (core/experiment/config.h): ParseRunConfig on arbitrary text, and an
// override ("key=value", the input's first line) applied to configs/smoke.yaml. Properties: no
// crash, no exception, a refusal is InvalidArgument, an accepted config round-trips: its ToYaml
// parses to a config with the same ToYaml.
#include <fstream>
#include <sstream>

#include "core/experiment/config.h"
#include "core/experiment/results.h"
#include "tests/fuzz/fuzz_util.h"

using scfl::fuzz::Require;

namespace {

const std::string& SmokeYaml() {
  static const std::string* yaml = [] {
    std::ifstream in(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml");
    std::stringstream ss;
    ss << in.rdbuf();
    return new std::string(ss.str());
  }();
  return *yaml;
}

void Check(const absl::StatusOr<scfl::experiment::RunConfig>& config) {
  if (!config.ok()) {
    Require(config.status().code() == absl::StatusCode::kInvalidArgument,
            "refusal not InvalidArgument");
    return;
  }
  const std::string yaml = scfl::experiment::ToYaml(*config);
  absl::StatusOr<scfl::experiment::RunConfig> again = scfl::experiment::ParseRunConfig(yaml);
  Require(again.ok(), "ToYaml of an accepted config is refused");
  Require(scfl::experiment::ToYaml(*again) == yaml, "config does not round-trip");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  Check(scfl::experiment::ParseRunConfig(text));
  const std::string first = text.substr(0, text.find('\n'));
  Check(scfl::experiment::ParseRunConfig(SmokeYaml(), {first}));
  return 0;
}

std::vector<std::string> FuzzSeeds() {
  std::vector<std::string> seeds = {SmokeYaml()};
  for (const char* name : {"paper.yaml", "quick.yaml", "reduced.yaml"}) {
    std::ifstream in(std::string(SCFL_SOURCE_DIR) + "/configs/" + name);
    std::stringstream ss;
    ss << in.rdbuf();
    if (!ss.str().empty()) seeds.push_back(ss.str());
  }
  seeds.push_back("training.epochs=5\n");
  seeds.push_back("chain.0.users.num_users=40\nrun: {method: fed_maddpg}\n");
  seeds.push_back("env.reward.weights=[0.2,0.3,0.8,1.2,0.8]\n");
  seeds.push_back("env: {num_uavs: 2, initial_xy: [[1, 2], [3, 4]]}\n");
  return seeds;
}
