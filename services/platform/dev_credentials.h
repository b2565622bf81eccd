// Throw-away credentials for one distributed run (scfl run --mode distributed): a fresh CA, one
// leaf certificate every local process presents (server and client: mutual TLS on loopback), a
// random bearer token for the driver and one per learner, and the services' token table. Written
// into a private temporary folder (mode 0700, files 0600) that the destructor removes; nothing in
// it outlives the run or is ever logged. For deployments use scripts/dev-certs.sh or a real CA.
#ifndef SCFL_SERVICES_PLATFORM_DEV_CREDENTIALS_H_
#define SCFL_SERVICES_PLATFORM_DEV_CREDENTIALS_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "services/common/security.h"

namespace scfl::services {

class DevCredentials {
 public:
  // Creates the folder under $TMPDIR (or /tmp) and everything in it. The certificates are EC P-256,
  // valid for a day, with the subject alternative names localhost, 127.0.0.1 and ::1. Errors:
  // Internal naming the OpenSSL or file step that failed.
  static absl::StatusOr<std::unique_ptr<DevCredentials>> Create(int num_learners);
  ~DevCredentials();
  DevCredentials(const DevCredentials&) = delete;
  DevCredentials& operator=(const DevCredentials&) = delete;

  const std::string& dir() const { return dir_; }
  const TlsFiles& tls() const { return tls_; }             // cert/key/ca every process uses
  const std::string& tokens_path() const { return tokens_path_; }  // the services' table
  const std::string& driver_token() const { return driver_token_; }
  // The file holding learner i's token (scfl-learner --token-file).
  std::string learner_token_path(int i) const;

 private:
  DevCredentials() = default;

  std::string dir_;
  TlsFiles tls_;
  std::string tokens_path_;
  std::string driver_token_;
  std::vector<std::string> learner_token_paths_;
};

// A random token: 32 bytes from the OS's CSPRNG, hex (64 characters).
absl::StatusOr<std::string> RandomToken();

}  // namespace scfl::services

#endif  // SCFL_SERVICES_PLATFORM_DEV_CREDENTIALS_H_
