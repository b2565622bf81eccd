#include "services/platform/run.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <iomanip>
#include <map>
#include <memory>
#include <ostream>
#include <sstream>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/atomic_file.h"
#include "core/common/background_writer.h"
#include "core/experiment/config.h"
#include "core/experiment/resume.h"
#include "core/experiment/evaluation.h"
#include "core/experiment/method.h"
#include "core/experiment/results.h"
#include "core/experiment/roster.h"
#include "services/common/convert.h"
#include "services/common/metrics.h"
#include "services/common/server.h"
#include "core/experiment/embedded.h"
#include "core/experiment/loop.h"
#include "core/experiment/strategy.h"
#include "services/common/clients.h"
#include "services/platform/remote_ports.h"
#include "services/platform/dev_credentials.h"
#include "services/platform/launcher.h"
#include "services/common/channel_options.h"
#include "services/platform/progress.h"

namespace scfl::services {
namespace {

using Clock = std::chrono::steady_clock;

// The services of a distributed run: processes and their clients.
struct Distributed {
  std::vector<std::unique_ptr<ServiceProcess>> processes;  // env, federation, learners
  std::unique_ptr<EnvClient> env;
  std::unique_ptr<FederationClient> federation;
  std::vector<std::unique_ptr<LearnerClient>> learners;

  // "; learner 2 (pid N) was killed by signal 9 (Killed)" for every process that has ended. Called
  // after a failure: a killed peer's sockets close before it can be reaped, so this waits up to
  // 1 s for some process to be seen dead.
  std::string Casualties() {
    for (int i = 0; i < 50; ++i) {
      bool any = false;
      for (auto& p : processes) any = any || !p->ExitDescription().empty();
      if (any || processes.empty()) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    std::string out;
    for (auto& p : processes) {
      const std::string how = p->ExitDescription();
      if (!how.empty()) absl::StrAppend(&out, "; ", p->name(), " (pid ", p->pid(), ") ", how);
    }
    return out;
  }
};

// A channel to a service once it is reachable; DeadlineExceeded naming it after `wait`.
absl::StatusOr<std::shared_ptr<grpc::Channel>> Connect(const std::string& name,
                                                       const std::string& address,
                                                       const ChannelConfig& config,
                                                       std::chrono::milliseconds wait) {
  std::shared_ptr<grpc::Channel> channel = MakeChannel(address, config);
  if (absl::Status s = WaitConnected(channel, name + " at " + address, wait); !s.ok()) return s;
  return channel;
}

constexpr std::chrono::milliseconds kRemoteWait{30'000};

// Connects the clients to services already running at the given addresses.
absl::Status ConnectRemote(const PlatformOptions& o, int num_learners, const ChannelConfig& config,
                           const ClientTimeouts& learner_timeouts, Distributed* d) {
  if (o.env_address.empty() || o.federation_address.empty()) {
    return absl::InvalidArgumentError("remote mode needs --env-address and --federation-address");
  }
  if (static_cast<int>(o.learner_addresses.size()) != num_learners) {
    return absl::InvalidArgumentError(absl::StrCat("remote mode needs ", num_learners,
                                                   " --learner-address (one per UAV), got ",
                                                   o.learner_addresses.size()));
  }
  absl::StatusOr<std::shared_ptr<grpc::Channel>> env =
      Connect("env", o.env_address, config, kRemoteWait);
  if (!env.ok()) return env.status();
  d->env = std::make_unique<EnvClient>(*env, "env at " + o.env_address);
  absl::StatusOr<std::shared_ptr<grpc::Channel>> fed =
      Connect("federation", o.federation_address, config, kRemoteWait);
  if (!fed.ok()) return fed.status();
  d->federation = std::make_unique<FederationClient>(*fed, "federation at " + o.federation_address);
  for (int i = 0; i < num_learners; ++i) {
    const std::string name = absl::StrCat("learner ", i);
    absl::StatusOr<std::shared_ptr<grpc::Channel>> l =
        Connect(name, o.learner_addresses[i], config, kRemoteWait);
    if (!l.ok()) return l.status();
    d->learners.push_back(std::make_unique<LearnerClient>(
        *l, name + " at " + o.learner_addresses[i], learner_timeouts));
  }
  return absl::OkStatus();
}

// Starts the services on loopback: with the run's throw-away credentials `creds` (mutual TLS, the
// token table; each learner its own token) or, when creds is null, plaintext (--insecure).
absl::Status StartDistributed(const std::string& bin_dir, int num_learners,
                              const DevCredentials* creds, const ChannelConfig& config,
                              const ClientTimeouts& learner_timeouts, Distributed* d) {
  std::vector<std::string> args = {"--listen", "127.0.0.1:0", "--metrics-port", "0",
                                   "--max-message-bytes",
                                   std::to_string(config.limits.max_message_bytes)};
  if (creds == nullptr) args.push_back("--insecure");
  // Each process gets its own principal's files only (DevCredentials::ServiceArgs, issue 24).
  auto start = [&](const std::string& name, const std::string& binary,
                   const std::string& principal) -> absl::Status {
    std::vector<std::string> own = args;
    if (creds != nullptr) {
      const std::vector<std::string> files = creds->ServiceArgs(principal);
      own.insert(own.end(), files.begin(), files.end());
    }
    absl::StatusOr<std::unique_ptr<ServiceProcess>> p =
        ServiceProcess::Start(name, bin_dir + "/" + binary, own);
    if (!p.ok()) return p.status();
    d->processes.push_back(*std::move(p));
    return absl::OkStatus();
  };
  if (absl::Status s = start("env", "scfl-env", "env"); !s.ok()) return s;
  if (absl::Status s = start("federation", "scfl-federation", "federation"); !s.ok()) return s;
  for (int i = 0; i < num_learners; ++i) {
    if (absl::Status s = start(absl::StrCat("learner ", i), "scfl-learner", absl::StrCat("learner-", i));
        !s.ok()) {
      return s;
    }
  }
  for (size_t k = 0; k < d->processes.size(); ++k) {
    const ServiceProcess& p = *d->processes[k];
    absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
        Connect(p.name(), p.address(), config, std::chrono::milliseconds(10'000));
    if (!channel.ok()) return channel.status();
    const std::string name = absl::StrCat(p.name(), " at ", p.address());
    if (k == 0) {
      d->env = std::make_unique<EnvClient>(*channel, name);
    } else if (k == 1) {
      d->federation = std::make_unique<FederationClient>(*channel, name);
    } else {
      d->learners.push_back(std::make_unique<LearnerClient>(*channel, name, learner_timeouts));
    }
  }
  return absl::OkStatus();
}

// How the driver reaches the services: the message bound (--max-message-bytes, else derived from
// the config) and the credentials: a distributed run's throw-away ones (created into *creds) unless
// --insecure; in remote mode the given certificate and token unless --insecure.
absl::StatusOr<ChannelConfig> DriverChannel(const PlatformOptions& o,
                                            const experiment::RunConfig& config,
                                            const experiment::MethodSpec& method,
                                            std::unique_ptr<DevCredentials>* creds) {
  ChannelConfig channel;
  if (o.max_message_bytes > 0) {
    channel.limits.max_message_bytes = o.max_message_bytes;
  } else {
    absl::StatusOr<int64_t> bytes = MaxMessageBytes(config);
    if (!bytes.ok()) return bytes.status();
    channel.limits.max_message_bytes = *bytes;
  }
  ClientSecurity security;
  security.insecure = o.insecure;
  if (o.insecure && (!o.tls.empty() || !o.token_file.empty())) {
    return absl::InvalidArgumentError("--insecure cannot be combined with --tls-* or --token-file");
  }
  if (!o.insecure && o.mode == RunMode::kDistributed) {
    if (!o.tls.empty() || !o.token_file.empty()) {
      return absl::InvalidArgumentError(
          "distributed mode makes its own credentials: --tls-* and --token-file are for --mode "
          "remote");
    }
    absl::StatusOr<std::unique_ptr<DevCredentials>> c =
        DevCredentials::Create(experiment::UsesAgents(method) ? config.run.env.num_uavs : 0);
    if (!c.ok()) return c.status();
    *creds = *std::move(c);
    security.tls = (*creds)->tls();
    security.token = (*creds)->driver_token();
  } else if (!o.insecure) {
    security.tls = o.tls;
    if (o.token_file.empty()) {
      return absl::InvalidArgumentError(
          "remote mode needs --token-file (the driver's token) with --tls-cert, --tls-key and "
          "--tls-ca, or --insecure");
    }
    absl::StatusOr<std::string> token = ReadTokenFile(o.token_file);
    if (!token.ok()) return token.status();
    security.token = *token;
  }
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> credentials =
      MakeChannelCredentials(security);
  if (!credentials.ok()) return credentials.status();
  channel.credentials = *credentials;
  return channel;
}

// The embedded env port with the step latency recorded (Metrics::RecordEnvStep), as the env
// service records it in the other modes.
class TimedEnv final : public experiment::EnvPort {
 public:
  TimedEnv(experiment::EnvPort* env, Metrics* metrics) : env_(env), metrics_(metrics) {}
  absl::Status Reset(int episode) override { return env_->Reset(episode); }
  absl::Status Step(int t, const std::vector<int>& actions) override {
    const Clock::time_point start = Clock::now();
    absl::Status s = env_->Step(t, actions);
    if (s.ok()) metrics_->RecordEnvStep(std::chrono::duration<double>(Clock::now() - start).count());
    return s;
  }
  int copies() const override { return env_->copies(); }
  const experiment::EnvView& view(int copy) const override { return env_->view(copy); }

 private:
  experiment::EnvPort* env_;
  Metrics* metrics_;
};

}  // namespace

namespace {

// A config text as the resolved config this build reads it as (ToYaml of its parse; "" when it
// does not parse): a run folder written before a key existed resumes with that key's default.
std::string Resolved(const std::string& yaml) {
  absl::StatusOr<experiment::RunConfig> c = experiment::ParseRunConfig(yaml);
  return c.ok() ? experiment::ToYaml(*c) : "";
}

// The folder's config.yaml, or "" when it has none.
std::string ReadText(const std::string& path, bool* ok) {
  std::ifstream in(path, std::ios::binary);
  *ok = static_cast<bool>(in);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

int RunPlatform(const PlatformOptions& options, std::ostream& out, std::ostream& err) {
  TuneProcess();
  const bool resuming = !options.resume_dir.empty();
  if (resuming && options.overwrite) {
    err << "scfl run: --resume and --overwrite exclude each other\n";
    return 2;
  }
  if (resuming && !options.out_dir.empty() && options.out_dir != options.resume_dir) {
    err << "scfl run: --resume " << options.resume_dir << " continues that folder; --out "
        << options.out_dir << " names another\n";
    return 2;
  }
  std::string folder_yaml;
  if (resuming) {
    bool ok = false;
    folder_yaml = ReadText(options.resume_dir + "/config.yaml", &ok);
    if (!ok) {
      err << "scfl run: --resume " << options.resume_dir
          << ": holds no run to resume (no config.yaml)\n";
      return 2;
    }
  }
  // 1. The config, checked before anything starts.
  const std::string config_path =
      resuming && options.config_path.empty() ? options.resume_dir + "/config.yaml"
                                              : options.config_path;
  std::vector<std::string> overrides = options.overrides;
  if (options.seed) overrides.push_back(absl::StrCat("run.seed=", *options.seed));
  if (options.method) overrides.push_back(absl::StrCat("run.method=", *options.method));
  absl::StatusOr<experiment::RunConfig> config = experiment::LoadRunConfig(config_path, overrides);
  if (!config.ok()) {
    err << "scfl run: " << config_path << ": " << config.status().message() << "\n";
    return 2;
  }
  absl::StatusOr<experiment::MethodSpec> method = experiment::FindMethod(config->method);
  if (!method.ok()) {
    err << "scfl run: " << method.status().message() << "\n";
    return 2;
  }
  const std::string yaml = experiment::ToYaml(*config);
  // The transport: the message bound of this config, and the driver's credentials (checked
  // before anything is written or started).
  std::unique_ptr<DevCredentials> creds;
  ChannelConfig channel;
  if (options.mode != RunMode::kEmbedded) {
    absl::StatusOr<ChannelConfig> c = DriverChannel(options, *config, *method, &creds);
    if (!c.ok()) {
      err << "scfl run: " << c.status().message() << "\n";
      return 2;
    }
    channel = *std::move(c);
  }
  const std::string dir = resuming               ? options.resume_dir
                          : options.out_dir.empty() ? absl::StrCat("runs/", config->method, "-seed",
                                                                   config->seed)
                                                    : options.out_dir;
  // The run folder: a run in it is never replaced or mixed with another silently.
  std::optional<experiment::ResumeState> resume;
  if (resuming) {
    if (yaml != Resolved(folder_yaml)) {
      err << "scfl run: --resume " << dir
          << ": the config given differs from the run's config.yaml (a resumed run continues "
             "with its own config: drop --config and --set)\n";
      return 2;
    }
    bool ok = false;
    const std::string bytes = ReadText(dir + "/" + experiment::kResumeStateFile, &ok);
    if (ok) {
      absl::StatusOr<experiment::ResumeState> state = experiment::ParseResumeState(bytes, dir);
      if (!state.ok()) {
        err << "scfl run: --resume " << dir << ": " << state.status().message() << "\n";
        return 2;
      }
      if (Resolved(state->config_yaml) != yaml) {
        err << "scfl run: --resume " << dir
            << ": its resume state was written with another config than its config.yaml\n";
        return 2;
      }
      if (state->next_episode >= config->run.chain.total_episodes()) {
        out << "scfl run: " << dir << " is complete (" << state->next_episode
            << " episodes); nothing to resume\n";
        return 0;
      }
      resume = *std::move(state);
    } else {
      out << "resume: " << dir << " has no resume state yet; the run starts again from its first "
          << "episode\n";
    }
  } else {
    std::error_code ec;
    if (std::filesystem::exists(dir, ec) && !std::filesystem::is_directory(dir, ec)) {
      err << "scfl run: --out " << dir << ": exists and is not a folder\n";
      return 2;
    }
    std::string found;
    if (!options.overwrite && experiment::HoldsRun(dir, &found)) {
      err << "scfl run: --out " << dir << " already holds a run (" << found
          << "); give --resume " << dir << " to continue it or --overwrite to replace it\n";
      return 2;
    }
  }
  // 2. Metrics, before the run folder is written: a busy --metrics-port changes nothing on disk.
  Metrics metrics;
  std::unique_ptr<MetricsEndpoint> endpoint;
  if (options.metrics_port >= 0) {
    absl::StatusOr<std::unique_ptr<MetricsEndpoint>> e =
        MetricsEndpoint::Start(options.metrics_host, options.metrics_port, &metrics);
    if (!e.ok()) {
      err << "scfl run: --metrics-port " << options.metrics_port << ": " << e.status().message()
          << "\n";
      return 2;
    }
    endpoint = *std::move(e);
    out << "metrics: http://" << options.metrics_host << ":" << endpoint->port() << "/metrics\n"
        << std::flush;
  }

  // 3. The ports of the loop: the core objects (embedded) or the services' clients.
  const int n = config->run.env.num_uavs;
  const bool agents = experiment::UsesAgents(*method);
  Distributed distributed;
  std::unique_ptr<experiment::EmbeddedRun> embedded;
  std::unique_ptr<RemotePorts> remote;
  std::unique_ptr<TimedEnv> timed_env;
  experiment::LoopPorts ports;
  if (options.mode == RunMode::kEmbedded) {
    absl::StatusOr<std::unique_ptr<experiment::EmbeddedRun>> e =
        experiment::EmbeddedRun::Create(config->run, *method);
    if (!e.ok()) {
      err << "scfl run: " << e.status().message() << "\n";
      return 1;
    }
    embedded = *std::move(e);
    if (resume.has_value()) {
      if (absl::Status s = embedded->RestoreState(resume->components); !s.ok()) {
        err << "scfl run: --resume " << dir << ": " << s.message() << "\n";
        return 2;
      }
    }
    ports = embedded->ports();
    // The env step latency, as the env service records it in the other modes.
    timed_env = std::make_unique<TimedEnv>(ports.env, &metrics);
    ports.env = timed_env.get();
  } else {
    const std::string bin_dir = options.bin_dir.empty() ? ExecutableDir() : options.bin_dir;
    // Quorum and rejoin: a learner has federation.learner_deadline_s to answer each call.
    ClientTimeouts learner_timeouts;
    learner_timeouts.call = std::chrono::milliseconds(
        static_cast<int64_t>(config->federation.learner_deadline_s * 1000));
    const absl::Status s =
        options.mode == RunMode::kRemote
            ? ConnectRemote(options, agents ? n : 0, channel, learner_timeouts, &distributed)
            : StartDistributed(bin_dir, agents ? n : 0, creds.get(), channel, learner_timeouts,
                               &distributed);
    if (!s.ok()) {
      err << "scfl run: starting the services: " << s.message() << distributed.Casualties()
          << "\n";
      return 1;
    }
    for (const auto& p : distributed.processes) {
      out << p->name() << ": " << p->address() << " (pid " << p->pid() << ", metrics on "
          << p->metrics_port() << ")\n";
    }
    out << std::flush;
    ServiceSet set;
    set.env = distributed.env.get();
    set.federation = distributed.federation.get();
    for (auto& l : distributed.learners) set.learners.push_back(l.get());
    set.env_address = options.mode == RunMode::kRemote ? options.env_address
                                                        : distributed.processes[0]->address();
    set.learner_ready = [&distributed](int i) { return distributed.learners[i]->Ready(); };
    absl::StatusOr<std::unique_ptr<RemotePorts>> r = RemotePorts::Configure(*config, yaml, set);
    if (!r.ok()) {
      err << "scfl run: configuring the services: " << r.status().message()
          << distributed.Casualties() << "\n";
      return 1;
    }
    remote = *std::move(r);
    if (resume.has_value()) {
      if (absl::Status s = remote->RestoreState(resume->components); !s.ok()) {
        err << "scfl run: --resume " << dir << ": restoring the services: " << s.message()
            << distributed.Casualties() << "\n";
        return s.code() == absl::StatusCode::kInvalidArgument ? 2 : 1;
      }
    }
    ports = remote->ports();
  }

  // 4. The run folder, once every check has passed and the ports are up: created (config.yaml,
  // run.json, the logs' headers) or, resuming, reopened with its logs cut back to the state's.
  absl::StatusOr<experiment::RunFolder> folder =
      resume.has_value() ? experiment::RunFolder::Reopen(dir, *config, resume->logs)
                         : experiment::RunFolder::Create(dir, *config);
  if (!folder.ok()) {
    err << "scfl run: " << folder.status().message() << "\n";
    return 2;
  }
  metrics.SetRun(folder->dir());
  // Quorum and rejoin: which learners take part (the loop's on_membership below).
  std::vector<bool> present(agents ? n : 0, true);
  if (remote != nullptr && agents) {
    metrics.StartLearners(config->method, n, experiment::QuorumOf(config->run));
  }
  const experiment::LoopStart start_at =
      resume.has_value() ? experiment::LoopStart{resume->next_episode, resume->steps_done}
                         : experiment::LoopStart{};
  if (resume.has_value()) {
    out << "resume: " << dir << " from episode " << resume->next_episode << "\n" << std::flush;
  }

  // 5. Run the loop, writing the run folder as it goes.
  const int total = config->run.chain.total_episodes();
  Progress progress(err, options.progress, total);
  int64_t steps = 0;
  const Clock::time_point start = Clock::now();
  // The steps of each episode (with training.rollout_envs > 1 the E episodes of a group run
  // together and their rows come at its end), and the step rate since the last row that had new
  // steps.
  Clock::time_point rate_start = start;
  int64_t rate_steps = 0;
  double rate = 0;
  std::map<int, int64_t> episode_steps;
  // Quorum and rejoin: drop-outs and rejoins seen, and the first episode the folder can resume
  // from (its last resume state; -1: none yet).
  int dropouts = 0, rejoins = 0;
  int resumable_from = resume.has_value() ? resume->next_episode : -1;
  // The resume states' writes (and fsyncs) off the loop's thread: ~25-35 ms per episode here.
  BackgroundWriter state_writer;
  // Where Fed-MADDPG's replay log stands (embedded; none yet: the first state starts one).
  std::optional<experiment::ReplayLogPosition> replay_log =
      resume.has_value() ? resume->replay_log : std::nullopt;
  experiment::LoopHooks hooks;
  hooks.on_step = [&](int episode, int) {
    ++steps;
    ++episode_steps[episode];
  };
  hooks.on_episode = [&](const experiment::EpisodeRow& row) -> absl::Status {
    const Clock::time_point now = Clock::now();
    const double secs = std::chrono::duration<double>(now - rate_start).count();
    if (steps > rate_steps && secs > 0) {
      rate = static_cast<double>(steps - rate_steps) / secs;
      rate_start = now;
      rate_steps = steps;
    }
    pb::EpisodeSummary e;
    ToProto(row, static_cast<int>(episode_steps[row.episode]), &e);
    episode_steps.erase(row.episode);
    metrics.RecordEpisode(e, rate);
    progress.Episode(e, rate);
    if (absl::Status s = folder->AppendEpisode(row); !s.ok()) return s;
    // The resume state after every `checkpoint.every_episodes` episodes and the chain's last: the
    // logs synced first, so the lengths it records are on disk (core/experiment/resume.h).
    const int every = config->checkpoint.every_episodes;
    const int next = row.episode + 1;
    if (every == 0 || (next % every != 0 && next != total)) return absl::OkStatus();
    // Embedded, Fed-MADDPG's replay transitions go to the folder's replay log, not into the
    // state (core/experiment/resume.h); a new log's older generations are removed once the state
    // that no longer needs them is on disk.
    experiment::EmbeddedRun::ReplayLogUpdate replay;
    absl::StatusOr<std::string> components =
        embedded != nullptr ? embedded->SaveState(&replay_log, &replay) : remote->SaveState(present);
    if (components.ok() && replay.start) {
      if (absl::Status s = folder->StartReplayLog(replay_log->generation, replay.bytes); !s.ok()) {
        return s;
      }
    } else if (components.ok() && !replay.bytes.empty()) {
      if (absl::Status s = folder->AppendReplay(replay.bytes); !s.ok()) return s;
    }
    absl::StatusOr<std::vector<std::string>> logs = folder->FlushLogs();
    if (!logs.ok()) return logs.status();
    if (!components.ok() && remote != nullptr) {
      // A learner (or the federation) that died since its last call: the loop's next call finds
      // it (a drop-out, or the run's failure). The last complete resume state stays.
      progress.Note(absl::StrCat(
          "resume state after episode ", row.episode, " not written (",
          components.status().message(), "); ",
          resumable_from >= 0 ? absl::StrCat("the one to resume from episode ", resumable_from,
                                             " stays")
                              : std::string("there is none yet")));
      return absl::OkStatus();
    }
    if (!components.ok()) {
      return absl::Status(components.status().code(),
                          absl::StrCat("resume state: ", components.status().message()));
    }
    experiment::ResumeState state{.next_episode = next,
                                  .steps_done = start_at.steps_done + steps,
                                  .logs = folder->lengths(),
                                  .config_yaml = yaml,
                                  .components = *std::move(components)};
    // Written by the state writer's thread while the loop goes on: the logs fsynced first, then
    // the state atomically (core/common/background_writer.h); an earlier write's failure stops
    // the run here.
    if (absl::Status s = state_writer.Submit(
            *std::move(logs), folder->dir() + "/" + experiment::kResumeStateFile,
            experiment::SerializeResumeState(state),
            replay.start ? folder->StaleReplayLogs() : std::vector<std::string>());
        !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("resume state: ", s.message()));
    }
    resumable_from = next;  // on disk once state_writer is flushed (after the loop)
    return absl::OkStatus();
  };
  hooks.on_membership = [&](const experiment::MembershipEvent& e) {
    present[e.id] = e.joined;
    (e.joined ? rejoins : dropouts) += 1;
    if (remote != nullptr) metrics.RecordMembership(config->method, e.id, e.joined, e.present);
    progress.Note(
        e.joined ? absl::StrFormat("quorum: learner %d rejoined in episode %d; %d of %d present",
                                   e.id, e.episode, e.present, n)
                 : absl::StrFormat(
                       "quorum: learner %d dropped out in episode %d (%s: %s); %d of %d present, "
                       "quorum %d",
                       e.id, e.episode, e.call, e.why.message(), e.present, n, e.quorum));
  };
  hooks.on_round = [&](int episode, const std::string& phase,
                       const experiment::RoundSummary& r) -> absl::Status {
    if (embedded != nullptr) {  // the federation process records its own rounds
      pb::RoundSummary summary;
      ToProto(r, &summary);
      metrics.RecordRound(config->method, summary);
    }
    return folder->AppendRound(episode, phase, r);
  };
  if (embedded != nullptr) {
    hooks.on_advantages = [&](const experiment::AdvantageSummary& a) {
      metrics.RecordCriticFit(
          config->method, a.value_loss_before, a.value_loss_after,
          std::vector<double>(a.explained_variance.data(),
                              a.explained_variance.data() + a.explained_variance.size()));
    };
  }
  // The run's starting point, so that `scfl eval --checkpoint initial` can check its untrained
  // control (the same bytes the federation holds after Configure).
  if (experiment::Learns(*method) && !resume.has_value()) {
    absl::StatusOr<std::string> initial = experiment::InitialCheckpoint(config->run, *method);
    absl::Status s = initial.ok() ? folder->WriteCheckpoint("initial", *initial) : initial.status();
    if (!s.ok()) {
      err << "scfl run: " << s.message() << "\n";
      return 1;
    }
  }
  // At every task end: the checkpoint, then the frozen evaluation of the current and the untrained
  // policy on every phase (SPEC 9; core code, so the same in every mode).
  hooks.on_task_end = [&](const std::string& task, const experiment::TaskEndSummary* end,
                          const std::string& ckpt) -> absl::Status {
    if (embedded != nullptr && end != nullptr) {
      metrics.RecordTaskEnd(config->method, end->num_anchors, end->ewc_tasks);
    }
    if (!ckpt.empty()) {
      if (absl::Status s = folder->WriteCheckpoint(task, ckpt); !s.ok()) return s;
    }
    if (config->evaluation.episodes == 0) return absl::OkStatus();
    absl::StatusOr<std::vector<experiment::EvaluationRow>> rows = experiment::EvaluateAfterTask(
        config->run, *method, task,
        ckpt.empty() ? std::nullopt : std::optional<std::string>(ckpt),
        config->evaluation.episodes, config->evaluation.sampled);
    if (!rows.ok()) {
      return absl::Status(rows.status().code(),
                          absl::StrCat("evaluation after task ", task, ": ", rows.status().message()));
    }
    for (const experiment::EvaluationRow& r : *rows) {
      if (absl::Status s = folder->AppendEvaluation(r); !s.ok()) return s;
    }
    return absl::OkStatus();
  };
  absl::Status s = experiment::RunLoop(config->run, *method, ports, hooks, start_at);
  // Every resume state submitted is on disk before the run reports how it ended.
  if (absl::Status written = state_writer.Flush(); !written.ok() && s.ok()) {
    s = absl::Status(written.code(), absl::StrCat("resume state: ", written.message()));
  }
  progress.Finish();
  const double secs = std::chrono::duration<double>(Clock::now() - start).count();
  if (experiment::IsQuorumLost(s)) {
    const char* mode = options.mode == RunMode::kRemote ? " --mode remote" : " --mode distributed";
    err << "scfl run: stopped: " << s.message() << distributed.Casualties() << "\n";
    if (resumable_from >= 0) {
      err << "scfl run: " << dir << " can be resumed from episode " << resumable_from
          << " (checkpoints/resume.state): scfl run --resume " << dir << mode
          << (options.mode == RunMode::kRemote ? " (with the same addresses and credentials)" : "")
          << "\n";
    } else {
      err << "scfl run: " << dir << " has no resume state yet (checkpoint.every_episodes): scfl "
          << "run --resume " << dir << mode << " starts it again from its first episode\n";
    }
    return kExitQuorumLost;
  }
  if (!s.ok()) {
    err << "scfl run: failed: " << s.message() << distributed.Casualties() << "\n";
    return 1;
  }
  out << absl::StrFormat("done: %s, %d episodes, %d steps in %.1f s (%.0f steps/s), %s mode\n",
                         config->method, total, steps, secs, secs > 0 ? steps / secs : 0.0,
                         options.mode == RunMode::kEmbedded     ? "embedded"
                         : options.mode == RunMode::kRemote ? "remote"
                                                            : "distributed")
      << "results: " << folder->dir()
      << " (config.yaml, run.json, episodes.csv, rounds.jsonl, evaluations.csv, checkpoints/)\n";
  if (dropouts > 0 || rejoins > 0) {
    out << absl::StrFormat("quorum: %d drop-out(s), %d rejoin(s); %d of %d learners present at the "
                           "end (quorum %d)\n",
                           dropouts, rejoins, static_cast<int>(std::count(present.begin(), present.end(), true)), n,
                           experiment::QuorumOf(config->run));
  }
  progress.PrintSummary(out);
  return 0;
}

}  // namespace scfl::services
