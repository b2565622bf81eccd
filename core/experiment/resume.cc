#include "core/experiment/resume.h"

#include <filesystem>
#include <fstream>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "core/baselines/planners.h"
#include "core/nn/serialize.h"

namespace scfl::experiment {
namespace {

constexpr std::string_view kTag = "scfl.experiment.ResumeState.v1";

absl::Status Bad(const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat("resume state: ", what));
}

}  // namespace

std::string SerializeResumeState(const ResumeState& s) {
  std::string out;
  nn::AppendString(&out, kTag);
  nn::AppendInt(&out, s.next_episode);
  nn::AppendInt(&out, s.steps_done);
  nn::AppendInt(&out, s.logs.episodes);
  nn::AppendInt(&out, s.logs.rounds);
  nn::AppendInt(&out, s.logs.evaluations);
  nn::AppendString(&out, s.config_yaml);
  nn::AppendString(&out, s.components);
  return out;
}

absl::StatusOr<ResumeState> ParseResumeState(std::string_view bytes) {
  std::string_view in = bytes;
  absl::StatusOr<std::string> tag = nn::ReadString(&in);
  if (!tag.ok() || *tag != kTag) return Bad(absl::StrCat("not a ", std::string(kTag), " record"));
  int64_t v[5];
  for (int64_t& x : v) {
    absl::StatusOr<int64_t> i = nn::ReadInt(&in);
    if (!i.ok()) return Bad(std::string(i.status().message()));
    if (*i < 0) return Bad(absl::StrCat("a negative count (", *i, ")"));
    x = *i;
  }
  if (v[0] > (int64_t{1} << 30)) return Bad(absl::StrCat("next episode ", v[0], " is out of range"));
  ResumeState s;
  s.next_episode = static_cast<int>(v[0]);
  s.steps_done = v[1];
  s.logs = LogLengths{v[2], v[3], v[4]};
  absl::StatusOr<std::string> yaml = nn::ReadString(&in);
  if (!yaml.ok()) return Bad(std::string(yaml.status().message()));
  absl::StatusOr<std::string> components = nn::ReadString(&in);
  if (!components.ok()) return Bad(std::string(components.status().message()));
  if (!in.empty()) return Bad(absl::StrCat(in.size(), " trailing bytes"));
  s.config_yaml = *std::move(yaml);
  s.components = *std::move(components);
  return s;
}

namespace {
constexpr std::string_view kRunStateTag = "scfl.experiment.EmbeddedRun.state.v1";
}  // namespace

std::string SerializeComponents(const ComponentStates& c) {
  std::string out;
  nn::AppendString(&out, kRunStateTag);
  if (c.planner) {
    nn::AppendInt(&out, 0);
    nn::AppendString(&out, c.planner_state);
    return out;
  }
  nn::AppendInt(&out, static_cast<int64_t>(c.agents.size()));
  nn::AppendString(&out, c.server);
  for (const std::string& a : c.agents) nn::AppendString(&out, a);
  return out;
}

absl::StatusOr<ComponentStates> ParseComponents(std::string_view data, int num_agents) {
  auto bad = [](const std::string& what) {
    return absl::InvalidArgumentError(absl::StrCat("run state: ", what));
  };
  std::string_view in = data;
  absl::StatusOr<std::string> tag = nn::ReadString(&in);
  if (!tag.ok()) return bad(std::string(tag.status().message()));
  if (*tag != kRunStateTag) {
    return bad(absl::StrCat("a \"", *tag, "\" record, expected \"", std::string(kRunStateTag),
                            "\""));
  }
  absl::StatusOr<int64_t> agents = nn::ReadInt(&in);
  if (!agents.ok()) return bad(std::string(agents.status().message()));
  if (*agents != num_agents) {
    return bad(absl::StrCat(*agents, " agents, this run has ", num_agents));
  }
  ComponentStates c;
  if (num_agents == 0) {
    c.planner = true;
    absl::StatusOr<std::string> p = nn::ReadString(&in);
    if (!p.ok()) return bad(std::string(p.status().message()));
    c.planner_state = *std::move(p);
  } else {
    absl::StatusOr<std::string> server = nn::ReadString(&in);
    if (!server.ok()) return bad(std::string(server.status().message()));
    c.server = *std::move(server);
    for (int64_t i = 0; i < *agents; ++i) {
      absl::StatusOr<std::string> a = nn::ReadString(&in);
      if (!a.ok()) return bad(std::string(a.status().message()));
      c.agents.push_back(*std::move(a));
    }
  }
  if (!in.empty()) return bad("trailing bytes");
  return c;
}

std::string ReplayLogFile(int64_t generation) { return absl::StrCat("replay.", generation, ".log"); }

absl::StatusOr<ResumeState> ParseResumeState(std::string_view bytes, const std::string& dir) {
  absl::StatusOr<ResumeState> s = ParseResumeState(bytes);
  if (!s.ok()) return s;
  // A planner's state (a G-MAPPO one has agents: RestoreState checks it).
  absl::StatusOr<ComponentStates> c = ParseComponents(s->components, 0);
  if (!c.ok() || !baselines::IsFedMaddpgLoggedState(c->planner_state)) return s;
  absl::StatusOr<baselines::FedMaddpgReplayLogInfo> info =
      baselines::ParseFedMaddpgReplayLogInfo(c->planner_state);
  if (!info.ok()) return Bad(std::string(info.status().message()));
  const std::string path = dir + "/" + ReplayLogFile(info->generation);
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) return absl::InvalidArgumentError(absl::StrCat(path, ": cannot resume (", ec.message(), ")"));
  if (static_cast<int64_t>(size) < info->bytes()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": has ", size, " bytes, fewer than the ",
                                                   info->bytes(), " the resume state recorded"));
  }
  std::string log(static_cast<size_t>(info->bytes()), '\0');
  {
    std::ifstream in(path, std::ios::binary);
    if (!in.read(log.data(), static_cast<std::streamsize>(log.size()))) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": cannot read its first ", log.size(),
                                                     " bytes"));
    }
  }
  absl::StatusOr<std::string> full = baselines::ExpandFedMaddpgLoggedState(c->planner_state, log);
  if (!full.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", full.status().message()));
  log = std::string();
  c->planner_state = *std::move(full);
  s->components = SerializeComponents(*c);
  s->logs.replay = info->bytes();
  s->logs.replay_generation = info->generation;
  s->replay_log = ReplayLogPosition{info->generation, info->records, info->end};
  return s;
}

bool HoldsRun(const std::string& dir, std::string* what) {
  for (const char* name : {"config.yaml", "run.json", "episodes.csv", "rounds.jsonl",
                           "evaluations.csv", "checkpoints"}) {
    std::error_code ec;
    if (std::filesystem::exists(std::filesystem::path(dir) / name, ec)) {
      if (what != nullptr) *what = name;
      return true;
    }
  }
  return false;
}

}  // namespace scfl::experiment
