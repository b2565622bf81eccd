// Helpers of the config tests (config_test.cc, learning_choices_test.cc, recipe_test.cc): parse a
// config and either take it or take its error message.
#ifndef SCFL_TESTS_UNIT_EXPERIMENT_CONFIG_TEST_UTIL_H_
#define SCFL_TESTS_UNIT_EXPERIMENT_CONFIG_TEST_UTIL_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/experiment/config.h"
#include "gtest/gtest.h"

namespace scfl::testing {

// The error message of parsing `yaml` with `overrides` (expected to be InvalidArgument), or ""
// when it parsed.
inline std::string ConfigErrorOf(const std::string& yaml,
                                 const std::vector<std::string>& overrides = {}) {
  absl::StatusOr<experiment::RunConfig> c = experiment::ParseRunConfig(yaml, overrides);
  if (c.ok()) return "";
  EXPECT_EQ(c.status().code(), absl::StatusCode::kInvalidArgument) << c.status();
  return std::string(c.status().message());
}

// The parsed config (a failure is a test failure, and gives the default config).
inline experiment::RunConfig ParseOrDie(const std::string& yaml,
                                        const std::vector<std::string>& overrides = {}) {
  absl::StatusOr<experiment::RunConfig> c = experiment::ParseRunConfig(yaml, overrides);
  EXPECT_TRUE(c.ok()) << c.status();
  return c.ok() ? *c : experiment::RunConfig{};
}

}  // namespace scfl::testing

#endif  // SCFL_TESTS_UNIT_EXPERIMENT_CONFIG_TEST_UTIL_H_
