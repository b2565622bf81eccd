// The command line's usage errors (cli/usage.h) and every binary's --version: unknown subcommands
// and options are named with the nearest valid name, every usage error exits 2 with one line on
// stderr, --version prints the version and the git commit.
#include "cli/usage.h"

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <sstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/common/version.h"

namespace scfl::cli {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

TEST(Usage, NearestFindsTyposOnly) {
  const std::vector<std::string> subs = {"run", "eval", "evaluate", "demo", "health"};
  EXPECT_EQ(Nearest("rn", subs), "run");
  EXPECT_EQ(Nearest("evalute", subs), "evaluate");
  EXPECT_EQ(Nearest("demo", subs), "demo");
  EXPECT_EQ(Nearest("--confg", {"--config", "--out", "--mode"}), "--config");
  EXPECT_EQ(Nearest("--mdoe", {"--config", "--out", "--mode"}), "--mode");  // a swap is one edit
  EXPECT_EQ(Nearest("xyzzy", subs), "");
  EXPECT_EQ(Nearest("distrib", {"embedded", "distributed", "remote"}), "distributed");
}

struct Result {
  int code;
  std::string out, err;
};

// Runs build/bin/BINARY ARGS, capturing stdout and stderr.
Result RunBinary(const std::string& binary, const std::string& args) {
  // Unique per process and call: ctest runs these tests in parallel processes.
  static int calls = 0;
  const std::string stem =
      ::testing::TempDir() + "/scfl_usage_" + std::to_string(getpid()) + "_" + std::to_string(++calls);
  const std::string out = stem + ".out", err = stem + ".err";
  const std::string cmd =
      std::string(SCFL_BIN_DIR) + "/" + binary + " " + args + " >" + out + " 2>" + err;
  const int status = std::system(cmd.c_str());
  auto read = [](const std::string& path) {
    std::string s;
    if (FILE* f = std::fopen(path.c_str(), "r")) {
      char buf[4096];
      size_t n;
      while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) s.append(buf, n);
      std::fclose(f);
    }
    return s;
  };
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, read(out), read(err)};
}

void ExpectUsageError(const std::string& args, const std::string& says) {
  const Result r = RunBinary("scfl", args);
  EXPECT_EQ(r.code, 2) << args << ": " << r.err;
  EXPECT_THAT(r.err, HasSubstr(says)) << args;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << "one line: " << r.err;
  EXPECT_EQ(r.out, "") << args;
}

TEST(Usage, EveryUsageErrorOfScflExits2NamingTheProblem) {
  ExpectUsageError("rn", "unknown subcommand \"rn\" (did you mean \"run\"?)");
  ExpectUsageError("", "a subcommand is required: ");
  ExpectUsageError("run --confg x", "scfl run: unknown option --confg (did you mean --config?)");
  ExpectUsageError("run --config x --mode distrib",
                   "--mode distrib: expected one of embedded, distributed, remote (did you mean "
                   "distributed?)");
  ExpectUsageError("run", "scfl run: --config is required");
  ExpectUsageError("eval --run", "scfl eval-run: ");  // the old name, an alias
  ExpectUsageError("evaluate --scenaro x", "did you mean --scenario?");
  ExpectUsageError("demo --episodes 0", "scfl demo: ");
  ExpectUsageError("health", "scfl health: ");
  ExpectUsageError("--verison", "unknown option --verison (did you mean --version?)");
  ExpectUsageError("run --config x --metrics-port 70000", "scfl run: ");
}

TEST(Usage, EveryBinaryPrintsItsVersionAndCommit) {
  for (const char* binary : {"scfl", "scfl-env", "scfl-learner", "scfl-federation"}) {
    const Result r = RunBinary(binary, "--version");
    EXPECT_EQ(r.code, 0) << binary << ": " << r.err;
    EXPECT_EQ(r.out, VersionLine(binary) + "\n") << binary;
    EXPECT_THAT(r.out, StartsWith(std::string(binary) + " " + std::string(Version()) + " (commit "));
  }
  EXPECT_NE(GitCommit(), "");
}

TEST(Usage, HealthOfNothingListeningExits1) {
  const Result r = RunBinary("scfl", "health 127.0.0.1:1 --timeout 0.2");
  EXPECT_EQ(r.code, 1) << r.err;
  EXPECT_THAT(r.err, HasSubstr("scfl health: "));
}

}  // namespace
}  // namespace scfl::cli
