#include "cli/demo.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

namespace scfl::cli {
namespace {

// Smoke test of the `make run` job: every example deployment is evaluated and one row per phase
// of the chain is printed; the same seed prints the same KPIs.
TEST(Demo, EvaluatesTheExamplesAndRollsThroughTheChain) {
  DemoOptions o;
  o.examples_dir = std::string(SCFL_SOURCE_DIR) + "/configs/examples";
  o.num_users = 20;
  auto run = [&] {
    std::ostringstream out, err;
    EXPECT_EQ(RunDemo(o, out, err), 0) << err.str();
    EXPECT_TRUE(err.str().empty()) << err.str();
    return out.str();
  };
  const std::string a = run();
  for (const char* s : {"four_uav_grid_urban.json", "hotspot_pair_suburban.json", "single_uav_highrise.json",
                        "\nurban ", "\nsuburban ", "\nrural "})
    EXPECT_NE(a.find(s), std::string::npos) << s;
  const std::string b = run();
  // Everything but the final timing line is deterministic.
  EXPECT_EQ(a.substr(0, a.rfind("env steps")), b.substr(0, b.rfind("env steps")));
}

TEST(Demo, ABadExampleFailsWithItsName) {
  DemoOptions o;
  o.examples_dir = ::testing::TempDir() + "/scfl_demo_bad";
  std::filesystem::create_directories(o.examples_dir);
  std::ofstream(o.examples_dir + "/broken.json") << "{\"environment\": \"urban\"";
  std::ostringstream out, err;
  EXPECT_NE(RunDemo(o, out, err), 0);
  EXPECT_NE(err.str().find("broken.json"), std::string::npos) << err.str();
}

// A missing or empty examples folder is a usage error (exit 2, one line), not an empty table.
TEST(Demo, AMissingOrEmptyExamplesFolderIsRefused) {
  DemoOptions o;
  o.examples_dir = ::testing::TempDir() + "/scfl_demo_missing";
  std::filesystem::remove_all(o.examples_dir);
  std::ostringstream out, err;
  EXPECT_EQ(RunDemo(o, out, err), 2);
  EXPECT_NE(err.str().find("scfl_demo_missing"), std::string::npos) << err.str();
  EXPECT_EQ(out.str(), "");
  std::filesystem::create_directories(o.examples_dir);
  std::ostringstream out2, err2;
  EXPECT_EQ(RunDemo(o, out2, err2), 2);
  EXPECT_NE(err2.str().find("no *.json"), std::string::npos) << err2.str();
}

}  // namespace
}  // namespace scfl::cli
