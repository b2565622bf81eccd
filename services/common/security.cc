#include "services/common/security.h"

#include <sys/stat.h>

#include <functional>
#include <cctype>
#include <fstream>
#include <iterator>
#include <set>
#include <sstream>
#include <string>
#include <tuple>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"

namespace scfl::services {
namespace {

// 128 bits written as hex (issue 24: a 16-character token was accepted silently).
constexpr size_t kMinTokenLength = 32;
constexpr std::string_view kHealthPrefix = "/grpc.health.v1.Health/";

// Equal lengths and bytes, in time independent of where they first differ.
bool ConstantTimeEquals(std::string_view a, std::string_view b) {
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  const size_t n = std::max(a.size(), b.size());
  for (size_t i = 0; i < n; ++i) {
    const unsigned char x = i < a.size() ? static_cast<unsigned char>(a[i]) : 0;
    const unsigned char y = i < b.size() ? static_cast<unsigned char>(b[i]) : 0;
    diff |= static_cast<unsigned char>(x ^ y);
  }
  return diff == 0;
}

bool Printable(std::string_view s) {
  for (char c : s) {
    if (!std::isgraph(static_cast<unsigned char>(c))) return false;
  }
  return true;
}

absl::Status NeedFlag(const std::string& value, const char* flag, const char* what) {
  if (!value.empty()) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(
      flag, " is required (", what, "); start with --tls-cert, --tls-key, --tls-ca and --tokens, "
      "or pass --insecure for plaintext without authentication"));
}

}  // namespace

std::string Principal::Name() const {
  return kind == Kind::kDriver ? std::string("driver") : absl::StrCat("learner-", learner_id);
}

absl::StatusOr<Principal> ParsePrincipal(std::string_view name) {
  if (name == "driver") return Principal{Principal::Kind::kDriver, -1};
  constexpr std::string_view kLearner = "learner-";
  int id = -1;
  if (name.substr(0, kLearner.size()) == kLearner &&
      absl::SimpleAtoi(std::string(name.substr(kLearner.size())), &id) && id >= 0 &&
      name.size() > kLearner.size() && std::isdigit(static_cast<unsigned char>(name.back()))) {
    return Principal{Principal::Kind::kLearner, id};
  }
  return absl::InvalidArgumentError(absl::StrCat("principal: expected \"driver\" or \"learner-I\", got \"",
                                                 std::string(name), "\""));
}

absl::StatusOr<TokenTable> TokenTable::Parse(std::string_view text) {
  TokenTable table;
  std::set<std::string> principals;
  int line_no = 0;
  for (absl::string_view raw : absl::StrSplit(absl::string_view(text.data(), text.size()), '\n')) {
    ++line_no;
    const absl::string_view line = absl::StripAsciiWhitespace(raw);
    if (line.empty() || line.front() == '#') continue;
    std::vector<std::string_view> fields;
    for (absl::string_view f : absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty())) {
      fields.emplace_back(f.data(), f.size());
    }
    const std::string where = absl::StrCat("tokens line ", line_no, ": ");
    if (fields.size() != 2) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, "expected \"PRINCIPAL TOKEN\" (two fields), got ", fields.size()));
    }
    absl::StatusOr<Principal> p = ParsePrincipal(fields[0]);
    if (!p.ok()) return absl::InvalidArgumentError(absl::StrCat(where, p.status().message()));
    if (fields[1].size() < kMinTokenLength || !Printable(fields[1])) {
      return absl::InvalidArgumentError(absl::StrCat(where, "the token of ", p->Name(),
                                                     " must be >= ", kMinTokenLength,
                                                     " printable characters"));
    }
    if (!principals.insert(p->Name()).second) {
      return absl::InvalidArgumentError(absl::StrCat(where, p->Name(), " is listed twice"));
    }
    for (const auto& [token, other] : table.entries_) {
      if (token == fields[1]) {
        return absl::InvalidArgumentError(
            absl::StrCat(where, p->Name(), " has the same token as ", other.Name()));
      }
    }
    table.entries_.emplace_back(std::string(fields[1]), *p);
  }
  return table;
}

absl::Status CheckPrivateFile(const std::string& path, std::string_view flag) {
  struct stat st;
  if (stat(path.c_str(), &st) != 0) return absl::OkStatus();  // the read names it
  if ((st.st_mode & 077) != 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s %s: readable by its group or others (mode %04o); a private key or token must be "
        "readable by its owner only (chmod 600)",
        std::string(flag), path, st.st_mode & 07777));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> ReadSecretFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read \"", path, "\""));
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

absl::StatusOr<TokenTable> TokenTable::Load(const std::string& path) {
  if (absl::Status s = CheckPrivateFile(path, "--tokens"); !s.ok()) return s;
  absl::StatusOr<std::string> text = ReadSecretFile(path);
  if (!text.ok()) return absl::NotFoundError(absl::StrCat("--tokens: ", text.status().message()));
  absl::StatusOr<TokenTable> table = Parse(*text);
  if (!table.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--tokens ", path, ": ", table.status().message()));
  }
  if (table->size() == 0) {
    return absl::InvalidArgumentError(absl::StrCat("--tokens ", path, ": no tokens"));
  }
  return table;
}

std::optional<Principal> TokenTable::Lookup(std::string_view token) const {
  std::optional<Principal> found;
  for (const auto& [t, p] : entries_) {
    if (ConstantTimeEquals(t, token) && !found) found = p;
  }
  return found;
}

absl::StatusOr<std::string> ReadTokenFile(const std::string& path) {
  if (absl::Status s = CheckPrivateFile(path, "--token-file"); !s.ok()) return s;
  absl::StatusOr<std::string> text = ReadSecretFile(path);
  if (!text.ok()) return absl::NotFoundError(absl::StrCat("--token-file: ", text.status().message()));
  const absl::string_view stripped =
      absl::StripAsciiWhitespace(absl::string_view(*text).substr(0, text->find('\n')));
  const std::string_view first(stripped.data(), stripped.size());
  if (first.size() < kMinTokenLength || !Printable(first)) {
    return absl::InvalidArgumentError(absl::StrCat("--token-file ", path, ": the token must be >= ",
                                                   kMinTokenLength, " printable characters"));
  }
  return std::string(first);
}

grpc::Status TokenAuthProcessor::Process(const InputMetadata& auth_metadata,
                                         grpc::AuthContext* context,
                                         OutputMetadata* consumed_auth_metadata,
                                         OutputMetadata*) {
  const auto path = auth_metadata.find(":path");
  const bool health = path != auth_metadata.end() &&
                      std::string_view(path->second.data(), path->second.size())
                              .substr(0, kHealthPrefix.size()) == kHealthPrefix;
  const auto auth = auth_metadata.find("authorization");
  if (auth == auth_metadata.end()) {
    if (health) return grpc::Status::OK;
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "missing credentials: no \"authorization: Bearer TOKEN\" metadata");
  }
  const std::string_view value(auth->second.data(), auth->second.size());
  const std::optional<std::string_view> token = BearerToken(value);
  std::optional<Principal> principal;
  if (token) principal = table_.Lookup(*token);
  if (!principal) {
    consumed_auth_metadata->emplace("authorization", std::string(value));  // not passed on
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "unknown token");
  }
  // The auth context is the connection's, shared by every call on it: the principal is recorded
  // under a name derived from the token, and CallerOf finds it from the call's own token, so a
  // call is never authorised as an earlier call of the same connection (issue 24). Recorded once
  // per token and connection.
  const std::string name = PrincipalPropertyOf(*token);
  if (context->FindPropertyValues(name).empty()) context->AddProperty(name, principal->Name());
  return grpc::Status::OK;
}

namespace {

// The three PEM files of one side of a mutual-TLS connection, each flag checked and read (its
// contents never logged).
struct TlsPem {
  std::string cert, key, ca;
};

absl::Status NeedTlsFlags(const TlsFiles& tls, const char* cert_role, const char* ca_role) {
  if (absl::Status s = NeedFlag(tls.cert, "--tls-cert", cert_role); !s.ok()) return s;
  if (absl::Status s = NeedFlag(tls.key, "--tls-key", "its private key"); !s.ok()) return s;
  return NeedFlag(tls.ca, "--tls-ca", ca_role);
}

absl::StatusOr<TlsPem> ReadTls(const TlsFiles& tls, const char* cert_role, const char* ca_role) {
  if (absl::Status s = NeedTlsFlags(tls, cert_role, ca_role); !s.ok()) return s;
  TlsPem pem;
  if (absl::Status s = CheckPrivateFile(tls.key, "--tls-key"); !s.ok()) return s;
  for (auto [path, flag, out] : {std::tuple{&tls.cert, "--tls-cert", &pem.cert},
                                 std::tuple{&tls.key, "--tls-key", &pem.key},
                                 std::tuple{&tls.ca, "--tls-ca", &pem.ca}}) {
    absl::StatusOr<std::string> bytes = ReadSecretFile(*path);
    if (!bytes.ok()) return absl::NotFoundError(absl::StrCat(flag, ": ", bytes.status().message()));
    *out = *std::move(bytes);
  }
  return pem;
}

}  // namespace

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const ServerSecurity& security) {
  if (security.insecure) return grpc::InsecureServerCredentials();
  // Every flag is checked before any file is read.
  constexpr const char* kCertRole = "this service's certificate";
  constexpr const char* kCaRole = "the CA its clients chain to";
  if (absl::Status s = NeedTlsFlags(security.tls, kCertRole, kCaRole); !s.ok()) return s;
  if (absl::Status s = NeedFlag(security.tokens_path, "--tokens", "the callers' token table"); !s.ok()) return s;
  absl::StatusOr<TlsPem> pem = ReadTls(security.tls, kCertRole, kCaRole);
  if (!pem.ok()) return pem.status();
  absl::StatusOr<TokenTable> table = TokenTable::Load(security.tokens_path);
  if (!table.ok()) return table.status();
  grpc::SslServerCredentialsOptions options(
      GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
  options.pem_root_certs = pem->ca;
  options.pem_key_cert_pairs.push_back({pem->key, pem->cert});
  std::shared_ptr<grpc::ServerCredentials> creds = grpc::SslServerCredentials(options);
  creds->SetAuthMetadataProcessor(std::make_shared<TokenAuthProcessor>(*std::move(table)));
  return creds;
}

absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const ClientSecurity& security) {
  if (security.insecure) return grpc::InsecureChannelCredentials();
  absl::StatusOr<TlsPem> pem =
      ReadTls(security.tls, "the client's certificate", "the CA the servers chain to");
  if (!pem.ok()) return pem.status();
  grpc::SslCredentialsOptions options;
  options.pem_root_certs = pem->ca;
  options.pem_private_key = pem->key;
  options.pem_cert_chain = pem->cert;
  std::shared_ptr<grpc::ChannelCredentials> channel = grpc::SslCredentials(options);
  if (security.token.empty()) return channel;
  return grpc::CompositeChannelCredentials(channel, grpc::AccessTokenCredentials(security.token));
}

std::optional<std::string_view> BearerToken(std::string_view authorization) {
  constexpr std::string_view kBearer = "Bearer ";
  if (authorization.substr(0, kBearer.size()) != kBearer) return std::nullopt;
  return authorization.substr(kBearer.size());
}

std::string PrincipalPropertyOf(std::string_view token) {
  return absl::StrCat(kPrincipalProperty, "/", absl::Hex(std::hash<std::string_view>{}(token)));
}

std::optional<Principal> CallerOf(const grpc::ServerContext& context) {
  const std::shared_ptr<const grpc::AuthContext> auth = context.auth_context();
  if (auth == nullptr) return std::nullopt;
  // This call's own token (the processor accepted it before the handler ran).
  const auto& metadata = context.client_metadata();
  const auto header = metadata.find("authorization");
  if (header == metadata.end()) return std::nullopt;
  const std::optional<std::string_view> token =
      BearerToken(std::string_view(header->second.data(), header->second.size()));
  if (!token) return std::nullopt;
  const std::vector<grpc::string_ref> values = auth->FindPropertyValues(PrincipalPropertyOf(*token));
  if (values.empty()) return std::nullopt;
  absl::StatusOr<Principal> p = ParsePrincipal(std::string(values.front().data(), values.front().size()));
  if (!p.ok()) return std::nullopt;
  return *p;
}

namespace {

// A TLS call that carries no principal (a health-style call without a token reaching a service
// RPC: cannot happen through TokenAuthProcessor, refused all the same) or a plaintext server.
bool IsTls(const grpc::ServerContext& context) {
  const std::shared_ptr<const grpc::AuthContext> auth = context.auth_context();
  if (auth == nullptr) return false;
  const std::vector<grpc::string_ref> type = auth->FindPropertyValues("transport_security_type");
  return !type.empty() && std::string_view(type.front().data(), type.front().size()) == "ssl";
}

}  // namespace

absl::Status RequireDriver(const grpc::ServerContext& context, std::string_view rpc) {
  const std::optional<Principal> caller = CallerOf(context);
  if (!caller) {
    if (IsTls(context)) return absl::UnauthenticatedError(absl::StrCat(std::string(rpc), ": no credentials"));
    return absl::OkStatus();
  }
  if (caller->kind == Principal::Kind::kDriver) return absl::OkStatus();
  return absl::PermissionDeniedError(absl::StrCat(std::string(rpc), ": needs the driver's credential (caller ",
                                                  caller->Name(), ")"));
}

absl::Status RequireSelfOrDriver(const grpc::ServerContext& context, std::string_view rpc,
                                 absl::Span<const int> ids) {
  const std::optional<Principal> caller = CallerOf(context);
  if (!caller) {
    if (IsTls(context)) return absl::UnauthenticatedError(absl::StrCat(std::string(rpc), ": no credentials"));
    return absl::OkStatus();
  }
  if (caller->kind == Principal::Kind::kDriver) return absl::OkStatus();
  for (int id : ids) {
    if (id != caller->learner_id) {
      return absl::PermissionDeniedError(absl::StrCat(std::string(rpc), ": ", caller->Name(),
                                                      " may only speak for UAV ", caller->learner_id,
                                                      ", not UAV ", id));
    }
  }
  return absl::OkStatus();
}

}  // namespace scfl::services
