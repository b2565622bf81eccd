// The `scfl` command.
#include <fstream>
#include <iostream>

#include <CLI/CLI.hpp>

#include "cli/demo.h"
#include "cli/evaluate.h"

int main(int argc, char** argv) {
  CLI::App app{"scfl: Spatiotemporal Continual Federated Learning for multi-UAV edge networks"};
  app.require_subcommand(1);
  // One line per usage error, like every other error of the command.
  app.failure_message([](const CLI::App*, const CLI::Error& e) { return std::string("scfl: ") + e.what() + "\n"; });

  std::string scenario;
  auto* evaluate = app.add_subcommand("evaluate", "Evaluate one frozen deployment (JSON, SPEC 7)");
  evaluate->add_option("--scenario", scenario, "Scenario JSON file, or - for stdin")->required();

  scfl::cli::DemoOptions demo;
  auto* demo_cmd = app.add_subcommand("demo", "Simulator demo: example deployments and a random-policy task chain");
  demo_cmd->add_option("--examples", demo.examples_dir, "Folder of example scenario JSON files");
  demo_cmd->add_option("--seed", demo.seed, "Run seed");
  demo_cmd->add_option("--users", demo.num_users, "Users per phase (M)")->check(CLI::Range(1, 100000));
  demo_cmd->add_option("--episodes", demo.episodes_per_phase, "Episodes per phase")->check(CLI::Range(1, 100000));

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  if (*evaluate) {
    if (scenario == "-") return scfl::cli::RunEvaluate(std::cin, std::cout, std::cerr);
    std::ifstream in(scenario);
    if (!in) {
      std::cerr << "scfl evaluate: cannot open scenario file \"" << scenario << "\"\n";
      return 2;
    }
    return scfl::cli::RunEvaluate(in, std::cout, std::cerr);
  }
  if (*demo_cmd) return scfl::cli::RunDemo(demo, std::cout, std::cerr);
  return 0;
}
