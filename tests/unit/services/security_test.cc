// The pieces of services/common/security.h and channel_options.h that need no socket: the token
// table, principals, and the message bound derived from a config.
#include "services/common/security.h"

#include <sys/stat.h>

#include <fstream>
#include <sstream>

#include "core/experiment/config.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/method.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/common/channel_options.h"

namespace scfl::services {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

const std::string kDriverToken = "0123456789abcdef0123456789abcdef";   // 32: the shortest
const std::string kLearnerToken = "fedcba9876543210fedcba9876543210ab";

TEST(TokenTableTest, MapsTokensToPrincipals) {
  absl::StatusOr<TokenTable> t = TokenTable::Parse(
      "# comment\n\ndriver " + kDriverToken + "\n  learner-12\t" + kLearnerToken + "  \n");
  ASSERT_TRUE(t.ok()) << t.status();
  EXPECT_EQ(t->size(), 2u);
  ASSERT_TRUE(t->Lookup(kDriverToken).has_value());
  EXPECT_EQ(t->Lookup(kDriverToken)->Name(), "driver");
  ASSERT_TRUE(t->Lookup(kLearnerToken).has_value());
  EXPECT_EQ(t->Lookup(kLearnerToken)->kind, Principal::Kind::kLearner);
  EXPECT_EQ(t->Lookup(kLearnerToken)->learner_id, 12);
  // A prefix, an extension or an empty token is no token.
  EXPECT_FALSE(t->Lookup(kDriverToken.substr(0, kDriverToken.size() - 1)).has_value());
  EXPECT_FALSE(t->Lookup(kDriverToken + "4").has_value());
  EXPECT_FALSE(t->Lookup("").has_value());
}

TEST(TokenTableTest, RefusesMalformedTablesNamingTheLineNeverTheToken) {
  const std::pair<std::string, std::string> cases[] = {
      {"driver " + kDriverToken + "\nlearner-1 short\n", "tokens line 2: the token of learner-1"},
      {"driver " + kDriverToken + " extra\n", "tokens line 1: expected \"PRINCIPAL TOKEN\""},
      {"admin " + kDriverToken + "\n", "tokens line 1: principal: expected"},
      {"learner-x " + kDriverToken + "\n", "principal: expected"},
      {"learner--1 " + kDriverToken + "\n", "principal: expected"},
      {"driver " + kDriverToken + "\ndriver " + kLearnerToken + "\n", "driver is listed twice"},
      {"driver " + kDriverToken + "\nlearner-0 " + kDriverToken + "\n",
       "learner-0 has the same token as driver"},
  };
  for (const auto& [text, error] : cases) {
    absl::StatusOr<TokenTable> t = TokenTable::Parse(text);
    ASSERT_FALSE(t.ok()) << text;
    EXPECT_EQ(t.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(t.status().message()), HasSubstr(error)) << text;
    EXPECT_THAT(std::string(t.status().message()), Not(HasSubstr(kDriverToken)));
    EXPECT_THAT(std::string(t.status().message()), Not(HasSubstr(kLearnerToken)));
  }
}

// Issue 24 item 2: a token shorter than 128 bits (32 hex characters) and a private key, token
// table or token file readable by its group or others are refused with a clear message.
TEST(TokenTableTest, RefusesShortTokensAndFilesOthersMayRead) {
  const std::string short_token(31, 'a');
  absl::StatusOr<TokenTable> t = TokenTable::Parse("driver " + short_token + "\n");
  ASSERT_FALSE(t.ok());
  EXPECT_THAT(std::string(t.status().message()), HasSubstr(">= 32"));
  EXPECT_TRUE(TokenTable::Parse("driver " + std::string(32, 'a') + "\n").ok());

  const std::string dir = ::testing::TempDir();
  const std::string tokens = dir + "/scfl_tokens_mode_test";
  const std::string token_file = dir + "/scfl_token_mode_test";
  for (const auto& [path, text] : {std::pair{tokens, "driver " + kDriverToken + "\n"},
                                   std::pair{token_file, kDriverToken + "\n"}}) {
    std::ofstream(path) << text;
  }
  for (mode_t mode : {0644, 0640, 0604, 0660}) {
    SCOPED_TRACE(mode);
    ASSERT_EQ(chmod(tokens.c_str(), mode), 0);
    ASSERT_EQ(chmod(token_file.c_str(), mode), 0);
    absl::StatusOr<TokenTable> loaded = TokenTable::Load(tokens);
    ASSERT_FALSE(loaded.ok());
    EXPECT_THAT(std::string(loaded.status().message()), HasSubstr("--tokens " + tokens));
    EXPECT_THAT(std::string(loaded.status().message()), HasSubstr("chmod 600"));
    absl::StatusOr<std::string> read = ReadTokenFile(token_file);
    ASSERT_FALSE(read.ok());
    EXPECT_THAT(std::string(read.status().message()), HasSubstr("--token-file"));
    EXPECT_THAT(std::string(read.status().message()), Not(HasSubstr(kDriverToken)));
  }
  ASSERT_EQ(chmod(tokens.c_str(), 0600), 0);
  ASSERT_EQ(chmod(token_file.c_str(), 0400), 0);
  EXPECT_TRUE(TokenTable::Load(tokens).ok());
  EXPECT_TRUE(ReadTokenFile(token_file).ok());
  // A private key others may read is refused before anything is read (--tls-key names it).
  const std::string key = dir + "/scfl_key_mode_test.pem";
  std::ofstream(key) << "not a key\n";
  ASSERT_EQ(chmod(key.c_str(), 0644), 0);
  ServerSecurity server{.insecure = false,
                        .tls = {.cert = key, .key = key, .ca = key},
                        .tokens_path = tokens};
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> creds = MakeServerCredentials(server);
  ASSERT_FALSE(creds.ok());
  EXPECT_THAT(std::string(creds.status().message()), HasSubstr("--tls-key " + key));
  EXPECT_THAT(std::string(creds.status().message()), HasSubstr("0644"));
}

TEST(SecurityTest, ServerAndChannelCredentialsFailClosedNamingTheMissingFlag) {
  ServerSecurity server;
  server.insecure = false;
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> s = MakeServerCredentials(server);
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(std::string(s.status().message()), HasSubstr("--tls-cert is required"));
  server.tls = {.cert = "/nonexistent/c.pem", .key = "/nonexistent/k.pem", .ca = "/nonexistent/ca"};
  s = MakeServerCredentials(server);
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(std::string(s.status().message()), HasSubstr("--tokens is required"));
  server.tokens_path = "/nonexistent/tokens";
  s = MakeServerCredentials(server);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(s.status().message()), HasSubstr("--tls-cert: cannot read \"/nonexistent/c.pem\""));
  ClientSecurity client;
  client.insecure = false;
  client.tls.cert = "/nonexistent/c.pem";
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> c = MakeChannelCredentials(client);
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()), HasSubstr("--tls-key is required"));
}

TEST(TokenProcessorTest, RefusesMissingAndUnknownTokensAndLetsHealthChecksThrough) {
  TokenAuthProcessor processor(*TokenTable::Parse("learner-3 " + kLearnerToken + "\n"));
  auto run = [&](std::multimap<std::string, std::string> md) {
    grpc::AuthMetadataProcessor::InputMetadata in;
    for (const auto& [k, v] : md) in.emplace(grpc::string_ref(k), grpc::string_ref(v));
    // No AuthContext (not constructible from the public API): only refusals and health checks,
    // which touch none, are run here; the accepted path is the integration tests'.
    grpc::AuthMetadataProcessor::OutputMetadata consumed, response;
    const grpc::Status status = processor.Process(in, nullptr, &consumed, &response);
    return std::make_pair(status, consumed.size());
  };
  const auto missing = run({{":path", "/scfl.v1.FederationService/Restore"}});
  EXPECT_EQ(missing.first.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(missing.first.error_message(), HasSubstr("missing credentials"));
  const auto wrong = run({{":path", "/scfl.v1.FederationService/Restore"},
                          {"authorization", "Bearer " + kDriverToken}});
  EXPECT_EQ(wrong.first.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(wrong.first.error_message(), Not(HasSubstr(kDriverToken)));
  EXPECT_EQ(wrong.second, 1u);  // the authorization header is consumed, never passed on
  // Health checking needs no token.
  EXPECT_TRUE(run({{":path", "/grpc.health.v1.Health/Check"}}).first.ok());
}

absl::StatusOr<experiment::RunConfig> Smoke(const std::vector<std::string>& overrides = {}) {
  std::ifstream in(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  return experiment::ParseRunConfig(ss.str(), overrides);
}

TEST(MaxMessageBytesTest, CoversTheRunsCheckpointsAndScalesWithTheNetwork) {
  absl::StatusOr<experiment::RunConfig> smoke = Smoke();
  ASSERT_TRUE(smoke.ok());
  absl::StatusOr<int64_t> bound = MaxMessageBytes(*smoke);
  ASSERT_TRUE(bound.ok()) << bound.status();
  absl::StatusOr<std::string> initial =
      experiment::InitialCheckpoint(smoke->run, *experiment::FindMethod("scfl"));
  ASSERT_TRUE(initial.ok());
  // Above the run's largest message (the checkpoint, plus an anchor per task), and not a blanket
  // "unlimited": within a small factor of it.
  EXPECT_GT(*bound, static_cast<int64_t>(initial->size()));
  EXPECT_LT(*bound, 8 * static_cast<int64_t>(initial->size()) + (2 << 20));
  // Wider networks need larger messages; so do more UAVs (a round holds N gradients).
  absl::StatusOr<experiment::RunConfig> wide =
      Smoke({"training.actor_hidden=[512, 512]", "training.critic_hidden=[512, 512]"});
  ASSERT_TRUE(wide.ok()) << wide.status();
  EXPECT_GT(*MaxMessageBytes(*wide), 4 * *bound);
  // The paper's sizes fit the default a bare service starts with.
  absl::StatusOr<experiment::RunConfig> paper = experiment::ParseRunConfig("");
  ASSERT_TRUE(paper.ok());
  EXPECT_LE(*MaxMessageBytes(*paper), kDefaultMaxMessageBytes);
  // Fed-MADDPG's replay memory is part of its checkpoint.
  paper->method = "fed_maddpg";
  EXPECT_GT(*MaxMessageBytes(*paper),
            static_cast<int64_t>(paper->run.maddpg.replay_capacity) * 8 * 4);
}

}  // namespace
}  // namespace scfl::services
