#include "core/experiment/evaluation.h"

#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/align/gdpo.h"
#include "core/baselines/maddpg.h"
#include "core/baselines/placement.h"
#include "core/baselines/planners.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/obs_norm.h"
#include "core/nn/categorical.h"
#include "core/experiment/strategy.h"
#include "core/nn/serialize.h"

namespace scfl::experiment {
namespace {

const std::string kTrained = "trained";
const std::string kUntrained = "untrained";

// A learned policy: greedy or sampled with the episode's action stream, labelled by its source.
class LearnedPolicy : public FrozenPolicy {
 public:
  LearnedPolicy(bool sampled, const std::string& label) : sampled_(sampled), label_(label) {}
  absl::Status Begin(const env::SwarmEnv&, Rng action_rng) override {
    rng_ = action_rng;
    return absl::OkStatus();
  }
  const std::string& label() const override { return label_; }

 protected:
  bool sampled_;
  Rng rng_;

 private:
  std::string label_;
};

// The global actor of G-MAPPO, shared by every UAV on its own observation (normalised with the
// checkpoint's frozen observation statistics when the run normalises observations).
class SharedActorPolicy final : public LearnedPolicy {
 public:
  SharedActorPolicy(nn::Mlp actor, std::optional<ObsNormalizer> norm, bool sampled,
                    const std::string& label)
      : LearnedPolicy(sampled, label), actor_(std::move(actor)), norm_(std::move(norm)) {}
  absl::Status Act(const env::SwarmEnv& env, std::vector<int>* actions) override {
    obs_ = env.last().observations.cast<nn::Scalar>();
    if (norm_.has_value()) {
      norm_->Apply(obs_, &normed_);
      obs_.swap(normed_);
    }
    const nn::Matrix logits = actor_.Forward(obs_);
    actions->resize(logits.cols());
    for (int i = 0; i < logits.cols(); ++i) {
      (*actions)[i] = sampled_ ? nn::Sample(logits.col(i), rng_) : nn::Greedy(logits.col(i));
    }
    return absl::OkStatus();
  }

 private:
  nn::Mlp actor_;
  std::optional<ObsNormalizer> norm_;
  nn::Matrix obs_, normed_;
};

// Fed-MADDPG's federated actor (greedy: no Gumbel noise; sampled: with it).
class MaddpgPolicy final : public LearnedPolicy {
 public:
  MaddpgPolicy(baselines::FedMaddpg maddpg, bool sampled, const std::string& label)
      : LearnedPolicy(sampled, label), maddpg_(std::move(maddpg)) {}
  absl::Status Act(const env::SwarmEnv& env, std::vector<int>* actions) override {
    *actions = maddpg_.ActAll(env.last().observations.cast<nn::Scalar>(), sampled_, rng_);
    return absl::OkStatus();
  }

 private:
  baselines::FedMaddpg maddpg_;
};

// The K-means heuristic (baselines::PlanKmeans at the episode start, k-means++ seeded from the
// episode's action stream), then fly there and hover; static_kmeans was placed and hovers.
class KmeansPolicy final : public FrozenPolicy {
 public:
  KmeansPolicy(const RunOptions& options, const MethodSpec& method)
      : env_(options.env),
        altitude_m_(options.kmeans_altitude_m),
        place_at_reset_(method.place_at_reset) {}

  absl::Status Begin(const env::SwarmEnv& env, Rng action_rng) override {
    absl::StatusOr<baselines::KmeansPlan> plan = baselines::PlanKmeans(
        env_, env.uav_positions(), env.users().positions(), altitude_m_,
        place_at_reset_, action_rng);
    if (!plan.ok()) return plan.status();
    plan_ = *std::move(plan);
    return absl::OkStatus();
  }
  absl::Status Act(const env::SwarmEnv& env, std::vector<int>* actions) override {
    *actions = baselines::StaticKMeansActions(env.uav_positions(), plan_.targets,
                                              plan_.target_of_uav, baselines::StepsOf(env_));
    return absl::OkStatus();
  }
  const std::string& label() const override { return kTrained; }

 private:
  env::SwarmConfig env_;  // a copy: the policy may outlive the options it was loaded from
  nn::Scalar altitude_m_;
  bool place_at_reset_;
  baselines::KmeansPlan plan_;
};

absl::Status Prefixed(const absl::Status& s, std::string_view prefix) {
  return absl::Status(s.code(), absl::StrCat(std::string(prefix), s.message()));
}

absl::StatusOr<std::unique_ptr<FrozenPolicy>> LoadMappo(const RunOptions& options,
                                                        const MethodSpec& method,
                                                        const PolicySource& source) {
  absl::StatusOr<GbsServer> server = GbsServer::Create(ServerOptionsOf(options), method);
  if (!server.ok()) return server.status();
  if (source.checkpoint.has_value()) {
    if (absl::Status s = server->Restore(*source.checkpoint); !s.ok()) {
      return Prefixed(s, "checkpoint: ");
    }
  }
  std::optional<ObsNormalizer> norm;
  if (options.normalize_observations) {
    norm.emplace(server->options().obs_dim, options.obs_clip);
    if (absl::Status s = norm->SetStats(server->observation_stats()); !s.ok()) {
      return Prefixed(s, "checkpoint: ");
    }
  }
  return std::make_unique<SharedActorPolicy>(server->actor(), std::move(norm), source.sampled,
                                             source.checkpoint.has_value() ? kTrained : kUntrained);
}

absl::StatusOr<std::unique_ptr<FrozenPolicy>> LoadMaddpg(const RunOptions& options,
                                                         const PolicySource& source) {
  Rng init = Rng::Stream(options.seed, "maddpg_init");
  absl::StatusOr<baselines::FedMaddpg> m = baselines::FedMaddpg::Create(MaddpgOptionsOf(options), init);
  if (!m.ok()) return m.status();
  if (source.checkpoint.has_value()) {
    absl::StatusOr<baselines::FedMaddpgCheckpoint> ckpt =
        baselines::ParseFedMaddpgCheckpoint(*source.checkpoint);
    if (!ckpt.ok()) return Prefixed(ckpt.status(), "checkpoint: ");
    if (absl::Status s = m->Restore(ckpt->learner); !s.ok()) return Prefixed(s, "checkpoint: ");
  }
  return std::make_unique<MaddpgPolicy>(*std::move(m), source.sampled,
                                        source.checkpoint.has_value() ? kTrained : kUntrained);
}

}  // namespace

uint64_t EvaluationEpisodeSeed(uint64_t run_seed, int phase_index, int episode) {
  return Rng::Stream(run_seed, "env/eval")
      .Child(static_cast<uint64_t>(phase_index))
      .Child(static_cast<uint64_t>(episode))
      .Next();
}

absl::Status StartEpisode(const RunOptions& options, const MethodSpec& method,
                          uint64_t episode_seed, const env::PhaseSpec& phase, env::SwarmEnv& env) {
  if (absl::Status s = env.Reset(episode_seed, phase); !s.ok()) return s;
  if (!method.place_at_reset) return absl::OkStatus();
  Rng rng = Rng::Stream(episode_seed, "kmeans/placement");
  absl::StatusOr<Eigen::MatrixXd> placed =
      baselines::CentroidDeployment(options.env, env.uav_positions(), env.users().positions(),
                                    options.kmeans_altitude_m,
                                    rng);
  if (!placed.ok()) return placed.status();
  return env.SetUavPositions(*placed);
}

absl::StatusOr<std::string> InitialCheckpoint(const RunOptions& options,
                                              const MethodSpec& method) {
  if (UsesAgents(method)) {
    absl::StatusOr<GbsServer> server = GbsServer::Create(ServerOptionsOf(options), method);
    if (!server.ok()) return server.status();
    return server->Save();
  }
  if (!Learns(method)) {
    return absl::FailedPreconditionError(
        absl::StrCat("method ", method.name, " learns nothing: it has no checkpoint"));
  }
  absl::StatusOr<std::unique_ptr<baselines::CentralPlanner>> planner = MakePlanner(options, method);
  if (!planner.ok()) return planner.status();
  return (*planner)->Save();  // the planner before any step: what a run's federation starts from
}

absl::StatusOr<std::unique_ptr<FrozenPolicy>> LoadPolicy(const RunOptions& options,
                                                         const MethodSpec& method,
                                                         const PolicySource& source) {
  if (UsesAgents(method)) return LoadMappo(options, method, source);
  if (Learns(method)) return LoadMaddpg(options, source);
  return std::make_unique<KmeansPolicy>(options, method);
}

absl::StatusOr<std::vector<EvaluationRow>> EvaluatePolicy(const RunOptions& options,
                                                          const MethodSpec& method,
                                                          int phase_index, int episodes,
                                                          const std::string& after_task,
                                                          FrozenPolicy& policy) {
  const int num_phases = static_cast<int>(options.chain.phases.size());
  if (phase_index < 0 || phase_index >= num_phases) {
    return absl::InvalidArgumentError(
        absl::StrFormat("phase: index %d not in [0, %d)", phase_index, num_phases));
  }
  if (episodes < 0) {
    return absl::InvalidArgumentError(absl::StrFormat("episodes: must be >= 0 (got %d)", episodes));
  }
  absl::StatusOr<env::SwarmEnv> env = env::SwarmEnv::Create(options.env);
  if (!env.ok()) return env.status();
  const env::PhaseSpec& phase = options.chain.phases[phase_index];
  std::vector<EvaluationRow> rows;
  std::vector<int> actions;
  for (int e = 0; e < episodes; ++e) {
    const uint64_t seed = EvaluationEpisodeSeed(options.seed, phase_index, e);
    if (absl::Status s = StartEpisode(options, method, seed, phase, *env); !s.ok()) return s;
    const Rng action_rng = Rng::Stream(options.seed, "eval/actions")
                               .Child(static_cast<uint64_t>(phase_index))
                               .Child(static_cast<uint64_t>(e));
    if (absl::Status s = policy.Begin(*env, action_rng); !s.ok()) return s;
    EvaluationRow row;
    row.after_task = after_task;
    row.policy = policy.label();
    row.episode.method = method.name;
    row.episode.seed = options.seed;
    row.episode.phase = phase.name;
    row.episode.episode = e;
    row.episode.episode_in_phase = e;
    row.episode.num_users = phase.users.num_users;
    for (int t = 0; t < options.env.horizon; ++t) {
      if (absl::Status s = policy.Act(*env, &actions); !s.ok()) return s;
      absl::StatusOr<const env::StepResult*> step = env->Step(actions);
      if (!step.ok()) return step.status();
      AddStep(**step, &row.episode);
      if ((*step)->done) break;
    }
    FinishEpisode(env->t(), &row.episode);
    rows.push_back(std::move(row));
  }
  return rows;
}

absl::StatusOr<std::vector<EvaluationRow>> EvaluateAfterTask(
    const RunOptions& options, const MethodSpec& method, const std::string& after_task,
    const std::optional<std::string>& checkpoint, int episodes, bool sampled) {
  std::vector<std::unique_ptr<FrozenPolicy>> policies;
  absl::StatusOr<std::unique_ptr<FrozenPolicy>> trained =
      LoadPolicy(options, method, PolicySource{.checkpoint = checkpoint, .sampled = sampled});
  if (!trained.ok()) return trained.status();
  policies.push_back(*std::move(trained));
  if (Learns(method) && checkpoint.has_value()) {
    absl::StatusOr<std::unique_ptr<FrozenPolicy>> untrained =
        LoadPolicy(options, method, PolicySource{.checkpoint = std::nullopt, .sampled = sampled});
    if (!untrained.ok()) return untrained.status();
    policies.push_back(*std::move(untrained));
  }
  std::vector<EvaluationRow> rows;
  for (int j = 0; j < static_cast<int>(options.chain.phases.size()); ++j) {
    for (auto& policy : policies) {
      absl::StatusOr<std::vector<EvaluationRow>> r =
          EvaluatePolicy(options, method, j, episodes, after_task, *policy);
      if (!r.ok()) return r.status();
      for (EvaluationRow& row : *r) rows.push_back(std::move(row));
    }
  }
  return rows;
}

}  // namespace scfl::experiment
