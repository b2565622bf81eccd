// Algorithm 1's lines are cited as "l. N", numbered from "for task T" (l. 1): l. 2 episodes,
// l. 3-7 trajectory sampling, l. 8-9 reward normalisation, l. 10-12 critic and GAE, l. 13-16
// Stage 1 and upload, l. 17-19 Stage 2, l. 20-23 Stage 3, l. 24 update and broadcast, l. 25 the
// anchor of the task.
#include "core/experiment/loop.h"

#include <algorithm>
#include <optional>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"

namespace scfl::experiment {
namespace {

absl::Status Context(const absl::Status& s, const std::string& what) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(what, ": ", s.message()));
}

class Loop {
 public:
  Loop(const RunOptions& options, const MethodSpec& method, const LoopPorts& ports,
       const LoopHooks& hooks, const LoopStart& start)
      : o_(options),
        method_(method),
        ports_(ports),
        hooks_(hooks),
        first_episode_(start.first_episode),
        steps_done_(start.steps_done),
        roster_(options.env.num_uavs, QuorumOf(options)) {}

  absl::Status Run() {
    const env::TaskChain& chain = o_.chain;
    const int copies = ports_.env->copies();
    // l. 1-2: every task, every episode; with E env copies the episodes of a group of E run
    // together (copy c on the group's episode e + c), their rows written in episode order.
    for (int e = first_episode_; e < chain.total_episodes(); e += copies) {
      const env::PhaseSpec& phase = chain.phases[chain.PhaseOf(e)];
      rows_.assign(copies, EpisodeRow{});
      for (int c = 0; c < copies; ++c) {
        EpisodeRow& row = rows_[c];
        row.method = method_.name;
        row.seed = o_.seed;
        row.phase = phase.name;
        row.episode = e + c;
        row.episode_in_phase = chain.EpisodeInPhase(e + c);
        row.num_users = phase.users.num_users;
      }
      const bool last_of_phase = rows_.back().episode_in_phase == phase.episodes - 1;
      if (absl::Status s = ports_.env->Reset(e); !s.ok()) return Context(s, "env reset");
      absl::Status s = ports_.planner != nullptr ? CentralEpisode(last_of_phase, &rows_[0])
                                                 : MappoEpisode(last_of_phase);
      if (!s.ok()) return s;
      for (EpisodeRow& row : rows_) {
        FinishEpisode(steps_in_episode_, &row);
        if (hooks_.on_episode) {
          if (absl::Status h = hooks_.on_episode(row); !h.ok()) return h;
        }
      }
    }
    return absl::OkStatus();
  }

 private:
  // Takes env step t and adds it to the row (the planners: one env copy).
  absl::Status Step(int t, const std::vector<int>& actions, EpisodeRow* row) {
    if (absl::Status s = ports_.env->Step(t, actions); !s.ok()) return Context(s, "env step");
    AddStep(ports_.env->view(0).last, row);
    ++steps_done_;
    ++steps_in_episode_;
    if (hooks_.on_step) hooks_.on_step(row->episode, t);
    return absl::OkStatus();
  }

  // The group's episodes (rows_), every interval federated over all E copies' samples; its rounds
  // are counted in the group's first row.
  absl::Status MappoEpisode(bool last_of_phase) {
    AgentsPort& agents = *ports_.agents;
    EnvPort& env = *ports_.env;
    const int horizon = o_.env.horizon;
    const int copies = env.copies();
    const int span = o_.interval + 1;  // a copy's columns in states_
    steps_in_episode_ = 0;
    episode_ = rows_[0].episode;
    int t = 0;
    while (t < horizon) {
      if (absl::Status s = Rejoin(); !s.ok()) return s;
      const int max_steps = std::min(o_.interval, horizon - t);
      // The interval's global states s(t0) .. s(t) of every copy as columns, copy c's from column
      // c (interval + 1): its first state, then every step's (held across intervals, so a step
      // allocates nothing).
      const int state_dim = static_cast<int>(env.view(0).last.state.size());
      if (states_.rows() != state_dim || states_.cols() != copies * span) {
        states_.resize(state_dim, copies * span);
      }
      for (int c = 0; c < copies; ++c) {
        states_.col(c * span) = env.view(c).last.state.cast<nn::Scalar>();
      }
      int taken = 0;
      bool done = false;
      // l. 3-7: up to `interval` steps of decentralised sampling, every UAV storing its
      // transitions locally (an absent UAV hovers).
      Dropouts dropped;
      if (absl::Status s = agents.Rollout(
              env, t, max_steps, roster_.present_ids(),
              [&]() -> absl::Status {
                if (taken == max_steps) return absl::InternalError("rollout: too many steps");
                ++taken;
                for (int c = 0; c < copies; ++c) {
                  const env::StepResult& r = env.view(c).last;
                  AddStep(r, &rows_[c]);
                  states_.col(c * span + taken) = r.state.cast<nn::Scalar>();
                  done = r.done;
                  if (hooks_.on_step) hooks_.on_step(rows_[c].episode, t);
                }
                ++t;
                steps_done_ += copies;
                ++steps_in_episode_;
                return absl::OkStatus();
              },
              &dropped);
          !s.ok()) {
        return Context(s, "rollout");
      }
      if (absl::Status s = Absorb("rollout", dropped); !s.ok()) return s;
      if (taken == 0) return absl::InternalError("rollout: no step taken");
      // l. 8-25: the federation of the interval (the task's end after its last interval).
      const bool episode_end = done || t == horizon;
      if (copies == 1) {
        interval_states_ = states_.leftCols(taken + 1);  // no allocation while T repeats
      } else {
        interval_states_.resize(state_dim, copies * (taken + 1));
        for (int c = 0; c < copies; ++c) {
          interval_states_.middleCols(c * (taken + 1), taken + 1) =
              states_.middleCols(c * span, taken + 1);
        }
      }
      if (absl::Status s = Federate(episode_end && last_of_phase, &rows_[0]); !s.ok()) return s;
      if (done) return absl::OkStatus();
    }
    return absl::FailedPreconditionError(
        absl::StrCat("env: episode ", rows_[0].episode, " did not end within the horizon ", horizon));
  }

  // Quorum and rejoin: the agents a call lost drop out (absent for the rest of the interval); the
  // run goes on while the quorum holds.
  absl::Status Absorb(const char* call, const Dropouts& dropped) {
    for (const Dropout& d : dropped) {
      roster_.Drop(d.id);
      if (hooks_.on_membership) {
        hooks_.on_membership(MembershipEvent{.episode = episode_,
                                             .id = d.id,
                                             .joined = false,
                                             .call = call,
                                             .why = d.why,
                                             .present = roster_.num_present(),
                                             .quorum = roster_.quorum()});
      }
    }
    return roster_.CheckQuorum(call, episode_, dropped);
  }

  // At an interval's start: every absent agent that may be back rejoins with the current global
  // actor; one that cannot yet stays absent.
  absl::Status Rejoin() {
    for (int id : roster_.absent_ids()) {
      if (!ports_.agents->MayRejoin(id)) continue;
      absl::StatusOr<JoinState> join = ports_.server->Join(id);
      if (!join.ok()) return Context(join.status(), "join");
      if (!ports_.agents->Rejoin(id, *join).ok()) continue;
      roster_.Join(id);
      if (hooks_.on_membership) {
        hooks_.on_membership(MembershipEvent{.episode = episode_,
                                             .id = id,
                                             .joined = true,
                                             .call = "rejoin",
                                             .present = roster_.num_present(),
                                             .quorum = roster_.quorum()});
      }
    }
    return absl::OkStatus();
  }

  // The interval in interval_states_ (state_dim x E (T + 1)); `row` is the group's first.
  absl::Status Federate(bool end_task, EpisodeRow* row) {
    AgentsPort& agents = *ports_.agents;
    ServerPort& server = *ports_.server;
    Dropouts dropped;
    // l. 8-9: GDPO statistics merged at the GBS, rewards z-scored with them (eq. 17).
    absl::StatusOr<PerAgent<IntervalStats>> local =
        agents.RewardStats(roster_.present_ids(), &dropped);
    if (!local.ok()) return Context(local.status(), "reward statistics");
    if (absl::Status s = Absorb("reward statistics", dropped); !s.ok()) return s;
    absl::StatusOr<IntervalStats> global = server.MergeStats(*local);
    if (!global.ok()) return Context(global.status(), "merge statistics");
    dropped.clear();
    absl::StatusOr<PerAgent<nn::Matrix>> rewards =
        agents.Normalise(roster_.present_ids(), *global, &dropped);
    if (!rewards.ok()) return Context(rewards.status(), "normalise rewards");
    if (absl::Status s = Absorb("normalise rewards", dropped); !s.ok()) return s;
    // l. 10-12: the critic's fit and the vector GAE on the interval's global states. Episode ends
    // are time limits: bootstrap from the final state (done = false).
    absl::StatusOr<AdvantageSummary> adv =
        server.ComputeAdvantages(interval_states_, *rewards, false);
    if (!adv.ok()) return Context(adv.status(), "advantages");
    if (hooks_.on_advantages) hooks_.on_advantages(*adv);
    const rl::RoundSchedule schedule = ScheduleAt(o_, row->episode, steps_done_);
    dropped.clear();
    absl::StatusOr<int> num_batches = agents.SetAdvantages(
        PerAgent<nn::Matrix>{.ids = rewards->ids, .values = std::move(adv->advantages)}, schedule,
        o_.minibatch, &dropped);
    if (!num_batches.ok()) return Context(num_batches.status(), "set advantages");
    if (absl::Status s = Absorb("set advantages", dropped); !s.ok()) return s;
    // Every (epoch, minibatch) is one federated round, over the agents that answer it.
    std::optional<nn::Vector> broadcast;  // the new actor, delivered with the next call
    std::vector<align::ClientUpdate> uploads;
    std::vector<LocalDiagnostics> diagnostics;
    for (int epoch = 0; epoch < o_.epochs; ++epoch) {
      for (int b = 0; b < *num_batches; ++b) {
        // l. 13-16: objective-wise gradients, Stage 1, upload of g_i.
        dropped.clear();
        if (absl::Status s = agents.ComputeUpdates(roster_.present_ids(), epoch, b,
                                                   broadcast ? &*broadcast : nullptr, &uploads,
                                                   &diagnostics, &dropped);
            !s.ok()) {
          return Context(s, "learner update");
        }
        if (absl::Status s = Absorb("learner update", dropped); !s.ok()) return s;
        // l. 17-24: Stage 2, Stage 3, the update of theta; broadcast.
        absl::StatusOr<RoundResult> round = server.ApplyRound(uploads, diagnostics);
        if (!round.ok()) return Context(round.status(), "round");
        broadcast = std::move(round->actor_params);
        ++row->rounds;
        if (hooks_.on_round) {
          if (absl::Status s = hooks_.on_round(row->episode, row->phase, round->summary);
              !s.ok()) {
            return s;
          }
        }
      }
    }
    if (end_task) {
      // l. 25: the task's anchor (Stage 3) or EWC consolidation, then the checkpoint.
      PerAgent<align::DiagonalFisher> fishers;
      if (method_.ewc) {
        dropped.clear();
        absl::StatusOr<PerAgent<align::DiagonalFisher>> f =
            agents.Fishers(roster_.present_ids(), broadcast ? &*broadcast : nullptr, &dropped);
        if (!f.ok()) return Context(f.status(), "fisher");
        if (absl::Status s = Absorb("fisher", dropped); !s.ok()) return s;
        fishers = *std::move(f);
        broadcast.reset();
      }
      absl::StatusOr<TaskEndSummary> end = server.EndTask(row->phase, fishers);
      if (!end.ok()) return Context(end.status(), "end task");
      absl::StatusOr<std::string> checkpoint = server.Checkpoint();
      if (!checkpoint.ok()) return Context(checkpoint.status(), "checkpoint");
      if (hooks_.on_task_end) {
        if (absl::Status s = hooks_.on_task_end(row->phase, &*end, *checkpoint); !s.ok()) return s;
      }
    }
    dropped.clear();
    if (absl::Status s =
            agents.EndInterval(roster_.present_ids(), broadcast ? &*broadcast : nullptr, &dropped);
        !s.ok()) {
      return Context(s, "end interval");
    }
    return Absorb("end interval", dropped);
  }

  absl::Status CentralEpisode(bool last_of_phase, EpisodeRow* row) {
    PlannerPort& planner = *ports_.planner;
    const int horizon = o_.env.horizon;
    steps_in_episode_ = 0;
    const EnvView& view = ports_.env->view(0);
    for (int t = 0; t < horizon; ++t) {
      baselines::SwarmView sv{.episode = row->episode,
                              .t = t,
                              .observations = &view.last.observations,
                              .state = &view.last.state,
                              .uav_positions = &view.uav_positions,
                              .user_positions = t == 0 ? &view.user_positions : nullptr,
                              .rewards = t == 0 ? nullptr : &view.last.rewards};
      absl::StatusOr<baselines::PlannerStep> step = planner.Act(sv);
      if (!step.ok()) return Context(step.status(), "planner");
      row->rounds += step->updated ? 1 : 0;
      if (static_cast<int>(step->actions.size()) != o_.env.num_uavs) {
        return absl::InternalError(absl::StrCat("planner: ", step->actions.size(),
                                                " actions for ", o_.env.num_uavs, " UAVs"));
      }
      if (absl::Status s = Step(t, step->actions, row); !s.ok()) return s;
      if (view.last.done) break;
    }
    if (!view.last.done) {
      return absl::FailedPreconditionError(absl::StrCat(
          "env: episode ", row->episode, " did not end within the horizon ", horizon));
    }
    // The last step's outcome (Fed-MADDPG stores it and updates).
    absl::StatusOr<baselines::PlannerStep> last = planner.Finish(
        baselines::SwarmView{.episode = row->episode,
                             .t = horizon,
                             .observations = &view.last.observations,
                             .state = &view.last.state,
                             .uav_positions = &view.uav_positions,
                             .rewards = &view.last.rewards});
    if (!last.ok()) return Context(last.status(), "planner");
    row->rounds += last->updated ? 1 : 0;
    if (!last_of_phase) return absl::OkStatus();
    std::string checkpoint;
    if (planner.learns()) {
      absl::StatusOr<std::string> saved = planner.Save();
      if (!saved.ok()) return Context(saved.status(), "checkpoint");
      checkpoint = *std::move(saved);
    }
    if (hooks_.on_task_end) return hooks_.on_task_end(row->phase, nullptr, checkpoint);
    return absl::OkStatus();
  }

  const RunOptions& o_;
  const MethodSpec& method_;
  const LoopPorts& ports_;
  const LoopHooks& hooks_;
  int first_episode_ = 0;
  int64_t steps_done_ = 0;  // env steps over the chain, for the schedule (ScheduleAt)
  int steps_in_episode_ = 0;
  int episode_ = 0;             // the running chain episode
  Roster roster_;               // the agents present (quorum and rejoin)
  std::vector<EpisodeRow> rows_;  // the running group's rows, one per env copy
  nn::Matrix states_;           // state_dim x E (interval + 1): the running interval's states
  nn::Matrix interval_states_;  // the federated interval's states, as the server takes them
};

}  // namespace

absl::Status RunLoop(const RunOptions& options, const MethodSpec& method, const LoopPorts& ports,
                     const LoopHooks& hooks, const LoopStart& start) {
  if (start.first_episode < 0 || start.first_episode > options.chain.total_episodes() ||
      start.steps_done < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "RunLoop: start at episode ", start.first_episode, " (", start.steps_done,
        " steps done) is outside the chain of ", options.chain.total_episodes(), " episodes"));
  }
  if (ports.env == nullptr) return absl::InvalidArgumentError("RunLoop: no env port");
  const int copies = ports.env->copies();
  if (copies < 1 || start.first_episode % copies != 0 ||
      (ports.planner != nullptr && copies != 1)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "RunLoop: start at episode ", start.first_episode, " with ", copies,
        " env copies (a group of training.rollout_envs episodes starts at a multiple of it; a "
        "planner steps one copy)"));
  }
  const bool central = ports.planner != nullptr;
  if (central == (ports.agents != nullptr || ports.server != nullptr) ||
      (!central && (ports.agents == nullptr || ports.server == nullptr))) {
    return absl::InvalidArgumentError(
        "RunLoop: give either the agents and the server (G-MAPPO) or a planner");
  }
  Loop loop(options, method, ports, hooks, start);
  return loop.Run();
}

}  // namespace scfl::experiment
