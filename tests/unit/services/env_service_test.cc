// The EnvService class and its gRPC adapter: the same episode as core SwarmEnv bit for bit, the
// barrier (many callers, one step; a missing UAV -> DEADLINE_EXCEEDED naming it, nothing applied),
// every refusal naming its field with the env still stepping afterwards, EvaluateDeployment =
// `scfl evaluate`, and a server on a loopback port answering a Step stream and the health check.
#include <sys/socket.h>
#include <netinet/in.h>
#include <arpa/inet.h>
#include <unistd.h>

#include <algorithm>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/strings/match.h"
#include "core/experiment/scenario.h"
#include "core/env/swarm_env.h"
#include "core/env/task_chain.h"
#include "core/experiment/config.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "services/common/metrics.h"
#include "services/common/server.h"
#include "services/env/env_service.h"

namespace scfl::services {
namespace {

using ::testing::HasSubstr;
namespace pb = ::scfl::v1;

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string SmokeYaml() {
  const std::string text = ReadFile(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml");
  EXPECT_FALSE(text.empty()) << "configs/smoke.yaml is missing";
  return text;
}

// Exact equality of a proto matrix and an Eigen matrix.
void ExpectSame(const pb::Matrix& p, const Eigen::MatrixXd& m, const std::string& what) {
  ASSERT_EQ(p.rows(), m.rows()) << what;
  ASSERT_EQ(p.cols(), m.cols()) << what;
  for (Eigen::Index i = 0; i < m.size(); ++i) {
    ASSERT_EQ(p.data(static_cast<int>(i)), m.data()[i]) << what << " entry " << i;
  }
}

void ExpectSame(const google::protobuf::RepeatedField<double>& p, const Eigen::VectorXd& v,
                const std::string& what) {
  ASSERT_EQ(p.size(), v.size()) << what;
  for (Eigen::Index i = 0; i < v.size(); ++i) ASSERT_EQ(p[static_cast<int>(i)], v[i]) << what;
}

pb::StepRequest AllActions(int t, const std::vector<int>& actions) {
  pb::StepRequest r;
  r.set_t(t);
  // Submitted in reverse id order: the env must still apply them in UAV id order.
  for (int i = static_cast<int>(actions.size()) - 1; i >= 0; --i) {
    pb::UavAction* a = r.add_actions();
    a->set_uav_id(i);
    a->set_action(actions[i]);
  }
  return r;
}

pb::StepRequest OneAction(int t, int uav, int action) {
  pb::StepRequest r;
  r.set_t(t);
  pb::UavAction* a = r.add_actions();
  a->set_uav_id(uav);
  a->set_action(action);
  return r;
}

std::vector<int> ActionsAt(int t, int n) {
  std::vector<int> a(n);
  for (int i = 0; i < n; ++i) a[i] = (t * 5 + i * 3 + 1) % env::kNumActions;
  return a;
}

class EnvServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    yaml_ = SmokeYaml();
    pb::ConfigureEnvRequest req;
    req.mutable_config()->set_yaml(yaml_);
    ASSERT_TRUE(service_.Configure(req, &dims_).ok());
  }

  absl::Status Reset(int episode, pb::ResetResponse* out = nullptr) {
    pb::ResetRequest r;
    r.set_episode(episode);
    pb::ResetResponse ignored;
    return service_.Reset(r, out ? out : &ignored);
  }

  int CurrentT() {
    pb::GetStateResponse s;
    EXPECT_TRUE(service_.GetState({}, &s).ok());
    return s.t();
  }

  Metrics metrics_;
  EnvService service_{&metrics_};
  std::string yaml_;
  pb::ConfigureEnvResponse dims_;
};

TEST_F(EnvServiceTest, ConfigureReportsTheDimensionsAndTheChain) {
  absl::StatusOr<experiment::RunConfig> c = experiment::ParseRunConfig(yaml_);
  ASSERT_TRUE(c.ok());
  const env::SwarmConfig& sc = c->run.env;
  EXPECT_EQ(dims_.num_uavs(), sc.num_uavs);
  EXPECT_EQ(dims_.obs_dim(), env::ObservationSize(sc));
  EXPECT_EQ(dims_.state_dim(), env::StateSize(sc));
  EXPECT_EQ(dims_.num_actions(), 7);
  EXPECT_EQ(dims_.num_objectives(), 5);
  EXPECT_EQ(dims_.horizon(), sc.horizon);
  EXPECT_EQ(dims_.total_episodes(), c->run.chain.total_episodes());
  ASSERT_EQ(dims_.phases_size(), static_cast<int>(c->run.chain.phases.size()));
  for (int p = 0; p < dims_.phases_size(); ++p) {
    EXPECT_EQ(dims_.phases(p).name(), c->run.chain.phases[p].name);
    EXPECT_EQ(dims_.phases(p).episodes(), c->run.chain.phases[p].episodes);
    EXPECT_EQ(dims_.phases(p).num_users(), c->run.chain.phases[p].users.num_users);
    EXPECT_EQ(dims_.phases(p).environment(), c->run.chain.phases[p].environment);
  }
}

TEST_F(EnvServiceTest, AWholeEpisodeMatchesTheCoreEnvBitForBit) {
  absl::StatusOr<experiment::RunConfig> c = experiment::ParseRunConfig(yaml_);
  ASSERT_TRUE(c.ok());
  const env::TaskChain& chain = c->run.chain;
  // The last episode of the second phase: a phase other than the first, last_of_phase.
  const int episode = chain.phases[0].episodes + chain.phases[1].episodes - 1;
  const env::PhaseSpec& phase = chain.phases[chain.PhaseOf(episode)];
  env::SwarmEnv core(c->run.env);
  ASSERT_TRUE(core.Reset(env::EpisodeSeed(c->run.seed, episode), phase).ok());

  pb::ResetResponse reset;
  ASSERT_TRUE(Reset(episode, &reset).ok());
  EXPECT_EQ(reset.episode(), episode);
  EXPECT_EQ(reset.phase(), phase.name);
  EXPECT_EQ(reset.episode_in_phase(), chain.EpisodeInPhase(episode));
  EXPECT_EQ(reset.num_users(), phase.users.num_users);
  EXPECT_TRUE(reset.last_of_phase());
  ExpectSame(reset.observations(), core.last().observations, "o(0)");
  ExpectSame(reset.state(), core.last().state, "s(0)");
  ExpectSame(reset.uav_positions(), core.uav_positions(), "uavs(0)");
  Eigen::MatrixXd users = Eigen::MatrixXd::Zero(3, core.users().size());
  users.topRows(2) = core.users().positions();
  ExpectSame(reset.user_positions(), users, "users(0)");

  const int n = dims_.num_uavs();
  env::Kpis kpis;
  double reward = 0, energy = 0;
  int violations = 0;
  for (int t = 0; t < dims_.horizon(); ++t) {
    const std::vector<int> actions = ActionsAt(t, n);
    pb::StepResponse r;
    ASSERT_TRUE(service_.Step(AllActions(t, actions), &r).ok()) << "t=" << t;
    absl::StatusOr<const env::StepResult*> step = core.Step(actions);
    ASSERT_TRUE(step.ok());
    const env::StepResult& e = **step;
    EXPECT_EQ(r.t(), t + 1);
    ExpectSame(r.observations(), e.observations, "obs");
    ExpectSame(r.state(), e.state, "state");
    ExpectSame(r.rewards(), e.rewards, "rewards");
    ExpectSame(r.energy_j(), e.energy_j, "energy");
    ExpectSame(r.uav_positions(), core.uav_positions(), "uavs");
    EXPECT_EQ(r.kpis().throughput_mbps(), e.kpis.throughput_mbps);
    EXPECT_EQ(r.kpis().jfi_rate(), e.kpis.jfi_rate);
    EXPECT_EQ(r.kpis().coverage(), e.kpis.coverage);
    EXPECT_EQ(r.kpis().min_qos_mbps(), e.kpis.min_qos_mbps);
    EXPECT_EQ(r.kpis().jfi_load(), e.kpis.jfi_load);
    EXPECT_EQ(r.total_reward(), e.total_reward);
    EXPECT_EQ(r.violations_boundary(), e.violations_boundary);
    EXPECT_EQ(r.violations_collision(), e.violations_collision);
    EXPECT_EQ(r.done(), e.done);
    // experiment::AddStep.
    kpis += e.kpis;
    reward += e.total_reward;
    energy += e.energy_j.sum();
    violations += e.violations_boundary + e.violations_collision;
    if (!r.done()) {
      EXPECT_FALSE(r.has_episode());
      continue;
    }
    kpis /= static_cast<double>(t + 1);
    ASSERT_TRUE(r.has_episode());
    const pb::EpisodeSummary& row = r.episode();
    EXPECT_EQ(row.method(), c->method);
    EXPECT_EQ(row.seed(), c->run.seed);
    EXPECT_EQ(row.phase(), phase.name);
    EXPECT_EQ(row.episode(), episode);
    EXPECT_EQ(row.episode_in_phase(), chain.EpisodeInPhase(episode));
    EXPECT_EQ(row.num_users(), phase.users.num_users);
    EXPECT_EQ(row.kpis().throughput_mbps(), kpis.throughput_mbps);
    EXPECT_EQ(row.kpis().jfi_rate(), kpis.jfi_rate);
    EXPECT_EQ(row.kpis().coverage(), kpis.coverage);
    EXPECT_EQ(row.kpis().min_qos_mbps(), kpis.min_qos_mbps);
    EXPECT_EQ(row.kpis().jfi_load(), kpis.jfi_load);
    EXPECT_EQ(row.total_reward(), reward);
    EXPECT_EQ(row.energy_j(), energy);
    EXPECT_EQ(row.violations(), violations);
    EXPECT_EQ(row.rounds(), 0);
    EXPECT_EQ(row.steps(), dims_.horizon());
  }
  EXPECT_TRUE(core.last().done);
  pb::GetStateResponse state;
  ASSERT_TRUE(service_.GetState({}, &state).ok());
  EXPECT_EQ(state.episode(), episode);
  EXPECT_EQ(state.t(), dims_.horizon());
  ExpectSame(state.state(), core.last().state, "final state");

  // After done: FailedPrecondition, and a Reset starts afresh.
  pb::StepResponse r;
  const absl::Status after = service_.Step(AllActions(dims_.horizon(), ActionsAt(0, n)), &r);
  EXPECT_EQ(after.code(), absl::StatusCode::kFailedPrecondition) << after;
  ASSERT_TRUE(Reset(0).ok());
  EXPECT_EQ(CurrentT(), 0);
  EXPECT_THAT(metrics_.Serialize(),
              HasSubstr("scfl_env_steps_total " + std::to_string(dims_.horizon())));
}

TEST_F(EnvServiceTest, EveryCallerOfTheBarrierGetsTheSameResponse) {
  ASSERT_TRUE(Reset(0).ok());
  const int n = dims_.num_uavs();
  for (int t = 0; t < 3; ++t) {
    std::vector<pb::StepResponse> got(n);
    std::vector<absl::Status> status(n);
    std::vector<std::thread> threads;
    const std::vector<int> actions = ActionsAt(t, n);
    for (int i = 0; i < n; ++i) {
      threads.emplace_back([&, i] { status[i] = service_.Step(OneAction(t, i, actions[i]), &got[i]); });
    }
    for (std::thread& th : threads) th.join();
    for (int i = 0; i < n; ++i) {
      ASSERT_TRUE(status[i].ok()) << "UAV " << i << ": " << status[i];
      EXPECT_EQ(got[i].t(), t + 1);
      EXPECT_EQ(got[i].SerializeAsString(), got[0].SerializeAsString()) << "UAV " << i;
    }
  }
  EXPECT_EQ(CurrentT(), 3);

  // The same steps taken by one caller give the same responses (the order of arrival does not
  // matter), and a mixed split (one caller with two UAVs, others with one) works too.
  EnvService other(nullptr);
  pb::ConfigureEnvResponse d;
  pb::ConfigureEnvRequest req;
  req.mutable_config()->set_yaml(yaml_);
  ASSERT_TRUE(other.Configure(req, &d).ok());
  pb::ResetRequest rr;
  pb::ResetResponse reset;
  ASSERT_TRUE(other.Reset(rr, &reset).ok());
  pb::StepResponse single;
  for (int t = 0; t < 3; ++t) ASSERT_TRUE(other.Step(AllActions(t, ActionsAt(t, n)), &single).ok());
  pb::StepResponse from_service;
  ASSERT_TRUE(Reset(0).ok());
  for (int t = 0; t < 3; ++t) {
    const std::vector<int> a = ActionsAt(t, n);
    pb::StepRequest pair = OneAction(t, 0, a[0]);
    *pair.add_actions() = OneAction(t, n - 1, a[n - 1]).actions(0);
    std::vector<pb::StepResponse> got(n);
    std::vector<absl::Status> status(n);
    std::vector<std::thread> threads;
    threads.emplace_back([&] { status[0] = service_.Step(pair, &got[0]); });
    for (int i = 1; i < n - 1; ++i) {
      threads.emplace_back([&, i] { status[i] = service_.Step(OneAction(t, i, a[i]), &got[i]); });
    }
    for (std::thread& th : threads) th.join();
    for (int i = 0; i < n - 1; ++i) ASSERT_TRUE(status[i].ok()) << status[i];
    from_service = got[0];
  }
  EXPECT_EQ(from_service.SerializeAsString(), single.SerializeAsString());
}

TEST_F(EnvServiceTest, AMissingUavTimesOutNamingItAndNothingIsApplied) {
  EnvService service(&metrics_, absl::Milliseconds(150));
  pb::ConfigureEnvRequest req;
  req.mutable_config()->set_yaml(yaml_);
  pb::ConfigureEnvResponse d;
  ASSERT_TRUE(service.Configure(req, &d).ok());
  pb::ResetRequest rr;
  pb::ResetResponse reset;
  ASSERT_TRUE(service.Reset(rr, &reset).ok());
  const int n = d.num_uavs();
  ASSERT_GE(n, 3);

  // One caller with every UAV but the last.
  pb::StepRequest partial;
  partial.set_t(0);
  for (int i = 0; i < n - 1; ++i) {
    pb::UavAction* a = partial.add_actions();
    a->set_uav_id(i);
    a->set_action(1);
  }
  pb::StepResponse r;
  absl::Status s = service.Step(partial, &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kDeadlineExceeded) << s;
  EXPECT_THAT(std::string(s.message()), HasSubstr("UAV " + std::to_string(n - 1) + " "));

  // Two waiting callers: both fail, naming the two UAVs still missing.
  std::vector<absl::Status> status(2);
  std::vector<std::thread> threads;
  for (int i = 0; i < 2; ++i) {
    threads.emplace_back([&, i] {
      pb::StepResponse out;
      status[i] = service.Step(OneAction(0, i, 2), &out);
    });
  }
  for (std::thread& th : threads) th.join();
  std::string missing = "UAVs 2";
  for (int i = 3; i < n; ++i) missing += ", " + std::to_string(i);
  for (const absl::Status& st : status) {
    EXPECT_EQ(st.code(), absl::StatusCode::kDeadlineExceeded) << st;
    EXPECT_THAT(std::string(st.message()), HasSubstr(missing + " "));
  }

  // Nothing applied: still t = 0, and the same UAVs may submit t = 0 again; the step taken is the
  // one of the complete submission only.
  pb::GetStateResponse st;
  ASSERT_TRUE(service.GetState({}, &st).ok());
  EXPECT_EQ(st.t(), 0);
  pb::StepResponse full;
  ASSERT_TRUE(service.Step(AllActions(0, ActionsAt(0, n)), &full).ok());
  pb::StepResponse expected;
  ASSERT_TRUE(Reset(0).ok());
  ASSERT_TRUE(service_.Step(AllActions(0, ActionsAt(0, n)), &expected).ok());
  EXPECT_EQ(full.SerializeAsString(), expected.SerializeAsString());
}

// Quorum and rejoin: an absent UAV takes the hover action, its own actions are refused, and the
// barrier steps with the present UAVs' actions: the step equals one where it sent the hover.
TEST_F(EnvServiceTest, AbsentUavsHoverAndTheBarrierStepsWithThePresentOnes) {
  const int n = dims_.num_uavs();
  ASSERT_EQ(n, 4);
  ASSERT_TRUE(Reset(0).ok());
  pb::SetAbsentRequest absent;
  absent.add_uav_ids(1);
  pb::SetAbsentResponse set;
  ASSERT_TRUE(service_.SetAbsent(absent, &set).ok());
  EXPECT_EQ(set.t(), 0);
  EXPECT_FALSE(set.step_taken());
  pb::StepResponse r;
  absl::Status refused = service_.Step(OneAction(0, 1, 3), &r);
  EXPECT_EQ(refused.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(refused.message()), HasSubstr("actions[0].uav_id: UAV 1 is absent"));
  std::vector<int> actions = ActionsAt(0, n);
  pb::StepRequest present;
  present.set_t(0);
  for (int i : {0, 2, 3}) {
    pb::UavAction* a = present.add_actions();
    a->set_uav_id(i);
    a->set_action(actions[i]);
  }
  pb::StepResponse got;
  ASSERT_TRUE(service_.Step(present, &got).ok());
  EXPECT_EQ(got.t(), 1);
  // The same step in a second env, every UAV submitting, UAV 1 the hover action.
  EnvService other(nullptr);
  pb::ConfigureEnvRequest req;
  req.mutable_config()->set_yaml(yaml_);
  pb::ConfigureEnvResponse d;
  ASSERT_TRUE(other.Configure(req, &d).ok());
  pb::ResetResponse reset;
  ASSERT_TRUE(other.Reset(pb::ResetRequest(), &reset).ok());
  actions[1] = env::kHoverAction;
  pb::StepResponse want;
  ASSERT_TRUE(other.Step(AllActions(0, actions), &want).ok());
  EXPECT_EQ(got.SerializeAsString(), want.SerializeAsString());
  // Present again: its actions count, every UAV must submit.
  ASSERT_TRUE(service_.SetAbsent(pb::SetAbsentRequest(), &set).ok());
  ASSERT_TRUE(service_.Step(AllActions(1, ActionsAt(1, n)), &got).ok());
  EXPECT_EQ(got.t(), 2);
  // Reset keeps the absent set, Configure clears it.
  ASSERT_TRUE(service_.SetAbsent(absent, &set).ok());
  ASSERT_TRUE(Reset(1).ok());
  EXPECT_EQ(service_.Step(OneAction(0, 1, 3), &r).code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(service_.Configure(req, &d).ok());
  ASSERT_TRUE(Reset(0).ok());
  ASSERT_TRUE(service_.Step(AllActions(0, ActionsAt(0, n)), &got).ok());
}

// A step waiting for a UAV that is then marked absent is taken (its UAV hovering), whichever of
// the two calls comes first.
TEST_F(EnvServiceTest, MarkingTheMissingUavAbsentCompletesTheWaitingStep) {
  const int n = dims_.num_uavs();
  ASSERT_TRUE(Reset(0).ok());
  std::vector<int> actions = ActionsAt(0, n);
  pb::StepRequest partial;
  partial.set_t(0);
  for (int i = 0; i < n - 1; ++i) {
    pb::UavAction* a = partial.add_actions();
    a->set_uav_id(i);
    a->set_action(actions[i]);
  }
  absl::Status waited;
  pb::StepResponse got;
  std::thread waiter([&] { waited = service_.Step(partial, &got); });
  pb::SetAbsentRequest absent;
  absent.add_uav_ids(n - 1);
  pb::SetAbsentResponse set;
  ASSERT_TRUE(service_.SetAbsent(absent, &set).ok());
  waiter.join();
  ASSERT_TRUE(waited.ok()) << waited;
  EXPECT_EQ(CurrentT(), 1);
  ASSERT_TRUE(service_.SetAbsent(pb::SetAbsentRequest(), &set).ok());
  ASSERT_TRUE(Reset(0).ok());
  actions[n - 1] = env::kHoverAction;
  pb::StepResponse want;
  ASSERT_TRUE(service_.Step(AllActions(0, actions), &want).ok());
  EXPECT_EQ(got.SerializeAsString(), want.SerializeAsString());
}

TEST_F(EnvServiceTest, BadSetAbsentRequestsAreRefusedNamingTheFieldAndChangeNothing) {
  EnvService fresh(nullptr);
  pb::SetAbsentResponse set;
  EXPECT_EQ(fresh.SetAbsent(pb::SetAbsentRequest(), &set).code(),
            absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(Reset(0).ok());
  pb::SetAbsentRequest two;
  two.add_uav_ids(2);
  ASSERT_TRUE(service_.SetAbsent(two, &set).ok());
  const struct {
    std::vector<int> ids;
    const char* message;
  } bad[] = {{{4}, "uav_ids[0]: 4 not in [0, 4)"},
             {{-1}, "uav_ids[0]: -1 not in [0, 4)"},
             {{1, 1}, "uav_ids[1]: UAV 1 appears twice in the request"},
             {{0, 1, 2, 3}, "uav_ids: all 4 UAVs absent; at least one must act"}};
  for (const auto& b : bad) {
    pb::SetAbsentRequest r;
    for (int id : b.ids) r.add_uav_ids(id);
    const absl::Status s = service_.SetAbsent(r, &set);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << b.message;
    EXPECT_EQ(s.message(), b.message);
  }
  // Still UAV 2 absent, no other.
  pb::StepResponse r;
  EXPECT_EQ(service_.Step(OneAction(0, 2, 1), &r).code(), absl::StatusCode::kFailedPrecondition);
  pb::StepRequest others;
  others.set_t(0);
  for (int i : {0, 1, 3}) {
    pb::UavAction* a = others.add_actions();
    a->set_uav_id(i);
    a->set_action(1);
  }
  ASSERT_TRUE(service_.Step(others, &r).ok());
  EXPECT_EQ(r.t(), 1);
}

// Without --step-timeout the barrier waits twice the run's federation.learner_deadline_s.
TEST_F(EnvServiceTest, TheBarrierTimeoutDerivesFromTheLearnerDeadline) {
  EnvService service(nullptr, absl::ZeroDuration());
  pb::ConfigureEnvRequest req;
  req.mutable_config()->set_yaml(yaml_ + "\nfederation: {learner_deadline_s: 0.05}\n");
  pb::ConfigureEnvResponse d;
  ASSERT_TRUE(service.Configure(req, &d).ok());
  pb::ResetResponse reset;
  ASSERT_TRUE(service.Reset(pb::ResetRequest(), &reset).ok());
  pb::StepResponse r;
  const absl::Status s = service.Step(OneAction(0, 0, 1), &r);
  EXPECT_EQ(s.code(), absl::StatusCode::kDeadlineExceeded);
  EXPECT_THAT(std::string(s.message()), HasSubstr("within 100ms"));
}

TEST_F(EnvServiceTest, OutOfOrderCallsAreFailedPreconditions) {
  EnvService fresh(nullptr);
  pb::ResetRequest rr;
  pb::ResetResponse reset;
  EXPECT_EQ(fresh.Reset(rr, &reset).code(), absl::StatusCode::kFailedPrecondition);
  pb::StepResponse r;
  EXPECT_EQ(fresh.Step(OneAction(0, 0, 0), &r).code(), absl::StatusCode::kFailedPrecondition);
  pb::GetStateResponse st;
  EXPECT_EQ(fresh.GetState({}, &st).code(), absl::StatusCode::kFailedPrecondition);
  // Configured, not reset.
  EXPECT_EQ(service_.Step(OneAction(0, 0, 0), &r).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(service_.GetState({}, &st).code(), absl::StatusCode::kFailedPrecondition);
}

// GetSteps hands back exactly the steps Step answered since the last Reset / GetSteps, once.
TEST_F(EnvServiceTest, GetStepsReturnsTheStepsTakenSinceTheLastCallOnce) {
  pb::GetStepsResponse none;
  EnvService fresh(nullptr);
  EXPECT_EQ(fresh.GetSteps({}, &none).code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(Reset(1).ok());
  std::vector<pb::StepResponse> answered(3);
  for (int t = 0; t < 3; ++t) {
    ASSERT_TRUE(service_.Step(AllActions(t, ActionsAt(t, dims_.num_uavs())), &answered[t]).ok());
  }
  pb::GetStepsResponse got;
  ASSERT_TRUE(service_.GetSteps({}, &got).ok());
  EXPECT_EQ(got.episode(), 1);
  ASSERT_EQ(got.steps_size(), 3);
  for (int t = 0; t < 3; ++t) {
    EXPECT_EQ(got.steps(t).SerializeAsString(), answered[t].SerializeAsString()) << t;
  }
  ASSERT_TRUE(service_.GetSteps({}, &got).ok());
  EXPECT_EQ(got.steps_size(), 0);
  // A reset forgets steps not yet read.
  pb::StepResponse r;
  ASSERT_TRUE(service_.Step(AllActions(3, ActionsAt(3, dims_.num_uavs())), &r).ok());
  ASSERT_TRUE(Reset(2).ok());
  ASSERT_TRUE(service_.GetSteps({}, &got).ok());
  EXPECT_EQ(got.steps_size(), 0);
}

TEST_F(EnvServiceTest, BadRequestsAreRefusedNamingTheFieldAndTheEnvStillSteps) {
  ASSERT_TRUE(Reset(1).ok());
  const int n = dims_.num_uavs();
  pb::StepResponse r;
  ASSERT_TRUE(service_.Step(AllActions(0, ActionsAt(0, n)), &r).ok());
  const std::string step1 = r.SerializeAsString();

  auto expect_refused = [&](const absl::Status& s, const std::string& needle) {
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
    EXPECT_THAT(std::string(s.message()), HasSubstr(needle));
    EXPECT_EQ(CurrentT(), 1) << "a refused request changed the env";
  };
  // Configure with a bad config: refused, the env unchanged (still at t = 1 of episode 1).
  pb::ConfigureEnvRequest bad_config;
  bad_config.mutable_config()->set_yaml("training: {epochs: -1}\n");
  pb::ConfigureEnvResponse d;
  expect_refused(service_.Configure(bad_config, &d), "training.epochs");
  bad_config.mutable_config()->set_yaml("env: {num_uavs: 4, bogus: 1}\n");
  expect_refused(service_.Configure(bad_config, &d), "env.bogus");
  bad_config.mutable_config()->set_yaml("env: [1, 2\n");
  expect_refused(service_.Configure(bad_config, &d), "config");

  pb::ResetRequest bad_reset;
  pb::ResetResponse reset;
  bad_reset.set_episode(-1);
  expect_refused(service_.Reset(bad_reset, &reset),
                 "episode: -1 not in [0, " + std::to_string(dims_.total_episodes()) + ")");
  bad_reset.set_episode(dims_.total_episodes());
  expect_refused(service_.Reset(bad_reset, &reset), "episode");

  expect_refused(service_.Step(AllActions(0, ActionsAt(0, n)), &r), "t: expected 1");
  expect_refused(service_.Step(AllActions(2, ActionsAt(0, n)), &r), "t: expected 1");
  pb::StepRequest empty;
  empty.set_t(1);
  expect_refused(service_.Step(empty, &r), "actions: empty");
  expect_refused(service_.Step(OneAction(1, n, 0), &r),
                 "actions[0].uav_id: " + std::to_string(n) + " not in [0, " + std::to_string(n) + ")");
  expect_refused(service_.Step(OneAction(1, -1, 0), &r), "actions[0].uav_id");
  expect_refused(service_.Step(OneAction(1, 0, 7), &r), "actions[0].action: 7 not in [0, 7)");
  expect_refused(service_.Step(OneAction(1, 0, -1), &r), "actions[0].action");
  pb::StepRequest twice = AllActions(1, ActionsAt(1, n));
  twice.mutable_actions(2)->set_uav_id(twice.actions(0).uav_id());
  expect_refused(service_.Step(twice, &r),
                 "actions[2].uav_id: UAV " + std::to_string(n - 1) + " appears twice");
  // A bad entry after good ones: none of the request is kept (all N then step at once).
  pb::StepRequest mixed = AllActions(1, ActionsAt(1, n));
  mixed.mutable_actions(n - 1)->set_action(9);
  expect_refused(service_.Step(mixed, &r), "actions[" + std::to_string(n - 1) + "].action");

  // Already submitted for t: UAV 0 waits in a thread, its second submission is refused, the rest
  // completes the step and the waiter gets it.
  const std::vector<int> a = ActionsAt(1, n);
  pb::StepResponse waited;
  absl::Status waited_status;
  std::thread waiter([&] { waited_status = service_.Step(OneAction(1, 0, a[0]), &waited); });
  // Until UAV 0 is pending, a repeat is accepted rather than refused; wait for it to be pending.
  absl::Status repeat;
  for (int tries = 0; tries < 2000; ++tries) {
    pb::StepRequest probe = OneAction(1, 0, a[0]);
    probe.add_actions()->set_uav_id(n);  // invalid: never joins the step
    repeat = service_.Step(probe, &r);
    if (absl::StrContains(repeat.message(), "actions[1].uav_id")) {
      // The probe only reaches the second entry when UAV 0 is not yet pending.
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
      continue;
    }
    break;
  }
  EXPECT_THAT(std::string(repeat.message()), HasSubstr("actions[0].uav_id: UAV 0 already submitted for t=1"));
  pb::StepRequest rest;
  rest.set_t(1);
  for (int i = 1; i < n; ++i) *rest.add_actions() = OneAction(1, i, a[i]).actions(0);
  pb::StepResponse done;
  ASSERT_TRUE(service_.Step(rest, &done).ok());
  waiter.join();
  ASSERT_TRUE(waited_status.ok()) << waited_status;
  EXPECT_EQ(waited.SerializeAsString(), done.SerializeAsString());
  EXPECT_EQ(done.t(), 2);
  EXPECT_EQ(CurrentT(), 2);

  // The same two steps on a fresh env: the refusals left no trace.
  EnvService other(nullptr);
  pb::ConfigureEnvRequest req;
  req.mutable_config()->set_yaml(yaml_);
  ASSERT_TRUE(other.Configure(req, &d).ok());
  pb::ResetRequest rr;
  rr.set_episode(1);
  ASSERT_TRUE(other.Reset(rr, &reset).ok());
  pb::StepResponse o1, o2;
  ASSERT_TRUE(other.Step(AllActions(0, ActionsAt(0, n)), &o1).ok());
  ASSERT_TRUE(other.Step(AllActions(1, ActionsAt(1, n)), &o2).ok());
  EXPECT_EQ(o1.SerializeAsString(), step1);
  EXPECT_EQ(o2.SerializeAsString(), done.SerializeAsString());
}

TEST_F(EnvServiceTest, EvaluateDeploymentIsTheScflEvaluateContract) {
  const std::string scenario =
      ReadFile(std::string(SCFL_SOURCE_DIR) + "/configs/examples/four_uav_grid_urban.json");
  ASSERT_FALSE(scenario.empty());
  pb::EvaluateDeploymentRequest req;
  req.set_scenario_json(scenario);
  pb::EvaluateDeploymentResponse resp;
  ASSERT_TRUE(service_.EvaluateDeployment(req, &resp).ok());
  // `scfl evaluate` prints experiment::EvaluateScenarioJson's document (cli/evaluate.cc).
  absl::StatusOr<std::string> cli = experiment::EvaluateScenarioJson(scenario);
  ASSERT_TRUE(cli.ok());
  EXPECT_EQ(resp.result_json(), *cli);
  EXPECT_EQ(resp.result_json().rfind("{\"users\":[{\"serving\":", 0), 0u) << resp.result_json();
  EXPECT_THAT(resp.result_json(), HasSubstr("\"loads\":["));
  EXPECT_THAT(resp.result_json(), HasSubstr("\"metrics\":{\"throughput_mbps\":"));

  req.set_scenario_json(R"({"environment": "urban", "uavs": [], "users": []})");
  absl::Status s = service_.EvaluateDeployment(req, &resp);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), HasSubstr("scenario_json: "));
  req.set_scenario_json(R"({"environment": "urban", "uavs": [[1, 2]], "users": []})");
  s = service_.EvaluateDeployment(req, &resp);
  EXPECT_THAT(std::string(s.message()), HasSubstr("scenario_json: uavs[0]"));
}

// ---------------------------------------------------------------------------------------------
// Over gRPC.

// GET /metrics from 127.0.0.1:port (HTTP/1.0, the whole body).
std::string Scrape(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    close(fd);
    return "";
  }
  const std::string req = "GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n";
  [[maybe_unused]] ssize_t w = write(fd, req.data(), req.size());
  std::string out;
  char buf[4096];
  for (ssize_t k; (k = read(fd, buf, sizeof buf)) > 0;) out.append(buf, static_cast<size_t>(k));
  close(fd);
  return out;
}

TEST(EnvGrpc, AServerOnLoopbackAnswersAStepStreamAndTheHealthCheck) {
  Metrics metrics;
  EnvService service(&metrics);
  EnvGrpcService adapter(&service, &metrics);
  absl::StatusOr<std::unique_ptr<RunningServer>> server =
      StartServer({"scfl-env", "127.0.0.1:0", 0}, {&adapter}, &metrics);
  ASSERT_TRUE(server.ok()) << server.status();
  auto channel = grpc::CreateChannel((*server)->address(), grpc::InsecureChannelCredentials());

  auto health = grpc::health::v1::Health::NewStub(channel);
  {
    grpc::ClientContext c;
    SetDeadline(&c, std::chrono::seconds(5));
    grpc::health::v1::HealthCheckRequest req;
    grpc::health::v1::HealthCheckResponse resp;
    const grpc::Status s = health->Check(&c, req, &resp);
    ASSERT_TRUE(s.ok()) << s.error_message();
    EXPECT_EQ(resp.status(), grpc::health::v1::HealthCheckResponse::SERVING);
  }

  auto stub = pb::EnvService::NewStub(channel);
  pb::ConfigureEnvResponse dims;
  {
    grpc::ClientContext c;
    SetDeadline(&c, std::chrono::seconds(5));
    pb::ConfigureEnvRequest req;
    req.mutable_config()->set_yaml("run: {seed: one}\n");
    const grpc::Status bad = stub->Configure(&c, req, &dims);
    EXPECT_EQ(bad.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(bad.error_message(), HasSubstr("run.seed"));
  }
  {
    grpc::ClientContext c;
    SetDeadline(&c, std::chrono::seconds(5));
    pb::ConfigureEnvRequest req;
    req.mutable_config()->set_yaml(SmokeYaml());
    ASSERT_TRUE(stub->Configure(&c, req, &dims).ok());
  }
  {
    grpc::ClientContext c;
    SetDeadline(&c, std::chrono::seconds(5));
    pb::ResetRequest req;
    pb::ResetResponse resp;
    ASSERT_TRUE(stub->Reset(&c, req, &resp).ok());
    EXPECT_EQ(resp.observations().cols(), dims.num_uavs());
  }
  // The reference: the class called directly on the same config.
  EnvService direct(nullptr);
  {
    pb::ConfigureEnvRequest req;
    req.mutable_config()->set_yaml(SmokeYaml());
    pb::ConfigureEnvResponse d;
    ASSERT_TRUE(direct.Configure(req, &d).ok());
    pb::ResetRequest rr;
    pb::ResetResponse reset;
    ASSERT_TRUE(direct.Reset(rr, &reset).ok());
  }
  {
    grpc::ClientContext c;
    SetDeadline(&c, std::chrono::seconds(30));
    auto stream = stub->Step(&c);
    for (int t = 0; t < dims.horizon(); ++t) {
      const pb::StepRequest req = AllActions(t, ActionsAt(t, dims.num_uavs()));
      ASSERT_TRUE(stream->Write(req));
      pb::StepResponse got, want;
      ASSERT_TRUE(stream->Read(&got));
      ASSERT_TRUE(direct.Step(req, &want).ok());
      EXPECT_EQ(got.SerializeAsString(), want.SerializeAsString()) << "t=" << t;
      EXPECT_EQ(got.done(), t + 1 == dims.horizon());
    }
    stream->WritesDone();
    EXPECT_TRUE(stream->Finish().ok());
  }
  {
    // A refused message ends its stream with INVALID_ARGUMENT naming the field.
    grpc::ClientContext c;
    SetDeadline(&c, std::chrono::seconds(5));
    auto stream = stub->Step(&c);
    ASSERT_TRUE(stream->Write(OneAction(dims.horizon(), 0, 0)));
    stream->WritesDone();
    pb::StepResponse ignored;
    EXPECT_FALSE(stream->Read(&ignored));
    const grpc::Status s = stream->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << s.error_message();
  }
  {
    grpc::ClientContext c;
    SetDeadline(&c, std::chrono::seconds(5));
    pb::GetStateResponse st;
    ASSERT_TRUE(stub->GetState(&c, {}, &st).ok());
    EXPECT_EQ(st.t(), dims.horizon());
  }
  const std::string text = metrics.Serialize();
  EXPECT_THAT(text, HasSubstr("scfl_rpc_duration_seconds_count{rpc=\"Step\",service=\"scfl.v1.EnvService\"} " +
                              std::to_string(dims.horizon() + 1)));
  EXPECT_THAT(text, HasSubstr("scfl_rpc_errors_total{code=\"INVALID_ARGUMENT\",rpc=\"Configure\","
                              "service=\"scfl.v1.EnvService\"} 1"));
  EXPECT_THAT(text, HasSubstr("scfl_rpc_errors_total{code=\"FAILED_PRECONDITION\",rpc=\"Step\","
                              "service=\"scfl.v1.EnvService\"} 1"));
  const std::string scraped = Scrape((*server)->metrics_port());
  EXPECT_THAT(scraped, HasSubstr("200 OK"));
  EXPECT_THAT(scraped, HasSubstr("scfl_env_steps_total " + std::to_string(dims.horizon())));
  (*server)->Shutdown();
}

}  // namespace
}  // namespace scfl::services
