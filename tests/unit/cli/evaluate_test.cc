#include "cli/evaluate.h"

#include <cstdio>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

namespace scfl::cli {
namespace {

struct Outcome {
  int code;
  std::string out, err;
};

Outcome RunCli(const std::string& input) {
  std::istringstream in(input);
  std::ostringstream out, err;
  const int code = RunEvaluate(in, out, err);
  return {code, out.str(), err.str()};
}

void ExpectRefused(const std::string& input, const std::string& needle) {
  const Outcome o = RunCli(input);
  EXPECT_NE(o.code, 0) << input;
  EXPECT_TRUE(o.out.empty()) << input;
  EXPECT_NE(o.err.find(needle), std::string::npos) << "stderr: " << o.err;
  // Exactly one line.
  ASSERT_FALSE(o.err.empty());
  EXPECT_EQ(o.err.find('\n'), o.err.size() - 1) << o.err;
}

TEST(Evaluate, ContractOnTheHandComputedLayout) {
  const Outcome o = RunCli(R"({"environment": "urban", "uavs": [[600, 1000, 100]],
                            "users": [[600, 1000], [1000, 1300]], "uav_speeds_mps": [10]})");
  ASSERT_EQ(o.code, 0) << o.err;
  EXPECT_TRUE(o.err.empty());
  const auto j = nlohmann::json::parse(o.out);
  // Keys in the SPEC 7 order.
  std::vector<std::string> keys;
  const auto ordered = nlohmann::ordered_json::parse(o.out);
  for (const auto& [k, v] : ordered.items()) keys.push_back(k);
  EXPECT_EQ(keys, (std::vector<std::string>{"users", "loads", "propulsion_w", "metrics"}));
  ASSERT_EQ(j["users"].size(), 2u);
  EXPECT_EQ(j["users"][0]["serving"], 1);
  EXPECT_EQ(j["users"][1]["serving"], 0);
  EXPECT_NEAR(j["users"][0]["sinr_db"].get<double>(), 17.09629528309759, 1e-9);
  EXPECT_NEAR(j["users"][1]["rate_mbps"].get<double>(), 120.03079453794713, 1e-8);
  EXPECT_EQ(j["loads"], nlohmann::json::parse("[1, 1]"));
  EXPECT_NEAR(j["propulsion_w"][0].get<double>(), 126.029, 5e-4);
  EXPECT_NEAR(j["metrics"]["throughput_mbps"].get<double>(), 234.1737842476466, 1e-7);
  EXPECT_DOUBLE_EQ(j["metrics"]["coverage"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(j["metrics"]["jfi_load"].get<double>(), 1.0);
  for (const char* k : {"throughput_mbps", "jfi_rate", "coverage", "min_qos_mbps", "jfi_load"})
    EXPECT_TRUE(j["metrics"].contains(k)) << k;
}

TEST(Evaluate, OptionalListsDefaultToZero) {
  const std::string base = R"({"environment": "suburban", "uavs": [[500, 500, 100], [1500, 1500, 90]],
                               "users": [[510, 500], [1400, 1500], [1000, 900]])";
  const Outcome a = RunCli(base + "}");
  const Outcome b = RunCli(base + R"(, "shadowing_db": [0, 0, 0], "uav_speeds_mps": [0, 0]})");
  ASSERT_EQ(a.code, 0) << a.err;
  EXPECT_EQ(a.out, b.out);
  const auto j = nlohmann::json::parse(a.out);
  EXPECT_NEAR(j["propulsion_w"][1].get<double>(), 168.484, 5e-4);
  // Shadowing changes the GBS link only.
  const Outcome c = RunCli(base + R"(, "shadowing_db": [0, 0, 30]})");
  ASSERT_EQ(c.code, 0);
  EXPECT_NE(c.out, a.out);
}

TEST(Evaluate, BadInputIsRefusedWithOneLineNamingTheProblem) {
  ExpectRefused("{not json", "malformed JSON");
  ExpectRefused("[1, 2]", "object");
  ExpectRefused(R"({"environment": "mars", "uavs": [[500, 500, 100]], "users": []})", "mars");
  ExpectRefused(R"({"environment": "urban", "uavs": [], "users": [[1, 1]]})", "at least one UAV");
  ExpectRefused(R"({"environment": "urban", "users": [[1, 1]]})", "uavs");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500, 130]], "users": []})", "C1");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500, 79.9]], "users": []})", "C1");
  ExpectRefused(R"({"environment": "urban", "uavs": [[2100, 500, 100]], "users": []})", "C2");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500, 100], [510, 500, 105]], "users": []})", "C3");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500, 100]], "users": [[-1, 5]]})", "users[0]");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500, 100]], "users": [[5, 2000.5]]})", "users[0]");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500, 100]], "users": [[1, 1]], "shadowing_db": [0, 1]})",
                "shadowing_db");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500, 100]], "users": [], "uav_speeds_mps": [1, 2]})",
                "uav_speeds_mps");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500]], "users": []})", "uavs[0]");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, "a", 100]], "users": []})", "uavs[0][1]");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500, 100]], "users": [], "extra": 1})", "extra");
  ExpectRefused(R"({"environment": "urban", "uavs": [[500, 500, 100]], "users": [], "uav_speeds_mps": [-3]})",
                "uav_speeds_mps[0]");
}

// Found by the scenario_json fuzz harness (docs/reliability.md): a number beyond double's range
// made nlohmann throw out_of_range past the parser's catch, which killed `scfl evaluate` and, in
// EvaluateDeployment, the scfl-env process.
TEST(Evaluate, ANumberBeyondDoublesRangeIsRefusedNotThrown) {
  ExpectRefused(R"({"environment": "urban", "uavs": [[1e3000, 0, 100]], "users": [[0, 0]]})",
                "number overflow");
  ExpectRefused(R"({"environment": "urban", "uavs": [], "users": [[-1e400, 0]]})",
                "malformed JSON");
}

// Found by the scenario_json fuzz harness: a string holding a newline, quoted in the refusal,
// made it span two lines.
TEST(Evaluate, ARefusalQuotingANewlineStaysOneLine) {
  const Outcome o = RunCli(R"({"environment": "dense\nurban", "uavs": [], "users": [[0, 0]]})");
  EXPECT_EQ(o.code, 2);
  EXPECT_NE(o.err.find("dense\\nurban"), std::string::npos) << o.err;
  EXPECT_EQ(o.err.find('\n'), o.err.size() - 1) << o.err;  // the one line's own end
}

TEST(Evaluate, BinaryReadsStdinAndExitsNonZeroOnBadInput) {
  const std::string bin = std::string(SCFL_BIN_DIR) + "/scfl";
  const std::string ok_cmd = "echo '{\"environment\":\"urban\",\"uavs\":[[1500,1500,100]],\"users\":[[1500,1500]]}' | " +
                             bin + " evaluate --scenario - 2>/dev/null";
  FILE* p = popen(ok_cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  char buf[4096];
  std::string out;
  while (fgets(buf, sizeof buf, p)) out += buf;
  EXPECT_EQ(pclose(p), 0);
  EXPECT_EQ(nlohmann::json::parse(out)["users"][0]["serving"], 1);

  const std::string bad_cmd = "echo '{\"environment\":\"urban\"' | " + bin + " evaluate --scenario - 2>&1 >/dev/null";
  p = popen(bad_cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string err;
  while (fgets(buf, sizeof buf, p)) err += buf;
  EXPECT_NE(pclose(p), 0);
  EXPECT_NE(err.find("malformed JSON"), std::string::npos) << err;

  const std::string missing = bin + " evaluate --scenario /nonexistent/x.json 2>&1 >/dev/null";
  p = popen(missing.c_str(), "r");
  err.clear();
  while (fgets(buf, sizeof buf, p)) err += buf;
  EXPECT_NE(pclose(p), 0);
  EXPECT_NE(err.find("/nonexistent/x.json"), std::string::npos);
}

}  // namespace
}  // namespace scfl::cli
