// Bootstrap shared by the service binaries and helpers shared by servers and clients.
#ifndef SCFL_SERVICES_COMMON_SERVER_H_
#define SCFL_SERVICES_COMMON_SERVER_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "grpcpp/grpcpp.h"
#include "services/common/channel_options.h"
#include "services/common/metrics.h"
#include "services/common/security.h"

namespace scfl::services {

// absl::Status <-> grpc::Status (same code, same message).
// OK for "HOST:PORT" (PORT in [1, 65535]) or "unix:PATH"; else InvalidArgument "FIELD: expected
// ..." ("expected ..." for an empty field): an address to connect to (the learner's env, issue 24).
absl::Status ValidateAddress(const std::string& address, std::string_view field);

// ToGrpc bounds the message (BoundedMessage): an error that echoes a long request (a 200 KB
// Configure YAML, a long method name) must not exceed a client's metadata limit and turn
// INVALID_ARGUMENT into RESOURCE_EXHAUSTED (issue 24).
grpc::Status ToGrpc(const absl::Status& status);
inline constexpr size_t kMaxErrorMessageBytes = 512;
// `message` itself when it has at most kMaxErrorMessageBytes bytes; else its start, cut on a
// character boundary, and its length, in at most kMaxErrorMessageBytes bytes.
std::string BoundedMessage(absl::string_view message);
absl::Status FromGrpc(const grpc::Status& status);

// The refusal of a request whose bytes do not parse as its RPC's request type: INVALID_ARGUMENT
// "scfl.v1.LearnerService/RunSteps: request is not a valid scfl.v1.RunStepsRequest", with
// " (DETAIL)" when `detail` is given. `method` is the RPC's full name (a leading '/', as gRPC
// spells it, is dropped). Unary requests get it from StartServer's servers (gRPC parses them before
// any handler runs and would answer INTERNAL with an empty message), stream messages from
// ServeStream (grpc_adapter.h).
grpc::Status UnparseableRequest(std::string_view method, std::string_view type,
                                std::string_view detail = "");

// Sets a deadline of `timeout` from now on a client call (every client call has one).
void SetDeadline(grpc::ClientContext* context, std::chrono::milliseconds timeout);

// Process-wide settings of every platform process (allocator thresholds, Abseil's mutex cycle
// detection off); ServeUntilSignal and scfl run call it first.
void TuneProcess();

// Connections a TCP server holds at once by default (--max-connections); at most the process's
// open-file limit (raised to its hard limit at start) less kFdReserve (ConnectionCap).
inline constexpr int kDefaultMaxConnections = 1024;
inline constexpr int kFdReserve = 256;  // files kept for everything else of the process
// The cap a server started with `max_connections` applies here: min(max_connections, the open
// file limit - kFdReserve), at least 16 (issue 24: the cap must be met before the fd limit).
int ConnectionCap(int max_connections);
// A raw connection that has not completed its TLS handshake (or, plaintext, its HTTP/2 preface)
// within this is closed by the server (gRPC's default is 120 s).
inline constexpr std::chrono::milliseconds kHandshakeTimeout{10'000};

struct ServeOptions {
  std::string name;          // "scfl-env", ... (logs)
  std::string listen = "127.0.0.1:0";  // host:port (port 0 picks a free one) or unix:PATH
  int metrics_port = -1;     // -1: no exposer; 0: a free port; else that port
  std::string metrics_host = "127.0.0.1";  // the exposer's address (loopback unless told)
  ServerSecurity security;   // default: plaintext (in-process tests); the binaries fail closed
  ChannelLimits limits;      // message size, keepalive, streams (channel_options.h)
  bool reflection = false;   // gRPC server reflection (--reflection)
  int max_connections = kDefaultMaxConnections;  // TCP connections held at once (--max-connections)
};

// Serves `services` (plus gRPC health checking and, with options.reflection, server reflection)
// with options.security's credentials and options.limits' bounds, and the metrics registry on
// metrics_host:metrics_port, until SIGTERM or SIGINT, then shuts down gracefully (in-flight calls get up to 5 s).
// A TCP listen address is accepted by a ConnectionGate of this process (not by gRPC's own
// listener): at most ConnectionCap(options.max_connections) connections at once, more wait in the
// kernel's backlog until some close, so a flood of connections (with or without a certificate)
// never exhausts the file descriptors, and the server accepts again as soon as the flood stops
// (issue 24); a connection that does not finish its handshake within kHandshakeTimeout is closed.
// The process's open-file limit is raised to its hard limit first. Failed authentications are
// counted in `metrics` (scfl_auth_failures_total{reason}).
// A unary request that does not parse is answered with UnparseableRequest (INVALID_ARGUMENT naming
// the RPC and the type) instead of gRPC's INTERNAL with an empty message; with `metrics` it is
// recorded as that RPC's INVALID_ARGUMENT (a client fault: health is unchanged).
// Health checking (grpc.health.v1.Health/Check) answers SERVING for the server as a whole ("") and
// for the full name of every service served ("scfl.v1.EnvService", ...), NOT_SERVING once shutting
// down, NOT_FOUND for any other name. With `metrics`, a service is also NOT_SERVING from a call it
// answered with a server-side fault (INTERNAL, RESOURCE_EXHAUSTED, DATA_LOSS, UNKNOWN, e.g. out of
// memory) until its next OK call (Metrics::AddHealthSink), and the server as a whole ("") is
// SERVING only while all of its services are. Unconfigured is SERVING: Configure is a call it serves. Prints one line "NAME listening on HOST:PORT metrics on PORT"
// to stdout (flushed) once serving, so a launcher can read the ports chosen. Returns the process exit code
// (0 after a clean shutdown, 1 if it could not listen, with the reason on stderr).
int ServeUntilSignal(const ServeOptions& options, const std::vector<grpc::Service*>& services,
                     Metrics* metrics);

// A Prometheus /metrics endpoint serving a Metrics registry on host:port (port 0: a free one).
// The destructor stops it in milliseconds (civetweb's listener otherwise notices the stop only
// after its 2 s poll). Used by every service and by `scfl run`.
class MetricsEndpoint {
 public:
  // Errors: Unavailable naming host:port when it cannot be bound.
  static absl::StatusOr<std::unique_ptr<MetricsEndpoint>> Start(const std::string& host, int port,
                                                                Metrics* metrics);
  ~MetricsEndpoint();
  MetricsEndpoint(const MetricsEndpoint&) = delete;
  MetricsEndpoint& operator=(const MetricsEndpoint&) = delete;

  int port() const { return port_; }  // the port bound
  int64_t scrapes() const;            // /metrics requests served so far

  // Process-wide: how long an endpoint, when it is destroyed, waits for one more scrape, so that
  // what was recorded since the last scrape (e.g. a run's last episodes) reaches Prometheus. It
  // waits only if the endpoint has been scraped before (something is scraping it) and returns as
  // soon as a scrape that started after the destruction began has been served. Default 0 (no
  // wait); `scfl run --final-scrape-wait S` sets it.
  static void SetFinalScrapeWait(std::chrono::milliseconds wait);

 private:
  MetricsEndpoint() = default;

  std::string host_;
  int port_ = -1;
  std::shared_ptr<void> exposer_;  // prometheus::Exposer (kept out of this header)
  std::shared_ptr<void> counter_;  // the scrape-counting collectable the exposer serves
};

// grpc.health.v1.Health/Check of `service` ("" = the server as a whole) at `address`, with a
// deadline of `timeout`: the status name ("SERVING", "NOT_SERVING", ...) of the answer, or the
// RPC's error (e.g. NotFound for a service the server does not know, Unavailable when nothing
// answers). `scfl health` and the container HEALTHCHECKs use it. `credentials` nullptr: plaintext
// (a TLS server needs the client's certificate, no token).
absl::StatusOr<std::string> CheckHealth(
    const std::string& address, const std::string& service, std::chrono::milliseconds timeout,
    std::shared_ptr<grpc::ChannelCredentials> credentials = nullptr);

// The serving half of ServeUntilSignal without the signal handling and the stdout line, for
// tests and for hosts that own their lifetime: the same builder, health service, reflection and
// exposer. Shutdown() (or the destructor) stops the gRPC server (in-flight calls get up to
// `grace`) and then the exposer.
class ConnectionGate;

class RunningServer {
 public:
  ~RunningServer();
  RunningServer(const RunningServer&) = delete;
  RunningServer& operator=(const RunningServer&) = delete;

  int port() const { return port_; }                  // the gRPC port chosen
  int metrics_port() const { return metrics_port_; }  // -1 without an exposer
  std::string host() const { return host_; }          // the host part of ServeOptions.listen
  std::string address() const;                        // host:port or unix:PATH, for a channel
  grpc::Server* server() { return server_.get(); }
  int connection_cap() const;         // 0 on a Unix domain socket (no gate)
  int open_connections();             // connections held now (TCP)
  void Shutdown(std::chrono::milliseconds grace = std::chrono::seconds(5));

 private:
  friend absl::StatusOr<std::unique_ptr<RunningServer>> StartServer(
      const ServeOptions&, const std::vector<grpc::Service*>&, Metrics*);
  RunningServer() = default;

  std::string host_;
  std::string unix_;  // "unix:PATH" when listening on a Unix domain socket
  int port_ = 0;
  int metrics_port_ = -1;
  std::unique_ptr<ConnectionGate> gate_;  // TCP: accepts the connections for server_
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<MetricsEndpoint> metrics_;
  Metrics* health_metrics_ = nullptr;  // the registry whose health sink health_sink_ is
  int health_sink_ = -1;
  bool shut_down_ = false;
};

// Starts serving as described above. Errors: InvalidArgument for a malformed listen address or a
// metrics_port < -1; the errors of MakeServerCredentials (a missing TLS flag or file, a bad token
// table); Unavailable when the address or the metrics port cannot be bound.
absl::StatusOr<std::unique_ptr<RunningServer>> StartServer(
    const ServeOptions& options, const std::vector<grpc::Service*>& services, Metrics* metrics);

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_SERVER_H_
