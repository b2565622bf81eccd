#include "services/common/service_main.h"

#include <fstream>
#include <iostream>
#include <iterator>

#include "core/common/version.h"
#include "core/experiment/config.h"
#include "services/common/security.h"
#include "services/common/server.h"

namespace scfl::services {

void AddSecurityOptions(CLI::App& app, TlsFiles* tls, bool* insecure) {
  app.add_option("--tls-cert", tls->cert, "PEM certificate chain this process presents (TLS)");
  app.add_option("--tls-key", tls->key, "PEM private key of --tls-cert");
  app.add_option("--tls-ca", tls->ca, "PEM CA certificate the peers must chain to (mutual TLS)");
  app.add_flag("--insecure", *insecure,
               "Plaintext without authentication (development on one trusted machine only)");
}

int ServiceMain(int argc, char** argv, const ServiceMainSpec& spec) {
  CLI::App app{spec.description};
  app.set_version_flag("--version", VersionLine(spec.name));
  ServeOptions options;
  options.name = spec.name;
  options.listen = "127.0.0.1:0";
  std::string config_path, token_file;
  bool insecure = false;
  int64_t max_message_bytes = 0;
  double idle_s = options.limits.stream_idle_timeout.count() / 1000.0;
  app.add_option("--listen", options.listen,
                 "HOST:PORT to serve on (default 127.0.0.1:0, loopback only; port 0: a free port)");
  app.add_option("--metrics-port", options.metrics_port,
                 "Prometheus /metrics port (-1: none, 0: a free port)");
  app.add_option("--metrics-host", options.metrics_host,
                 "Address of the metrics endpoint (default 127.0.0.1)");
  app.add_option("--config", config_path, spec.config_help);
  AddSecurityOptions(app, &options.security.tls, &insecure);
  app.add_option("--tokens", options.security.tokens_path,
                 "Token table: one \"PRINCIPAL TOKEN\" a line, PRINCIPAL driver or learner-I");
  if (spec.makes_calls) {
    app.add_option("--token-file", token_file,
                   "File holding this process's bearer token for its own calls");
  }
  app.add_option("--max-message-bytes", max_message_bytes,
                 "Largest message accepted or sent (default: derived from --config, else 64 MiB)")
      ->check(CLI::Range(int64_t{1024}, int64_t{INT32_MAX}));
  app.add_option("--stream-idle-timeout", idle_s,
                 "Seconds a stream may go without a message before it is cancelled")
      ->check(CLI::PositiveNumber);
  app.add_option("--max-streams", options.limits.max_streams_per_connection,
                 "Concurrent streams per client connection")
      ->check(CLI::Range(1, 1 << 16));
  app.add_option("--max-open-streams", options.limits.max_open_streams,
                 "Bidirectional streams served at once (the rest of the handler threads stay for "
                 "unary calls)")
      ->check(CLI::Range(1, options.limits.max_threads - 1));
  app.add_option("--max-buffered-bytes", options.limits.max_buffered_bytes,
                 "gRPC memory quota of the server (default: 2 x the message bound + 64 MiB, at "
                 "least 256 MiB)")
      ->check(CLI::Range(int64_t{1} << 20, int64_t{1} << 40));
  app.add_option("--max-connections", options.max_connections,
                 "TCP connections held at once (default 1024, at most the open-file limit - 256); "
                 "more wait until some close")
      ->check(CLI::Range(1, 1 << 20));
  app.add_flag("--reflection", options.reflection, "Serve gRPC server reflection (off by default)");
  if (spec.add_options) spec.add_options(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << spec.name << ": " << e.what() << "\n";
    return 2;
  }
  options.limits.stream_idle_timeout = std::chrono::milliseconds(static_cast<int64_t>(idle_s * 1000));
  options.security.insecure = insecure;
  if (insecure && (!options.security.tls.empty() || !options.security.tokens_path.empty())) {
    std::cerr << spec.name << ": --insecure cannot be combined with --tls-* or --tokens\n";
    return 2;
  }
  // Fail closed: check the TLS files and the token table before anything starts.
  if (absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> c =
          MakeServerCredentials(options.security);
      !c.ok()) {
    std::cerr << spec.name << ": " << c.status().message() << "\n";
    return 2;
  }
  if (insecure) {
    std::cerr << spec.name << ": --insecure: plaintext and no authentication; anyone who can reach "
              << options.listen << " controls this service\n";
  }
  std::optional<std::string> yaml;
  if (!config_path.empty()) {
    // A directory or an empty file is refused, naming it (never the silent default run).
    absl::StatusOr<std::string> text = experiment::ReadConfigFile(config_path);
    if (!text.ok()) {
      std::cerr << spec.name << ": --config: " << text.status().message() << "\n";
      return 2;
    }
    yaml = *std::move(text);
  }
  if (max_message_bytes > 0) {
    options.limits.max_message_bytes = max_message_bytes;
  } else if (yaml.has_value()) {
    absl::StatusOr<experiment::RunConfig> config = experiment::ParseRunConfig(*yaml);
    absl::StatusOr<int64_t> bytes =
        config.ok() ? MaxMessageBytes(*config) : absl::StatusOr<int64_t>(config.status());
    if (!bytes.ok()) {
      std::cerr << spec.name << ": " << bytes.status().message() << " (in " << config_path << ")\n";
      return 2;
    }
    options.limits.max_message_bytes = *bytes;
  }
  ChannelConfig outgoing;
  outgoing.limits = options.limits;
  ClientSecurity client;
  client.insecure = insecure;
  client.tls = options.security.tls;
  if (!token_file.empty()) {
    absl::StatusOr<std::string> token = ReadTokenFile(token_file);
    if (!token.ok()) {
      std::cerr << spec.name << ": " << token.status().message() << "\n";
      return 2;
    }
    client.token = *token;
  }
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> credentials =
      MakeChannelCredentials(client);
  if (!credentials.ok()) {
    std::cerr << spec.name << ": " << credentials.status().message() << "\n";
    return 2;
  }
  outgoing.credentials = *credentials;
  Metrics metrics;
  absl::StatusOr<Served> served = spec.start(&metrics, yaml, outgoing);
  if (!served.ok()) {
    std::cerr << spec.name << ": " << served.status().message();
    if (!config_path.empty()) std::cerr << " (in " << config_path << ")";
    std::cerr << "\n";
    return 2;
  }
  return ServeUntilSignal(options, served->services, &metrics);
}

}  // namespace scfl::services
