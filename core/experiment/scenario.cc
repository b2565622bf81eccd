#include "core/experiment/scenario.h"

#include <cmath>

#include <set>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_replace.h"

namespace scfl::experiment {
namespace {

using nlohmann::json;

absl::Status Bad(const std::string& msg) { return absl::InvalidArgumentError(msg); }

// The same status with control characters escaped (\n, \xHH): a refusal is one line even when it
// quotes a string of the scenario that holds a newline (found by tests/fuzz/scenario_json_fuzz.cc).
absl::Status OneLine(const absl::Status& s) {
  std::string out;
  for (const char c : s.message()) {
    const auto u = static_cast<unsigned char>(c);
    if (c == '\n') {
      out += "\\n";
    } else if (u < 0x20 || u == 0x7f) {
      out += absl::StrCat("\\x", absl::Hex(u, absl::kZeroPad2));
    } else {
      out += c;
    }
  }
  return absl::Status(s.code(), out);
}

absl::StatusOr<std::vector<double>> NumberList(const json& v, const std::string& key, size_t arity) {
  if (!v.is_array()) return Bad(absl::StrCat(key, ": must be an array"));
  if (arity != 0 && v.size() != arity)
    return Bad(absl::StrCat(key, ": must have ", arity, " numbers, has ", v.size()));
  std::vector<double> out;
  out.reserve(v.size());
  for (size_t i = 0; i < v.size(); ++i) {
    if (!v[i].is_number()) return Bad(absl::StrCat(key, "[", i, "]: must be a number"));
    out.push_back(v[i].get<double>());
  }
  return out;
}

}  // namespace

absl::StatusOr<env::Deployment> ParseScenario(const std::string& text) {
  if (text.size() > kMaxScenarioBytes) {
    return Bad(absl::StrCat("scenario: ", text.size(), " bytes, more than the ", kMaxScenarioBytes,
                            " a scenario within the bounds needs (refused before parsing)"));
  }
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for a number like 1e999
    return Bad(absl::StrCat("malformed JSON: ", absl::StrReplaceAll(e.what(), {{"\n", " "}})));
  }
  if (!doc.is_object()) return Bad("malformed scenario: the top level must be a JSON object");
  static const std::set<std::string> kKeys = {"environment", "uavs", "users", "shadowing_db", "uav_speeds_mps"};
  for (const auto& [key, value] : doc.items()) {
    if (!kKeys.count(key))
      return Bad(absl::StrCat("unknown key \"", key,
                              "\" (expected environment, uavs, users, shadowing_db, uav_speeds_mps)"));
  }
  env::Deployment d;
  if (!doc.contains("environment")) return Bad("environment: required");
  if (!doc["environment"].is_string()) return Bad("environment: must be a string");
  d.environment = doc["environment"].get<std::string>();
  if (!doc.contains("uavs")) return Bad("uavs: required");
  const json& uavs = doc["uavs"];
  if (!uavs.is_array()) return Bad("uavs: must be an array of [x, y, h]");
  if (uavs.size() > static_cast<size_t>(kMaxScenarioUavs)) {
    return Bad(absl::StrCat("uavs: ", uavs.size(), " UAVs, more than the ", kMaxScenarioUavs,
                            " a deployment may have (env.num_uavs's range)"));
  }
  for (size_t i = 0; i < uavs.size(); ++i) {
    auto q = NumberList(uavs[i], absl::StrCat("uavs[", i, "]"), 3);
    if (!q.ok()) return q.status();
    d.uavs.emplace_back((*q)[0], (*q)[1], (*q)[2]);
  }
  if (!doc.contains("users")) return Bad("users: required");
  const json& users = doc["users"];
  if (!users.is_array()) return Bad("users: must be an array of [x, y]");
  if (users.size() > static_cast<size_t>(kMaxScenarioUsers)) {
    return Bad(absl::StrCat("users: ", users.size(), " users, more than the ", kMaxScenarioUsers,
                            " a deployment may have"));
  }
  for (size_t u = 0; u < users.size(); ++u) {
    auto p = NumberList(users[u], absl::StrCat("users[", u, "]"), 2);
    if (!p.ok()) return p.status();
    d.users.emplace_back((*p)[0], (*p)[1]);
  }
  for (const char* key : {"shadowing_db", "uav_speeds_mps"}) {
    if (!doc.contains(key) || doc[key].is_null()) continue;
    auto list = NumberList(doc[key], key, 0);
    if (!list.ok()) return list.status();
    // Finite but huge values would overflow the model (P_fly grows with V^4): refused.
    const double bound = std::string(key) == "shadowing_db" ? kMaxScenarioShadowingDb : kMaxScenarioSpeedMps;
    for (size_t i = 0; i < list->size(); ++i) {
      if (!(std::abs((*list)[i]) <= bound)) {
        return Bad(absl::StrCat(key, "[", i, "]: ", (*list)[i], " is outside [-", bound, ", ", bound, "]"));
      }
    }
    (std::string(key) == "shadowing_db" ? d.shadowing_db : d.uav_speeds_mps) = std::move(*list);
    // An explicitly given list must match even when it is empty.
    if (std::string(key) == "shadowing_db" && d.shadowing_db.size() != d.users.size())
      return Bad(absl::StrCat("shadowing_db: has ", d.shadowing_db.size(), " values for ", d.users.size(), " users"));
    if (std::string(key) == "uav_speeds_mps" && d.uav_speeds_mps.size() != d.uavs.size())
      return Bad(absl::StrCat("uav_speeds_mps: has ", d.uav_speeds_mps.size(), " values for ", d.uavs.size(), " UAVs"));
  }
  return d;
}

std::string ResultToJson(const env::DeploymentResult& r) {
  nlohmann::ordered_json out;
  out["users"] = nlohmann::ordered_json::array();
  for (const auto& u : r.users) {
    nlohmann::ordered_json j;
    j["serving"] = u.serving;
    j["sinr_db"] = u.sinr_db;
    j["rate_mbps"] = u.rate_mbps;
    out["users"].push_back(j);
  }
  out["loads"] = r.loads;
  out["propulsion_w"] = r.propulsion_w;
  nlohmann::ordered_json m;
  m["throughput_mbps"] = r.metrics.throughput_mbps;
  m["jfi_rate"] = r.metrics.jfi_rate;
  m["coverage"] = r.metrics.coverage;
  m["min_qos_mbps"] = r.metrics.min_qos_mbps;
  m["jfi_load"] = r.metrics.jfi_load;
  out["metrics"] = m;
  return out.dump();
}

absl::StatusOr<std::string> EvaluateScenarioJson(const std::string& json_text) {
  absl::StatusOr<env::Deployment> scenario = ParseScenario(json_text);
  if (!scenario.ok()) return OneLine(scenario.status());
  absl::StatusOr<env::DeploymentResult> result =
      env::EvaluateDeployment(*scenario, env::SwarmConfig{});
  if (!result.ok()) return OneLine(result.status());
  return ResultToJson(*result);
}

}  // namespace scfl::experiment
