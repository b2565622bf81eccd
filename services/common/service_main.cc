#include "services/common/service_main.h"

#include <fstream>
#include <iostream>
#include <iterator>

#include "core/common/version.h"
#include "core/experiment/config.h"
#include "services/common/server.h"

namespace scfl::services {

int ServiceMain(int argc, char** argv, const ServiceMainSpec& spec) {
  CLI::App app{spec.description};
  app.set_version_flag("--version", VersionLine(spec.name));
  ServeOptions options;
  options.name = spec.name;
  options.listen = "127.0.0.1:0";
  std::string config_path;
  app.add_option("--listen", options.listen, "HOST:PORT to serve on (port 0: a free port)");
  app.add_option("--metrics-port", options.metrics_port,
                 "Prometheus /metrics port (-1: none, 0: a free port)");
  app.add_option("--config", config_path, spec.config_help);
  if (spec.add_options) spec.add_options(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << spec.name << ": " << e.what() << "\n";
    return 2;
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
  Metrics metrics;
  absl::StatusOr<Served> served = spec.start(&metrics, yaml);
  if (!served.ok()) {
    std::cerr << spec.name << ": " << served.status().message();
    if (!config_path.empty()) std::cerr << " (in " << config_path << ")";
    std::cerr << "\n";
    return 2;
  }
  return ServeUntilSignal(options, served->services, &metrics);
}

}  // namespace scfl::services
