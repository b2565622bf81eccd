// Throw-away credentials for one distributed run (scfl run --mode distributed): one credential per
// principal (issue 24). A fresh CA signs a certificate for every process: the driver, the env, the
// federation and each learner, each with its own EC P-256 key; the driver and each learner get a
// random bearer token; the services get the token table as hashes only (TokenTable: a service
// recognises tokens, it never presents another principal's). Each principal's files are in a
// folder of its own, and each process is started with its own folder's files only (ServiceArgs):
//
//   DIR/                     0700, $TMPDIR/scfl-creds-XXXXXX
//     driver/                cert.pem key.pem ca.pem token
//     env/, federation/      cert.pem key.pem ca.pem tokens        (tokens: "PRINCIPAL sha256:HEX")
//     learner-I/             cert.pem key.pem ca.pem tokens token
//
// every file 0600. The CA's private key is never written: it signs the certificates in memory and
// is gone when Create returns, so no process of the run can mint a certificate. A learner's folder
// holds its own key and token, the CA certificate and the hashes: nothing that lets it act as the
// driver or another learner. The folder is removed by the destructor and, however the creating
// process ends (an error, SIGINT / SIGTERM, even SIGKILL), by a small watcher process that removes
// it once the creator is gone (it waits for the end of a pipe only the creator holds). Nothing in
// it is ever logged. For deployments use scripts/dev-certs.sh (the same layout) or a real CA.
#ifndef SCFL_SERVICES_PLATFORM_DEV_CREDENTIALS_H_
#define SCFL_SERVICES_PLATFORM_DEV_CREDENTIALS_H_

#include <sys/types.h>

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "services/common/security.h"

namespace scfl::services {

class DevCredentials {
 public:
  // Creates the folder under $TMPDIR (or /tmp) and everything in it. The certificates are EC P-256,
  // valid for a day, each named (CN) after its principal, with the subject alternative names
  // localhost, 127.0.0.1 and ::1. Errors: Internal naming the OpenSSL or file step that failed.
  static absl::StatusOr<std::unique_ptr<DevCredentials>> Create(int num_learners);
  ~DevCredentials();
  DevCredentials(const DevCredentials&) = delete;
  DevCredentials& operator=(const DevCredentials&) = delete;

  const std::string& dir() const { return dir_; }
  int num_learners() const { return num_learners_; }
  // The names of every principal with a folder: driver, env, federation, learner-0, ...
  std::vector<std::string> names() const;
  // The folder of `name` (DIR/NAME) and its TLS files (cert.pem, key.pem, ca.pem).
  std::string folder(std::string_view name) const;
  TlsFiles tls_of(std::string_view name) const;
  // The flags that give process `name` its own files and no others: --tls-cert, --tls-key,
  // --tls-ca, --tokens (the hashes), and for learner-I --token-file (its token).
  std::vector<std::string> ServiceArgs(std::string_view name) const;

  const TlsFiles& tls() const { return driver_tls_; }  // the driver's (the client of every call)
  // A service's token table (the env's copy; every service's is the same, hashes only).
  const std::string& tokens_path() const { return tokens_path_; }
  const std::string& driver_token() const { return driver_token_; }
  // The file holding learner i's token (scfl-learner --token-file).
  std::string learner_token_path(int i) const;
  pid_t watcher_pid() const { return watcher_pid_; }  // the process that removes dir() (-1: none)

 private:
  DevCredentials() = default;

  std::string dir_;
  int num_learners_ = 0;
  TlsFiles driver_tls_;
  std::string tokens_path_;
  std::string driver_token_;
  int watcher_fd_ = -1;  // the write end of the watcher's pipe
  pid_t watcher_pid_ = -1;
};

// A random token: 32 bytes from the OS's CSPRNG, hex (64 characters).
absl::StatusOr<std::string> RandomToken();

}  // namespace scfl::services

#endif  // SCFL_SERVICES_PLATFORM_DEV_CREDENTIALS_H_
