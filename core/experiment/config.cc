#include "core/experiment/config.h"

#include <charconv>
#include <filesystem>
#include <cmath>
#include <fstream>
#include <functional>
#include <limits>
#include <set>
#include <sstream>
#include <system_error>
#include <type_traits>
#include <utility>

#include <yaml-cpp/yaml.h>

#include "absl/status/status.h"
#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "core/env/channel.h"
#include "core/env/task_chain.h"
#include "core/experiment/memory_budget.h"
#include "core/experiment/method.h"
#include "core/experiment/yaml_fields.h"

namespace scfl::experiment {
namespace {

using namespace yaml_fields;  // Reader, Writer, Range, EnumName, Bad, ... (the generic engine)

// The config's enum names.
constexpr EnumName<env::UserLayout> kLayouts[] = {{env::UserLayout::kUrban, "thomas"},
                                                  {env::UserLayout::kSuburban, "gmm"},
                                                  {env::UserLayout::kRural, "poisson"}};
constexpr EnumName<bool> kEvaluationModes[] = {{false, "greedy"}, {true, "sampled"}};
constexpr EnumName<env::RewardScheme> kRewardSchemes[] = {{env::RewardScheme::kLocal, "local"},
                                                          {env::RewardScheme::kTeam, "team"},
                                                          {env::RewardScheme::kDifference, "difference"}};
constexpr EnumName<env::LoadCredit> kLoadCredits[] = {{env::LoadCredit::kShared, "shared"},
                                                      {env::LoadCredit::kDifference, "difference"}};
constexpr EnumName<nn::Activation> kActivations[] = {{nn::Activation::kTanh, "tanh"},
                                                     {nn::Activation::kRelu, "relu"}};
constexpr EnumName<GdpoMemory> kGdpoMemories[] = {{GdpoMemory::kRunning, "running"},
                                                  {GdpoMemory::kPerTask, "per_task"},
                                                  {GdpoMemory::kEma, "ema"}};
constexpr EnumName<rl::ScheduleHorizon> kScheduleHorizons[] = {{rl::ScheduleHorizon::kRun, "run"},
                                                               {rl::ScheduleHorizon::kTask, "task"}};

// "a, b or c"

// The config is read and written by walking one description of its fields (the Visit* templates
// below) with either a Reader (YAML node -> structs, every value checked) or a Writer (structs ->
// YAML). A field added to a Visit* function is therefore read, checked and written in one place.

std::string KnownMethod(const std::string& s) {
  if (FindMethod(s).ok()) return "";
  return absl::StrCat("unknown method \"", s, "\" (expected ", absl::StrJoin(MethodNames(), ", "),
                      ")");
}

std::string KnownEnvironment(const std::string& s) {
  absl::StatusOr<env::LosEnvironment> e = env::LosEnvironmentByName(s);
  return e.ok() ? "" : std::string(e.status().message());
}

// ---------------------------------------------------------------------------------------------
// The field descriptions. S is the struct, const for the Writer.

template <class V, class S>
void VisitArea(V& v, S& a) {
  v.Double("x_min", a.x_min, kAny);
  v.Double("x_max", a.x_max, kAny);
  v.Double("y_min", a.y_min, kAny);
  v.Double("y_max", a.y_max, kAny);
}

template <class V, class S>
void VisitChannel(V& v, S& c) {
  v.Double("carrier_hz", c.carrier_hz, kPositive);
  v.Double("bandwidth_hz", c.bandwidth_hz, kPositive);
  v.Double("noise_dbm_per_hz", c.noise_dbm_per_hz, kAny);
  v.Double("noise_figure_db", c.noise_figure_db, kNonNegative);
  v.Double("uav_tx_dbm", c.uav_tx_dbm, kAny);
  v.Double("gbs_tx_dbm", c.gbs_tx_dbm, kAny);
  v.Double("uav_gain_dbi", c.uav_gain_dbi, kAny);
  v.Double("gbs_gain_dbi", c.gbs_gain_dbi, kAny);
  v.Double("gbs_kappa", c.gbs_kappa, kPositive);
  v.Double("gbs_d_ref_m", c.gbs_d_ref_m, kPositive);
  v.Double("shadowing_sigma_db", c.shadowing_sigma_db, kNonNegative);
  v.Double("rate_threshold_bps", c.rate_threshold_bps, kPositive);
}

template <class V, class S>
void VisitPropulsion(V& v, S& p) {
  v.Double("p0_w", p.p0_w, kNonNegative);
  v.Double("pi_w", p.pi_w, kNonNegative);
  v.Double("u_tip_mps", p.u_tip_mps, kPositive);
  v.Double("v0_mps", p.v0_mps, kPositive);
  v.Double("d0", p.d0, kNonNegative);
  v.Double("rho", p.rho, kPositive);
  v.Double("s", p.s, kNonNegative);
  v.Double("area_m2", p.area_m2, kPositive);
}

template <class V, class S>
void VisitReward(V& v, S& r) {
  v.Enum("scheme", r.scheme, kRewardSchemes, "reward scheme");
  v.template Vector<env::kNumObjectives>("weights", r.weights, kAny);
  v.Double("penalty_boundary", r.penalty_boundary, kNonNegative);
  v.Double("penalty_collision", r.penalty_collision, kNonNegative);
  v.Enum("load_credit", r.load_credit, kLoadCredits, "load credit");
}

template <class V, class S>
void VisitSwarm(V& v, S& c) {
  v.Map("area", [&](auto& m) { VisitArea(m, c.area); });
  v.Int("num_uavs", c.num_uavs, Between(1, 64));
  v.Double("h_min_m", c.h_min_m, kPositive);
  v.Double("h_max_m", c.h_max_m, kPositive);
  v.Double("h_init_m", c.h_init_m, kPositive);
  v.Points("initial_xy", c.initial_xy);
  v.Double("d_min_m", c.d_min_m, kNonNegative);
  v.Double("dt_s", c.dt_s, kPositive);
  v.Int("horizon", c.horizon, kPositive);
  v.Double("move_horizontal_m", c.move_horizontal_m, kPositive);
  v.Double("move_vertical_m", c.move_vertical_m, kPositive);
  v.template Vector<3>("gbs_position", c.gbs_position, kAny);
  v.Map("channel", [&](auto& m) { VisitChannel(m, c.channel); });
  v.Map("propulsion", [&](auto& m) { VisitPropulsion(m, c.propulsion); });
  v.Map("reward", [&](auto& m) { VisitReward(m, c.reward); });
  v.Int("obs_grid", c.obs_grid, Between(1, 15));
  v.Double("obs_cell_m", c.obs_cell_m, kPositive);
  v.Int("state_grid", c.state_grid, Between(1, 64));
  v.Int("obs_global_grid", c.obs_global_grid, Between(0, 16));
}

template <class V, class S>
void VisitUsers(V& v, S& u) {
  v.Enum("layout", u.layout, kLayouts, "layout");
  v.Int("num_users", u.num_users, kPositive);
  v.Int("num_hotspots", u.num_hotspots, kPositive);
  v.Double("sigma_pop_m", u.sigma_pop_m, kPositive);
  v.Double("background_share", u.background_share, kUnit);
  v.Int("num_clusters", u.num_clusters, kPositive);
  v.Double("cluster_sigma_m", u.cluster_sigma_m, kPositive);
  v.Double("alpha_m", u.alpha_m, kUnit);
  v.Double("sigma_z_mps", u.sigma_z_mps, kNonNegative);
  v.Double("reference_speed_mps", u.reference_speed_mps, kNonNegative);
}

template <class V, class S>
void VisitPhase(V& v, S& p) {
  v.String("name", p.name, NotEmpty);
  v.String("environment", p.environment, KnownEnvironment);
  v.Int("episodes", p.episodes, kNonNegative);
  v.Uint64("users_seed", p.users_seed);
  v.Map("users", [&](auto& m) { VisitUsers(m, p.users); });
}

template <class V, class S>
void VisitTraining(V& v, S& t) {
  v.Int("interval", t.interval, kPositive);
  v.Int("epochs", t.epochs, kPositive);
  v.Int("minibatch", t.minibatch, kPositive);
  v.IntList("actor_hidden", t.actor_hidden, kPositive);
  v.IntList("critic_hidden", t.critic_hidden, kPositive);
  v.Int("critic_epochs", t.critic_epochs, kNonNegative);
  v.Int("critic_minibatch", t.critic_minibatch, kPositive);
  v.Double("actor_lr", t.actor_lr, kPositive);
  v.Double("critic_lr", t.critic_lr, kPositive);
  v.Double("gamma", t.gamma, kUnit);
  v.Double("gae_lambda", t.gae_lambda, kUnit);
  v.Double("cosine_delta", t.cosine_delta, kUnitOpenBelow);
  v.Double("soft_beta", t.soft_beta, kUnit);
  v.Bool("normalize_advantages", t.normalize_advantages);
  v.Enum("gdpo_memory", t.gdpo_memory, kGdpoMemories, "GDPO memory");
  v.Double("gdpo_ema_decay", t.gdpo_ema_decay, kUnitOpenBelow);
  v.Enum("schedule_horizon", t.schedule_horizon, kScheduleHorizons, "schedule horizon");
  v.Double("clip_floor", t.clip_floor, Between(0.0, rl::kInitialClipEpsilon));
  v.Double("entropy_floor", t.entropy_floor, kNonNegative);
  v.Bool("normalize_observations", t.normalize_observations);
  v.Double("obs_clip", t.obs_clip, kPositive);
  v.Bool("normalize_values", t.normalize_values);
  v.Double("actor_max_grad_norm", t.actor_max_grad_norm, kNonNegative);
  v.Double("critic_max_grad_norm", t.critic_max_grad_norm, kNonNegative);
  v.Int("rollout_envs", t.rollout_envs, Between(1, kMaxRolloutEnvs));
  v.Double("kmeans_altitude_m", t.kmeans_altitude_m, kPositive);
}

template <class V, class S>
void VisitMaddpg(V& v, S& m) {
  v.IntList("actor_hidden", m.actor_hidden, kPositive);
  v.IntList("critic_hidden", m.critic_hidden, kPositive);
  v.Enum("activation", m.activation, kActivations, "activation");
  v.Double("actor_lr", m.actor_lr, kPositive);
  v.Double("critic_lr", m.critic_lr, kPositive);
  v.Double("gamma", m.gamma, kUnit);
  v.Double("tau_polyak", m.tau_polyak, kUnitOpenBelow);
  v.Double("temperature", m.temperature, kPositive);
  v.Double("logit_l2", m.logit_l2, kNonNegative);
  v.Int("batch_size", m.batch_size, kPositive);
  v.Int("replay_capacity", m.replay_capacity, kPositive);
  v.Int("warmup", m.warmup, kNonNegative);
}

// The chain: a list of phase maps. Reading: an entry starts from its preset (if any), every other
// key overrides it.
void VisitChain(Reader& v, std::vector<env::PhaseSpec>& phases) {
  const YAML::Node n = v.Find("chain");
  if (!n.IsDefined() || !v.ok()) return;
  const std::string key = JoinKey(v.path(), "chain");
  if (!n.IsSequence()) return v.Fail(key, absl::StrCat("expected a list of phases, got ", Describe(n)));
  if (n.size() == 0) return v.Fail(key, "must have at least one phase");
  std::vector<env::PhaseSpec> out;
  for (size_t i = 0; i < n.size() && v.ok(); ++i) {
    const std::string entry_key = JoinKey(key, std::to_string(i));
    if (!n[i].IsMap()) return v.Fail(entry_key, absl::StrCat("expected a map, got ", Describe(n[i])));
    Reader entry(n[i], entry_key, v.status());
    std::string preset;
    entry.String("preset", preset, [](const std::string& s) -> std::string {
      if (s == "urban" || s == "suburban" || s == "rural") return "";
      return absl::StrCat("unknown preset \"", s, "\" (expected urban, suburban or rural)");
    });
    env::PhaseSpec phase;
    if (preset == "urban") phase = env::UrbanPhase(100, 100);
    if (preset == "suburban") phase = env::SuburbanPhase(100, 100);
    if (preset == "rural") phase = env::RuralPhase(100, 100);
    VisitPhase(entry, phase);
    entry.Finish();
    out.push_back(std::move(phase));
  }
  if (v.ok()) phases = std::move(out);
}

void VisitChain(Writer& v, const std::vector<env::PhaseSpec>& phases) {
  YAML::Emitter& out = v.out();
  out << YAML::Key << "chain" << YAML::Value << YAML::BeginSeq;
  for (const env::PhaseSpec& p : phases) {
    out << YAML::BeginMap;
    VisitPhase(v, p);
    out << YAML::EndMap;
  }
  out << YAML::EndSeq;
}

template <class V, class S>
void VisitRunConfig(V& v, S& c) {
  v.Map("run", [&](auto& m) {
    m.String("method", c.method, KnownMethod);
    m.Uint64("seed", c.seed);
  });
  v.Map("env", [&](auto& m) { VisitSwarm(m, c.run.env); });
  VisitChain(v, c.run.chain.phases);
  v.Map("training", [&](auto& m) { VisitTraining(m, c.run); });
  v.Map("maddpg", [&](auto& m) { VisitMaddpg(m, c.run.maddpg); });
  v.Map("evaluation", [&](auto& m) {
    m.Int("episodes", c.evaluation.episodes, Between(0, 10000));
    m.Enum("mode", c.evaluation.sampled, kEvaluationModes, "evaluation mode");
  });
  v.Map("checkpoint", [&](auto& m) {
    m.Int("every_episodes", c.checkpoint.every_episodes, kNonNegative);
  });
  v.Map("federation", [&](auto& m) {
    // <= env.num_uavs too (CheckCrossFields); not given: every UAV (Convert), and a RunOptions
    // built in code with 0 is written as its effective value.
    if constexpr (std::is_const_v<S>) {
      m.Int("quorum", QuorumOf(c.run), Between(1, 64));
    } else {
      m.Int("quorum", c.run.quorum, Between(1, 64));
    }
    m.Double("learner_deadline_s", c.federation.learner_deadline_s, Range{0.0, 3600.0, true, false});
  });
}

// ---------------------------------------------------------------------------------------------

// The checks that involve more than one field, with the dotted key of the field that is wrong.
absl::Status CheckCrossFields(const RunConfig& c) {
  const env::SwarmConfig& e = c.run.env;
  const auto num = [](double x) { return FormatDouble(x); };
  if (!(e.area.x_max > e.area.x_min)) {
    return Bad("env.area.x_max", absl::StrCat("must be > env.area.x_min (", num(e.area.x_min),
                                              ") (got ", num(e.area.x_max), ")"));
  }
  if (!(e.area.y_max > e.area.y_min)) {
    return Bad("env.area.y_max", absl::StrCat("must be > env.area.y_min (", num(e.area.y_min),
                                              ") (got ", num(e.area.y_max), ")"));
  }
  if (!(e.h_max_m >= e.h_min_m)) {
    return Bad("env.h_max_m", absl::StrCat("must be >= env.h_min_m (", num(e.h_min_m), ") (got ",
                                           num(e.h_max_m), ")"));
  }
  if (!(e.h_init_m >= e.h_min_m && e.h_init_m <= e.h_max_m)) {
    return Bad("env.h_init_m", absl::StrCat("must be in [env.h_min_m, env.h_max_m] = [",
                                            num(e.h_min_m), ", ", num(e.h_max_m), "] (got ",
                                            num(e.h_init_m), ")"));
  }
  if (static_cast<int>(e.initial_xy.size()) != e.num_uavs) {
    return Bad("env.initial_xy", absl::StrCat("has ", e.initial_xy.size(),
                                              " positions for env.num_uavs = ", e.num_uavs,
                                              " UAVs (one [x, y] per UAV)"));
  }
  for (size_t i = 0; i < e.initial_xy.size(); ++i) {
    const Eigen::Vector2d& p = e.initial_xy[i];
    const std::string k = absl::StrCat("env.initial_xy.", i);
    if (!(p.x() >= e.area.x_min && p.x() <= e.area.x_max && p.y() >= e.area.y_min &&
          p.y() <= e.area.y_max)) {
      return Bad(k, absl::StrCat("[", num(p.x()), ", ", num(p.y()), "] is outside env.area (C2)"));
    }
    for (size_t j = 0; j < i; ++j) {
      if ((p - e.initial_xy[j]).norm() < e.d_min_m) {
        return Bad(k, absl::StrCat("is closer than env.d_min_m (", num(e.d_min_m),
                                   ") to env.initial_xy.", j, " (C3)"));
      }
    }
  }
  const std::vector<env::PhaseSpec>& phases = c.run.chain.phases;
  for (size_t i = 0; i < phases.size(); ++i) {
    for (size_t j = 0; j < i; ++j) {
      if (phases[i].name == phases[j].name) {
        return Bad(absl::StrCat("chain.", i, ".name"),
                   absl::StrCat("\"", phases[i].name, "\" is already used by chain.", j));
      }
    }
  }
  if (c.run.quorum > e.num_uavs) {
    return Bad("federation.quorum", absl::StrCat("must be in [1, env.num_uavs] = [1, ", e.num_uavs,
                                                 "] (got ", c.run.quorum, ")"));
  }
  // training.rollout_envs: a resume state can only be written between two groups of E episodes
  // (the phases' episodes are checked by Validate(RunOptions)).
  const int copies = c.run.rollout_envs;
  if (copies > 1 && c.checkpoint.every_episodes % copies != 0) {
    return Bad("checkpoint.every_episodes",
               absl::StrCat("must be a multiple of training.rollout_envs = ", copies,
                            " (a resume state is written between two groups of ", copies,
                            " episodes) (got ", c.checkpoint.every_episodes, ")"));
  }
  const baselines::FedMaddpgOptions& m = c.run.maddpg;
  if (m.replay_capacity < m.batch_size) {
    return Bad("maddpg.replay_capacity", absl::StrCat("must be >= maddpg.batch_size (", m.batch_size,
                                                      ") (got ", m.replay_capacity, ")"));
  }
  if (m.warmup > m.replay_capacity) {
    return Bad("maddpg.warmup", absl::StrCat("must be <= maddpg.replay_capacity (",
                                             m.replay_capacity, ") (got ", m.warmup, ")"));
  }
  return absl::OkStatus();
}

absl::Status Prefixed(const absl::Status& s, absl::string_view prefix) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(prefix, s.message()));
}

// The domain validators of the components, as a last line of defence behind the converter's checks.
absl::Status CheckDomain(const RunConfig& c) {
  if (absl::Status s = env::Validate(c.run.env); !s.ok()) return Prefixed(s, "env.");
  if (absl::Status s = env::Validate(c.run.chain); !s.ok()) return Prefixed(s, "chain: ");
  if (absl::Status s = Validate(c.run); !s.ok()) return s;
  baselines::FedMaddpgOptions m = c.run.maddpg;  // with plausible sizes, as the trainer sets them
  m.obs_dim = env::ObservationSize(c.run.env);
  m.state_dim = env::StateSize(c.run.env);
  m.num_agents = c.run.env.num_uavs;
  m.num_actions = env::kNumActions;
  if (absl::Status s = baselines::Validate(m); !s.ok()) return Prefixed(s, "maddpg: ");
  return absl::OkStatus();
}

// The one converter: a YAML document tree -> a checked RunConfig.
absl::StatusOr<RunConfig> Convert(const YAML::Node& root) {
  RunConfig c;
  absl::Status status;
  try {
    Reader reader(root, "", &status);
    VisitRunConfig(reader, c);
    reader.Finish();
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("YAML error: ", e.what()));
  }
  if (!status.ok()) return status;
  c.run.seed = c.seed;
  if (c.run.quorum == 0) c.run.quorum = c.run.env.num_uavs;  // not given: every UAV
  if (absl::Status s = CheckCrossFields(c); !s.ok()) return s;
  if (absl::Status s = CheckDomain(c); !s.ok()) return s;
  if (absl::Status s = CheckMemoryBudget(c); !s.ok()) return s;
  return c;
}

absl::StatusOr<RunConfig> ParseWithOverrides(std::string_view yaml_text,
                                             const std::vector<std::string>& overrides) {
  absl::StatusOr<YAML::Node> root = ParseYaml(yaml_text);
  if (!root.ok()) return root.status();
  try {
    const YAML::Node defaults = overrides.empty() ? YAML::Node() : YAML::Load(ToYaml(RunConfig{}));
    for (const std::string& o : overrides) {
      if (absl::Status s = ApplyOverride(*root, o, defaults); !s.ok()) return s;
    }
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("--set: YAML error: ", e.what()));
  }
  return Convert(*root);
}

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": is a directory, not a config file"));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot read the config file"));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return absl::NotFoundError(absl::StrCat(path, ": cannot read the config file"));
  return ss.str();
}

}  // namespace

absl::StatusOr<std::string> ReadConfigFile(const std::string& path) {
  absl::StatusOr<std::string> text = ReadFile(path);
  if (!text.ok()) return text.status();
  if (absl::StatusOr<YAML::Node> root = ParseYaml(*text); root.ok() && root->IsNull()) {
    return absl::InvalidArgumentError(absl::StrCat(
        path, ": the config file is empty (no key at all; an empty file never means the default "
              "run: start from configs/smoke.yaml or configs/paper.yaml)"));
  }
  return text;
}

RunOptions DefaultRunOptions() {
  RunOptions o;
  o.chain = env::DefaultTaskChain();
  o.seed = 1;
  return o;
}

absl::StatusOr<RunConfig> ParseRunConfig(std::string_view yaml_text) {
  return ParseWithOverrides(yaml_text, {});
}

absl::StatusOr<RunConfig> ParseRunConfig(std::string_view yaml_text,
                                         const std::vector<std::string>& overrides) {
  return ParseWithOverrides(yaml_text, overrides);
}

absl::StatusOr<RunConfig> LoadRunConfig(const std::string& path) { return LoadRunConfig(path, {}); }

absl::StatusOr<RunConfig> LoadRunConfig(const std::string& path,
                                        const std::vector<std::string>& overrides) {
  absl::StatusOr<std::string> text = ReadConfigFile(path);
  if (!text.ok()) return text.status();
  absl::StatusOr<RunConfig> c = ParseWithOverrides(*text, overrides);
  if (!c.ok()) {
    return absl::Status(c.status().code(), absl::StrCat(c.status().message(), " (in ", path, ")"));
  }
  return c;
}

std::string ToYaml(const RunConfig& config) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  Writer writer(out);
  VisitRunConfig(writer, config);
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

}  // namespace scfl::experiment
