// The three service binaries over loopback: a malformed request to each RPC gets INVALID_ARGUMENT
// naming the field and the service keeps serving; health checking and reflection are on; the
// metrics endpoints pass `promtool check metrics`.
#include <cmath>
#include <limits>
#include <memory>
#include <regex>
#include <string>

#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "scfl/v1/env.grpc.pb.h"
#include "scfl/v1/federation.grpc.pb.h"
#include "scfl/v1/learner.grpc.pb.h"
#include "services/common/clients.h"
#include "services/platform/launcher.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "services/common/server.h"
#include "tests/integration/process_util.h"

namespace scfl {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using namespace testing_util;
namespace pb = ::scfl::v1;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::unique_ptr<services::ServiceProcess> Start(const std::string& name, const std::string& bin) {
  absl::StatusOr<std::unique_ptr<services::ServiceProcess>> p = services::ServiceProcess::Start(
      name, Bin(bin),
      {"--listen", "127.0.0.1:0", "--metrics-port", "0", "--insecure", "--reflection"});
  EXPECT_TRUE(p.ok()) << p.status();
  return p.ok() ? *std::move(p) : nullptr;
}

// Calls `rpc` with a fresh context (5 s deadline) and returns the status.
template <typename Fn>
grpc::Status Call(Fn fn) {
  grpc::ClientContext c;
  c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  return fn(&c);
}

// Expects INVALID_ARGUMENT naming `field`.
#define EXPECT_INVALID(status, field)                                              \
  do {                                                                             \
    const grpc::Status _s = (status);                                              \
    EXPECT_EQ(_s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << _s.error_message(); \
    EXPECT_THAT(_s.error_message(), HasSubstr(field));                             \
  } while (0)

// One streamed request -> its final status (a refused stream message ends the stream).
template <typename Stub, typename Open, typename Req>
grpc::Status StreamOnce(Open open, const Req& request) {
  grpc::ClientContext c;
  c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  auto stream = open(&c);
  stream->Write(request);
  stream->WritesDone();
  return stream->Finish();
}

class ServicesRpcTest : public ::testing::Test {
 protected:
  void SetUp() override {
    yaml_ = ReadFile(Source("configs/smoke.yaml"));
    env_ = Start("env", "scfl-env");
    fed_ = Start("federation", "scfl-federation");
    learner_ = Start("learner 0", "scfl-learner");
    ASSERT_TRUE(env_ && fed_ && learner_);
    env_stub_ = pb::EnvService::NewStub(services::MakeChannel(env_->address()));
    fed_stub_ = pb::FederationService::NewStub(services::MakeChannel(fed_->address()));
    learner_stub_ = pb::LearnerService::NewStub(services::MakeChannel(learner_->address()));
  }

  std::string yaml_;
  std::unique_ptr<services::ServiceProcess> env_, fed_, learner_;
  std::unique_ptr<pb::EnvService::Stub> env_stub_;
  std::unique_ptr<pb::FederationService::Stub> fed_stub_;
  std::unique_ptr<pb::LearnerService::Stub> learner_stub_;
};

TEST_F(ServicesRpcTest, HealthCheckingAndReflectionAreOn) {
  for (const auto* p : {env_.get(), fed_.get(), learner_.get()}) {
    auto health = grpc::health::v1::Health::NewStub(services::MakeChannel(p->address()));
    grpc::health::v1::HealthCheckRequest req;
    grpc::health::v1::HealthCheckResponse resp;
    const grpc::Status s = Call([&](grpc::ClientContext* c) { return health->Check(c, req, &resp); });
    ASSERT_TRUE(s.ok()) << p->name() << ": " << s.error_message();
    EXPECT_EQ(resp.status(), grpc::health::v1::HealthCheckResponse::SERVING) << p->name();
  }
  // Each binary answers for its own service's full name (what the compose healthchecks ask),
  // NOT_FOUND for another's.
  const std::pair<const services::ServiceProcess*, const char*> named[] = {
      {env_.get(), "scfl.v1.EnvService"},
      {fed_.get(), "scfl.v1.FederationService"},
      {learner_.get(), "scfl.v1.LearnerService"}};
  for (const auto& [p, name] : named) {
    EXPECT_EQ(services::CheckHealth(p->address(), name, std::chrono::seconds(10)).value_or("error"),
              "SERVING")
        << p->name() << " " << name;
  }
  EXPECT_EQ(services::CheckHealth(env_->address(), "scfl.v1.LearnerService", std::chrono::seconds(10))
                .status()
                .code(),
            absl::StatusCode::kNotFound);
}

TEST_F(ServicesRpcTest, EnvRefusesMalformedRequestsAndKeepsServing) {
  pb::ConfigureEnvRequest bad_config;
  bad_config.mutable_config()->set_yaml("run: {seed: one}\n");
  pb::ConfigureEnvResponse dims;
  EXPECT_INVALID(Call([&](auto* c) { return env_stub_->Configure(c, bad_config, &dims); }), "run.seed");
  pb::ConfigureEnvRequest config;
  config.mutable_config()->set_yaml(yaml_);
  ASSERT_TRUE(Call([&](auto* c) { return env_stub_->Configure(c, config, &dims); }).ok());

  pb::ResetRequest bad_reset;
  bad_reset.set_episode(-1);
  pb::ResetResponse reset;
  EXPECT_INVALID(Call([&](auto* c) { return env_stub_->Reset(c, bad_reset, &reset); }), "episode");
  pb::ResetRequest good_reset;
  ASSERT_TRUE(Call([&](auto* c) { return env_stub_->Reset(c, good_reset, &reset); }).ok());

  pb::StepRequest bad_step;
  bad_step.set_t(0);
  pb::UavAction* a = bad_step.add_actions();
  a->set_uav_id(99);
  a->set_action(0);
  EXPECT_INVALID(StreamOnce<pb::EnvService::Stub>(
                     [&](grpc::ClientContext* c) { return env_stub_->Step(c); }, bad_step),
                 "uav_id");
  bad_step.mutable_actions(0)->set_uav_id(0);
  bad_step.mutable_actions(0)->set_action(7);
  EXPECT_INVALID(StreamOnce<pb::EnvService::Stub>(
                     [&](grpc::ClientContext* c) { return env_stub_->Step(c); }, bad_step),
                 "action");

  pb::EvaluateDeploymentRequest bad_eval;
  bad_eval.set_scenario_json("{\"environment\": ");
  pb::EvaluateDeploymentResponse eval;
  EXPECT_INVALID(Call([&](auto* c) { return env_stub_->EvaluateDeployment(c, bad_eval, &eval); }),
                 "scenario");

  // Still serving: a whole valid step of all UAVs.
  grpc::ClientContext c;
  auto stream = env_stub_->Step(&c);
  pb::StepRequest step;
  step.set_t(0);
  for (int i = 0; i < dims.num_uavs(); ++i) {
    pb::UavAction* u = step.add_actions();
    u->set_uav_id(i);
    u->set_action(0);
  }
  ASSERT_TRUE(stream->Write(step));
  pb::StepResponse response;
  ASSERT_TRUE(stream->Read(&response));
  EXPECT_EQ(response.t(), 1);
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

TEST_F(ServicesRpcTest, FederationAndLearnerRefuseMalformedRequestsAndKeepServing) {
  pb::ConfigureFederationRequest config;
  config.mutable_config()->set_yaml(yaml_ + "\nbogus_section: 1\n");
  pb::ConfigureFederationResponse fed;
  EXPECT_INVALID(Call([&](auto* c) { return fed_stub_->Configure(c, config, &fed); }), "bogus_section");
  config.mutable_config()->set_yaml(yaml_);
  ASSERT_TRUE(Call([&](auto* c) { return fed_stub_->Configure(c, config, &fed); }).ok());

  pb::JoinRequest bad_join;
  bad_join.set_uav_id(99);
  pb::JoinResponse joined;
  EXPECT_INVALID(Call([&](auto* c) { return fed_stub_->Join(c, bad_join, &joined); }), "uav_id");
  pb::JoinRequest join;
  ASSERT_TRUE(Call([&](auto* c) { return fed_stub_->Join(c, join, &joined); }).ok());

  pb::MergeRewardStatsRequest bad_merge;
  for (int i = 0; i < 2; ++i) bad_merge.add_clients()->set_uav_id(0);  // duplicate ids
  bad_merge.set_interval(0);
  pb::MergeRewardStatsResponse merged;
  EXPECT_INVALID(Call([&](auto* c) { return fed_stub_->MergeRewardStats(c, bad_merge, &merged); }),
                 "uav_id");

  pb::ComputeAdvantagesRequest bad_adv;
  bad_adv.mutable_states()->set_rows(3);
  bad_adv.mutable_states()->set_cols(2);
  for (int k = 0; k < 6; ++k) bad_adv.mutable_states()->add_data(0.0);
  bad_adv.set_interval(0);
  pb::ComputeAdvantagesResponse adv;
  EXPECT_INVALID(Call([&](auto* c) { return fed_stub_->ComputeAdvantages(c, bad_adv, &adv); }),
                 "states");

  pb::SubmitGradientsRequest bad_round;
  bad_round.set_round(0);
  pb::ClientGradient* g = bad_round.add_clients();
  g->set_uav_id(0);
  g->mutable_gradient()->CopyFrom(joined.actor_params());
  g->mutable_gradient()->Set(3, kNaN);
  g->set_num_samples(1);
  pb::SubmitGradientsResponse round;
  EXPECT_INVALID(Call([&](auto* c) { return fed_stub_->SubmitGradients(c, bad_round, &round); }),
                 "gradient");

  pb::EndTaskRequest bad_end;
  bad_end.set_interval(0);
  pb::EndTaskResponse ended;
  EXPECT_INVALID(Call([&](auto* c) { return fed_stub_->EndTask(c, bad_end, &ended); }), "task");

  pb::RestoreRequest bad_restore;
  bad_restore.set_state("not a checkpoint");
  pb::RestoreResponse restored;
  EXPECT_INVALID(Call([&](auto* c) { return fed_stub_->Restore(c, bad_restore, &restored); }),
                 "state");

  // The learner.
  pb::ConfigureLearnerRequest bad_learner;
  bad_learner.mutable_config()->set_yaml(yaml_);
  bad_learner.set_uav_id(-1);
  *bad_learner.mutable_actor_params() = joined.actor_params();
  pb::ConfigureLearnerResponse configured;
  EXPECT_INVALID(Call([&](auto* c) { return learner_stub_->Configure(c, bad_learner, &configured); }),
                 "uav_id");
  pb::ConfigureLearnerRequest good_learner = bad_learner;
  good_learner.set_uav_id(0);
  ASSERT_TRUE(Call([&](auto* c) { return learner_stub_->Configure(c, good_learner, &configured); }).ok());

  pb::ActRequest bad_act;
  bad_act.add_observation(0.5);  // wrong size
  EXPECT_INVALID(StreamOnce<pb::LearnerService::Stub>(
                     [&](grpc::ClientContext* c) { return learner_stub_->Act(c); }, bad_act),
                 "observation");
  bad_act.clear_observation();
  for (int k = 0; k < configured.obs_dim(); ++k) bad_act.add_observation(k == 2 ? kNaN : 0.1);
  EXPECT_INVALID(StreamOnce<pb::LearnerService::Stub>(
                     [&](grpc::ClientContext* c) { return learner_stub_->Act(c); }, bad_act),
                 "observation");

  pb::NormaliseRewardsRequest bad_norm;
  bad_norm.mutable_global()->set_count(3);
  bad_norm.mutable_global()->add_mean(1.0);
  bad_norm.mutable_global()->add_m2(1.0);
  pb::NormaliseRewardsResponse norm;
  EXPECT_INVALID(Call([&](auto* c) { return learner_stub_->NormaliseRewards(c, bad_norm, &norm); }),
                 "global");

  // One valid transition (act, then its reward), so that the interval holds T = 1 step.
  {
    grpc::ClientContext c;
    c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    auto stream = learner_stub_->Act(&c);
    pb::ActRequest act;
    for (int k = 0; k < configured.obs_dim(); ++k) act.add_observation(0.1);
    pb::ActResponse acted;
    ASSERT_TRUE(stream->Write(act) && stream->Read(&acted));
    EXPECT_TRUE(acted.acted());
    pb::ActRequest feedback;
    for (int k = 0; k < 5; ++k) feedback.mutable_feedback()->add_raw_reward(0.5);
    ASSERT_TRUE(stream->Write(feedback) && stream->Read(&acted));
    EXPECT_EQ(acted.num_steps(), 1);
    stream->WritesDone();
    ASSERT_TRUE(stream->Finish().ok());
  }
  pb::SetAdvantagesRequest bad_set;
  bad_set.mutable_advantages()->set_rows(2);
  bad_set.mutable_advantages()->set_cols(5);
  for (int k = 0; k < 9; ++k) bad_set.mutable_advantages()->add_data(0.0);  // 9 != 10
  bad_set.set_minibatch(8);
  pb::SetAdvantagesResponse set;
  EXPECT_INVALID(Call([&](auto* c) { return learner_stub_->SetAdvantages(c, bad_set, &set); }),
                 "advantages");

  pb::ComputeUpdateRequest bad_update;
  bad_update.set_epoch(-1);
  pb::ComputeUpdateResponse update;
  const grpc::Status us =
      Call([&](auto* c) { return learner_stub_->ComputeUpdate(c, bad_update, &update); });
  EXPECT_NE(us.error_code(), grpc::StatusCode::OK);  // refused (no advantages set / bad epoch)

  pb::SetActorRequest bad_actor;
  bad_actor.add_actor_params(1.0);
  pb::SetActorResponse actor;
  EXPECT_INVALID(Call([&](auto* c) { return learner_stub_->SetActor(c, bad_actor, &actor); }),
                 "actor_params");

  // Both still serve.
  pb::FederationStatus fs;
  ASSERT_TRUE(Call([&](auto* c) {
                return fed_stub_->GetStatus(c, pb::GetFederationStatusRequest(), &fs);
              }).ok());
  EXPECT_TRUE(fs.configured());
  EXPECT_EQ(fs.rounds(), 0);  // nothing half-applied
  pb::LearnerStatus ls;
  ASSERT_TRUE(Call([&](auto* c) {
                return learner_stub_->GetStatus(c, pb::GetLearnerStatusRequest(), &ls);
              }).ok());
  EXPECT_TRUE(ls.configured());
  EXPECT_EQ(ls.num_steps(), 1);  // the one valid transition, nothing from the refused calls
}

TEST_F(ServicesRpcTest, CentralPlannerRefusesMalformedStepsAndKeepsServing) {
  std::string yaml = yaml_;
  const size_t at = yaml.find("method: scfl");
  ASSERT_NE(at, std::string::npos);
  yaml.replace(at, 12, "method: fed_maddpg");
  pb::ConfigureFederationRequest config;
  config.mutable_config()->set_yaml(yaml);
  pb::ConfigureFederationResponse fed;
  ASSERT_TRUE(Call([&](auto* c) { return fed_stub_->Configure(c, config, &fed); }).ok());
  pb::ConfigureEnvRequest env_config;
  env_config.mutable_config()->set_yaml(yaml);
  pb::ConfigureEnvResponse dims;
  ASSERT_TRUE(Call([&](auto* c) { return env_stub_->Configure(c, env_config, &dims); }).ok());
  pb::ResetResponse reset;
  ASSERT_TRUE(Call([&](auto* c) { return env_stub_->Reset(c, pb::ResetRequest(), &reset); }).ok());

  pb::CentralActRequest good;
  good.set_t(0);
  *good.mutable_observations() = reset.observations();
  *good.mutable_state() = reset.state();
  *good.mutable_uav_positions() = reset.uav_positions();
  *good.mutable_user_positions() = reset.user_positions();
  pb::CentralActRequest bad = good;
  bad.mutable_observations()->mutable_data()->Set(1, kNaN);
  EXPECT_INVALID(StreamOnce<pb::FederationService::Stub>(
                     [&](grpc::ClientContext* c) { return fed_stub_->CentralAct(c); }, bad),
                 "observations");
  bad = good;
  bad.mutable_state()->RemoveLast();
  EXPECT_INVALID(StreamOnce<pb::FederationService::Stub>(
                     [&](grpc::ClientContext* c) { return fed_stub_->CentralAct(c); }, bad),
                 "state");
  // Still serving: the good request gets N actions.
  grpc::ClientContext c;
  c.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  auto stream = fed_stub_->CentralAct(&c);
  pb::CentralActResponse actions;
  ASSERT_TRUE(stream->Write(good) && stream->Read(&actions));
  EXPECT_EQ(actions.actions_size(), dims.num_uavs());
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

// Runs promtool on an exposition; returns its output and sets *ok.
std::string Promtool(const std::string& text, const std::string& dir, bool* ok) {
  WriteFile(dir + "/metrics.txt", text);
  const std::string cmd = "/usr/bin/promtool check metrics < " + dir + "/metrics.txt > " + dir +
                          "/promtool.txt 2>&1";
  *ok = std::system(cmd.c_str()) == 0;
  return ReadFile(dir + "/promtool.txt");
}

TEST(LiveMetricsTest, ScrapedMetricsOfADistributedRunPassPromtool) {
  const std::string dir = TempDir("metrics");
  Child run({Bin("scfl"), "run", "--config", Source("configs/smoke.yaml"), "--out", dir + "/run",
             "--mode", "distributed", "--metrics-port", "0", "--no-progress", "--set",
             "chain.0.episodes=200"},
            dir + "/stdout.txt", dir + "/stderr.txt");
  std::smatch m;
  std::string out;
  const std::regex driver_re(R"(metrics: http://127\.0\.0\.1:(\d+)/metrics)");
  ASSERT_TRUE(WaitFor([&] { out = run.out(); return std::regex_search(out, m, driver_re); },
                      std::chrono::seconds(30)))
      << run.err();
  const int driver_port = std::stoi(m[1].str());
  const std::regex fed_re(R"(federation: \S+ \(pid \d+, metrics on (\d+)\))");
  const std::regex env_re(R"(env: \S+ \(pid \d+, metrics on (\d+)\))");
  ASSERT_TRUE(WaitFor([&] { out = run.out(); return std::regex_search(out, m, fed_re); },
                      std::chrono::seconds(30)));
  const int fed_port = std::stoi(m[1].str());
  ASSERT_TRUE(std::regex_search(out, m, env_re));
  const int env_port = std::stoi(m[1].str());
  // Wait for a finished episode, then scrape all three live.
  std::string driver;
  ASSERT_TRUE(WaitFor([&] {
    driver = HttpGet(driver_port, "/metrics");
    return driver.find("scfl_episode_throughput_bytes_per_second_count{") != std::string::npos;
  }, std::chrono::seconds(60))) << driver;
  for (const char* series : {"scfl_episode_jfi_rate_count{", "scfl_episode_jfi_load_sum{",
                             "scfl_episode_coverage_ratio_bucket{", "scfl_last_episode_min_qos_bytes_per_second{",
                             "scfl_last_episode_reward{", "method=\"scfl\"", "phase=\"urban\"",
                             "run=\"run\"", "seed=\"1\""}) {
    EXPECT_THAT(driver, HasSubstr(series));
  }
  // Each process exports only what it owns: no env steps or RPCs at the driver, no episodes or
  // env steps at the federation.
  EXPECT_THAT(driver, Not(HasSubstr("scfl_env_steps_total")));
  EXPECT_THAT(driver, Not(HasSubstr("scfl_rpc_duration_seconds")));
  const std::string fed = HttpGet(fed_port, "/metrics");
  EXPECT_THAT(fed, HasSubstr("scfl_federation_rounds_total"));
  EXPECT_THAT(fed, HasSubstr("scfl_cosine_weight"));
  EXPECT_THAT(fed, HasSubstr("scfl_critic_explained_variance{"));
  EXPECT_THAT(fed, HasSubstr("scfl_rpc_duration_seconds_count{rpc=\"SubmitGradients\",service=\"scfl.v1.FederationService\"}"));
  EXPECT_THAT(fed, Not(HasSubstr("scfl_env_steps_total")));
  EXPECT_THAT(fed, Not(HasSubstr("scfl_episode_")));
  const std::string env = HttpGet(env_port, "/metrics");
  EXPECT_THAT(env, HasSubstr("scfl_env_steps_total"));
  EXPECT_THAT(env, HasSubstr("scfl_rpc_duration_seconds"));
  EXPECT_THAT(env, Not(HasSubstr("scfl_federation_rounds_total{")));
  for (const std::string* text : std::initializer_list<const std::string*>{&driver, &fed, &env}) {
    bool ok = false;
    const std::string report = Promtool(*text, dir, &ok);
    EXPECT_TRUE(ok) << report;
    EXPECT_EQ(report, "") << report;
  }
  kill(run.pid(), SIGTERM);
  EXPECT_NE(run.Wait(std::chrono::seconds(30)), -1);
}

}  // namespace
}  // namespace scfl
