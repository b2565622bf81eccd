// Quorum and rejoin with real processes (docs/reliability.md, "Quorum and rejoin"): a learner
// killed with SIGKILL mid-run is left out and the run completes (federation.quorum below N); the
// learner restarted at its address rejoins and takes part in later rounds; a SIGSTOPped learner is
// dropped within seconds (keepalive) and rejoins once continued; below the quorum the run stops
// with exit 3 and resumes (distributed, or in another mode) to the files of an uninterrupted run;
// a driver killed in remote mode resumes against the same running services (which were ahead of
// the resume state) with no lost and no doubled round. Nothing here asserts a duration: the waits
// are for events in the run's output, bounded only so that a broken build fails instead of
// hanging.
#include <signal.h>

#include <chrono>
#include <filesystem>
#include <iostream>
#include <memory>
#include <regex>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/platform/launcher.h"
#include "tests/integration/process_util.h"

namespace scfl {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using namespace testing_util;
using Clock = std::chrono::steady_clock;

constexpr auto kEventWait = std::chrono::seconds(120);

int CsvRows(const std::string& csv) { return static_cast<int>(Lines(csv).size()) - 1; }

// The client_ids of every line of rounds.jsonl.
std::vector<std::vector<int>> RoundClients(const std::string& jsonl) {
  std::vector<std::vector<int>> out;
  const std::regex ids_re("\"client_ids\":\\[([0-9,]*)\\]");
  for (const std::string& line : Lines(jsonl)) {
    std::smatch m;
    if (!std::regex_search(line, m, ids_re)) continue;
    std::vector<int> ids;
    std::stringstream ss(m[1].str());
    for (std::string id; std::getline(ss, id, ',');) ids.push_back(std::stoi(id));
    out.push_back(ids);
  }
  return out;
}

bool Has(const std::vector<int>& ids, int id) {
  return std::find(ids.begin(), ids.end(), id) != ids.end();
}

// The run's result files, byte for byte (rounds.jsonl is empty for a central baseline).
void ExpectSameRun(const std::string& a, const std::string& b) {
  EXPECT_GT(CsvRows(ReadFile(a + "/episodes.csv")), 0) << a;
  for (const char* f : {"episodes.csv", "rounds.jsonl", "evaluations.csv", "checkpoints/urban.ckpt",
                        "checkpoints/suburban.ckpt", "checkpoints/rural.ckpt"}) {
    const std::string x = ReadFile(a + "/" + f), y = ReadFile(b + "/" + f);
    EXPECT_TRUE(std::filesystem::exists(a + "/" + f)) << a << "/" << f;
    EXPECT_TRUE(x == y) << f << " differs between " << a << " and " << b;
  }
}

std::vector<std::string> SmokeRun(const std::string& out, const std::string& mode,
                                  const std::vector<std::string>& extra) {
  std::vector<std::string> a = {Bin("scfl"), "run", "--config", Source("configs/smoke.yaml"),
                                "--out", out, "--mode", mode, "--no-progress"};
  a.insert(a.end(), extra.begin(), extra.end());
  return a;
}

pid_t LearnerPid(Child& run, int id) {
  std::smatch m;
  const std::regex re("learner " + std::to_string(id) + R"(: \S+ \(pid (\d+))");
  std::string out;
  EXPECT_TRUE(WaitFor([&] { out = run.out(); return std::regex_search(out, m, re); }, kEventWait))
      << out << run.err();
  return m.empty() ? -1 : std::stoi(m[1].str());
}

int MetricsPort(Child& run) {
  std::smatch m;
  const std::regex re(R"(metrics: http://127\.0\.0\.1:(\d+)/metrics)");
  std::string out;
  EXPECT_TRUE(WaitFor([&] { out = run.out(); return std::regex_search(out, m, re); }, kEventWait))
      << out;
  return m.empty() ? -1 : std::stoi(m[1].str());
}

// The services of a remote-mode run, started here on Unix sockets (plaintext, one trusted
// machine), so that a learner can be killed and started again at the same address.
class RemoteServices {
 public:
  explicit RemoteServices(const std::string& dir) : dir_(dir) {
    env_ = Start("env", "scfl-env", "env");
    fed_ = Start("federation", "scfl-federation", "fed");
    for (int i = 0; i < 4; ++i) learners_.push_back(StartLearner(i));
  }

  std::unique_ptr<services::ServiceProcess> StartLearner(int i) {
    return Start("learner", "scfl-learner", "l" + std::to_string(i));
  }
  void Restart(int i) { learners_[i] = StartLearner(i); }
  services::ServiceProcess& learner(int i) { return *learners_[i]; }

  // The driver's options for these services (`learners`: a G-MAPPO method's).
  std::vector<std::string> Args(bool learners = true) const {
    std::vector<std::string> a = {"--insecure", "--env-address", "unix:" + dir_ + "/env.sock",
                                  "--federation-address", "unix:" + dir_ + "/fed.sock"};
    for (int i = 0; learners && i < 4; ++i) {
      a.push_back("--learner-address");
      a.push_back("unix:" + dir_ + "/l" + std::to_string(i) + ".sock");
    }
    return a;
  }

 private:
  std::unique_ptr<services::ServiceProcess> Start(const std::string& name, const std::string& bin,
                                                  const std::string& socket) {
    absl::StatusOr<std::unique_ptr<services::ServiceProcess>> p = services::ServiceProcess::Start(
        name, Bin(bin), {"--listen", "unix:" + dir_ + "/" + socket + ".sock", "--insecure"});
    EXPECT_TRUE(p.ok()) << p.status();
    return p.ok() ? *std::move(p) : nullptr;
  }

  std::string dir_;
  std::unique_ptr<services::ServiceProcess> env_, fed_;
  std::vector<std::unique_ptr<services::ServiceProcess>> learners_;
};

// Remote mode, quorum 3 of 4: learner 2 killed with SIGKILL mid-run is left out (the rounds after
// it lack UAV 2, the metrics count the drop-out); started again at the same address, it rejoins
// and takes part in the rounds after; the run completes with every episode.
TEST(QuorumTest, AKilledLearnerIsLeftOutAndOneRestartedAtItsAddressRejoins) {
  const std::string dir = TempDir("quorum_kill");
  RemoteServices services(dir);
  std::vector<std::string> args =
      SmokeRun(dir + "/run", "remote",
               {"--set", "federation.quorum=3", "--set", "chain.0.episodes=40", "--metrics-port",
                "0"});
  for (const std::string& a : services.Args()) args.push_back(a);
  Child run(args, dir + "/stdout.txt", dir + "/stderr.txt");
  const int metrics_port = MetricsPort(run);
  ASSERT_TRUE(WaitFor([&] { return Lines(ReadFile(dir + "/run/rounds.jsonl")).size() >= 6; },
                      kEventWait))
      << run.err();
  ASSERT_EQ(kill(services.learner(2).pid(), SIGKILL), 0);
  ASSERT_TRUE(WaitFor([&] { return run.err().find("learner 2 dropped out") != std::string::npos; },
                      kEventWait))
      << run.err();
  const std::string metrics = HttpGet(metrics_port, "/metrics");
  EXPECT_THAT(metrics, HasSubstr("scfl_learner_dropouts_total{method=\"scfl\",run=\"run\",uav=\"2\"} 1"));
  EXPECT_THAT(metrics, HasSubstr("scfl_learner_dropouts_total{method=\"scfl\",run=\"run\",uav=\"0\"} 0"));
  EXPECT_THAT(metrics, HasSubstr("scfl_learners_present{method=\"scfl\",run=\"run\"} 3"));
  EXPECT_THAT(metrics, HasSubstr("scfl_learners_quorum{method=\"scfl\",run=\"run\"} 3"));
  // The learner's restart, with the driver held still meanwhile (so the run cannot end first).
  ASSERT_EQ(kill(run.pid(), SIGSTOP), 0);
  services.Restart(2);
  ASSERT_EQ(kill(run.pid(), SIGCONT), 0);
  ASSERT_TRUE(WaitFor([&] { return run.err().find("learner 2 rejoined") != std::string::npos; },
                      kEventWait))
      << run.err();
  ASSERT_EQ(run.Wait(std::chrono::minutes(5)), 0) << run.out() << run.err();
  EXPECT_THAT(run.out(), HasSubstr("quorum: 1 drop-out(s), 1 rejoin(s); 4 of 4 learners present at "
                                   "the end (quorum 3)"));
  EXPECT_EQ(CsvRows(ReadFile(dir + "/run/episodes.csv")), 44);
  // Rounds with UAV 2, then without it, then with it again.
  const std::vector<std::vector<int>> rounds = RoundClients(ReadFile(dir + "/run/rounds.jsonl"));
  ASSERT_FALSE(rounds.empty());
  EXPECT_TRUE(Has(rounds.front(), 2));
  size_t first_without = 0;
  while (first_without < rounds.size() && Has(rounds[first_without], 2)) ++first_without;
  ASSERT_LT(first_without, rounds.size()) << "no round without UAV 2";
  EXPECT_EQ(rounds[first_without], (std::vector<int>{0, 1, 3}));
  size_t back = first_without;
  while (back < rounds.size() && !Has(rounds[back], 2)) ++back;
  ASSERT_LT(back, rounds.size()) << "UAV 2 never took part again";
  EXPECT_EQ(rounds[back], (std::vector<int>{0, 1, 2, 3}));
  for (size_t k = back; k < rounds.size(); ++k) EXPECT_TRUE(Has(rounds[k], 2)) << "round " << k;
  std::cout << "learner 2 absent for rounds " << first_without << " to " << back - 1 << " of "
            << rounds.size() << "\n";
}

// Distributed mode (mutual TLS), quorum 3 of 4: a SIGSTOPped learner is dropped once the
// keepalive gives up on it (about 10 s; printed, not asserted), the run goes on without it, and
// once continued it rejoins.
TEST(QuorumTest, AStoppedLearnerIsDroppedWithinSecondsAndRejoinsOnceContinued) {
  const std::string dir = TempDir("quorum_stop");
  Child run(SmokeRun(dir + "/run", "distributed",
                     {"--set", "federation.quorum=3", "--set", "chain.0.episodes=40"}),
            dir + "/stdout.txt", dir + "/stderr.txt");
  const pid_t learner = LearnerPid(run, 2);
  ASSERT_GT(learner, 0);
  ASSERT_TRUE(WaitFor([&] { return CsvRows(ReadFile(dir + "/run/episodes.csv")) >= 1; },
                      kEventWait));
  ASSERT_EQ(kill(learner, SIGSTOP), 0);
  const Clock::time_point stopped = Clock::now();
  ASSERT_TRUE(WaitFor([&] { return run.err().find("learner 2 dropped out") != std::string::npos; },
                      kEventWait))
      << run.err();
  const double detected_s = std::chrono::duration<double>(Clock::now() - stopped).count();
  std::cout << "SIGSTOPped learner dropped after " << detected_s << " s\n";
  ASSERT_EQ(kill(learner, SIGCONT), 0);
  ASSERT_EQ(run.Wait(std::chrono::minutes(5)), 0) << run.out() << run.err();
  EXPECT_THAT(run.err(), HasSubstr("learner 2 rejoined"));
  EXPECT_THAT(run.out(), HasSubstr("quorum: 1 drop-out(s), 1 rejoin(s)"));
  EXPECT_EQ(CsvRows(ReadFile(dir + "/run/episodes.csv")), 44);
  const std::vector<std::vector<int>> rounds = RoundClients(ReadFile(dir + "/run/rounds.jsonl"));
  EXPECT_TRUE(std::any_of(rounds.begin(), rounds.end(),
                          [](const std::vector<int>& r) { return r == std::vector<int>{0, 1, 3}; }));
  EXPECT_TRUE(Has(rounds.back(), 2));
}

// The default quorum (every learner): a killed learner stops the run with exit 3, naming how many
// answered against the quorum and the --resume that continues it; resumed in the distributed mode
// (fresh services restored from the resume state) or embedded, the run ends with the files of an
// uninterrupted run.
TEST(QuorumTest, BelowTheQuorumTheRunStopsAndResumesToTheUninterruptedFiles) {
  const std::string dir = TempDir("quorum_resume");
  const std::vector<std::string> set = {"--set", "chain.0.episodes=8"};
  std::string out, err;
  ASSERT_EQ(RunToEnd(SmokeRun(dir + "/reference", "embedded", set), dir, &out, &err), 0) << err;
  Child run(SmokeRun(dir + "/run", "distributed", set), dir + "/stdout.txt", dir + "/stderr.txt");
  const pid_t learner = LearnerPid(run, 2);
  ASSERT_GT(learner, 0);
  ASSERT_TRUE(WaitFor([&] { return CsvRows(ReadFile(dir + "/run/episodes.csv")) >= 2; },
                      kEventWait));
  ASSERT_EQ(kill(learner, SIGKILL), 0);
  const int code = run.Wait(std::chrono::minutes(2));
  ASSERT_EQ(code, 3) << run.out() << run.err();
  err = run.err();
  EXPECT_THAT(err, HasSubstr("scfl run: stopped: quorum lost in "));
  EXPECT_THAT(err, HasSubstr("3 of 4 learners present, the quorum is 4 (federation.quorum)"));
  EXPECT_THAT(err, HasSubstr("learner 2 dropped out"));
  EXPECT_THAT(err, HasSubstr("killed by signal 9"));
  EXPECT_THAT(err, HasSubstr("can be resumed from episode "));
  EXPECT_THAT(err, HasSubstr("scfl run --resume " + dir + "/run --mode distributed"));
  ASSERT_LT(CsvRows(ReadFile(dir + "/run/episodes.csv")), 12);
  std::filesystem::copy(dir + "/run", dir + "/copy", std::filesystem::copy_options::recursive);

  ASSERT_EQ(RunToEnd({Bin("scfl"), "run", "--resume", dir + "/run", "--mode", "distributed",
                      "--no-progress"},
                     dir, &out, &err),
            0)
      << out << err;
  EXPECT_THAT(out, HasSubstr("resume: " + dir + "/run from episode "));
  ExpectSameRun(dir + "/run", dir + "/reference");
  ASSERT_EQ(RunToEnd({Bin("scfl"), "run", "--resume", dir + "/copy", "--no-progress"}, dir, &out,
                     &err),
            0)
      << out << err;
  ExpectSameRun(dir + "/copy", dir + "/reference");
}

// Remote mode: the driver killed (SIGKILL) at a few instants while the services keep running
// ahead of its last resume state; each --resume against the same services restores them to that
// state (the round ids go back with it: no round lost, none applied twice) and the run ends with
// the files of an uninterrupted one. Fed-MADDPG's planner state travels the same way.
TEST(QuorumTest, ARemoteDriverKilledMidRunResumesAgainstTheRunningServices) {
  for (const std::string method : {"scfl", "fed_maddpg"}) {
    SCOPED_TRACE(method);
    const std::string dir = TempDir("quorum_remote_" + method);
    const std::vector<std::string> set = {"--method", method, "--set", "chain.0.episodes=6"};
    std::string out, err;
    ASSERT_EQ(RunToEnd(SmokeRun(dir + "/reference", "embedded", set), dir, &out, &err), 0) << err;
    RemoteServices services(dir);
    const bool learners = method == "scfl";
    std::vector<std::string> args = SmokeRun(dir + "/run", "remote", set);
    for (const std::string& a : services.Args(learners)) args.push_back(a);
    int killed = 0;
    for (int rows : {2, 5}) {
      Child run(args, dir + "/stdout.txt", dir + "/stderr.txt");
      ASSERT_TRUE(WaitFor([&] { return CsvRows(ReadFile(dir + "/run/episodes.csv")) >= rows; },
                          kEventWait))
          << run.err();
      if (kill(run.pid(), SIGKILL) == 0 && run.Wait(std::chrono::seconds(30)) == 128 + SIGKILL) {
        ++killed;
      }
      args = {Bin("scfl"), "run", "--resume", dir + "/run", "--mode", "remote", "--no-progress"};
      for (const std::string& a : services.Args(learners)) args.push_back(a);
    }
    EXPECT_GE(killed, 1);
    ASSERT_EQ(RunToEnd(args, dir, &out, &err), 0) << out << err;
    ExpectSameRun(dir + "/run", dir + "/reference");
  }
}

}  // namespace
}  // namespace scfl
