// `scfl run` end to end, as a user runs it: the binary, a config, a run folder; both modes.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <regex>
#include <string>
#include <vector>

#include "core/experiment/evaluation.h"
#include "core/experiment/method.h"
#include "services/platform/dev_credentials.h"
#include "services/platform/launcher.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/integration/process_util.h"

namespace scfl {
namespace {

using ::testing::HasSubstr;
using namespace testing_util;

std::vector<std::string> RunArgs(const std::string& out, const std::string& mode,
                                 const std::vector<std::string>& extra = {}) {
  std::vector<std::string> a = {Bin("scfl"), "run", "--config", Source("configs/smoke.yaml"),
                                "--out", out, "--mode", mode, "--no-progress"};
  a.insert(a.end(), extra.begin(), extra.end());
  return a;
}

// Runs smoke.yaml with `method` in `mode` and returns the run folder.
std::string RunSmoke(const std::string& name, const std::string& method, const std::string& mode) {
  const std::string dir = TempDir(name);
  std::string out, err;
  const int code = RunToEnd(RunArgs(dir + "/run", mode, {"--method", method}), dir, &out, &err);
  EXPECT_EQ(code, 0) << "stdout:\n" << out << "stderr:\n" << err;
  EXPECT_THAT(out, HasSubstr("results: " + dir + "/run"));
  return dir + "/run";
}

int CsvRows(const std::string& csv) { return static_cast<int>(Lines(csv).size()) - 1; }

TEST(RunTest, EmbeddedAndDistributedGiveTheSameEpisodes) {
  const std::string embedded = RunSmoke("emb_scfl", "scfl", "embedded");
  const std::string distributed = RunSmoke("dist_scfl", "scfl", "distributed");
  const std::string a = ReadFile(embedded + "/episodes.csv");
  const std::string b = ReadFile(distributed + "/episodes.csv");
  ASSERT_GT(CsvRows(a), 2);
  EXPECT_EQ(a, b);
  // The rounds log agrees too, and every episode federated at least one round.
  EXPECT_EQ(ReadFile(embedded + "/rounds.jsonl"), ReadFile(distributed + "/rounds.jsonl"));
  // ... including the learners' diagnostics, which the distributed run carries through the protos.
  const std::vector<std::string> rounds = Lines(ReadFile(embedded + "/rounds.jsonl"));
  ASSERT_FALSE(rounds.empty());
  EXPECT_TRUE(std::regex_search(rounds[0], std::regex("\"entropies\":\\[[0-9]")))
      << rounds[0];
  EXPECT_TRUE(std::regex_search(rounds[0], std::regex("\"objective_grad_norms\":\\[\\[[0-9]")))
      << rounds[0];
  const std::vector<std::string> lines = Lines(a);
  for (size_t i = 1; i < lines.size(); ++i) {
    EXPECT_THAT(lines[i], ::testing::StartsWith("scfl,"));
    EXPECT_THAT(lines[i], ::testing::Not(::testing::EndsWith(",0")));  // rounds > 0
  }
}

// The learning choices (docs/training.md) off their defaults, ema included (its fractional
// statistics travel in RewardStats.weight): embedded and distributed still agree byte for byte,
// checkpoints included.
TEST(RunTest, NonDefaultLearningChoicesGiveTheSameBytesInBothModes) {
  const std::vector<std::string> choices = {
      "--set", "training.normalize_advantages=false", "--set", "training.gdpo_memory=ema",
      "--set", "training.gdpo_ema_decay=0.7",         "--set", "training.schedule_horizon=task",
      "--set", "training.clip_floor=0.05",            "--set", "training.entropy_floor=0.01"};
  std::string runs[2];
  const char* modes[2] = {"embedded", "distributed"};
  for (int m = 0; m < 2; ++m) {
    const std::string dir = TempDir(std::string("choices_") + modes[m]);
    std::string out, err;
    const int code = RunToEnd(RunArgs(dir + "/run", modes[m], choices), dir, &out, &err);
    ASSERT_EQ(code, 0) << "stdout:\n" << out << "stderr:\n" << err;
    runs[m] = dir + "/run";
  }
  EXPECT_THAT(ReadFile(runs[0] + "/config.yaml"), HasSubstr("gdpo_memory: ema"));
  const std::string csv = ReadFile(runs[0] + "/episodes.csv");
  ASSERT_GT(CsvRows(csv), 2);
  EXPECT_EQ(csv, ReadFile(runs[1] + "/episodes.csv"));
  EXPECT_EQ(ReadFile(runs[0] + "/rounds.jsonl"), ReadFile(runs[1] + "/rounds.jsonl"));
  for (const char* task : {"urban", "suburban", "rural"}) {
    const std::string ckpt = std::string("/checkpoints/") + task + ".ckpt";
    EXPECT_TRUE(ReadFile(runs[0] + ckpt) == ReadFile(runs[1] + ckpt)) << task;
  }
}

TEST(RunTest, RunFolderHoldsConfigEpisodesRoundsAndCheckpoints) {
  const std::string run = RunSmoke("folder", "scfl", "embedded");
  const std::string csv = ReadFile(run + "/episodes.csv");
  EXPECT_THAT(Lines(csv)[0], ::testing::StartsWith("method,seed,phase,episode,episode_in_phase,num_users,"
                                                   "throughput_mbps,jfi_rate,coverage,min_qos_mbps,jfi_load,"
                                                   "total_reward,energy_j,violations,rounds"));
  EXPECT_THAT(ReadFile(run + "/config.yaml"), HasSubstr("method: scfl"));
  const std::vector<std::string> rounds = Lines(ReadFile(run + "/rounds.jsonl"));
  ASSERT_FALSE(rounds.empty());
  EXPECT_THAT(rounds[0], HasSubstr("\"cosines\""));
  EXPECT_THAT(rounds[0], HasSubstr("\"anchor_dot_before\""));
  EXPECT_THAT(Lines(ReadFile(run + "/evaluations.csv"))[0],
              ::testing::StartsWith("method,seed,after_task,phase,policy,episode,num_users,"
                                    "throughput_mbps,jfi_rate,coverage,min_qos_mbps,jfi_load,"
                                    "total_reward,energy_j,violations"));
  // scfl eval of the final checkpoint on its own reproduces the run's own rows after "rural".
  std::string out, err;
  const int code = RunToEnd({SCFL_BIN_DIR "/scfl", "eval", "--run", run, "--episodes", "2"}, run,
                            &out, &err);
  ASSERT_EQ(code, 0) << err;
  std::vector<std::string> run_rows;
  for (const std::string& line : Lines(ReadFile(run + "/evaluations.csv"))) {
    if (line.rfind("scfl,1,rural,", 0) == 0 && line.find(",trained,") != std::string::npos) {
      run_rows.push_back(line);
    }
  }
  std::vector<std::string> eval_rows = Lines(out);
  eval_rows.erase(eval_rows.begin());
  EXPECT_EQ(run_rows.size(), 6u);  // 3 phases x 2 episodes (smoke.yaml)
  EXPECT_EQ(eval_rows, run_rows);
  // One checkpoint per task of the chain, and the initial one.
  EXPECT_TRUE(std::filesystem::exists(run + "/checkpoints/initial.ckpt"));
  for (const char* task : {"urban", "suburban", "rural"}) {
    EXPECT_TRUE(std::filesystem::exists(run + "/checkpoints/" + task + ".ckpt")) << task;
  }
}

TEST(RunTest, EveryMethodCompletesSmokeEmbedded) {
  for (const std::string& m : experiment::MethodNames()) {
    SCOPED_TRACE(m);
    const std::string run = RunSmoke("method_" + m, m, "embedded");
    const std::string csv = ReadFile(run + "/episodes.csv");
    EXPECT_GT(CsvRows(csv), 2);
    EXPECT_THAT(Lines(csv)[1], ::testing::StartsWith(m + ","));
  }
}

// Every method of the registry through the services as processes gives the embedded episodes.
TEST(RunTest, EveryMethodMatchesAcrossModes) {
  for (const std::string& m : experiment::MethodNames()) {
    SCOPED_TRACE(m);
    const std::string a = RunSmoke("x_emb_" + m, m, "embedded");
    const std::string b = RunSmoke("x_dist_" + m, m, "distributed");
    const std::string csv = ReadFile(a + "/episodes.csv");
    EXPECT_GT(CsvRows(csv), 2);
    EXPECT_EQ(csv, ReadFile(b + "/episodes.csv"));
    EXPECT_EQ(ReadFile(a + "/rounds.jsonl"), ReadFile(b + "/rounds.jsonl"));
    // The end-of-phase frozen evaluations (SPEC 9): 3 phases x 3 phases x 2 episodes per policy,
    // trained and untrained for learning methods.
    const std::string evals = ReadFile(a + "/evaluations.csv");
    EXPECT_EQ(evals, ReadFile(b + "/evaluations.csv"));
    EXPECT_EQ(CsvRows(evals), experiment::Learns(*experiment::FindMethod(m)) ? 36 : 18);
  }
}

// Remote mode: services started by someone else (as in deploy/docker-compose.yml), one of them on
// a Unix socket, give the embedded episodes — over mutual TLS with per-learner tokens.
TEST(RunTest, RemoteModeDrivesRunningServices) {
  absl::StatusOr<std::unique_ptr<services::DevCredentials>> creds =
      services::DevCredentials::Create(4);
  ASSERT_TRUE(creds.ok()) << creds.status();
  const services::TlsFiles& tls = (*creds)->tls();
  const std::vector<std::string> tls_args = {"--tls-cert", tls.cert, "--tls-key", tls.key,
                                             "--tls-ca", tls.ca};
  auto start = [&](const std::string& name, const std::string& bin, const std::string& listen,
                   std::vector<std::string> extra) {
    std::vector<std::string> args = {"--listen", listen, "--tokens", (*creds)->tokens_path()};
    args.insert(args.end(), tls_args.begin(), tls_args.end());
    args.insert(args.end(), extra.begin(), extra.end());
    absl::StatusOr<std::unique_ptr<services::ServiceProcess>> p =
        services::ServiceProcess::Start(name, Bin(bin), args);
    EXPECT_TRUE(p.ok()) << p.status();
    return p.ok() ? *std::move(p) : nullptr;
  };
  const std::string dir = TempDir("remote");
  WritePrivateFile(dir + "/driver.token", (*creds)->driver_token() + "\n");
  auto env = start("env", "scfl-env", "unix:" + dir + "/env.sock", {});
  auto fed = start("federation", "scfl-federation", "127.0.0.1:0", {});
  std::vector<std::unique_ptr<services::ServiceProcess>> learners;
  std::vector<std::string> args = RunArgs(dir + "/run", "remote",
                                          {"--env-address", env ? env->address() : "",
                                           "--federation-address", fed ? fed->address() : "",
                                           "--token-file", dir + "/driver.token"});
  args.insert(args.end(), tls_args.begin(), tls_args.end());
  for (int i = 0; i < 4; ++i) {
    learners.push_back(start("learner", "scfl-learner", "127.0.0.1:0",
                             {"--token-file", (*creds)->learner_token_path(i)}));
    ASSERT_TRUE(learners.back());
    args.push_back("--learner-address");
    args.push_back(learners.back()->address());
  }
  ASSERT_TRUE(env && fed);
  std::string out, err;
  ASSERT_EQ(RunToEnd(args, dir, &out, &err), 0) << out << err;
  EXPECT_THAT(out, HasSubstr("remote mode"));
  const std::string embedded = RunSmoke("remote_ref", "scfl", "embedded");
  EXPECT_EQ(ReadFile(dir + "/run/episodes.csv"), ReadFile(embedded + "/episodes.csv"));
  // Too few learners is refused, naming the option, before a run folder is written.
  args.resize(args.size() - 2);  // drop the last --learner-address
  ASSERT_EQ(args[5], dir + "/run");
  args[5] = dir + "/run_refused";
  EXPECT_EQ(RunToEnd(args, dir, &out, &err), 1);
  EXPECT_THAT(err, HasSubstr("--learner-address"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/run_refused"));
}

TEST(RunTest, BadConfigIsRefusedNamingTheKeyBeforeAnythingStarts) {
  const std::string dir = TempDir("badcfg");
  WriteFile(dir + "/bad.yaml", "run: {method: scfl, seed: 1}\ntraining: {epochs: 3, epocs: 4}\n");
  std::string out, err;
  int code = RunToEnd({Bin("scfl"), "run", "--config", dir + "/bad.yaml", "--out", dir + "/run"},
                      dir, &out, &err);
  EXPECT_EQ(code, 2);
  EXPECT_THAT(err, HasSubstr("training.epocs"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/run"));  // nothing started
  code = RunToEnd(RunArgs(dir + "/run2", "embedded", {"--set", "training.epochs=-1"}), dir, &out,
                  &err);
  EXPECT_EQ(code, 2);
  EXPECT_THAT(err, HasSubstr("training.epochs"));
  code = RunToEnd(RunArgs(dir + "/run3", "embedded", {"--method", "no_such_method"}), dir, &out,
                  &err);
  EXPECT_EQ(code, 2);
  EXPECT_THAT(err, HasSubstr("no_such_method"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/run2"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/run3"));
}

// A busy --metrics-port is refused before the run folder is touched: an earlier run's files stay.
TEST(RunTest, BusyMetricsPortIsRefusedBeforeTheRunFolderIsWritten) {
  const std::string run = RunSmoke("busyport", "static_kmeans", "embedded");
  const std::string before = ReadFile(run + "/episodes.csv");
  ASSERT_GT(CsvRows(before), 0);
  // A loopback port held by a listening socket.
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  ASSERT_GE(fd, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  ASSERT_EQ(listen(fd, 1), 0);
  socklen_t len = sizeof(addr);
  ASSERT_EQ(getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len), 0);
  const int port = ntohs(addr.sin_port);
  std::string out, err;
  const int code = RunToEnd(
      RunArgs(run, "embedded", {"--method", "static_kmeans", "--overwrite", "--metrics-port", std::to_string(port)}),
      TempDir("busyport2"), &out, &err);
  close(fd);
  EXPECT_EQ(code, 2) << err;
  EXPECT_THAT(err, HasSubstr("--metrics-port " + std::to_string(port)));
  EXPECT_EQ(ReadFile(run + "/episodes.csv"), before);
}

// With the default federation.quorum (every learner) a killed learner stops the run (exit 3,
// resumable; tests/integration/quorum_test.cc has the rest).
TEST(RunTest, KilledLearnerStopsTheRunWithAClearMessage) {
  const std::string dir = TempDir("kill");
  Child run(RunArgs(dir + "/run", "distributed", {"--set", "chain.0.episodes=200"}),
            dir + "/stdout.txt", dir + "/stderr.txt");
  // The launcher prints every service's pid; wait for learner 2 and its first episode.
  std::smatch m;
  const std::regex pid_re(R"(learner 2: \S+ \(pid (\d+))");
  std::string out;
  ASSERT_TRUE(WaitFor([&] { out = run.out(); return std::regex_search(out, m, pid_re); },
                      std::chrono::seconds(30)))
      << out << run.err();
  const pid_t learner = std::stoi(m[1].str());
  ASSERT_TRUE(WaitFor([&] { return CsvRows(ReadFile(dir + "/run/episodes.csv")) >= 1; },
                      std::chrono::seconds(60)));
  ASSERT_EQ(kill(learner, SIGKILL), 0);
  const int code = run.Wait(std::chrono::seconds(60));
  ASSERT_NE(code, -1) << "the run hangs after a learner died";
  EXPECT_EQ(code, 3);
  const std::string err = run.err();
  EXPECT_THAT(err, HasSubstr("quorum lost"));
  EXPECT_THAT(err, HasSubstr("learner 2"));
  EXPECT_THAT(err, HasSubstr("killed by signal 9"));
  EXPECT_THAT(err, HasSubstr("--resume"));
}

}  // namespace
}  // namespace scfl
