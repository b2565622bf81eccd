#include "services/common/channel_options.h"

#include <optional>
#include <string>

#include "absl/strings/str_cat.h"
#include "services/common/security.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/gbs_server.h"
#include "core/experiment/method.h"
#include "core/experiment/strategy.h"
#include "core/experiment/run_options.h"
#include "grpcpp/resource_quota.h"

namespace scfl::services {
namespace {

constexpr int64_t kDouble = 9;     // a packed double on the wire (8 bytes) with slack for tags
constexpr int64_t kPerEntry = 512; // per repeated message entry: ids, counts, diagnostics, tags
constexpr int64_t kFloor = 1ll << 20;  // the YAML of a config, a scenario, health: 1 MiB at least

}  // namespace

absl::StatusOr<int64_t> MaxMessageBytes(const experiment::RunConfig& config) {
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config.method);
  if (!method.ok()) return method.status();
  const experiment::RunOptions& run = config.run;
  const experiment::GbsServerOptions sizes = experiment::ServerOptionsOf(run);
  const int64_t n = run.env.num_uavs, k = sizes.num_objectives;
  const int64_t obs = sizes.obs_dim, state = sizes.state_dim;
  const int64_t steps = std::max<int64_t>(run.interval, run.env.horizon) + 1;
  const int64_t tasks = static_cast<int64_t>(run.chain.phases.size());
  int64_t max_users = 0;
  for (const auto& phase : run.chain.phases) {
    max_users = std::max<int64_t>(max_users, phase.users.num_users);
  }
  // The env: an interval's steps (GetSteps), each as Step answers it.
  const int64_t step_response = (n * obs + state + n * k + 4 * n + 8) * kDouble + kPerEntry;
  int64_t largest = steps * step_response;
  // The central planner's step (CentralAct): observations, state, positions, rewards.
  largest = std::max(largest, (obs * n + state + 3 * n + 3 * max_users + k * n) * kDouble + kPerEntry);
  int64_t checkpoint = 0;
  if (method->learner == experiment::LearnerKind::kMappo) {
    absl::StatusOr<experiment::GbsServer> server = experiment::GbsServer::Create(sizes, *method);
    if (!server.ok()) return server.status();
    const int64_t p = static_cast<int64_t>(server->actor_params().size());
    // A round's gradients (SubmitGradients), the Fishers of a task end (EndTask), an actor.
    largest = std::max(largest, n * (p * kDouble + kPerEntry));
    // An interval's states and every UAV's T x K rewards or advantages (ComputeAdvantages).
    largest = std::max(largest, state * steps * kDouble + n * (steps * k * kDouble + kPerEntry));
    // The checkpoint grows by at most an anchor, an EWC Fisher and an EWC anchor per task.
    checkpoint = static_cast<int64_t>(server->Save().size()) + tasks * (3 * p * 8 + kPerEntry);
  } else if (experiment::Learns(*method)) {
    absl::StatusOr<std::string> initial = experiment::InitialCheckpoint(run, *method);
    if (!initial.ok()) return initial.status();
    // Fed-MADDPG: its replay memory fills up to capacity (per transition: observations and next
    // observations, states and next states, actions, rewards).
    const int64_t transition = (2 * n * obs + 2 * state + n + k * n + 8) * 8;
    checkpoint = static_cast<int64_t>(initial->size()) +
                 static_cast<int64_t>(run.maddpg.replay_capacity) * transition;
  }
  largest = std::max(largest, checkpoint);
  return std::max(kFloor, largest + largest / 4 + (64 << 10));
}

void ApplyClientLimits(const ChannelLimits& limits, grpc::ChannelArguments* args) {
  const int bytes = static_cast<int>(std::min<int64_t>(limits.max_message_bytes, INT32_MAX));
  args->SetMaxReceiveMessageSize(bytes);
  args->SetMaxSendMessageSize(bytes);
  args->SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, static_cast<int>(kKeepaliveTime.count()));
  args->SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, static_cast<int>(kKeepaliveTimeout.count()));
  // Pings only while a call is open: an idle channel costs nothing and is not GOAWAYed.
  args->SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 0);
  args->SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
}

int64_t ServerMemoryQuotaBytes(const ChannelLimits& limits) {
  if (limits.max_buffered_bytes > 0) return limits.max_buffered_bytes;
  return std::max<int64_t>(256ll << 20, 2 * limits.max_message_bytes + (64ll << 20));
}

void ApplyServerLimits(const ChannelLimits& limits, grpc::ServerBuilder* builder) {
  const int bytes = static_cast<int>(std::min<int64_t>(limits.max_message_bytes, INT32_MAX));
  builder->SetMaxReceiveMessageSize(bytes);
  builder->SetMaxSendMessageSize(bytes);
  builder->AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, static_cast<int>(kKeepaliveTime.count()));
  builder->AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS,
                              static_cast<int>(kKeepaliveTimeout.count()));
  builder->AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  builder->AddChannelArgument(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  // The clients' keepalive pings (every kKeepaliveTime) are welcome; faster ones are abuse.
  builder->AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS,
                              static_cast<int>(kKeepaliveTime.count() / 2));
  builder->AddChannelArgument(GRPC_ARG_MAX_CONCURRENT_STREAMS, limits.max_streams_per_connection);
  grpc::ResourceQuota quota("scfl");
  quota.SetMaxThreads(limits.max_threads);
  quota.Resize(static_cast<size_t>(ServerMemoryQuotaBytes(limits)));
  builder->SetResourceQuota(quota);
}

// --- StreamWatchdog ----------------------------------------------------------------------------

StreamWatchdog& StreamWatchdog::Global() {
  static StreamWatchdog* watchdog = new StreamWatchdog();
  return *watchdog;
}

int64_t StreamWatchdog::NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

StreamWatchdog::StreamWatchdog() {
  thread_ = std::thread([this] { Loop(); });
  thread_.detach();  // lives as long as the process
}

std::unique_ptr<StreamWatchdog::Registration> StreamWatchdog::Watch(grpc::ServerContext* context,
                                                                     std::string* why) {
  // Whose stream: the driver's (or any caller of a plaintext server, where every caller may do
  // everything) or a learner's, decided from this call's own token (CallerOf).
  const std::optional<Principal> caller = context != nullptr ? CallerOf(*context) : std::nullopt;
  const bool learner = caller && caller->kind == Principal::Kind::kLearner;
  const std::string key = learner ? caller->Name() : "";
  const int max = max_streams_.load();
  const int learners_max = LearnersMax(max), per_learner = PerLearnerMax(max);
  absl::MutexLock lock(&mu_);
  std::string reason;
  if (static_cast<int64_t>(entries_.size()) >= max) {
    reason = absl::StrCat(max, " streams are open, the most this process serves at once "
                               "(--max-open-streams)");
  } else if (learner && learner_streams_ >= learners_max) {
    reason = absl::StrCat("the learners hold ", learner_streams_, " streams, the most they may hold "
                          "at once (half of --max-open-streams; the rest is the driver's)");
  } else if (learner && per_principal_[key] >= per_learner) {
    reason = absl::StrCat(key, " holds ", per_principal_[key], " streams, the most one learner may "
                          "hold at once (--max-open-streams / 8)");
  }
  if (!reason.empty()) {
    refused_.fetch_add(1);
    if (why != nullptr) *why = std::move(reason);
    return nullptr;
  }
  auto r = std::make_unique<Registration>();
  r->owner_ = this;
  entries_.emplace_back();
  r->it_ = std::prev(entries_.end());
  r->it_->context = context;
  r->it_->last_ms = NowMs();
  r->it_->principal = key;
  if (learner) {
    ++learner_streams_;
    ++per_principal_[key];
  }
  return r;
}

void StreamWatchdog::Registration::Touch() { it_->last_ms = NowMs(); }

int StreamWatchdog::open() {
  absl::MutexLock lock(&mu_);
  return static_cast<int>(entries_.size());
}

StreamWatchdog::Registration::~Registration() {
  if (owner_ == nullptr) return;
  absl::MutexLock lock(&owner_->mu_);
  if (!it_->principal.empty()) {
    --owner_->learner_streams_;
    if (--owner_->per_principal_[it_->principal] <= 0) owner_->per_principal_.erase(it_->principal);
  }
  owner_->entries_.erase(it_);
}

void StreamWatchdog::Loop() {
  while (true) {
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
    const int64_t now = NowMs(), idle = idle_ms_.load();
    absl::MutexLock lock(&mu_);
    for (Registration::Entry& e : entries_) {
      if (!e.cancelled && now - e.last_ms.load() > idle) {
        e.cancelled = true;
        e.context->TryCancel();
        cancelled_.fetch_add(1);
      }
    }
  }
}

}  // namespace scfl::services
