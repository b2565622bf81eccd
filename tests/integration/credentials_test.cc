// Issue 24 items 2 and 5: one credential per principal in the distributed mode, read from what
// each launched process is actually given (its argv, the files it names, its environment), and the
// throw-away credentials folder removed however the driver ends.
#include <dirent.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/platform/dev_credentials.h"
#include "tests/integration/process_util.h"

namespace scfl {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using namespace testing_util;
namespace fs = std::filesystem;

struct Launched {
  pid_t pid = -1;
  std::vector<std::string> argv;
  std::string environ;
};

std::vector<std::string> SplitNul(const std::string& s) {
  std::vector<std::string> out;
  size_t start = 0;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '\0') {
      out.push_back(s.substr(start, i - start));
      start = i + 1;
    }
  }
  return out;
}

// The live children of `parent` (from /proc/PID/stat), with their argv and environment.
std::vector<Launched> ChildrenOf(pid_t parent) {
  std::vector<Launched> out;
  DIR* d = opendir("/proc");
  if (d == nullptr) return out;
  while (dirent* e = readdir(d)) {
    const std::string name = e->d_name;
    if (name.empty() || name.find_first_not_of("0123456789") != std::string::npos) continue;
    const std::string stat = ReadFile("/proc/" + name + "/stat");
    const size_t paren = stat.rfind(')');
    if (paren == std::string::npos) continue;
    std::istringstream f(stat.substr(paren + 2));
    std::string state;
    pid_t ppid = -1;
    f >> state >> ppid;
    if (ppid != parent || state == "Z") continue;
    Launched l;
    l.pid = std::stoi(name);
    l.argv = SplitNul(ReadFile("/proc/" + name + "/cmdline"));
    l.environ = ReadFile("/proc/" + name + "/environ");
    out.push_back(std::move(l));
  }
  closedir(d);
  return out;
}

// The value of `flag` in argv ("" when absent).
std::string FlagValue(const std::vector<std::string>& argv, const std::string& flag) {
  for (size_t i = 0; i + 1 < argv.size(); ++i) {
    if (argv[i] == flag) return argv[i + 1];
  }
  return "";
}

// Every regular file under `dir`, relative path -> contents.
std::map<std::string, std::string> FilesUnder(const std::string& dir) {
  std::map<std::string, std::string> out;
  std::error_code ec;
  for (const auto& e : fs::recursive_directory_iterator(dir, ec)) {
    if (e.is_regular_file()) out[fs::relative(e.path(), dir).string()] = ReadFile(e.path());
  }
  return out;
}

// The service processes of a distributed run of the driver `pid` once all `count` are up.
std::vector<Launched> ServicesOf(pid_t pid, size_t count) {
  std::vector<Launched> services;
  WaitFor(
      [&] {
        services.clear();
        for (Launched& l : ChildrenOf(pid)) {
          if (!l.argv.empty() && l.argv[0].find("/scfl-") != std::string::npos &&
              !FlagValue(l.argv, "--tls-cert").empty()) {
            services.push_back(std::move(l));
          }
        }
        return services.size() >= count;
      },
      std::chrono::seconds(60));
  return services;
}

// TMPDIR for the processes started by the test (the driver makes its folder there), restored at
// the end.
class TmpDirScope {
 public:
  explicit TmpDirScope(const std::string& dir) {
    if (const char* old = getenv("TMPDIR")) old_ = old;
    setenv("TMPDIR", dir.c_str(), 1);
  }
  ~TmpDirScope() {
    if (old_.empty()) {
      unsetenv("TMPDIR");
    } else {
      setenv("TMPDIR", old_.c_str(), 1);
    }
  }

 private:
  std::string old_;
};

std::vector<std::string> CredentialFolders(const std::string& tmp) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(tmp, ec)) {
    if (e.path().filename().string().rfind("scfl-creds-", 0) == 0) out.push_back(e.path());
  }
  return out;
}

TEST(CredentialsTest, EachLaunchedProcessHoldsOnlyItsOwnCredential) {
  const std::string dir = TempDir("creds_each");
  const std::string tmp = dir + "/tmp";
  fs::create_directories(tmp);
  TmpDirScope scope(tmp);
  Child run({Bin("scfl"), "run", "--config", Source("configs/smoke.yaml"), "--mode", "distributed",
             "--out", dir + "/run", "--no-progress", "--set", "chain.0.episodes=6"},
            dir + "/out.txt", dir + "/err.txt");
  constexpr int kLearners = 4;  // smoke.yaml: N = 4
  const std::vector<Launched> services = ServicesOf(run.pid(), 2 + kLearners);
  ASSERT_EQ(services.size(), 2u + kLearners) << run.err();

  // Every process names the files of one folder, DIR/PRINCIPAL; read them all while it runs.
  const std::vector<std::string> folders = CredentialFolders(tmp);
  ASSERT_EQ(folders.size(), 1u);
  const std::string creds = folders[0];
  const std::map<std::string, std::string> all = FilesUnder(creds);
  const std::string driver_token = ReadFile(creds + "/driver/token").substr(0, 64);
  ASSERT_EQ(driver_token.size(), 64u);
  std::map<std::string, std::string> learner_tokens;  // principal -> token
  for (int i = 0; i < kLearners; ++i) {
    const std::string p = "learner-" + std::to_string(i);
    learner_tokens[p] = ReadFile(creds + "/" + p + "/token").substr(0, 64);
    ASSERT_EQ(learner_tokens[p].size(), 64u) << p;
  }
  // The CA's private key is not on disk at all; every private key is its principal's alone.
  std::set<std::string> keys;
  for (const auto& [path, text] : all) {
    EXPECT_THAT(path, Not(HasSubstr("ca.key")));
    if (text.find("PRIVATE KEY") != std::string::npos) {
      EXPECT_EQ(fs::path(path).filename(), "key.pem") << path;
      EXPECT_TRUE(keys.insert(text).second) << path << " repeats another principal's key";
    }
    struct stat st;
    ASSERT_EQ(stat((creds + "/" + path).c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 077, 0u) << path;
  }
  EXPECT_EQ(keys.size(), 3u + kLearners);  // driver, env, federation, learners

  std::set<std::string> principals;
  for (const Launched& l : services) {
    std::string folder;
    for (const char* flag : {"--tls-cert", "--tls-key", "--tls-ca", "--tokens", "--token-file"}) {
      const std::string value = FlagValue(l.argv, flag);
      if (value.empty()) continue;
      const std::string parent = fs::path(value).parent_path();
      if (folder.empty()) folder = parent;
      EXPECT_EQ(parent, folder) << flag << " of " << l.argv[0] << " is outside its own folder";
      EXPECT_EQ(fs::path(parent).parent_path(), fs::path(creds));
    }
    const std::string principal = fs::path(folder).filename();
    principals.insert(principal);
    SCOPED_TRACE(principal);
    const bool learner = principal.rfind("learner-", 0) == 0;
    EXPECT_EQ(l.argv[0].substr(l.argv[0].rfind('/') + 1),
              learner ? "scfl-learner" : "scfl-" + principal);
    // What the process can read of the credentials: its argv, its environment, its own folder.
    std::string given;
    for (const std::string& a : l.argv) given += a + "\n";
    given += l.environ;
    std::set<std::string> names;
    for (const auto& [path, text] : FilesUnder(folder)) {
      names.insert(path);
      given += text;
    }
    const std::set<std::string> expected =
        learner ? std::set<std::string>{"ca.pem", "cert.pem", "key.pem", "tokens", "token"}
                : std::set<std::string>{"ca.pem", "cert.pem", "key.pem", "tokens"};
    EXPECT_EQ(names, expected);
    EXPECT_THAT(given, Not(HasSubstr(driver_token))) << "holds the driver's token";
    for (const auto& [other, token] : learner_tokens) {
      if (other == principal) {
        EXPECT_EQ(ReadFile(folder + "/token").substr(0, 64), token);
        EXPECT_EQ(FlagValue(l.argv, "--token-file"), folder + "/token");
      } else {
        EXPECT_THAT(given, Not(HasSubstr(token))) << "holds " << other << "'s token";
      }
    }
    // The table is hashes only.
    for (const std::string& line : Lines(ReadFile(folder + "/tokens"))) {
      if (line.empty() || line[0] == '#') continue;
      EXPECT_THAT(line, ::testing::MatchesRegex("(driver|learner-[0-9]+) sha256:[0-9a-f]{64}"));
    }
  }
  std::set<std::string> want = {"env", "federation"};
  for (const auto& [p, token] : learner_tokens) want.insert(p);
  EXPECT_EQ(principals, want);

  ASSERT_EQ(run.Wait(std::chrono::minutes(5)), 0) << run.err();
  EXPECT_FALSE(fs::exists(creds)) << "the credentials folder outlived the run";
}

// The folder goes however the driver ends: Ctrl-C, SIGTERM, even SIGKILL (the watcher process),
// and an error exit (a learner killed: below the quorum, exit 3).
TEST(CredentialsTest, TheFolderIsRemovedHoweverTheDriverEnds) {
  for (const int how : {SIGINT, SIGTERM, SIGKILL, 0}) {
    SCOPED_TRACE(how == 0 ? std::string("quorum lost") : std::string(strsignal(how)));
    const std::string dir = TempDir("creds_end_" + std::to_string(how));
    const std::string tmp = dir + "/tmp";
    fs::create_directories(tmp);
    TmpDirScope scope(tmp);
    Child run({Bin("scfl"), "run", "--config", Source("configs/smoke.yaml"), "--mode",
               "distributed", "--out", dir + "/run", "--no-progress", "--set",
               "chain.0.episodes=400"},
              dir + "/out.txt", dir + "/err.txt");
    const std::vector<Launched> services = ServicesOf(run.pid(), 6);
    ASSERT_EQ(services.size(), 6u) << run.err();
    const std::vector<std::string> folders = CredentialFolders(tmp);
    ASSERT_EQ(folders.size(), 1u);
    EXPECT_TRUE(fs::exists(folders[0] + "/driver/token"));
    std::this_thread::sleep_for(std::chrono::milliseconds(500));  // into the run
    if (how == 0) {
      const auto learner = std::find_if(services.begin(), services.end(), [](const Launched& l) {
        return l.argv[0].find("scfl-learner") != std::string::npos;
      });
      ASSERT_NE(learner, services.end());
      kill(learner->pid, SIGKILL);
      EXPECT_EQ(run.Wait(std::chrono::minutes(2)), 3) << run.err();
    } else {
      kill(run.pid(), how);
      EXPECT_NE(run.Wait(std::chrono::minutes(1)), -1);
    }
    EXPECT_TRUE(WaitFor([&] { return !fs::exists(folders[0]); }, std::chrono::seconds(15)))
        << folders[0] << " is still there";
    // The services went with their driver (PR_SET_PDEATHSIG) before the test moves on.
    for (const Launched& l : services) {
      WaitFor([&] { return kill(l.pid, 0) != 0; }, std::chrono::seconds(15));
    }
  }
}

}  // namespace
}  // namespace scfl
