// `scfl run`: loads and checks the config (before anything starts), creates the run folder, hosts
// or launches the services, exposes the metrics, shows progress and drives the chain
// (core/experiment/loop.h) on the ports of the mode.
//   embedded (default): the three service classes in this process, called directly;
//   distributed: scfl-env, scfl-federation and N scfl-learner processes on loopback ports (free
//   ports chosen by the services), driven over gRPC;
//   remote: services already running elsewhere (e.g. deploy/docker-compose.yml), at the addresses
//   given, driven over gRPC.
#ifndef SCFL_SERVICES_PLATFORM_RUN_H_
#define SCFL_SERVICES_PLATFORM_RUN_H_

#include <cstdint>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "services/common/security.h"

namespace scfl::services {

enum class RunMode { kEmbedded, kDistributed, kRemote };

struct PlatformOptions {
  std::string config_path;              // configs/*.yaml
  std::vector<std::string> overrides;   // --set key=value, applied in order
  std::optional<uint64_t> seed;         // --seed: the same as --set run.seed=S (applied last)
  std::optional<std::string> method;    // --method: the same as --set run.method=NAME (last)
  std::string out_dir;                  // "" = runs/<method>-seed<S>
  // A folder that already holds a run is refused unless one of these is given:
  bool overwrite = false;               // --overwrite: replace the run in out_dir
  std::string resume_dir;               // --resume DIR: continue the run in DIR from its last
                                        // resume state (any mode; core/experiment/resume.h)
  RunMode mode = RunMode::kEmbedded;
  int metrics_port = -1;                // -1: no exposer; 0: a free port
  std::string metrics_host = "127.0.0.1";  // the exposer's address (0.0.0.0 in a container)
  bool progress = true;                 // a progress line on `err`
  std::string bin_dir;                  // where scfl-env & co. are ("" = next to this executable)
  // kRemote: host:port of each service (one learner per UAV, in UAV order).
  std::string env_address, federation_address;
  std::vector<std::string> learner_addresses;
  // Security (services/common/security.h). kDistributed: TLS by default with throw-away
  // credentials of the run (DevCredentials), or plaintext with `insecure`. kRemote: the driver's
  // certificate and token (tls and token_file, required) or `insecure`.
  TlsFiles tls;
  std::string token_file;  // kRemote: the driver's bearer token
  bool insecure = false;
  int64_t max_message_bytes = 0;  // 0: MaxMessageBytes of the config (channel_options.h)
};

// The exit code of a run stopped because fewer than federation.quorum learners answered
// (docs/reliability.md, "Quorum and rejoin"); it can be resumed (--resume).
inline constexpr int kExitQuorumLost = 3;

// Runs and returns the process exit code: 0 done, 2 a refused config or option (one line naming
// the key on `err`, nothing started and nothing written: an --out that holds a run without
// --overwrite / --resume, a busy --metrics-port, a config that does not fit in memory, a --resume
// whose folder holds no run or whose config differs), 1 a failure during the run (what failed on
// `err`; starting or configuring the services included, before the run folder is written),
// kExitQuorumLost (3) a run stopped below its quorum (how many answered against the quorum, and
// the --resume that continues it, on `err`). `out` gets where the results are.
int RunPlatform(const PlatformOptions& options, std::ostream& out, std::ostream& err);

}  // namespace scfl::services

#endif  // SCFL_SERVICES_PLATFORM_RUN_H_
