// Transport security and caller identity of the services (issue 11).
//
// Two layers, both fail-closed:
//  1. Mutual TLS. A server started with TLS presents --tls-cert/--tls-key and accepts only clients
//     whose certificate chains to --tls-ca; a client verifies the server against the same CA and
//     presents its own certificate. Without TLS a process must be started with an explicit
//     --insecure (plaintext, no authentication at all: development on one trusted machine).
//  2. Per-caller bearer tokens, checked on every call by a gRPC AuthMetadataProcessor (TLS only)
//     before the handler runs. The server's token table (--tokens FILE) maps each token to a
//     principal: `driver` (the run's driver: every RPC, including the administrative ones such as
//     Configure and Restore) or `learner-I` (the learner of UAV I: it may only speak for UAV I).
//     A call without a token, or with a token the table does not hold, is refused with
//     UNAUTHENTICATED before it reaches the service; a learner speaking for another id or calling
//     an administrative RPC gets PERMISSION_DENIED from the adapter (RequireDriver /
//     RequireSelfOrDriver). Either way nothing changes. Health checking (grpc.health.v1) needs the
//     mutual TLS but no token, so probes work with a certificate alone.
// No function here logs or returns a token or a key: errors name files, principals and RPCs only.
#ifndef SCFL_SERVICES_COMMON_SECURITY_H_
#define SCFL_SERVICES_COMMON_SECURITY_H_

#include <functional>
#include <map>
#include <mutex>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/security/auth_metadata_processor.h"

namespace scfl::services {

// PEM files of one process: its certificate chain, its private key and the CA it trusts.
struct TlsFiles {
  std::string cert, key, ca;
  bool empty() const { return cert.empty() && key.empty() && ca.empty(); }
};

// How a server authenticates its callers.
// What the token processor reports of each refused call (a metric, issue 24): `reason` is
// "missing_token", "unknown_token" or "rate_limited".
using AuthFailureSink = std::function<void(std::string_view reason)>;

struct ServerSecurity {
  bool insecure = true;      // plaintext, no authentication (in-process tests; --insecure)
  TlsFiles tls;              // required unless insecure
  std::string tokens_path;   // the token table, required unless insecure (format: TokenTable)
  AuthFailureSink on_auth_failure;  // optional (StartServer counts them in its Metrics)
};

// How a client reaches a server.
struct ClientSecurity {
  bool insecure = true;      // plaintext, no token sent
  TlsFiles tls;              // required unless insecure
  std::string token;         // the bearer token sent on every call ("" = none: health only)
};

// A client over mutual TLS with these files, sending `token` ("" = none).
inline ClientSecurity MutualTlsClient(const TlsFiles& tls, std::string token = "") {
  return ClientSecurity{.insecure = false, .tls = tls, .token = std::move(token)};
}

// The principal a token stands for.
struct Principal {
  enum class Kind { kDriver, kLearner };
  Kind kind = Kind::kDriver;
  int learner_id = -1;  // kLearner: the UAV id
  std::string Name() const;  // "driver", "learner-3"
};

// Parses "driver" or "learner-I" (I >= 0). Errors: InvalidArgument naming the text.
absl::StatusOr<Principal> ParsePrincipal(std::string_view name);

// The shortest token accepted anywhere (a table entry, a --token-file): 32 characters, 128 bits
// written as hex (issue 24). The platform's own tokens are 64 hex characters (256 bits).
inline constexpr size_t kMinTokenLength = 32;

// SHA-256 of `data` as 64 lowercase hex characters (FIPS 180-4).
std::string Sha256Hex(std::string_view data);

// The table line of a principal whose token is `token`, holding its hash only:
// "learner-3 sha256:HEX" (what DevCredentials and scripts/dev-certs.sh write).
std::string HashedTokenLine(const Principal& principal, std::string_view token);

// The server's token table: token -> principal. File format, one entry a line:
//   PRINCIPAL sha256:HEX   (the token's SHA-256, 64 hex digits: the table holds no token)
//   PRINCIPAL TOKEN        (the token itself, >= kMinTokenLength printable characters)
// PRINCIPAL: driver | learner-I. A service needs to recognise tokens, not to present them, so the
// tables the platform writes hold hashes only: a stolen table lets nobody call anything (the
// tokens are 256 random bits, not guessable from their hash). Plain entries are still read (old
// tables) and hashed on load; only hashes are kept in memory. Blank lines and lines starting with
// '#' are skipped. Errors: InvalidArgument naming the line number (never its token) for a
// malformed line, a token shorter than 128 bits ("shorter than 128 bits: ... >= 32 ..."), a
// malformed hash, or a repeated token or principal.
class TokenTable {
 public:
  static absl::StatusOr<TokenTable> Parse(std::string_view text);
  static absl::StatusOr<TokenTable> Load(const std::string& path);
  // The principal of `token`: its hash compared in constant time with every entry's; nullopt
  // when unknown.
  std::optional<Principal> Lookup(std::string_view token) const;
  size_t size() const { return entries_.size(); }

 private:
  std::vector<std::pair<std::string, Principal>> entries_;  // (SHA-256 hex, principal)
};

// Reads a client's token file: its first line, surrounding whitespace trimmed. Errors: NotFound /
// InvalidArgument naming the path (empty, shorter than 128 bits: kMinTokenLength characters).
absl::StatusOr<std::string> ReadTokenFile(const std::string& path);

// Reads a whole file (PEM, tokens). Errors: NotFound naming the path.
absl::StatusOr<std::string> ReadSecretFile(const std::string& path);
// OK unless the file at `path` exists and its group or others may read or write it
// (InvalidArgument naming `flag`, the path and the mode): private keys, token tables and token
// files must be the owner's only (issue 24).
absl::Status CheckPrivateFile(const std::string& path, std::string_view flag);

// Server credentials for `security`: InsecureServerCredentials when insecure, else mutual TLS
// (client certificates required and verified against tls.ca) with the token processor installed.
// Errors: InvalidArgument naming the missing flag (--tls-cert, --tls-key, --tls-ca, --tokens),
// NotFound naming an unreadable file, InvalidArgument for an empty token table.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const ServerSecurity& security);

// Channel credentials for `security`: insecure, or TLS with the client certificate plus the bearer
// token as call credentials. Errors as MakeServerCredentials.
absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const ClientSecurity& security);

// The bidirectional streams that only the driver may open: FederationService/CentralAct and
// LearnerService/Act (full method names, "/scfl.v1.FederationService/CentralAct"). The token
// processor refuses a learner's such stream before any handler thread or stream slot is taken
// (issue 24: a learner filled the stream cap with CentralAct streams it could not even use); the
// handlers' own RequireDriver stays the rule, this is its early copy for streams. EnvService/Step
// is open to every principal (a learner steps its own UAV).
bool DriverOnlyStream(std::string_view method);

// Failed authentications per client, as a token bucket: each client (the certificate it
// presented: every caller of a TLS server has one, and every principal its own) may fail `burst`
// times at once and then `per_second` times a second; beyond that every call of that client, with
// any token, is refused (UNAUTHENTICATED "too many failed authentications") until the bucket
// refills, so a guess made while limited cannot succeed. Thread-safe; at most `max_clients`
// buckets are kept (the fullest are dropped first).
class AuthFailureLimiter {
 public:
  AuthFailureLimiter(double burst = 20, double per_second = 2, size_t max_clients = 4096)
      : burst_(burst), per_second_(per_second), max_clients_(max_clients) {}
  // Whether `client` may try now (false while its bucket is empty); `now_s` a monotonic clock.
  bool Allowed(const std::string& client, double now_s);
  // Records one failure of `client`.
  void Failed(const std::string& client, double now_s);

 private:
  struct Bucket {
    double tokens = 0, at_s = 0;
  };
  void Refill(Bucket* b, double now_s) const;
  const double burst_, per_second_;
  const size_t max_clients_;
  std::mutex mu_;
  std::map<std::string, Bucket> buckets_;
};

// The AuthMetadataProcessor behind MakeServerCredentials (exposed for tests): accepts a call whose
// "authorization: Bearer TOKEN" names a principal of the table (recorded in the connection's auth
// context under PrincipalPropertyOf(TOKEN); the header then reaches the handler, which CallerOf
// reads), and health checks without a token; refuses everything else with UNAUTHENTICATED
// ("missing credentials" / "unknown token" / "too many failed authentications"; a refused header
// is consumed), and a learner's DriverOnlyStream with PERMISSION_DENIED. Each refusal is reported
// to `on_failure` (when set) and counted against the caller's certificate (AuthFailureLimiter).
class TokenAuthProcessor final : public grpc::AuthMetadataProcessor {
 public:
  explicit TokenAuthProcessor(TokenTable table, AuthFailureSink on_failure = {},
                              std::shared_ptr<AuthFailureLimiter> limiter = nullptr)
      : table_(std::move(table)),
        on_failure_(std::move(on_failure)),
        limiter_(limiter ? std::move(limiter) : std::make_shared<AuthFailureLimiter>()) {}
  bool IsBlocking() const override { return false; }
  grpc::Status Process(const InputMetadata& auth_metadata, grpc::AuthContext* context,
                       OutputMetadata* consumed_auth_metadata,
                       OutputMetadata* response_metadata) override;

 private:
  grpc::Status Refuse(const std::string& client, std::string_view reason, std::string message);
  TokenTable table_;
  AuthFailureSink on_failure_;
  std::shared_ptr<AuthFailureLimiter> limiter_;
};

inline constexpr char kPrincipalProperty[] = "scfl-principal";

// TOKEN of "Bearer TOKEN", nullopt for any other header value.
std::optional<std::string_view> BearerToken(std::string_view authorization);
// The auth-context property a token's principal is recorded under (a hash of the token: never
// the token itself).
std::string PrincipalPropertyOf(std::string_view token);

// Who made a call, decided from THIS call's token (not from the connection: gRPC's auth context
// is per connection, and a connection may carry calls of several principals): the principal the
// token processor recorded for it, or nullopt on a plaintext (--insecure) server, where every
// caller may do everything.
std::optional<Principal> CallerOf(const grpc::ServerContext& context);

// OK for the driver or a plaintext server; PermissionDenied "RPC: needs the driver's credential
// (caller learner-3)" for a learner.
absl::Status RequireDriver(const grpc::ServerContext& context, std::string_view rpc);

// OK for the driver, a plaintext server, or learner I when every id in `ids` is I (a learner may
// only speak for its own UAV); PermissionDenied naming the caller and the foreign id otherwise.
absl::Status RequireSelfOrDriver(const grpc::ServerContext& context, std::string_view rpc,
                                 absl::Span<const int> ids);

// Any authenticated caller (or a plaintext server): read-only calls such as GetStatus. Always OK
// (the processor has already refused unauthenticated callers); spelled out so every handler states
// its rule.
inline absl::Status RequireAnyCaller(const grpc::ServerContext&) { return absl::OkStatus(); }

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_SECURITY_H_
