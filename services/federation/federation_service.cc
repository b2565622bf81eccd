#include "services/federation/federation_service.h"

#include <algorithm>
#include <string>
#include <string_view>
#include <utility>

#include "absl/strings/str_cat.h"
#include "google/protobuf/io/coded_stream.h"
#include "google/protobuf/io/zero_copy_stream_impl_lite.h"
#include "absl/strings/str_format.h"
#include "core/align/ewc.h"
#include "core/env/swarm_env.h"
#include "core/nn/serialize.h"
#include "services/common/convert.h"
#include "core/experiment/run_options.h"
#include "core/experiment/strategy.h"

namespace scfl::services {
namespace {


absl::Status Prefixed(const absl::Status& s, const std::string& prefix) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(prefix, s.message()));
}

std::string Item(const char* list, int j) { return absl::StrFormat("%s[%d]", list, j); }

// Validates the uav_id of every entry of a client list (in [0, n), distinct) and returns, per id,
// the index of its entry (-1 when absent). With `require_all`, every id must be present.
template <typename Entry>
absl::StatusOr<std::vector<int>> IndexById(const google::protobuf::RepeatedPtrField<Entry>& entries,
                                           const char* list, int n, bool require_all) {
  std::vector<int> index(n, -1);
  for (int j = 0; j < entries.size(); ++j) {
    const int id = entries[j].uav_id();
    if (id < 0 || id >= n) {
      return absl::InvalidArgumentError(
          absl::StrFormat("%s.uav_id: %d outside [0, %d)", Item(list, j), id, n));
    }
    if (index[id] >= 0) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "%s.uav_id: %d repeats %s", Item(list, j), id, Item(list, index[id])));
    }
    index[id] = j;
  }
  if (require_all) {
    for (int id = 0; id < n; ++id) {
      if (index[id] < 0) {
        return absl::InvalidArgumentError(absl::StrFormat(
            "%s: UAV %d is missing (all %d UAVs are required, got %d)", list, id, n, entries.size()));
      }
    }
  }
  return index;
}

// Quorum and rejoin: a client list of an interval (MergeRewardStats, ComputeAdvantages) holds at
// least `quorum` of the N UAVs (federation.quorum; `index` from IndexById).
absl::Status CheckQuorum(const std::vector<int>& index, const char* list, int quorum) {
  const int given = static_cast<int>(std::count_if(index.begin(), index.end(),
                                                   [](int j) { return j >= 0; }));
  if (given >= quorum) return absl::OkStatus();
  const int missing = static_cast<int>(std::find(index.begin(), index.end(), -1) - index.begin());
  return absl::InvalidArgumentError(absl::StrFormat(
      "%s: UAV %d is missing (%d of the %d UAVs are required, federation.quorum; got %d)", list,
      missing, quorum, static_cast<int>(index.size()), given));
}

bool Given(const ::scfl::v1::Matrix& m) { return m.rows() != 0 || m.cols() != 0 || m.data_size() != 0; }

using Applied = FederationService::Applied;

std::string Bytes(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::io::StringOutputStream stream(&out);
  google::protobuf::io::CodedOutputStream coded(&stream);
  coded.SetSerializationDeterministic(true);
  m.SerializeToCodedStream(&coded);
  coded.Trim();
  return out;
}

// A byte-identical repeat of the last applied request of an RPC: its response, again.
template <typename Response>
bool Replay(const Applied& last, const google::protobuf::Message& request, Response* response) {
  if (last.id < 0 || last.request != Bytes(request)) return false;
  response->Clear();
  return response->ParseFromString(last.response);
}

void Remember(Applied* last, int64_t id, const google::protobuf::Message& request,
              const google::protobuf::Message& response) {
  last->id = id;
  last->request = Bytes(request);
  last->response = Bytes(response);
}

// The id `field` of a request that is not a repeat: missing, or not `next` (stale or ahead).
// `what` names the counter ("intervals", "rounds"); `last` is the RPC's last applied request.
absl::Status CheckId(const char* field, bool has, int64_t id, int64_t next, const char* what,
                     const Applied& last) {
  if (!has) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: missing (every call that changes the federation carries its id; the next is %d)",
        field, next));
  }
  if (id == last.id) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "%s: %d was already applied with another request (a repeat must be identical); nothing "
        "applied",
        field, id));
  }
  if (id < next) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "%s: %d is stale: %d %s done, the next is %d; nothing applied", field, id, next, what,
        next));
  }
  if (id > next) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "%s: %d is ahead: %d %s done, the next is %d; nothing applied", field, id, next, what,
        next));
  }
  return absl::OkStatus();
}

}  // namespace

FederationService::FederationService(Metrics* metrics) : metrics_(metrics) {}

absl::StatusOr<FederationService::State*> FederationService::Configured() {
  if (!state_.has_value()) {
    return absl::FailedPreconditionError(
        "FederationService: not configured (call Configure first)");
  }
  return &*state_;
}

absl::StatusOr<experiment::GbsServer*> FederationService::Server() {
  absl::StatusOr<State*> s = Configured();
  if (!s.ok()) return s.status();
  if (!(*s)->server.has_value()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "method %s is a central-planner baseline: it has no GBS rounds (use CentralAct)",
        (*s)->method.name));
  }
  return &*(*s)->server;
}

absl::Status FederationService::Configure(const pb::ConfigureFederationRequest& request,
                                          pb::ConfigureFederationResponse* response) {
  absl::StatusOr<experiment::RunConfig> config =
      experiment::ParseRunConfig(request.config().yaml());
  if (!config.ok()) return Prefixed(config.status(), "config: ");
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config->method);
  if (!method.ok()) return Prefixed(method.status(), "config: run.method: ");
  const experiment::RunOptions& o = config->run;

  State s;
  s.config = *config;
  s.method = *method;
  s.num_agents = o.env.num_uavs;
  s.obs_dim = env::ObservationSize(o.env);
  s.state_dim = env::StateSize(o.env);
  int64_t num_params = 0;
  if (experiment::UsesAgents(*method)) {
    absl::StatusOr<experiment::GbsServer> server =
        experiment::GbsServer::Create(experiment::ServerOptionsOf(o), *method);
    if (!server.ok()) return Prefixed(server.status(), "config: ");
    num_params = server->actor().num_params();
    s.server.emplace(std::move(*server));
  } else {
    absl::StatusOr<std::unique_ptr<baselines::CentralPlanner>> planner =
        experiment::MakePlanner(o, *method);
    if (!planner.ok()) return Prefixed(planner.status(), "config: ");
    s.planner = *std::move(planner);
  }
  response->set_method(method->name);
  response->set_num_agents(s.num_agents);
  response->set_num_params(num_params);
  absl::MutexLock lock(&mu_);
  state_.emplace(std::move(s));
  return absl::OkStatus();
}

absl::Status FederationService::Join(const pb::JoinRequest& request, pb::JoinResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::GbsServer*> server = Server();
  if (!server.ok()) return server.status();
  const int n = state_->num_agents;
  if (request.uav_id() < 0 || request.uav_id() >= n) {
    return absl::InvalidArgumentError(
        absl::StrFormat("uav_id: %d outside [0, %d)", request.uav_id(), n));
  }
  ToProto((*server)->actor_params(), response->mutable_actor_params());
  response->set_round((*server)->num_rounds());
  response->set_interval((*server)->num_intervals());
  ToProto((*server)->global_stats(), response->mutable_global());
  if ((*server)->options().normalize_observations) {
    ToProto((*server)->observation_stats(), response->mutable_global_obs());
  }
  return absl::OkStatus();
}

absl::Status FederationService::MergeRewardStats(const pb::MergeRewardStatsRequest& request,
                                                 pb::MergeRewardStatsResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::GbsServer*> server = Server();
  if (!server.ok()) return server.status();
  State& st = *state_;
  if (Replay(st.merge, request, response)) return absl::OkStatus();
  const int64_t next = (*server)->num_intervals();
  if (absl::Status id = CheckId("interval", request.has_interval(), request.interval(), next,
                                "intervals", st.merge);
      !id.ok()) {
    return id;
  }
  const int n = state_->num_agents;
  absl::StatusOr<std::vector<int>> index = IndexById(request.clients(), "clients", n, false);
  if (!index.ok()) return index.status();
  if (absl::Status q = CheckQuorum(*index, "clients", experiment::QuorumOf(st.config.run)); !q.ok()) {
    return q;
  }
  const bool obs_norm = (*server)->options().normalize_observations;
  const int obs_features = obs_norm ? (*server)->options().obs_dim : 0;
  std::vector<experiment::IntervalStats> stats;
  stats.reserve(n);
  for (int id = 0; id < n; ++id) {  // merged in id order, whatever the arrival order
    const int j = (*index)[id];
    if (j < 0) continue;  // absent
    experiment::IntervalStats c;
    absl::StatusOr<align::RewardStats> s =
        FromProto(request.clients(j).stats(), Item("clients", j) + ".stats", env::kNumObjectives);
    if (!s.ok()) return s.status();
    c.rewards = std::move(*s);
    if (!obs_norm && request.clients(j).has_obs_stats()) {
      return absl::InvalidArgumentError(
          Item("clients", j) +
          ".obs_stats: observation statistics sent, but observation normalisation is off "
          "(training.normalize_observations)");
    }
    if (obs_norm) {
      absl::StatusOr<align::RewardStats> o = FromProto(
          request.clients(j).obs_stats(), Item("clients", j) + ".obs_stats", obs_features);
      if (!o.ok()) return o.status();
      c.observations = std::move(*o);
    }
    stats.push_back(std::move(c));
  }
  absl::StatusOr<experiment::IntervalStats> global = (*server)->MergeInterval(stats);
  if (!global.ok()) return global.status();
  ToProto(global->rewards, response->mutable_global());
  if (obs_norm) ToProto(global->observations, response->mutable_global_obs());
  Remember(&st.merge, next, request, *response);
  return absl::OkStatus();
}

absl::Status FederationService::ComputeAdvantages(const pb::ComputeAdvantagesRequest& request,
                                                  pb::ComputeAdvantagesResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::GbsServer*> server = Server();
  if (!server.ok()) return server.status();
  State& st = *state_;
  if (Replay(st.advantages, request, response)) return absl::OkStatus();
  const int64_t next = (*server)->num_intervals();
  if (absl::Status id = CheckId("interval", request.has_interval(), request.interval(), next,
                                "intervals", st.advantages);
      !id.ok()) {
    return id;
  }
  const int n = state_->num_agents;
  absl::StatusOr<nn::Matrix> states = FromProto(request.states(), "states", state_->state_dim);
  if (!states.ok()) return states.status();
  // With E env copies (training.rollout_envs) the states are every copy's T + 1, and a client's
  // rewards its E T steps (GbsServer::ComputeAdvantages).
  const int copies = (*server)->options().rollout_envs;
  if (states->cols() < 2 * copies || states->cols() % copies != 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        copies == 1
            ? "states: %d columns; needs T + 1 >= 2 (the interval's states and the bootstrap state)"
            : "states: %d columns; needs E (T + 1) with T >= 1 for E = %d env copies",
        states->cols(), copies));
  }
  const int t_count = copies * (static_cast<int>(states->cols()) / copies - 1);
  absl::StatusOr<std::vector<int>> index = IndexById(request.clients(), "clients", n, false);
  if (!index.ok()) return index.status();
  if (absl::Status q = CheckQuorum(*index, "clients", experiment::QuorumOf(st.config.run)); !q.ok()) {
    return q;
  }
  std::vector<int> ids;
  std::vector<nn::Matrix> rewards;
  rewards.reserve(n);
  for (int id = 0; id < n; ++id) {
    const int j = (*index)[id];
    if (j < 0) continue;  // absent: no sample in the critic's fit
    absl::StatusOr<nn::Matrix> r = FromProto(request.clients(j).rewards(),
                                             Item("clients", j) + ".rewards", t_count,
                                             env::kNumObjectives);
    if (!r.ok()) return r.status();
    ids.push_back(id);
    rewards.push_back(std::move(*r));
  }
  absl::StatusOr<experiment::AdvantageSummary> adv =
      (*server)->ComputeAdvantages(*states, ids, rewards, request.done());
  if (!adv.ok()) return adv.status();
  for (size_t j = 0; j < ids.size(); ++j) {
    pb::ClientAdvantages* c = response->add_clients();
    c->set_uav_id(ids[j]);
    ToProto(adv->advantages[j], c->mutable_advantages());
  }
  response->set_value_loss_before(adv->value_loss_before);
  response->set_value_loss_after(adv->value_loss_after);
  response->set_critic_steps(adv->critic_steps);
  Remember(&st.advantages, next, request, *response);
  if (metrics_ != nullptr) {
    metrics_->RecordCriticFit(
        state_->method.name, adv->value_loss_before, adv->value_loss_after,
        std::vector<double>(adv->explained_variance.data(),
                            adv->explained_variance.data() + adv->explained_variance.size()));
  }
  return absl::OkStatus();
}

absl::Status FederationService::SubmitGradients(const pb::SubmitGradientsRequest& request,
                                                pb::SubmitGradientsResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::GbsServer*> server = Server();
  if (!server.ok()) return server.status();
  State& st = *state_;
  if (Replay(st.gradients, request, response)) return absl::OkStatus();
  const int64_t next = (*server)->num_rounds();
  if (absl::Status id = CheckId("round", request.has_round(), request.round(), next, "rounds",
                                st.gradients);
      !id.ok()) {
    return id;
  }
  const int n = state_->num_agents;
  if (request.clients().empty()) {
    return absl::InvalidArgumentError("clients: empty (a round needs at least one gradient)");
  }
  absl::StatusOr<std::vector<int>> index = IndexById(request.clients(), "clients", n, false);
  if (!index.ok()) return index.status();
  const int p = static_cast<int>((*server)->actor().num_params());
  const bool with_diagnostics = request.clients(0).has_diagnostics();
  std::vector<align::ClientUpdate> updates;
  std::vector<experiment::LocalDiagnostics> diagnostics;
  for (int id = 0; id < n; ++id) {
    const int j = (*index)[id];
    if (j < 0) continue;
    const pb::ClientGradient& c = request.clients(j);
    absl::StatusOr<nn::Vector> g = FromProto(c.gradient(), Item("clients", j) + ".gradient", p);
    if (!g.ok()) return g.status();
    if (c.num_samples() < 1) {
      return absl::InvalidArgumentError(absl::StrFormat("%s.num_samples: %d, must be >= 1",
                                                        Item("clients", j), c.num_samples()));
    }
    if (c.has_diagnostics() != with_diagnostics) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "%s.diagnostics: %s, unlike clients[0] (give them for every client or none)",
          Item("clients", j), c.has_diagnostics() ? "given" : "missing"));
    }
    if (with_diagnostics) {
      absl::StatusOr<experiment::LocalDiagnostics> d =
          FromProto(c.diagnostics(), Item("clients", j) + ".diagnostics", id);
      if (!d.ok()) return d.status();
      diagnostics.push_back(std::move(*d));
    }
    updates.push_back(align::ClientUpdate{.client_id = id, .g = std::move(*g),
                                          .num_samples = c.num_samples()});
  }
  absl::StatusOr<experiment::RoundResult> round = (*server)->ApplyRound(updates, diagnostics);
  if (!round.ok()) return round.status();
  ToProto(round->actor_params, response->mutable_actor_params());
  ToProto(round->summary, response->mutable_summary());
  Remember(&st.gradients, next, request, *response);
  if (metrics_ != nullptr) metrics_->RecordRound(state_->method.name, response->summary());
  return absl::OkStatus();
}

absl::Status FederationService::EndTask(const pb::EndTaskRequest& request,
                                        pb::EndTaskResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<experiment::GbsServer*> server = Server();
  if (!server.ok()) return server.status();
  State& st = *state_;
  if (Replay(st.end_task, request, response)) return absl::OkStatus();
  const int64_t done = (*server)->num_intervals();
  if (absl::Status id = CheckId("interval", request.has_interval(), request.interval(), done,
                                "intervals", st.end_task);
      !id.ok()) {
    return id;
  }
  if (st.merge.id == done) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "interval: %d: interval %d has begun (its statistics are merged); a task ends between "
        "intervals; nothing applied",
        done, done));
  }
  const experiment::MethodSpec& method = state_->method;
  if (request.task().empty()) return absl::InvalidArgumentError("task: empty");
  if (!method.ewc && !request.fishers().empty()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("fishers: method %s has no EWC; send none", method.name));
  }
  const int n = state_->num_agents;
  absl::StatusOr<std::vector<int>> index = IndexById(request.fishers(), "fishers", n, false);
  if (!index.ok()) return index.status();
  const int p = static_cast<int>((*server)->actor().num_params());
  std::vector<align::DiagonalFisher> fishers;
  for (int id = 0; id < n; ++id) {  // merged in id order
    const int j = (*index)[id];
    if (j < 0) continue;
    const pb::ClientFisher& f = request.fishers(j);
    absl::StatusOr<nn::Vector> sum = FromProto(f.sum_sq(), Item("fishers", j) + ".sum_sq", p);
    if (!sum.ok()) return sum.status();
    if ((sum->array() < 0.0).any()) {
      return absl::InvalidArgumentError(
          absl::StrFormat("%s.sum_sq: has a negative entry (a sum of squares)", Item("fishers", j)));
    }
    if (f.count() < 0) {
      return absl::InvalidArgumentError(
          absl::StrFormat("%s.count: %d, must be >= 0", Item("fishers", j), f.count()));
    }
    if (f.count() == 0 && !sum->isZero(0)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("%s.count: 0 with non-zero sums", Item("fishers", j)));
    }
    fishers.push_back(align::DiagonalFisher::FromSums(std::move(*sum), f.count()));
  }
  absl::StatusOr<experiment::TaskEndSummary> end = (*server)->EndTask(request.task(), fishers);
  if (!end.ok()) return end.status();
  response->set_task(end->task);
  response->set_anchor_stored(end->anchor_stored);
  response->set_anchor_norm(end->anchor_norm);
  response->set_anchor_rounds(end->anchor_rounds);
  response->set_num_anchors(end->num_anchors);
  response->set_ewc_consolidated(end->ewc_consolidated);
  response->set_ewc_tasks(end->ewc_tasks);
  response->set_fisher_samples(end->fisher_samples);
  Remember(&st.end_task, done, request, *response);
  if (metrics_ != nullptr) metrics_->RecordTaskEnd(method.name, end->num_anchors, end->ewc_tasks);
  return absl::OkStatus();
}

absl::Status FederationService::CentralAct(const pb::CentralActRequest& request,
                                           pb::CentralActResponse* response) {
  response->Clear();  // a stream's caller may reuse its response
  absl::MutexLock lock(&mu_);
  absl::StatusOr<State*> st = Configured();
  if (!st.ok()) return st.status();
  State& s = **st;
  if (s.planner == nullptr) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "method %s is a G-MAPPO method: its UAVs act in their LearnerService, not in CentralAct",
        s.method.name));
  }
  if (Replay(s.central, request, response)) return absl::OkStatus();
  // Convert what is given (shapes checked here, the rest by the planner).
  const int n = s.num_agents;
  std::optional<Eigen::MatrixXd> obs, uav, users, rewards;
  std::optional<Eigen::VectorXd> state;
  if (Given(request.observations())) {
    absl::StatusOr<Eigen::MatrixXd> m = FromProtoDouble(request.observations(), "observations", s.obs_dim, n);
    if (!m.ok()) return m.status();
    obs = *std::move(m);
  }
  if (request.state_size() > 0) {
    absl::StatusOr<Eigen::VectorXd> v = FromProtoDouble(request.state(), "state", s.state_dim);
    if (!v.ok()) return v.status();
    state = *std::move(v);
  }
  if (Given(request.uav_positions())) {
    absl::StatusOr<Eigen::MatrixXd> m = FromProtoDouble(request.uav_positions(), "uav_positions", 3, n);
    if (!m.ok()) return m.status();
    uav = *std::move(m);
  }
  if (Given(request.user_positions())) {
    absl::StatusOr<Eigen::MatrixXd> m = FromProtoDouble(request.user_positions(), "user_positions", 3);
    if (!m.ok()) return m.status();
    users = Eigen::MatrixXd(m->topRows(2));
  }
  if (Given(request.rewards())) {
    absl::StatusOr<Eigen::MatrixXd> m = FromProtoDouble(request.rewards(), "rewards", env::kNumObjectives, n);
    if (!m.ok()) return m.status();
    rewards = *std::move(m);
  }
  const baselines::SwarmView view{.episode = request.episode(),
                                  .t = request.t(),
                                  .observations = obs ? &*obs : nullptr,
                                  .state = state ? &*state : nullptr,
                                  .uav_positions = uav ? &*uav : nullptr,
                                  .user_positions = users ? &*users : nullptr,
                                  .rewards = rewards ? &*rewards : nullptr};
  absl::StatusOr<baselines::PlannerStep> step =
      request.feedback_only() ? s.planner->Finish(view) : s.planner->Act(view);
  if (!step.ok()) return step.status();
  for (int a : step->actions) response->add_actions(a);
  response->set_updated(step->updated);
  Remember(&s.central, 0, request, *response);
  return absl::OkStatus();
}

absl::Status FederationService::Checkpoint(const pb::CheckpointRequest& request,
                                           pb::CheckpointResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<State*> st = Configured();
  if (!st.ok()) return st.status();
  State& s = **st;
  if (s.server.has_value()) {
    const int64_t interval = s.server->num_intervals();
    if (s.merge.id == interval) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "interval %d is open (its statistics are merged, its advantages not computed): "
          "checkpoint between intervals",
          interval));
    }
    response->set_state(s.server->Save());
    response->set_round(s.server->num_rounds());
    response->set_interval(interval);
    return absl::OkStatus();
  }
  if (request.resume()) {  // the planner with its random stream (K-means has nothing else)
    absl::StatusOr<std::string> state = s.planner->SaveState();
    if (!state.ok()) return state.status();
    response->set_state(*std::move(state));
    response->set_round(s.planner->num_updates());
    return absl::OkStatus();
  }
  if (!s.planner->learns()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "method %s learns nothing: it has no state to checkpoint", s.method.name));
  }
  absl::StatusOr<std::string> saved = s.planner->Save();
  if (!saved.ok()) return saved.status();
  response->set_state(*std::move(saved));
  response->set_round(s.planner->num_updates());
  return absl::OkStatus();
}

absl::Status FederationService::Restore(const pb::RestoreRequest& request,
                                        pb::RestoreResponse* response) {
  absl::MutexLock lock(&mu_);
  absl::StatusOr<State*> st = Configured();
  if (!st.ok()) return st.status();
  State& s = **st;
  if (s.server.has_value()) {
    if (absl::Status r = s.server->Restore(request.state()); !r.ok()) {
      return Prefixed(r, "state: ");
    }
    // The ids continue from the checkpoint's counters; the repeat cache belongs to the old state.
    s.merge = s.advantages = s.gradients = s.end_task = s.central = Applied();
    response->set_round(s.server->num_rounds());
    response->set_interval(s.server->num_intervals());
    return absl::OkStatus();
  }
  if (request.resume()) {
    if (absl::Status r = s.planner->RestoreState(request.state()); !r.ok()) {
      return Prefixed(r, "state: ");
    }
    s.central = Applied();
    response->set_round(s.planner->num_updates());
    return absl::OkStatus();
  }
  if (!s.planner->learns()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "method %s learns nothing: it has no state to restore", s.method.name));
  }
  if (absl::Status r = s.planner->Restore(request.state()); !r.ok()) return Prefixed(r, "state: ");
  s.central = Applied();
  response->set_round(s.planner->num_updates());
  return absl::OkStatus();
}

absl::Status FederationService::GetStatus(const pb::GetFederationStatusRequest& request,
                                          pb::FederationStatus* response) {
  absl::MutexLock lock(&mu_);
  response->set_configured(state_.has_value());
  if (!state_.has_value()) return absl::OkStatus();
  const State& s = *state_;
  response->set_method(s.method.name);
  response->set_num_agents(s.num_agents);
  if (s.server.has_value()) {
    response->set_rounds(s.server->num_rounds());
    response->set_intervals(s.server->num_intervals());
    response->set_num_anchors(s.server->anchors().size());
    response->set_ewc_tasks(s.server->ewc().num_tasks());
  }
  if (s.planner != nullptr) response->set_maddpg_updates(s.planner->num_updates());
  return absl::OkStatus();
}

std::string FederationService::GbsStateForTesting() {
  absl::MutexLock lock(&mu_);
  if (!state_.has_value() || !state_->server.has_value()) return "";
  return state_->server->Save();
}

}  // namespace scfl::services
