// Issue 24 items 2 and 3 without sockets: token tables of hashes, the 128-bit floor, the
// distributed mode's per-principal credentials (DevCredentials), the failed-authentication limiter
// and the streams only the driver may open.
#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/security.h"
#include "services/platform/dev_credentials.h"

namespace scfl::services {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

std::string Read(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(Sha256Test, MatchesTheStandardVectors) {
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256Hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  EXPECT_EQ(Sha256Hex(std::string(1000000, 'a')),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST(TokenTableTest, HoldsHashesAndRecognisesTheirTokens) {
  const std::string driver = std::string(64, 'd');
  const std::string learner = std::string(40, 'l');
  const std::string text = "# hashes only\n" +
                           HashedTokenLine(Principal{Principal::Kind::kDriver, -1}, driver) + "\n" +
                           HashedTokenLine(Principal{Principal::Kind::kLearner, 2}, learner) + "\n";
  EXPECT_THAT(text, Not(HasSubstr(driver)));
  EXPECT_THAT(text, HasSubstr("driver sha256:" + Sha256Hex(driver)));
  absl::StatusOr<TokenTable> t = TokenTable::Parse(text);
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_TRUE(t->Lookup(driver).has_value());
  EXPECT_EQ(t->Lookup(driver)->Name(), "driver");
  ASSERT_TRUE(t->Lookup(learner).has_value());
  EXPECT_EQ(t->Lookup(learner)->Name(), "learner-2");
  // The hash itself is no token.
  EXPECT_FALSE(t->Lookup(Sha256Hex(driver)).has_value());
  EXPECT_FALSE(t->Lookup("sha256:" + Sha256Hex(driver)).has_value());
  // A malformed hash, and the same token as a hash and in plain, are refused.
  for (const std::string& bad : {"driver sha256:" + std::string(63, 'a') + "\n",
                                 "driver sha256:" + std::string(64, 'A') + "\n",
                                 "driver sha256:" + std::string(64, 'g') + "\n"}) {
    absl::StatusOr<TokenTable> r = TokenTable::Parse(bad);
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_THAT(std::string(r.status().message()), HasSubstr("64 lowercase hex digits"));
  }
  absl::StatusOr<TokenTable> twice = TokenTable::Parse(
      "driver " + driver + "\n" + HashedTokenLine(Principal{Principal::Kind::kLearner, 0}, driver));
  ASSERT_FALSE(twice.ok());
  EXPECT_THAT(std::string(twice.status().message()), HasSubstr("same token as driver"));
}

TEST(TokenTableTest, ATokenShorterThan128BitsIsRefusedSayingSo) {
  absl::StatusOr<TokenTable> t = TokenTable::Parse("learner-1 " + std::string(31, 'x') + "\n");
  ASSERT_FALSE(t.ok());
  EXPECT_THAT(std::string(t.status().message()),
              HasSubstr("tokens line 1: the token of learner-1 is shorter than 128 bits"));
  EXPECT_THAT(std::string(t.status().message()), HasSubstr("openssl rand -hex 32"));
  EXPECT_THAT(std::string(t.status().message()), Not(HasSubstr(std::string(31, 'x'))));
  const std::string file = ::testing::TempDir() + "/scfl_short_token_file";
  std::ofstream(file) << std::string(16, 'y') << "\n";
  chmod(file.c_str(), 0600);
  absl::StatusOr<std::string> read = ReadTokenFile(file);
  ASSERT_FALSE(read.ok());
  EXPECT_THAT(std::string(read.status().message()), HasSubstr("shorter than 128 bits"));
}

TEST(DevCredentialsTest, EachPrincipalHasItsOwnFolderKeyAndTokenAndNoCaKey) {
  absl::StatusOr<std::unique_ptr<DevCredentials>> c = DevCredentials::Create(3);
  ASSERT_TRUE(c.ok()) << c.status();
  const DevCredentials& creds = **c;
  EXPECT_EQ(creds.names(), (std::vector<std::string>{"driver", "env", "federation", "learner-0",
                                                      "learner-1", "learner-2"}));
  std::set<std::string> keys, certs, tokens;
  for (const std::string& name : creds.names()) {
    SCOPED_TRACE(name);
    const TlsFiles tls = creds.tls_of(name);
    EXPECT_EQ(tls.cert, creds.folder(name) + "/cert.pem");
    EXPECT_TRUE(keys.insert(Read(tls.key)).second);
    EXPECT_TRUE(certs.insert(Read(tls.cert)).second);
    EXPECT_EQ(Read(tls.ca), Read(creds.tls().ca));
    EXPECT_THAT(Read(tls.key), HasSubstr("PRIVATE KEY"));
    // Every flag names a file of this principal's folder.
    const std::vector<std::string> args = creds.ServiceArgs(name);
    for (size_t i = 1; i < args.size(); i += 2) {
      EXPECT_EQ(std::filesystem::path(args[i]).parent_path(), creds.folder(name)) << args[i - 1];
    }
    const bool learner = name.rfind("learner-", 0) == 0;
    EXPECT_EQ(std::find(args.begin(), args.end(), "--token-file") != args.end(), learner);
    if (std::filesystem::exists(creds.folder(name) + "/token")) {
      EXPECT_TRUE(tokens.insert(Read(creds.folder(name) + "/token")).second);
    }
  }
  EXPECT_EQ(tokens.size(), 4u);  // the driver's and one per learner
  EXPECT_EQ(creds.tls().key, creds.folder("driver") + "/key.pem");
  EXPECT_EQ(Read(creds.folder("driver") + "/token"), creds.driver_token() + "\n");
  EXPECT_EQ(creds.learner_token_path(1), creds.folder("learner-1") + "/token");
  // No file holds a CA key, and no table a token.
  for (const auto& e : std::filesystem::recursive_directory_iterator(creds.dir())) {
    if (!e.is_regular_file()) continue;
    const std::string text = Read(e.path());
    if (text.find("PRIVATE KEY") != std::string::npos) EXPECT_EQ(e.path().filename(), "key.pem");
    if (e.path().filename() == "tokens") {
      for (const std::string& token : tokens) {
        EXPECT_THAT(text, Not(HasSubstr(token.substr(0, 64)))) << e.path();
      }
      absl::StatusOr<TokenTable> table = TokenTable::Parse(text);
      ASSERT_TRUE(table.ok()) << table.status();
      EXPECT_EQ(table->size(), 4u);
      EXPECT_EQ(table->Lookup(creds.driver_token())->Name(), "driver");
    }
  }
  // Removed by the destructor.
  const std::string dir = creds.dir();
  c->reset();
  EXPECT_FALSE(std::filesystem::exists(dir));
}

TEST(AuthFailureLimiterTest, AClientThatKeepsFailingIsHeldBackOthersAreNot) {
  AuthFailureLimiter limiter(/*burst=*/5, /*per_second=*/2);
  double t = 100.0;
  for (int i = 0; i < 5; ++i) {
    EXPECT_TRUE(limiter.Allowed("guesser", t)) << i;
    limiter.Failed("guesser", t);
  }
  EXPECT_FALSE(limiter.Allowed("guesser", t));   // the burst is spent
  EXPECT_TRUE(limiter.Allowed("driver", t));     // another certificate is unaffected
  EXPECT_FALSE(limiter.Allowed("guesser", t + 0.4));
  EXPECT_TRUE(limiter.Allowed("guesser", t + 0.5));  // 2 a second
  limiter.Failed("guesser", t + 0.5);
  EXPECT_FALSE(limiter.Allowed("guesser", t + 0.6));
  EXPECT_TRUE(limiter.Allowed("guesser", t + 10));  // refilled
}

TEST(AuthFailureLimiterTest, KeepsAtMostMaxClientsBuckets) {
  AuthFailureLimiter limiter(/*burst=*/1, /*per_second=*/0.001, /*max_clients=*/2);
  limiter.Failed("a", 0);
  limiter.Failed("b", 0);
  limiter.Failed("c", 0);  // one of a, b forgotten
  int held = 0;
  for (const char* k : {"a", "b", "c"}) held += limiter.Allowed(k, 0) ? 0 : 1;
  EXPECT_EQ(held, 2);
}

TEST(TokenProcessorTest, ALearnerCannotOpenADriverOnlyStream) {
  EXPECT_TRUE(DriverOnlyStream("/scfl.v1.FederationService/CentralAct"));
  EXPECT_TRUE(DriverOnlyStream("/scfl.v1.LearnerService/Act"));
  EXPECT_FALSE(DriverOnlyStream("/scfl.v1.EnvService/Step"));
  EXPECT_FALSE(DriverOnlyStream("/scfl.v1.FederationService/Join"));
}

TEST(TokenProcessorTest, RefusalsAreReportedAndAGuesserIsRateLimited) {
  std::vector<std::string> reasons;
  auto limiter = std::make_shared<AuthFailureLimiter>(/*burst=*/3, /*per_second=*/0.01);
  TokenAuthProcessor processor(*TokenTable::Parse("driver " + std::string(40, 'd') + "\n"),
                               [&](std::string_view r) { reasons.emplace_back(r); }, limiter);
  auto call = [&](const std::string& token) {
    grpc::AuthMetadataProcessor::InputMetadata in;
    const std::string path = "/scfl.v1.EnvService/Reset", auth = "Bearer " + token;
    in.emplace(grpc::string_ref(":path"), grpc::string_ref(path));
    if (!token.empty()) in.emplace(grpc::string_ref("authorization"), grpc::string_ref(auth));
    grpc::AuthMetadataProcessor::OutputMetadata consumed, response;
    return processor.Process(in, nullptr, &consumed, &response);
  };
  EXPECT_EQ(call("").error_code(), grpc::StatusCode::UNAUTHENTICATED);
  for (int i = 0; i < 2; ++i) EXPECT_EQ(call(std::string(40, 'x')).error_message(), "unknown token");
  // The burst (3) is spent: every further call of this client is refused, counted as limited.
  const grpc::Status limited = call(std::string(40, 'y'));
  EXPECT_EQ(limited.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(limited.error_message(), HasSubstr("too many failed authentications"));
  EXPECT_EQ(reasons, (std::vector<std::string>{"missing_token", "unknown_token", "unknown_token",
                                               "rate_limited"}));
}

}  // namespace
}  // namespace scfl::services
