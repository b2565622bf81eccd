#include "services/common/security.h"

#include <sys/stat.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdint>
#include <functional>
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

// The refusal of a token shorter than 128 bits (issue 24), naming `what` (never the token).
std::string ShortTokenMessage(const std::string& what) {
  return absl::StrCat(what, " is shorter than 128 bits: a token must be >= ", kMinTokenLength,
                      " printable characters (128 bits as hex; make one with `openssl rand -hex ",
                      "32`)");
}

constexpr std::string_view kSha256Prefix = "sha256:";

bool IsLowerHex(std::string_view s) {
  for (char c : s) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

}  // namespace

std::string Sha256Hex(std::string_view data) {
  static constexpr uint32_t k[64] = {
      0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
      0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
      0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
      0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
      0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
      0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
      0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
      0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
      0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
      0xc67178f2};
  uint32_t h[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                   0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
  auto rotr = [](uint32_t x, int n) { return (x >> n) | (x << (32 - n)); };
  std::string msg(data);
  const uint64_t bits = static_cast<uint64_t>(data.size()) * 8;
  msg.push_back(static_cast<char>(0x80));
  while (msg.size() % 64 != 56) msg.push_back('\0');
  for (int i = 7; i >= 0; --i) msg.push_back(static_cast<char>((bits >> (8 * i)) & 0xff));
  for (size_t chunk = 0; chunk < msg.size(); chunk += 64) {
    uint32_t w[64];
    for (int i = 0; i < 16; ++i) {
      const auto* b = reinterpret_cast<const unsigned char*>(msg.data() + chunk + 4 * i);
      w[i] = (uint32_t{b[0]} << 24) | (uint32_t{b[1]} << 16) | (uint32_t{b[2]} << 8) | b[3];
    }
    for (int i = 16; i < 64; ++i) {
      const uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
      const uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
      w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], hh = h[7];
    for (int i = 0; i < 64; ++i) {
      const uint32_t s1 = rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25);
      const uint32_t ch = (e & f) ^ (~e & g);
      const uint32_t t1 = hh + s1 + ch + k[i] + w[i];
      const uint32_t s0 = rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22);
      const uint32_t maj = (a & b) ^ (a & c) ^ (b & c);
      const uint32_t t2 = s0 + maj;
      hh = g;
      g = f;
      f = e;
      e = d + t1;
      d = c;
      c = b;
      b = a;
      a = t1 + t2;
    }
    h[0] += a;
    h[1] += b;
    h[2] += c;
    h[3] += d;
    h[4] += e;
    h[5] += f;
    h[6] += g;
    h[7] += hh;
  }
  return absl::StrFormat("%08x%08x%08x%08x%08x%08x%08x%08x", h[0], h[1], h[2], h[3], h[4], h[5],
                         h[6], h[7]);
}

std::string HashedTokenLine(const Principal& principal, std::string_view token) {
  return absl::StrCat(principal.Name(), " ", std::string(kSha256Prefix), Sha256Hex(token));
}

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
    std::string hash;
    if (fields[1].substr(0, kSha256Prefix.size()) == kSha256Prefix) {
      hash = std::string(fields[1].substr(kSha256Prefix.size()));
      if (hash.size() != 64 || !IsLowerHex(hash)) {
        return absl::InvalidArgumentError(absl::StrCat(
            where, "the token hash of ", p->Name(), " must be sha256: and 64 lowercase hex digits"));
      }
    } else if (fields[1].size() < kMinTokenLength || !Printable(fields[1])) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ShortTokenMessage(absl::StrCat("the token of ", p->Name()))));
    } else {
      hash = Sha256Hex(fields[1]);
    }
    if (!principals.insert(p->Name()).second) {
      return absl::InvalidArgumentError(absl::StrCat(where, p->Name(), " is listed twice"));
    }
    for (const auto& [other_hash, other] : table.entries_) {
      if (other_hash == hash) {
        return absl::InvalidArgumentError(
            absl::StrCat(where, p->Name(), " has the same token as ", other.Name()));
      }
    }
    table.entries_.emplace_back(std::move(hash), *p);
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
  const std::string hash = Sha256Hex(token);
  std::optional<Principal> found;
  for (const auto& [h, p] : entries_) {
    if (ConstantTimeEquals(h, hash) && !found) found = p;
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
    return absl::InvalidArgumentError(
        absl::StrCat("--token-file ", path, ": ", ShortTokenMessage("the token")));
  }
  return std::string(first);
}

bool DriverOnlyStream(std::string_view method) {
  return method == "/scfl.v1.FederationService/CentralAct" ||
         method == "/scfl.v1.LearnerService/Act";
}

void AuthFailureLimiter::Refill(Bucket* b, double now_s) const {
  b->tokens = std::min(burst_, b->tokens + std::max(0.0, now_s - b->at_s) * per_second_);
  b->at_s = now_s;
}

bool AuthFailureLimiter::Allowed(const std::string& client, double now_s) {
  std::lock_guard<std::mutex> lock(mu_);
  const auto it = buckets_.find(client);
  if (it == buckets_.end()) return true;
  Refill(&it->second, now_s);
  return it->second.tokens >= 1.0;
}

void AuthFailureLimiter::Failed(const std::string& client, double now_s) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = buckets_.find(client);
  if (it == buckets_.end()) {
    if (buckets_.size() >= max_clients_) {
      // Forget the client closest to a full bucket (the one that failed least recently).
      auto fullest = buckets_.begin();
      for (auto b = buckets_.begin(); b != buckets_.end(); ++b) {
        Refill(&b->second, now_s);
        if (b->second.tokens > fullest->second.tokens) fullest = b;
      }
      buckets_.erase(fullest);
    }
    it = buckets_.emplace(client, Bucket{burst_, now_s}).first;
  }
  Refill(&it->second, now_s);
  it->second.tokens = std::max(0.0, it->second.tokens - 1.0);
}

namespace {

double MonotonicSeconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Who a refusal is counted against: the client certificate of the connection (hashed), or "" on
// a connection without one (not possible on a server that requires and verifies them).
std::string ClientKey(const grpc::AuthContext* context) {
  if (context == nullptr) return "";
  const std::vector<grpc::string_ref> pem = context->FindPropertyValues("x509_pem_cert");
  if (pem.empty()) return "";
  return Sha256Hex(std::string_view(pem.front().data(), pem.front().size()));
}

}  // namespace

grpc::Status TokenAuthProcessor::Refuse(const std::string& client, std::string_view reason,
                                        std::string message) {
  limiter_->Failed(client, MonotonicSeconds());
  if (on_failure_) on_failure_(reason);
  return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, std::move(message));
}

grpc::Status TokenAuthProcessor::Process(const InputMetadata& auth_metadata,
                                         grpc::AuthContext* context,
                                         OutputMetadata* consumed_auth_metadata,
                                         OutputMetadata*) {
  const auto path = auth_metadata.find(":path");
  const std::string_view method =
      path == auth_metadata.end() ? std::string_view()
                                  : std::string_view(path->second.data(), path->second.size());
  const bool health = method.substr(0, kHealthPrefix.size()) == kHealthPrefix;
  const auto auth = auth_metadata.find("authorization");
  if (auth == auth_metadata.end()) {
    if (health) return grpc::Status::OK;
    return Refuse(ClientKey(context), "missing_token",
                  "missing credentials: no \"authorization: Bearer TOKEN\" metadata");
  }
  const std::string_view value(auth->second.data(), auth->second.size());
  const std::string client = ClientKey(context);
  if (!limiter_->Allowed(client, MonotonicSeconds())) {
    // Every call of this client is refused while it is limited, so that a guess made now cannot
    // succeed; not counted again (the bucket refills at its rate whatever the client does).
    consumed_auth_metadata->emplace("authorization", std::string(value));
    if (on_failure_) on_failure_("rate_limited");
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "too many failed authentications from this client certificate; retry in "
                        "a few seconds");
  }
  const std::optional<std::string_view> token = BearerToken(value);
  std::optional<Principal> principal;
  if (token) principal = table_.Lookup(*token);
  if (!principal) {
    consumed_auth_metadata->emplace("authorization", std::string(value));  // not passed on
    return Refuse(client, "unknown_token", "unknown token");
  }
  if (principal->kind != Principal::Kind::kDriver && DriverOnlyStream(method)) {
    // Refused before a handler thread or a stream slot is taken (issue 24).
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        absl::StrCat(std::string(method.substr(method.rfind('/') + 1)),
                                     ": needs the driver's credential (caller ", principal->Name(),
                                     ")"));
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
  creds->SetAuthMetadataProcessor(
      std::make_shared<TokenAuthProcessor>(*std::move(table), security.on_auth_failure));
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
  return absl::StrCat(kPrincipalProperty, "/", Sha256Hex(token).substr(0, 32));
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
