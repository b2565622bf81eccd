// The LearnerService class and its gRPC adapter: the same actions, statistics, normalised rewards,
// gradients (epoch by epoch, minibatch by minibatch) and Fisher as a hand-driven UavLearner with
// the run's streams (UavAgent), bit for bit; every bad request InvalidArgument naming the field and
// changing nothing (the next good call still matches the reference); out-of-order calls
// FailedPrecondition; the Act stream over loopback.
#include "services/learner/learner_service.h"

#include "services/env/env_service.h"

#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "core/env/swarm_env.h"
#include "core/experiment/config.h"
#include "core/rl/rollout_buffer.h"
#include "grpcpp/grpcpp.h"
#include "services/common/convert.h"
#include "services/common/metrics.h"
#include "services/common/server.h"
#include "core/experiment/run_options.h"

namespace scfl::services {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;
namespace v1 = ::scfl::v1;

#define ASSERT_OK(expr)                          \
  do {                                           \
    const absl::Status _s = (expr);              \
    ASSERT_TRUE(_s.ok()) << #expr << ": " << _s; \
  } while (0)

std::string LearnerYaml(const std::string& method = "scfl") {
  return absl::StrCat("run: {method: ", method, ", seed: 9}\n", R"(env:
  num_uavs: 2
  initial_xy: [[600, 700], [1400, 1300]]
  horizon: 20
chain:
  - {preset: urban, episodes: 1, users: {num_users: 10}}
training: {interval: 10, epochs: 2, minibatch: 4, actor_hidden: [16, 16], critic_hidden: [16],
           normalize_observations: false}
)");
}
// (Observation normalisation, on by default, is off here: the requests are built by hand and the
// reference is a bare UavLearner; the learner's side of it is FederationServiceTest's
// NonDefaultLearningChoicesThroughTheServicesEqualTheEmbeddedRun.)

experiment::RunConfig ConfigOf(const std::string& yaml) {
  absl::StatusOr<experiment::RunConfig> c = experiment::ParseRunConfig(yaml);
  EXPECT_TRUE(c.ok()) << c.status();
  return *c;
}

template <typename V>
void ExpectBitEqual(const google::protobuf::RepeatedField<double>& p, const V& v,
                    const std::string& what) {
  ASSERT_EQ(p.size(), v.size()) << what;
  for (int j = 0; j < p.size(); ++j) ASSERT_EQ(p[j], v[j]) << what << " entry " << j;
}

void ExpectBitEqual(const v1::Matrix& p, const nn::Matrix& m, const std::string& what) {
  ASSERT_EQ(p.rows(), m.rows()) << what;
  ASSERT_EQ(p.cols(), m.cols()) << what;
  for (int j = 0; j < p.data_size(); ++j) ASSERT_EQ(p.data(j), m.data()[j]) << what << " " << j;
}

// A LearnerService for UAV `id` next to the reference: a UavLearner built the same way, driven by
// hand with the run's streams (UavAgent) of UAV `id`.
class LearnerFixture : public testing::Test {
 protected:
  static constexpr int kId = 1;

  void SetUp() override {
    yaml_ = LearnerYaml();
    config_ = ConfigOf(yaml_);
    absl::StatusOr<nn::Vector> actor = InitialGlobalActor(config_);
    ASSERT_TRUE(actor.ok()) << actor.status();
    actor_ = *actor;
    v1::ConfigureLearnerRequest r = ConfigureRequest();
    v1::ConfigureLearnerResponse resp;
    ASSERT_OK(service_.Configure(r, &resp));
    EXPECT_EQ(resp.obs_dim(), env::ObservationSize(config_.run.env));
    EXPECT_EQ(resp.num_params(), actor_.size());
    absl::StatusOr<experiment::UavLearner> ref = experiment::UavLearner::Create(
        kId, LearnerOptionsOf(config_.run), *experiment::FindMethod("scfl"), actor_);
    ASSERT_TRUE(ref.ok());
    ref_.emplace(std::move(*ref));
    const uint64_t seed = config_.run.seed;
    act_rng_ = Rng::Stream(seed, "agent").Child(kId);
    stage1_rng_ = Rng::Stream(seed, "stage1").Child(kId);
    minibatch_rng_ = Rng::Stream(seed, "minibatch").Child(kId);
    env_.emplace(config_.run.env);
    ASSERT_OK(env_->Reset(env::EpisodeSeed(seed, 0), config_.run.chain.phases[0]));
  }

  v1::ConfigureLearnerRequest ConfigureRequest() {
    v1::ConfigureLearnerRequest r;
    r.mutable_config()->set_yaml(yaml_);
    r.set_uav_id(kId);
    ToProto(actor_, r.mutable_actor_params());
    return r;
  }

  nn::Vector Obs() const { return env_->last().observations.col(kId).cast<nn::Scalar>(); }
  nn::Vector Reward() const { return env_->last().rewards.col(kId).cast<nn::Scalar>(); }

  // One step of both: the service acts on the current observation (with the previous step's
  // feedback when `feedback`), the reference acts and stores the same; then the env steps.
  void Step(bool feedback) {
    v1::ActRequest r;
    if (feedback) ToProto(Reward(), r.mutable_feedback()->mutable_raw_reward());
    ToProto(Obs(), r.mutable_observation());
    v1::ActResponse a;
    ASSERT_OK(service_.Act(r, &a));
    if (feedback) StoreReference();
    absl::StatusOr<experiment::Action> expected = ref_->Act(Obs(), false, act_rng_);
    ASSERT_TRUE(expected.ok());
    EXPECT_TRUE(a.acted());
    EXPECT_EQ(a.action(), expected->action);
    EXPECT_EQ(a.log_prob(), expected->log_prob);
    EXPECT_EQ(a.num_steps(), ref_->num_steps());
    pending_obs_ = Obs();
    pending_ = *expected;
    std::vector<int> actions(2, 0);
    actions[kId] = a.action();
    ASSERT_TRUE(env_->Step(actions).ok());
  }
  void StoreReference() {
    ASSERT_OK(ref_->Store(pending_obs_, pending_.action, pending_.log_prob, Reward(), false));
  }
  // Steps `steps` times and delivers the last feedback: `steps` transitions stored.
  void Interval(int steps) {
    for (int t = 0; t < steps; ++t) {
      Step(t > 0);
      if (HasFatalFailure()) return;
    }
    v1::ActRequest r;
    ToProto(Reward(), r.mutable_feedback()->mutable_raw_reward());
    v1::ActResponse a;
    ASSERT_OK(service_.Act(r, &a));
    EXPECT_FALSE(a.acted());
    StoreReference();
    EXPECT_EQ(a.num_steps(), steps);
  }

  v1::SetAdvantagesRequest AdvantagesRequest(const nn::Matrix& adv) {
    v1::SetAdvantagesRequest r;
    ToProto(adv, r.mutable_advantages());
    r.set_clip_epsilon(0.15);
    r.set_entropy_coef(0.04);
    r.set_minibatch(4);
    return r;
  }
  experiment::UpdateOptions Options() const {
    experiment::UpdateOptions o;
    o.clip_epsilon = 0.15;
    o.entropy_coef = 0.04;
    o.weights = config_.run.env.reward.weights.cast<nn::Scalar>();
    return o;
  }
  static nn::Matrix RandomAdvantages(int t, uint64_t seed) {
    Rng rng(seed);
    nn::Matrix a(t, env::kNumObjectives);
    for (Eigen::Index j = 0; j < a.size(); ++j) a.data()[j] = rng.Normal();
    return a;
  }

  int NumSteps() {
    v1::LearnerStatus s;
    EXPECT_TRUE(service_.GetStatus({}, &s).ok());
    return s.num_steps();
  }

  std::string yaml_;
  experiment::RunConfig config_;
  nn::Vector actor_;
  LearnerService service_{nullptr};
  std::optional<experiment::UavLearner> ref_;
  Rng act_rng_, stage1_rng_, minibatch_rng_;
  std::optional<env::SwarmEnv> env_;
  nn::Vector pending_obs_;
  experiment::Action pending_;
  v1::EndIntervalResponse end_resp_;
  v1::SetActorResponse actor_resp_;
};

TEST_F(LearnerFixture, AnIntervalEqualsTheHandDrivenLearnerBitForBit) {
  Interval(10);
  ASSERT_FALSE(HasFatalFailure());
  // Statistics and normalised rewards (eq. 17).
  v1::GetRewardStatsResponse stats;
  ASSERT_OK(service_.GetRewardStats({}, &stats));
  EXPECT_EQ(stats.uav_id(), kId);
  EXPECT_EQ(stats.num_steps(), 10);
  const align::RewardStats expected_stats = ref_->LocalRewardStats();
  EXPECT_EQ(stats.stats().count(), expected_stats.count());
  ExpectBitEqual(stats.stats().mean(), expected_stats.Mean(), "mean");
  ExpectBitEqual(stats.stats().m2(), expected_stats.M2(), "m2");
  v1::NormaliseRewardsRequest nr;
  *nr.mutable_global() = stats.stats();
  v1::NormaliseRewardsResponse z;
  ASSERT_OK(service_.NormaliseRewards(nr, &z));
  ExpectBitEqual(z.rewards(), *ref_->NormalisedRewards(expected_stats), "normalised rewards");

  // Two epochs of ceil(10 / 4) = 3 minibatches, a broadcast actor after every round.
  const nn::Matrix adv = RandomAdvantages(10, 4);
  v1::SetAdvantagesResponse set;
  ASSERT_OK(service_.SetAdvantages(AdvantagesRequest(adv), &set));
  EXPECT_EQ(set.num_batches(), 3);
  Rng perturb(17);
  for (int epoch = 0; epoch < 2; ++epoch) {
    const std::vector<std::vector<int>> batches = rl::MinibatchIndices(10, 4, minibatch_rng_);
    for (int b = 0; b < 3; ++b) {
      SCOPED_TRACE(absl::StrCat("epoch ", epoch, " batch ", b));
      // A refused call first: nothing drawn, the good one still matches.
      v1::ComputeUpdateRequest bad;
      bad.set_epoch(epoch + 2);
      v1::ComputeUpdateResponse u;
      EXPECT_EQ(service_.ComputeUpdate(bad, &u).code(), absl::StatusCode::kInvalidArgument);
      v1::ComputeUpdateRequest r;
      r.set_epoch(epoch);
      r.set_batch(b);
      ASSERT_OK(service_.ComputeUpdate(r, &u));
      absl::StatusOr<experiment::LearnerUpdate> expected =
          ref_->ComputeUpdate(adv, batches[b], Options(), stage1_rng_);
      ASSERT_TRUE(expected.ok());
      EXPECT_EQ(u.uav_id(), kId);
      EXPECT_EQ(u.num_samples(), static_cast<int64_t>(batches[b].size()));
      ExpectBitEqual(u.gradient(), expected->upload.g, "gradient");
      EXPECT_EQ(u.diagnostics().uav_id(), kId);
      EXPECT_EQ(u.diagnostics().conflicting_pairs(), expected->diagnostics.conflicting_pairs);
      EXPECT_EQ(u.diagnostics().entropy(), expected->diagnostics.entropy);
      nn::Vector theta = ref_->actor().params();
      for (Eigen::Index j = 0; j < theta.size(); ++j) theta[j] += 1e-3 * perturb.Normal();
      ASSERT_OK(ref_->SetActor(theta));
      v1::SetActorRequest broadcast;
      ToProto(theta, broadcast.mutable_actor_params());
      v1::SetActorResponse ok;
      ASSERT_OK(service_.SetActor(broadcast, &ok));
    }
  }
  // The Fisher as sums.
  v1::GetFisherResponse fisher;
  ASSERT_OK(service_.GetFisher({}, &fisher));
  const align::DiagonalFisher expected_fisher = *ref_->FisherContribution();
  EXPECT_EQ(fisher.uav_id(), kId);
  EXPECT_EQ(fisher.count(), 10);
  ExpectBitEqual(fisher.sum_sq(), expected_fisher.sum_sq(), "fisher");

  v1::LearnerStatus status;
  ASSERT_OK(service_.GetStatus({}, &status));
  EXPECT_TRUE(status.configured());
  EXPECT_EQ(status.uav_id(), kId);
  EXPECT_EQ(status.method(), "scfl");
  EXPECT_EQ(status.actions(), 10);
  EXPECT_EQ(status.updates(), 6);

  // EndInterval forgets the steps and the advantages; the next interval continues the streams.
  ASSERT_OK(service_.EndInterval({}, &end_resp_));
  ref_->ClearInterval();
  EXPECT_EQ(NumSteps(), 0);
  v1::ComputeUpdateResponse u;
  EXPECT_EQ(service_.ComputeUpdate({}, &u).code(), absl::StatusCode::kFailedPrecondition);
  Interval(5);
  ASSERT_FALSE(HasFatalFailure());
  const nn::Matrix adv2 = RandomAdvantages(5, 5);
  ASSERT_OK(service_.SetAdvantages(AdvantagesRequest(adv2), &set));
  EXPECT_EQ(set.num_batches(), 2);
  ASSERT_OK(service_.ComputeUpdate({}, &u));
  const std::vector<std::vector<int>> batches = rl::MinibatchIndices(5, 4, minibatch_rng_);
  ExpectBitEqual(u.gradient(), ref_->ComputeUpdate(adv2, batches[0], Options(), stage1_rng_)->upload.g,
                 "second interval gradient");
}

// Resume: the agent's state between two intervals restores into another learner of the same run
// and UAV, which then acts, updates and saves exactly as the first; refused states change nothing.
TEST_F(LearnerFixture, SaveStateRestoresIntoAnotherLearnerThatContinuesTheSame) {
  Interval(6);
  ASSERT_FALSE(HasFatalFailure());
  v1::SetAdvantagesResponse set;
  ASSERT_OK(service_.SetAdvantages(AdvantagesRequest(RandomAdvantages(6, 3)), &set));
  v1::ComputeUpdateResponse u;
  ASSERT_OK(service_.ComputeUpdate({}, &u));
  v1::LearnerState mid;
  EXPECT_EQ(service_.SaveState({}, &mid).code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_OK(service_.EndInterval({}, &end_resp_));
  v1::LearnerState saved;
  ASSERT_OK(service_.SaveState({}, &saved));
  EXPECT_EQ(saved.uav_id(), kId);
  EXPECT_FALSE(saved.state().empty());

  LearnerService other(nullptr);
  v1::ConfigureLearnerResponse resp;
  ASSERT_OK(other.Configure(ConfigureRequest(), &resp));
  v1::LearnerState before;
  ASSERT_OK(other.SaveState({}, &before));
  // Refused: another UAV's state, bytes that are no state, a truncated one. Nothing changes.
  v1::RestoreLearnerStateResponse restored;
  v1::LearnerState wrong = saved;
  wrong.set_uav_id(0);
  absl::Status s = other.RestoreState(wrong, &restored);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(s.message()), StartsWith("uav_id: 0, this learner is UAV 1"));
  for (const std::string& bytes : {std::string("garbage"), saved.state().substr(0, 40)}) {
    v1::LearnerState bad = saved;
    bad.set_state(bytes);
    s = other.RestoreState(bad, &restored);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
    EXPECT_THAT(std::string(s.message()), StartsWith("state: "));
    v1::LearnerState now;
    ASSERT_OK(other.SaveState({}, &now));
    EXPECT_EQ(now.state(), before.state());
  }
  ASSERT_OK(other.RestoreState(saved, &restored));
  v1::LearnerState again;
  ASSERT_OK(other.SaveState({}, &again));
  EXPECT_EQ(again.state(), saved.state());
  // Both act on the same observations from here with the same draws.
  v1::ActRequest act;
  ToProto(Obs(), act.mutable_observation());
  for (int k = 0; k < 3; ++k) {
    v1::ActResponse a, b;
    ASSERT_OK(service_.Act(act, &a));
    ASSERT_OK(other.Act(act, &b));
    EXPECT_EQ(a.action(), b.action());
    EXPECT_EQ(a.log_prob(), b.log_prob());
    v1::ActRequest feedback;
    ToProto(Reward(), feedback.mutable_feedback()->mutable_raw_reward());
    ASSERT_OK(service_.Act(feedback, &a));
    ASSERT_OK(other.Act(feedback, &b));
  }
  v1::LearnerStatus x, y;
  ASSERT_OK(service_.GetStatus({}, &x));
  ASSERT_OK(other.GetStatus({}, &y));
  EXPECT_EQ(x.SerializeAsString(), y.SerializeAsString());

  LearnerService unconfigured(nullptr);
  EXPECT_EQ(unconfigured.SaveState({}, &mid).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(unconfigured.RestoreState(saved, &restored).code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST_F(LearnerFixture, BadActRequestsAreRefusedAndChangeNothing) {
  const auto code = absl::StatusCode::kInvalidArgument;
  const auto pre = absl::StatusCode::kFailedPrecondition;
  v1::ActResponse a;
  auto expect = [&](const v1::ActRequest& r, absl::StatusCode c, const std::string& field) {
    const absl::Status s = service_.Act(r, &a);
    EXPECT_EQ(s.code(), c) << s;
    EXPECT_THAT(std::string(s.message()), StartsWith(field));
  };
  v1::ActRequest r;
  expect(r, code, "observation: empty");
  r.mutable_feedback()->set_done(true);
  expect(r, code, "feedback.raw_reward");
  r.Clear();
  ToProto(nn::Vector(Obs().head(Obs().size() - 1)), r.mutable_observation());
  expect(r, code, "observation");
  r.Clear();
  ToProto(Obs(), r.mutable_observation());
  r.set_observation(3, std::nan(""));
  expect(r, code, "observation[3]");
  r.Clear();
  ToProto(Reward(), r.mutable_feedback()->mutable_raw_reward());
  ToProto(Obs(), r.mutable_observation());
  expect(r, pre, "feedback: no action is pending");
  EXPECT_EQ(NumSteps(), 0);

  Step(false);  // an action is pending now
  ASSERT_FALSE(HasFatalFailure());
  r.Clear();
  ToProto(Obs(), r.mutable_observation());
  expect(r, pre, "observation: the previous action is still pending");
  r.Clear();
  ToProto(nn::Vector(Reward().head(4)), r.mutable_feedback()->mutable_raw_reward());
  ToProto(Obs(), r.mutable_observation());
  expect(r, code, "feedback.raw_reward");
  r.Clear();
  ToProto(Reward(), r.mutable_feedback()->mutable_raw_reward());
  r.mutable_feedback()->set_raw_reward(2, std::numeric_limits<double>::infinity());
  ToProto(Obs(), r.mutable_observation());
  expect(r, code, "feedback.raw_reward[2]");
  r.Clear();  // a good feedback with a bad observation: the feedback is not stored either
  ToProto(Reward(), r.mutable_feedback()->mutable_raw_reward());
  ToProto(nn::Vector(Obs().head(3)), r.mutable_observation());
  expect(r, code, "observation");
  EXPECT_EQ(NumSteps(), 0);
  // Nothing changed: the next steps still match the reference, stream included.
  Step(true);
  Step(true);
  ASSERT_FALSE(HasFatalFailure());
  EXPECT_EQ(NumSteps(), 2);
}

TEST_F(LearnerFixture, BadRoundRequestsAreRefusedNamingTheField) {
  const auto code = absl::StatusCode::kInvalidArgument;
  const auto pre = absl::StatusCode::kFailedPrecondition;
  auto expect = [&](const absl::Status& s, absl::StatusCode c, const std::string& field) {
    EXPECT_EQ(s.code(), c) << s;
    EXPECT_THAT(std::string(s.message()), StartsWith(field));
  };
  v1::SetAdvantagesResponse set;
  v1::ComputeUpdateResponse u;
  v1::GetFisherResponse f;
  v1::NormaliseRewardsResponse z;
  // Nothing stored yet.
  EXPECT_EQ(service_.SetAdvantages(AdvantagesRequest(RandomAdvantages(1, 1)), &set).code(), pre);
  EXPECT_EQ(service_.GetFisher({}, &f).code(), pre);
  v1::NormaliseRewardsRequest nr;
  ToProto(ref_->LocalRewardStats(), nr.mutable_global());
  expect(service_.NormaliseRewards(nr, &z), code, "global: empty");

  Interval(6);
  ASSERT_FALSE(HasFatalFailure());
  nr.mutable_global()->mutable_mean()->RemoveLast();
  expect(service_.NormaliseRewards(nr, &z), code, "global.mean");
  EXPECT_EQ(service_.ComputeUpdate({}, &u).code(), pre);
  const nn::Matrix adv = RandomAdvantages(6, 2);
  v1::SetAdvantagesRequest r = AdvantagesRequest(RandomAdvantages(5, 2));
  expect(service_.SetAdvantages(r, &set), code, "advantages");
  r = AdvantagesRequest(adv);
  r.mutable_advantages()->set_data(7, std::nan(""));
  expect(service_.SetAdvantages(r, &set), code, "advantages");
  r = AdvantagesRequest(adv);
  r.set_clip_epsilon(1.0);
  expect(service_.SetAdvantages(r, &set), code, "clip_epsilon");
  r = AdvantagesRequest(adv);
  r.set_entropy_coef(std::numeric_limits<double>::infinity());
  expect(service_.SetAdvantages(r, &set), code, "entropy_coef");
  r = AdvantagesRequest(adv);
  r.set_minibatch(0);
  expect(service_.SetAdvantages(r, &set), code, "minibatch");
  EXPECT_EQ(service_.ComputeUpdate({}, &u).code(), pre);  // none of those was applied

  ASSERT_OK(service_.SetAdvantages(AdvantagesRequest(adv), &set));
  EXPECT_EQ(set.num_batches(), 2);
  // Feedback would change T under the advantages: refused until EndInterval.
  Step(false);
  v1::ActRequest fb;
  ToProto(Reward(), fb.mutable_feedback()->mutable_raw_reward());
  v1::ActResponse a;
  expect(service_.Act(fb, &a), pre, "feedback: the interval's advantages are set");
  // A bad epoch sequence.
  v1::ComputeUpdateRequest cu;
  cu.set_epoch(1);
  expect(service_.ComputeUpdate(cu, &u), code, "epoch: 1; expected 0");
  // Epoch -1 before any epoch is not "the current epoch" (it crashed the learner: no batches yet).
  cu.set_epoch(-1);
  expect(service_.ComputeUpdate(cu, &u), code, "epoch: -1; expected 0");
  cu.set_epoch(0);
  cu.set_batch(1);
  expect(service_.ComputeUpdate(cu, &u), code, "batch: 1; epoch 0 starts at batch 0");
  cu.set_batch(0);
  ASSERT_OK(service_.ComputeUpdate(cu, &u));
  cu.set_batch(2);
  expect(service_.ComputeUpdate(cu, &u), code, "batch: 2 outside [0, 2)");
  cu.set_epoch(2);
  cu.set_batch(0);
  expect(service_.ComputeUpdate(cu, &u), code, "epoch: 2; expected 1");
  cu.set_epoch(1);
  ASSERT_OK(service_.ComputeUpdate(cu, &u));
  // Streams untouched by the refusals: both rounds equal the reference.
  const std::vector<std::vector<int>> epoch0 = rl::MinibatchIndices(6, 4, minibatch_rng_);
  ASSERT_TRUE(ref_->ComputeUpdate(adv, epoch0[0], Options(), stage1_rng_).ok());
  const std::vector<std::vector<int>> epoch1 = rl::MinibatchIndices(6, 4, minibatch_rng_);
  ExpectBitEqual(u.gradient(), ref_->ComputeUpdate(adv, epoch1[0], Options(), stage1_rng_)->upload.g,
                 "epoch 1 gradient");

  v1::SetActorRequest actor;
  ToProto(actor_, actor.mutable_actor_params());
  actor.mutable_actor_params()->RemoveLast();
  expect(service_.SetActor(actor, &actor_resp_), code, "actor_params");
  ToProto(actor_, actor.mutable_actor_params());
  actor.set_actor_params(0, std::nan(""));
  expect(service_.SetActor(actor, &actor_resp_), code, "actor_params[0]");

  // After EndInterval the pending action's feedback starts the next interval.
  ASSERT_OK(service_.EndInterval({}, &end_resp_));
  ASSERT_OK(service_.Act(fb, &a));
  EXPECT_EQ(a.num_steps(), 1);
}

TEST_F(LearnerFixture, ConfigureRefusesBadRequestsAndKeepsTheAgent) {
  Step(false);
  ASSERT_FALSE(HasFatalFailure());
  v1::ConfigureLearnerResponse resp;
  auto expect = [&](const v1::ConfigureLearnerRequest& r, absl::StatusCode c,
                    const std::string& message) {
    const absl::Status s = service_.Configure(r, &resp);
    EXPECT_EQ(s.code(), c) << s;
    EXPECT_THAT(std::string(s.message()), StartsWith(message));
  };
  const auto code = absl::StatusCode::kInvalidArgument;
  v1::ConfigureLearnerRequest r = ConfigureRequest();
  r.mutable_config()->set_yaml(absl::StrReplaceAll(yaml_, {{"minibatch: 4", "minibatch: 0"}}));
  expect(r, code, "config: training.minibatch");
  r.mutable_config()->set_yaml(absl::StrCat(yaml_, "extra: 1\n"));
  expect(r, code, "config: extra");
  r = ConfigureRequest();
  r.set_uav_id(2);
  expect(r, code, "uav_id: 2 outside [0, 2)");
  r.set_uav_id(-1);
  expect(r, code, "uav_id");
  r = ConfigureRequest();
  r.mutable_actor_params()->RemoveLast();
  expect(r, code, "actor_params");
  r = ConfigureRequest();
  r.set_actor_params(5, std::nan(""));
  expect(r, code, "actor_params[5]");
  for (const char* baseline : {"fed_maddpg", "static_kmeans"}) {
    r = ConfigureRequest();
    r.mutable_config()->set_yaml(LearnerYaml(baseline));
    expect(r, absl::StatusCode::kFailedPrecondition,
           absl::StrCat("method ", baseline,
                        " is a central-planner baseline hosted by the federation service; it has "
                        "no learner"));
  }
  // The agent is the one configured before, its action still pending.
  v1::LearnerStatus status;
  ASSERT_OK(service_.GetStatus({}, &status));
  EXPECT_EQ(status.uav_id(), kId);
  EXPECT_EQ(status.actions(), 1);
  Step(true);
  ASSERT_FALSE(HasFatalFailure());
  // A good Configure replaces the agent: fresh streams, nothing pending, zero counters.
  ASSERT_OK(service_.Configure(ConfigureRequest(), &resp));
  ASSERT_OK(service_.GetStatus({}, &status));
  EXPECT_EQ(status.actions(), 0);
  EXPECT_EQ(status.num_steps(), 0);
  v1::ActRequest act;
  ToProto(Obs(), act.mutable_observation());
  v1::ActResponse a;
  ASSERT_OK(service_.Act(act, &a));
  Rng fresh = Rng::Stream(config_.run.seed, "agent").Child(kId);
  EXPECT_EQ(a.action(), ref_->Act(Obs(), false, fresh)->action);
}

// RunSteps: refused without an env to step and for bad requests, changing nothing; with two
// learners on one in-process env, each rollout takes the steps of the env's barrier together.
TEST_F(LearnerFixture, RunStepsNeedsAnEnvAndRefusesBadRequests) {
  v1::RunStepsRequest r;
  ToProto(Obs(), r.mutable_observation());
  r.set_max_steps(3);
  v1::RunStepsResponse out;
  absl::Status s = service_.RunSteps(r, &out);
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition) << s;
  EXPECT_THAT(std::string(s.message()), HasSubstr("env"));

  EnvService env(nullptr, absl::Seconds(10));
  v1::ConfigureEnvRequest ce;
  ce.mutable_config()->set_yaml(yaml_);
  v1::ConfigureEnvResponse dims;
  ASSERT_OK(env.Configure(ce, &dims));
  v1::ResetRequest rr;
  v1::ResetResponse reset;
  ASSERT_OK(env.Reset(rr, &reset));
  auto connect = [&env](const std::string& address) -> absl::StatusOr<std::unique_ptr<EnvApi>> {
    EXPECT_EQ(address, "env-host:1");
    struct Forward final : EnvApi {
      EnvApi* e;
      explicit Forward(EnvApi* env) : e(env) {}
      absl::Status Configure(const v1::ConfigureEnvRequest& q, v1::ConfigureEnvResponse* o) override { return e->Configure(q, o); }
      absl::Status Reset(const v1::ResetRequest& q, v1::ResetResponse* o) override { return e->Reset(q, o); }
      absl::Status Step(const v1::StepRequest& q, v1::StepResponse* o) override { return e->Step(q, o); }
      absl::Status SetAbsent(const v1::SetAbsentRequest& q, v1::SetAbsentResponse* o) override { return e->SetAbsent(q, o); }
      absl::Status GetState(const v1::GetStateRequest& q, v1::GetStateResponse* o) override { return e->GetState(q, o); }
      absl::Status GetSteps(const v1::GetStepsRequest& q, v1::GetStepsResponse* o) override { return e->GetSteps(q, o); }
      absl::Status EvaluateDeployment(const v1::EvaluateDeploymentRequest& q, v1::EvaluateDeploymentResponse* o) override { return e->EvaluateDeployment(q, o); }
    };
    return std::make_unique<Forward>(&env);
  };
  // Issue 24: with the gRPC connector (the binary's), an env_address that is no address is
  // refused at Configure, naming the field.
  for (const char* bogus : {"env-host", "env-host:0", "env-host:70000", ":50051", "unix:",
                            "env host:1", "http://env:1"}) {
    LearnerService refusing(nullptr);
    v1::ConfigureLearnerRequest c = ConfigureRequest();
    c.set_env_address(bogus);
    v1::ConfigureLearnerResponse cr;
    const absl::Status s = refusing.Configure(c, &cr);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << bogus;
    EXPECT_THAT(std::string(s.message()), StartsWith("env_address: expected ")) << bogus;
  }
  {
    LearnerService accepting(nullptr);  // a well-formed address: accepted (connected lazily)
    v1::ConfigureLearnerRequest c = ConfigureRequest();
    c.set_env_address("127.0.0.1:1");
    v1::ConfigureLearnerResponse cr;
    ASSERT_OK(accepting.Configure(c, &cr));
  }
  const int n = config_.run.env.num_uavs;
  std::vector<std::unique_ptr<LearnerService>> learners;
  for (int i = 0; i < n; ++i) {
    learners.push_back(std::make_unique<LearnerService>(nullptr, connect));
    v1::ConfigureLearnerRequest c = ConfigureRequest();
    c.set_uav_id(i);
    c.set_env_address("env-host:1");
    v1::ConfigureLearnerResponse cr;
    ASSERT_OK(learners[i]->Configure(c, &cr));
  }
  v1::RunStepsRequest bad;
  bad.set_max_steps(0);
  ToProto(nn::Vector(nn::Vector::Zero(dims.obs_dim())), bad.mutable_observation());
  EXPECT_THAT(std::string(learners[0]->RunSteps(bad, &out).message()), StartsWith("max_steps"));
  bad.set_max_steps(2);
  bad.clear_observation();
  bad.add_observation(1.0);
  EXPECT_THAT(std::string(learners[0]->RunSteps(bad, &out).message()), StartsWith("observation"));

  // Every learner's rollout of 4 steps, concurrently: the env takes 4 steps, each learner stores 4.
  absl::StatusOr<nn::Matrix> obs = FromProto(reset.observations(), "observations");
  ASSERT_TRUE(obs.ok());
  std::vector<std::thread> threads;
  std::vector<absl::Status> status(n);
  std::vector<v1::RunStepsResponse> done(n);
  for (int i = 0; i < n; ++i) {
    threads.emplace_back([&, i] {
      v1::RunStepsRequest q;
      q.set_t(0);
      ToProto(nn::Vector(obs->col(i)), q.mutable_observation());
      q.set_max_steps(4);
      status[i] = learners[i]->RunSteps(q, &done[i]);
    });
  }
  for (std::thread& t : threads) t.join();
  for (int i = 0; i < n; ++i) {
    ASSERT_OK(status[i]);
    EXPECT_EQ(done[i].steps(), 4);
    EXPECT_FALSE(done[i].done());
    v1::GetRewardStatsResponse stats;
    ASSERT_OK(learners[i]->GetRewardStats({}, &stats));
    EXPECT_EQ(stats.num_steps(), 4);
  }
  v1::GetStepsResponse steps;
  ASSERT_OK(env.GetSteps({}, &steps));
  EXPECT_EQ(steps.steps_size(), 4);
}

TEST(LearnerServiceTest, EveryCallBeforeConfigureIsAPrecondition) {
  LearnerService service(nullptr);
  const auto pre = absl::StatusCode::kFailedPrecondition;
  v1::ActResponse a;
  EXPECT_EQ(service.Act({}, &a).code(), pre);
  v1::GetRewardStatsResponse b;
  EXPECT_EQ(service.GetRewardStats({}, &b).code(), pre);
  v1::NormaliseRewardsResponse c;
  EXPECT_EQ(service.NormaliseRewards({}, &c).code(), pre);
  v1::SetAdvantagesResponse d;
  EXPECT_EQ(service.SetAdvantages({}, &d).code(), pre);
  v1::ComputeUpdateResponse e;
  EXPECT_EQ(service.ComputeUpdate({}, &e).code(), pre);
  v1::SetActorResponse f;
  EXPECT_EQ(service.SetActor({}, &f).code(), pre);
  v1::GetFisherResponse g;
  EXPECT_EQ(service.GetFisher({}, &g).code(), pre);
  v1::EndIntervalResponse h;
  EXPECT_EQ(service.EndInterval({}, &h).code(), pre);
  v1::LearnerStatus status;
  ASSERT_OK(service.GetStatus({}, &status));
  EXPECT_FALSE(status.configured());
}

TEST_F(LearnerFixture, TheActStreamServesOverLoopbackUntilABadRequest) {
  Metrics metrics;
  LearnerService service(&metrics);
  LearnerGrpcService grpc_service(&service, &metrics);
  absl::StatusOr<std::unique_ptr<RunningServer>> server =
      StartServer({.name = "test", .listen = "127.0.0.1:0"}, {&grpc_service}, &metrics);
  ASSERT_TRUE(server.ok()) << server.status();
  auto stub = v1::LearnerService::NewStub(
      grpc::CreateChannel((*server)->address(), grpc::InsecureChannelCredentials()));
  {
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::seconds(10));
    v1::ConfigureLearnerResponse resp;
    ASSERT_TRUE(stub->Configure(&context, ConfigureRequest(), &resp).ok());
    EXPECT_EQ(resp.num_params(), actor_.size());
  }
  {
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::seconds(10));
    auto stream = stub->Act(&context);
    v1::ActRequest r;
    ToProto(Obs(), r.mutable_observation());
    v1::ActResponse a;
    ASSERT_TRUE(stream->Write(r));
    ASSERT_TRUE(stream->Read(&a));
    EXPECT_TRUE(a.acted());
    EXPECT_EQ(a.action(), ref_->Act(Obs(), false, act_rng_)->action);
    ASSERT_TRUE(env_->Step({0, a.action()}).ok());
    r.Clear();
    ToProto(Reward(), r.mutable_feedback()->mutable_raw_reward());
    ASSERT_TRUE(stream->Write(r));
    ASSERT_TRUE(stream->Read(&a));
    EXPECT_FALSE(a.acted());
    EXPECT_EQ(a.num_steps(), 1);
    stream->Write(r);  // feedback again: nothing is pending
    EXPECT_FALSE(stream->Read(&a));
    const grpc::Status s = stream->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_THAT(s.error_message(), StartsWith("feedback: no action is pending"));
  }
  {  // still serving
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::seconds(10));
    v1::LearnerStatus status;
    ASSERT_TRUE(stub->GetStatus(&context, {}, &status).ok());
    EXPECT_EQ(status.num_steps(), 1);
    EXPECT_EQ(status.actions(), 1);
  }
  {  // a unary refusal
    grpc::ClientContext context;
    SetDeadline(&context, std::chrono::seconds(10));
    v1::SetActorRequest r;
    r.add_actor_params(1.0);
    v1::SetActorResponse resp;
    const grpc::Status s = stub->SetActor(&context, r, &resp);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_THAT(s.error_message(), StartsWith("actor_params"));
  }
  EXPECT_THAT(metrics.Serialize(), HasSubstr("service=\"scfl.v1.LearnerService\""));
  (*server)->Shutdown();
}

}  // namespace
}  // namespace scfl::services
