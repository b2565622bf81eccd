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

#include <map>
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
struct ServerSecurity {
  bool insecure = true;      // plaintext, no authentication (in-process tests; --insecure)
  TlsFiles tls;              // required unless insecure
  std::string tokens_path;   // the token table, required unless insecure (format: ParseTokenTable)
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

// The server's token table: token -> principal. File format, one entry a line:
//   PRINCIPAL TOKEN      (PRINCIPAL: driver | learner-I; TOKEN: >= 32 printable characters, 128 bits as hex)
// Blank lines and lines starting with '#' are skipped. Errors: InvalidArgument naming the line
// number (never its token) for a malformed line, a short token or a repeated token or principal.
class TokenTable {
 public:
  static absl::StatusOr<TokenTable> Parse(std::string_view text);
  static absl::StatusOr<TokenTable> Load(const std::string& path);
  // The principal of `token`, compared in constant time over every entry; nullopt when unknown.
  std::optional<Principal> Lookup(std::string_view token) const;
  size_t size() const { return entries_.size(); }

 private:
  std::vector<std::pair<std::string, Principal>> entries_;
};

// Reads a client's token file: its first line, surrounding whitespace trimmed. Errors: NotFound /
// InvalidArgument naming the path (empty, shorter than 16 characters).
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

// The AuthMetadataProcessor behind MakeServerCredentials (exposed for tests): accepts a call whose
// "authorization: Bearer TOKEN" names a principal of the table (recorded in the connection's auth
// context under PrincipalPropertyOf(TOKEN); the header then reaches the handler, which CallerOf
// reads), and health checks without a token; refuses everything else with UNAUTHENTICATED
// ("missing credentials" / "unknown token"; a refused header is consumed).
class TokenAuthProcessor final : public grpc::AuthMetadataProcessor {
 public:
  explicit TokenAuthProcessor(TokenTable table) : table_(std::move(table)) {}
  bool IsBlocking() const override { return false; }
  grpc::Status Process(const InputMetadata& auth_metadata, grpc::AuthContext* context,
                       OutputMetadata* consumed_auth_metadata,
                       OutputMetadata* response_metadata) override;

 private:
  TokenTable table_;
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
