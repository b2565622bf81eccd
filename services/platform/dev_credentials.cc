#include "services/platform/dev_credentials.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <stdexcept>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "openssl/bio.h"
#include "openssl/evp.h"
#include "openssl/pem.h"
#include "openssl/rand.h"
#include "openssl/x509.h"
#include "openssl/x509v3.h"

namespace scfl::services {
namespace {

struct Freer {
  void operator()(EVP_PKEY* p) const { EVP_PKEY_free(p); }
  void operator()(X509* p) const { X509_free(p); }
  void operator()(BIO* p) const { BIO_free(p); }
  void operator()(X509_EXTENSION* p) const { X509_EXTENSION_free(p); }
};
template <typename T>
using Owned = std::unique_ptr<T, Freer>;

absl::Status OpenSslError(const char* step) {
  return absl::InternalError(absl::StrCat("dev credentials: ", step, " failed (OpenSSL)"));
}

absl::Status AddExtension(X509* cert, X509* issuer, int nid, const char* value) {
  X509V3_CTX ctx;
  X509V3_set_ctx_nodb(&ctx);
  X509V3_set_ctx(&ctx, issuer, cert, nullptr, nullptr, 0);
  Owned<X509_EXTENSION> ext(X509V3_EXT_conf_nid(nullptr, &ctx, nid, value));
  if (!ext || X509_add_ext(cert, ext.get(), -1) != 1) return OpenSslError("X509_add_ext");
  return absl::OkStatus();
}

// A certificate for `key` named `cn`, signed by (issuer, issuer_key), or self-signed when issuer
// is null.
absl::StatusOr<Owned<X509>> MakeCert(EVP_PKEY* key, const char* cn, X509* issuer,
                                     EVP_PKEY* issuer_key, long serial) {
  Owned<X509> cert(X509_new());
  if (!cert) return OpenSslError("X509_new");
  X509_set_version(cert.get(), 2);
  ASN1_INTEGER_set(X509_get_serialNumber(cert.get()), serial);
  X509_gmtime_adj(X509_getm_notBefore(cert.get()), -3600);
  X509_gmtime_adj(X509_getm_notAfter(cert.get()), 24 * 3600);
  X509_set_pubkey(cert.get(), key);
  X509_NAME* name = X509_get_subject_name(cert.get());
  X509_NAME_add_entry_by_txt(name, "O", MBSTRING_ASC,
                             reinterpret_cast<const unsigned char*>("scfl dev"), -1, -1, 0);
  X509_NAME_add_entry_by_txt(name, "CN", MBSTRING_ASC, reinterpret_cast<const unsigned char*>(cn),
                             -1, -1, 0);
  X509* signer = issuer != nullptr ? issuer : cert.get();
  X509_set_issuer_name(cert.get(), X509_get_subject_name(signer));
  if (issuer == nullptr) {
    if (absl::Status s = AddExtension(cert.get(), signer, NID_basic_constraints, "critical,CA:TRUE"); !s.ok()) return s;
    if (absl::Status s = AddExtension(cert.get(), signer, NID_key_usage, "critical,keyCertSign,cRLSign"); !s.ok()) return s;
  } else {
    if (absl::Status s = AddExtension(cert.get(), signer, NID_basic_constraints, "critical,CA:FALSE"); !s.ok()) return s;
    if (absl::Status s = AddExtension(cert.get(), signer, NID_key_usage, "critical,digitalSignature"); !s.ok()) return s;
    if (absl::Status s = AddExtension(cert.get(), signer, NID_ext_key_usage, "serverAuth,clientAuth"); !s.ok()) return s;
    if (absl::Status s = AddExtension(cert.get(), signer, NID_subject_alt_name,
                                      "DNS:localhost,IP:127.0.0.1,IP:::1");
        !s.ok()) {
      return s;
    }
  }
  if (absl::Status s = AddExtension(cert.get(), signer, NID_subject_key_identifier, "hash"); !s.ok()) return s;
  if (X509_sign(cert.get(), issuer_key != nullptr ? issuer_key : key, EVP_sha256()) <= 0) {
    return OpenSslError("X509_sign");
  }
  return cert;
}

// Writes `data` to `path` with mode 0600.
absl::Status WritePrivate(const std::string& path, const std::string& data) {
  const int fd = open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) return absl::InternalError(absl::StrCat("dev credentials: cannot create ", path));
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = write(fd, data.data() + done, data.size() - done);
    if (n <= 0) {
      close(fd);
      return absl::InternalError(absl::StrCat("dev credentials: cannot write ", path));
    }
    done += static_cast<size_t>(n);
  }
  close(fd);
  return absl::OkStatus();
}

template <typename WriteFn>
absl::StatusOr<std::string> Pem(WriteFn write) {
  Owned<BIO> bio(BIO_new(BIO_s_mem()));
  if (!bio || write(bio.get()) != 1) return OpenSslError("PEM_write");
  char* data = nullptr;
  const long n = BIO_get_mem_data(bio.get(), &data);
  return std::string(data, static_cast<size_t>(n));
}

}  // namespace

absl::StatusOr<std::string> RandomToken() {
  unsigned char bytes[32];
  if (RAND_bytes(bytes, sizeof(bytes)) != 1) return OpenSslError("RAND_bytes");
  return absl::BytesToHexString(
      absl::string_view(reinterpret_cast<const char*>(bytes), sizeof(bytes)));
}

namespace {

// Starts the process that removes `dir` once this process is gone: /bin/sh waiting on a pipe whose
// only write end this process holds (close-on-exec, so no child started later holds it); when it
// reads end-of-file (this process closed it or ended in any way) it removes the folder. It leaves
// the terminal's process group and ignores SIGINT, SIGTERM and SIGHUP, so a Ctrl-C that stops the
// run does not stop it first. Between fork and exec only async-signal-safe calls.
pid_t StartWatcher(const std::string& dir, int* write_fd) {
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0) return -1;
  const char* argv[] = {"/bin/sh", "-c", "read _ignored; rm -rf -- \"$0\"", dir.c_str(), nullptr};
  const pid_t pid = fork();
  if (pid < 0) {
    close(fds[0]);
    close(fds[1]);
    return -1;
  }
  if (pid == 0) {
    setsid();
    signal(SIGINT, SIG_IGN);
    signal(SIGTERM, SIG_IGN);
    signal(SIGHUP, SIG_IGN);
    signal(SIGPIPE, SIG_IGN);
    dup2(fds[0], STDIN_FILENO);  // dup2 clears close-on-exec on the copy
    const int null = open("/dev/null", O_WRONLY);
    if (null >= 0) {
      dup2(null, STDOUT_FILENO);
      dup2(null, STDERR_FILENO);
    }
    execv(argv[0], const_cast<char* const*>(argv));
    _exit(127);
  }
  close(fds[0]);
  *write_fd = fds[1];
  return pid;
}

constexpr const char* kCertFile = "cert.pem";
constexpr const char* kKeyFile = "key.pem";
constexpr const char* kCaFile = "ca.pem";
constexpr const char* kTokensFile = "tokens";
constexpr const char* kTokenFile = "token";

}  // namespace

std::vector<std::string> DevCredentials::names() const {
  std::vector<std::string> out = {"driver", "env", "federation"};
  for (int i = 0; i < num_learners_; ++i) out.push_back(absl::StrCat("learner-", i));
  return out;
}

std::string DevCredentials::folder(std::string_view name) const {
  return absl::StrCat(dir_, "/", std::string(name));
}

TlsFiles DevCredentials::tls_of(std::string_view name) const {
  const std::string f = folder(name);
  return {.cert = f + "/" + kCertFile, .key = f + "/" + kKeyFile, .ca = f + "/" + kCaFile};
}

std::vector<std::string> DevCredentials::ServiceArgs(std::string_view name) const {
  const TlsFiles tls = tls_of(name);
  std::vector<std::string> args = {"--tls-cert", tls.cert, "--tls-key", tls.key, "--tls-ca", tls.ca,
                                   "--tokens", folder(name) + "/" + kTokensFile};
  if (name.substr(0, 8) == "learner-") {
    args.insert(args.end(), {"--token-file", folder(name) + "/" + kTokenFile});
  }
  return args;
}

absl::StatusOr<std::unique_ptr<DevCredentials>> DevCredentials::Create(int num_learners) {
  const char* tmp = std::getenv("TMPDIR");
  std::string pattern = absl::StrCat(tmp != nullptr && *tmp ? tmp : "/tmp", "/scfl-creds-XXXXXX");
  if (mkdtemp(pattern.data()) == nullptr) {
    return absl::InternalError(absl::StrCat("dev credentials: cannot create a folder like ", pattern));
  }
  std::unique_ptr<DevCredentials> c(new DevCredentials());
  c->dir_ = pattern;  // mkdtemp makes it 0700
  c->num_learners_ = num_learners;
  c->watcher_pid_ = StartWatcher(c->dir_, &c->watcher_fd_);

  // The CA: its key lives in this function only.
  Owned<EVP_PKEY> ca_key(EVP_EC_gen("P-256"));
  if (!ca_key) return OpenSslError("EVP_EC_gen");
  absl::StatusOr<Owned<X509>> ca = MakeCert(ca_key.get(), "scfl dev CA", nullptr, nullptr, 1);
  if (!ca.ok()) return ca.status();
  absl::StatusOr<std::string> ca_pem = Pem([&](BIO* b) { return PEM_write_bio_X509(b, ca->get()); });
  if (!ca_pem.ok()) return ca_pem.status();

  // The tokens, and the table of their hashes.
  absl::StatusOr<std::string> driver = RandomToken();
  if (!driver.ok()) return driver.status();
  c->driver_token_ = *driver;
  std::vector<std::string> learner_tokens;
  std::string table = absl::StrCat(
      "# scfl run: the token hashes of one distributed run (PRINCIPAL sha256:HEX)\n",
      HashedTokenLine(Principal{Principal::Kind::kDriver, -1}, *driver), "\n");
  for (int i = 0; i < num_learners; ++i) {
    absl::StatusOr<std::string> t = RandomToken();
    if (!t.ok()) return t.status();
    learner_tokens.push_back(*t);
    absl::StrAppend(&table, HashedTokenLine(Principal{Principal::Kind::kLearner, i}, *t), "\n");
  }

  long serial = 2;
  for (const std::string& name : c->names()) {
    const std::string f = c->folder(name);
    if (mkdir(f.c_str(), 0700) != 0) {
      return absl::InternalError(absl::StrCat("dev credentials: cannot create ", f));
    }
    Owned<EVP_PKEY> key(EVP_EC_gen("P-256"));
    if (!key) return OpenSslError("EVP_EC_gen");
    absl::StatusOr<Owned<X509>> leaf = MakeCert(key.get(), name.c_str(), ca->get(), ca_key.get(), serial++);
    if (!leaf.ok()) return leaf.status();
    absl::StatusOr<std::string> cert_pem =
        Pem([&](BIO* b) { return PEM_write_bio_X509(b, leaf->get()); });
    absl::StatusOr<std::string> key_pem = Pem([&](BIO* b) {
      return PEM_write_bio_PrivateKey(b, key.get(), nullptr, nullptr, 0, nullptr, nullptr);
    });
    if (!cert_pem.ok()) return cert_pem.status();
    if (!key_pem.ok()) return key_pem.status();
    const TlsFiles tls = c->tls_of(name);
    if (absl::Status s = WritePrivate(tls.ca, *ca_pem); !s.ok()) return s;
    if (absl::Status s = WritePrivate(tls.cert, *cert_pem); !s.ok()) return s;
    if (absl::Status s = WritePrivate(tls.key, *key_pem); !s.ok()) return s;
    if (name != "driver") {
      if (absl::Status s = WritePrivate(f + "/" + kTokensFile, table); !s.ok()) return s;
    }
    std::string token;
    if (name == "driver") {
      token = *driver;
    } else if (name.rfind("learner-", 0) == 0) {
      token = learner_tokens[std::stoi(name.substr(8))];
    }
    if (!token.empty()) {
      if (absl::Status s = WritePrivate(f + "/" + kTokenFile, token + "\n"); !s.ok()) return s;
    }
  }
  c->driver_tls_ = c->tls_of("driver");
  c->tokens_path_ = c->folder("env") + "/" + kTokensFile;
  return c;
}

std::string DevCredentials::learner_token_path(int i) const {
  if (i < 0 || i >= num_learners_) {
    throw std::out_of_range(absl::StrCat("learner_token_path: no learner ", i));
  }
  return absl::StrCat(folder(absl::StrCat("learner-", i)), "/", kTokenFile);
}

DevCredentials::~DevCredentials() {
  if (!dir_.empty()) {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  if (watcher_fd_ >= 0) close(watcher_fd_);  // the watcher wakes, finds nothing left, and ends
  if (watcher_pid_ > 0) {
    int status = 0;
    waitpid(watcher_pid_, &status, 0);
  }
}

}  // namespace scfl::services
