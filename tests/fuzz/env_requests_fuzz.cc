// EnvService's request validation (services/env/env_service.h): every RPC but Configure (the YAML
// harness covers the config) with a fuzzed request against an env configured from
// configs/smoke.yaml (N = 4). Selector byte: the RPC. Properties: no crash, only documented codes,
// a refused Reset / Step leaves the env's state unchanged (GetState before == after). Every 512
// inputs the env is reset, so that episodes do not simply run out.
#include <fstream>
#include <sstream>

#include "services/common/convert.h"
#include "services/env/env_service.h"
#include "tests/fuzz/fuzz_util.h"

namespace pb = ::scfl::v1;
using scfl::fuzz::Require;
using scfl::fuzz::RequireDocumentedCode;

namespace {

std::string SmokeYaml() {
  std::ifstream in(std::string(SCFL_SOURCE_DIR) + "/configs/smoke.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

scfl::services::EnvService& Env() {
  static scfl::services::EnvService* env = [] {
    // A Step with some UAVs' actions waits for the others: 1 us, not the 30 s default.
    auto* e = new scfl::services::EnvService(nullptr, absl::Microseconds(1));
    pb::ConfigureEnvRequest c;
    c.mutable_config()->set_yaml(SmokeYaml());
    pb::ConfigureEnvResponse r;
    Require(e->Configure(c, &r).ok(), "smoke config");
    pb::ResetRequest reset;
    pb::ResetResponse rr;
    Require(e->Reset(reset, &rr).ok(), "first reset");
    return e;
  }();
  return *env;
}

std::string State() {
  pb::GetStateResponse s;
  if (!Env().GetState({}, &s).ok()) return "";
  return s.SerializeAsString();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static int count = 0;
  scfl::services::EnvService& env = Env();
  if (++count % 512 == 0) {
    pb::ResetResponse rr;
    env.Reset({}, &rr).IgnoreError();
    pb::SetAbsentResponse present;
    env.SetAbsent({}, &present).IgnoreError();  // every UAV present again
  }
  const scfl::fuzz::Input in = scfl::fuzz::Split(data, size);
  switch (in.selector % 6) {
    case 0: {
      pb::ResetRequest req;
      if (!req.ParseFromString(in.body)) return 0;
      const std::string before = State();
      pb::ResetResponse resp;
      const absl::Status s = env.Reset(req, &resp);
      RequireDocumentedCode(s, "Reset");
      if (!s.ok()) Require(State() == before, "a refused Reset changed the env");
      break;
    }
    case 1: {
      pb::StepRequest req;
      if (!req.ParseFromString(in.body)) return 0;
      const std::string before = State();
      pb::StepResponse resp;
      const absl::Status s = env.Step(req, &resp);
      RequireDocumentedCode(s, "Step");
      if (!s.ok()) Require(State() == before, "a refused Step changed the env");
      break;
    }
    case 2: {
      pb::GetStepsResponse resp;
      RequireDocumentedCode(env.GetSteps({}, &resp), "GetSteps");
      break;
    }
    case 3: {
      pb::EvaluateDeploymentRequest req;
      if (!req.ParseFromString(in.body)) return 0;
      pb::EvaluateDeploymentResponse resp;
      RequireDocumentedCode(env.EvaluateDeployment(req, &resp), "EvaluateDeployment");
      break;
    }
    case 4: {
      pb::SetAbsentRequest req;
      if (!req.ParseFromString(in.body)) return 0;
      const std::string before = State();
      pb::SetAbsentResponse resp;
      const absl::Status s = env.SetAbsent(req, &resp);
      RequireDocumentedCode(s, "SetAbsent");
      if (!s.ok()) Require(State() == before, "a refused SetAbsent changed the env");
      break;
    }
    default: {
      pb::GetStateResponse resp;
      RequireDocumentedCode(env.GetState({}, &resp), "GetState");
    }
  }
  return 0;
}

std::vector<std::string> FuzzSeeds() {
  std::vector<std::string> seeds;
  pb::SetAbsentRequest absent;
  absent.add_uav_ids(2);
  seeds.push_back(scfl::fuzz::Join(4, absent.SerializeAsString()));
  pb::ResetRequest reset;
  reset.set_episode(1);
  seeds.push_back(scfl::fuzz::Join(0, reset.SerializeAsString()));
  pb::StepRequest step;
  step.set_t(0);
  for (int i = 0; i < 4; ++i) {
    pb::UavAction* a = step.add_actions();
    a->set_uav_id(i);
    a->set_action(i + 1);
  }
  seeds.push_back(scfl::fuzz::Join(1, step.SerializeAsString()));
  step.mutable_actions()->DeleteSubrange(1, 3);
  seeds.push_back(scfl::fuzz::Join(1, step.SerializeAsString()));
  seeds.push_back(scfl::fuzz::Join(2, ""));
  pb::EvaluateDeploymentRequest eval;
  eval.set_scenario_json(
      R"({"environment": "urban", "uavs": [[600, 1000, 100]], "users": [[600, 1000], [1000, 1300]], "uav_speeds_mps": [10]})");
  seeds.push_back(scfl::fuzz::Join(3, eval.SerializeAsString()));
  seeds.push_back(scfl::fuzz::Join(4, ""));
  return seeds;
}
