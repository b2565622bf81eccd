// `scfl health ADDR [--service NAME] [--timeout S]`: one grpc.health.v1 Check, for container
// HEALTHCHECKs and scripts. Prints the status ("SERVING") on stdout and exits 0 when the server
// (or the named service, e.g. scfl.v1.EnvService) is SERVING; otherwise one line on stderr and
// exit 1 (NOT_SERVING, an unknown service name, nothing answering within the timeout). With
// --tls-cert/--tls-key/--tls-ca it speaks mutual TLS (a TLS service refuses plaintext).
#ifndef SCFL_CLI_HEALTH_H_
#define SCFL_CLI_HEALTH_H_

#include <iosfwd>
#include <string>

#include "services/common/security.h"

namespace scfl::cli {

struct HealthOptions {
  std::string address;  // host:port or unix:PATH
  std::string service;  // "" = the server as a whole
  double timeout_s = 5.0;
  // A TLS server: the client certificate, its key and the CA (no token: health needs none).
  // All empty: plaintext.
  services::TlsFiles tls;
};

int RunHealth(const HealthOptions& options, std::ostream& out, std::ostream& err);

}  // namespace scfl::cli

#endif  // SCFL_CLI_HEALTH_H_
