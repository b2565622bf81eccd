// LearnerService's request validation (services/learner/learner_service.h) on fuzzed requests:
// UAV 0 of configs/smoke.yaml (scfl), stepping an in-process EnvService (RunSteps). Selector byte:
// the RPC. Properties: no crash, only documented codes, a refused call leaves the learner's status
// (transitions, actions, updates) unchanged. Every 256 inputs the learner is configured afresh.
#include <fstream>
#include <sstream>

#include "core/experiment/config.h"
#include "services/common/convert.h"
#include "services/env/env_service.h"
#include "services/learner/learner_service.h"
#include "tests/fuzz/fuzz_util.h"

namespace pb = ::scfl::v1;
using scfl::fuzz::Require;
using scfl::fuzz::RequireDocumentedCode;
using scfl::services::LearnerService;

namespace {

std::string SmokeYaml() {
  std::ifstream in(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The env the learner steps, shared (not owned) through the EnvApi the connector returns.
class SharedEnv final : public scfl::services::EnvApi {
 public:
  explicit SharedEnv(scfl::services::EnvApi* env) : env_(env) {}
  absl::Status Configure(const pb::ConfigureEnvRequest& r, pb::ConfigureEnvResponse* o) override { return env_->Configure(r, o); }
  absl::Status Reset(const pb::ResetRequest& r, pb::ResetResponse* o) override { return env_->Reset(r, o); }
  absl::Status Step(const pb::StepRequest& r, pb::StepResponse* o) override { return env_->Step(r, o); }
  absl::Status SetAbsent(const pb::SetAbsentRequest& r, pb::SetAbsentResponse* o) override { return env_->SetAbsent(r, o); }
  absl::Status GetState(const pb::GetStateRequest& r, pb::GetStateResponse* o) override { return env_->GetState(r, o); }
  absl::Status GetSteps(const pb::GetStepsRequest& r, pb::GetStepsResponse* o) override { return env_->GetSteps(r, o); }
  absl::Status EvaluateDeployment(const pb::EvaluateDeploymentRequest& r, pb::EvaluateDeploymentResponse* o) override { return env_->EvaluateDeployment(r, o); }

 private:
  scfl::services::EnvApi* env_;
};

scfl::services::EnvService& Env() {
  static scfl::services::EnvService* env = [] {
    auto* e = new scfl::services::EnvService(nullptr, absl::Microseconds(1));
    pb::ConfigureEnvRequest c;
    c.mutable_config()->set_yaml(SmokeYaml());
    pb::ConfigureEnvResponse r;
    Require(e->Configure(c, &r).ok(), "env config");
    return e;
  }();
  return *env;
}

const pb::ConfigureLearnerRequest& ConfigureRequest() {
  static const pb::ConfigureLearnerRequest* req = [] {
    auto* r = new pb::ConfigureLearnerRequest();
    const std::string yaml = SmokeYaml();
    absl::StatusOr<scfl::experiment::RunConfig> config = scfl::experiment::ParseRunConfig(yaml);
    Require(config.ok(), "smoke parses");
    absl::StatusOr<scfl::nn::Vector> actor = scfl::services::InitialGlobalActor(*config);
    Require(actor.ok(), "initial actor");
    r->mutable_config()->set_yaml(yaml);
    r->set_uav_id(0);
    r->set_env_address("in-process");
    scfl::services::ToProto(*actor, r->mutable_actor_params());
    return r;
  }();
  return *req;
}

LearnerService& Learner() {
  static LearnerService* l = new LearnerService(
      nullptr, [](const std::string&) -> absl::StatusOr<std::unique_ptr<scfl::services::EnvApi>> {
        return std::make_unique<SharedEnv>(&Env());
      });
  return *l;
}

void Reconfigure() {
  pb::ConfigureLearnerResponse r;
  Require(Learner().Configure(ConfigureRequest(), &r).ok(), "learner config");
  pb::ResetResponse rr;
  Require(Env().Reset({}, &rr).ok(), "env reset");
}

std::string Status() {
  pb::LearnerStatus s;
  Learner().GetStatus({}, &s).IgnoreError();
  return s.SerializeAsString();
}

template <typename Request, typename Response, typename Rpc>
void Run(const std::string& body, const char* name, Rpc rpc) {
  Request req;
  if (!req.ParseFromString(body)) return;
  const std::string before = Status();
  Response resp;
  const absl::Status s = (Learner().*rpc)(req, &resp);
  RequireDocumentedCode(s, name);
  // RunSteps refused by the env (its "env: " errors) after this learner acted keeps that action
  // pending: a known gap (docs/reliability.md, "Fuzzing"), not checked here.
  const bool env_refusal = std::string(s.message()).rfind("env: ", 0) == 0;
  if (!s.ok() && !env_refusal) Require(Status() == before, name);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static int count = 0;
  if (count++ % 256 == 0) Reconfigure();
  const scfl::fuzz::Input in = scfl::fuzz::Split(data, size);
  switch (in.selector % 12) {
    case 0: Run<pb::ActRequest, pb::ActResponse>(in.body, "Act", &LearnerService::Act); break;
    case 1: Run<pb::RunStepsRequest, pb::RunStepsResponse>(in.body, "RunSteps", &LearnerService::RunSteps); break;
    case 2: Run<pb::GetRewardStatsRequest, pb::GetRewardStatsResponse>(in.body, "GetRewardStats", &LearnerService::GetRewardStats); break;
    case 3: Run<pb::NormaliseRewardsRequest, pb::NormaliseRewardsResponse>(in.body, "NormaliseRewards", &LearnerService::NormaliseRewards); break;
    case 4: Run<pb::SetAdvantagesRequest, pb::SetAdvantagesResponse>(in.body, "SetAdvantages", &LearnerService::SetAdvantages); break;
    case 5: Run<pb::ComputeUpdateRequest, pb::ComputeUpdateResponse>(in.body, "ComputeUpdate", &LearnerService::ComputeUpdate); break;
    case 6: Run<pb::SetActorRequest, pb::SetActorResponse>(in.body, "SetActor", &LearnerService::SetActor); break;
    case 7: Run<pb::GetFisherRequest, pb::GetFisherResponse>(in.body, "GetFisher", &LearnerService::GetFisher); break;
    case 8: Run<pb::EndIntervalRequest, pb::EndIntervalResponse>(in.body, "EndInterval", &LearnerService::EndInterval); break;
    case 9: Run<pb::SaveLearnerStateRequest, pb::LearnerState>(in.body, "SaveState", &LearnerService::SaveState); break;
    case 10: Run<pb::LearnerState, pb::RestoreLearnerStateResponse>(in.body, "RestoreState", &LearnerService::RestoreState); break;
    default: Run<pb::GetLearnerStatusRequest, pb::LearnerStatus>(in.body, "GetStatus", &LearnerService::GetStatus);
  }
  return 0;
}

std::vector<std::string> FuzzSeeds() {
  std::vector<std::string> seeds;
  Reconfigure();
  pb::ActRequest act;
  pb::ResetResponse reset;
  Env().Reset({}, &reset).IgnoreError();
  for (int i = 0; i < reset.observations().rows(); ++i) act.add_observation(reset.observations().data(i));
  seeds.push_back(scfl::fuzz::Join(0, act.SerializeAsString()));
  act.mutable_feedback()->add_raw_reward(0.5);
  for (int k = 1; k < 5; ++k) act.mutable_feedback()->add_raw_reward(0.1 * k);
  seeds.push_back(scfl::fuzz::Join(0, act.SerializeAsString()));
  pb::RunStepsRequest run;
  run.set_t(0);
  run.set_max_steps(1);
  for (int i = 0; i < reset.observations().rows(); ++i) run.add_observation(reset.observations().data(i));
  seeds.push_back(scfl::fuzz::Join(1, run.SerializeAsString()));
  seeds.push_back(scfl::fuzz::Join(2, ""));
  pb::NormaliseRewardsRequest norm;
  norm.mutable_global()->set_count(10);
  for (int k = 0; k < 5; ++k) {
    norm.mutable_global()->add_mean(0.1);
    norm.mutable_global()->add_m2(2);
  }
  seeds.push_back(scfl::fuzz::Join(3, norm.SerializeAsString()));
  pb::SetAdvantagesRequest adv;
  adv.mutable_advantages()->set_rows(1);
  adv.mutable_advantages()->set_cols(5);
  for (int k = 0; k < 5; ++k) adv.mutable_advantages()->add_data(0.2 * k - 0.4);
  adv.set_clip_epsilon(0.2);
  adv.set_entropy_coef(0.01);
  adv.set_minibatch(64);
  seeds.push_back(scfl::fuzz::Join(4, adv.SerializeAsString()));
  pb::ComputeUpdateRequest upd;
  seeds.push_back(scfl::fuzz::Join(5, upd.SerializeAsString()));
  pb::SetActorRequest set;
  *set.mutable_actor_params() = ConfigureRequest().actor_params();
  seeds.push_back(scfl::fuzz::Join(6, set.SerializeAsString()));
  seeds.push_back(scfl::fuzz::Join(7, ""));
  seeds.push_back(scfl::fuzz::Join(8, ""));
  seeds.push_back(scfl::fuzz::Join(11, ""));
  seeds.push_back(scfl::fuzz::Join(9, ""));
  Reconfigure();
  pb::LearnerState state;
  Learner().SaveState({}, &state).IgnoreError();
  seeds.push_back(scfl::fuzz::Join(10, state.SerializeAsString()));
  return seeds;
}
