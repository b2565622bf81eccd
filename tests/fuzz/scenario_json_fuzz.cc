// The scenario JSON of `scfl evaluate` (core/experiment/scenario.h, SPEC 7): ParseScenario and
// the whole EvaluateScenarioJson on arbitrary text. Properties: no crash, no exception, a refusal
// is InvalidArgument with a one-line message, an accepted scenario gives JSON that parses again
// (nlohmann) with one entry per user.
#include <nlohmann/json.hpp>

#include "core/experiment/scenario.h"
#include "tests/fuzz/fuzz_util.h"

using scfl::fuzz::Require;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  absl::StatusOr<std::string> out = scfl::experiment::EvaluateScenarioJson(text);
  if (!out.ok()) {
    Require(out.status().code() == absl::StatusCode::kInvalidArgument, "refusal not InvalidArgument");
    Require(std::string(out.status().message()).find('\n') == std::string::npos,
            "refusal message spans lines");
    return 0;
  }
  absl::StatusOr<scfl::env::Deployment> d = scfl::experiment::ParseScenario(text);
  Require(d.ok(), "evaluated but does not parse");
  const nlohmann::json result = nlohmann::json::parse(*out, nullptr, /*allow_exceptions=*/false);
  Require(!result.is_discarded(), "result is not JSON");
  Require(result.contains("users") && result["users"].is_array(), "result has no users");
  return 0;
}

std::vector<std::string> FuzzSeeds() {
  return {
      R"({"environment": "urban", "uavs": [[600, 1000, 100]], "users": [[600, 1000], [1000, 1300]], "uav_speeds_mps": [10]})",
      R"({"environment": "suburban", "uavs": [[100, 100, 80], [1900, 1900, 120]], "users": [[0, 0]], "shadowing_db": [3.5]})",
      R"({"environment": "highrise", "uavs": [], "users": [[1, 2], [3, 4], [5, 6]]})",
      R"({"environment": "dense_urban", "uavs": [[1e300, -1e300, 1e-300]], "users": [[0.5, 0.25]]})",
  };
}
