// The `scfl` command.
#include "core/common/cpu_check.h"  // refuses a CPU without the build's instruction set
#include <chrono>
#include <fstream>
#include <iostream>

#include <CLI/CLI.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "cli/config_check.h"
#include "cli/demo.h"
#include "cli/eval.h"
#include "cli/evaluate.h"
#include "cli/health.h"
#include "cli/interrupt_hint.h"
#include "cli/usage.h"
#include "core/common/version.h"
#include "core/experiment/method.h"
#include "services/common/server.h"
#include "cli/report.h"
#include "cli/sweep.h"
#include "services/common/service_main.h"
#include "services/platform/run.h"

int main(int argc, char** argv) {
  CLI::App app{"scfl: Spatiotemporal Continual Federated Learning for multi-UAV edge networks",
               "scfl"};
  app.require_subcommand(1);
  app.set_version_flag("--version", scfl::VersionLine("scfl"), "Print the version and git commit");

  // Two evaluations, named for what they take: a scenario (UAV positions, users) or a run folder.
  // Their first names, `evaluate` and `eval`, stay as aliases.
  std::string scenario;
  auto* evaluate = app.add_subcommand(
      "eval-scenario",
      "KPIs of one fixed deployment given as JSON (UAV positions and users; SPEC 7); no policy, no "
      "learning. Old name: evaluate (still accepted)");
  evaluate->alias("evaluate");
  evaluate->add_option("--scenario", scenario, "Scenario JSON file, or - for stdin")->required();

  scfl::cli::DemoOptions demo;
  auto* demo_cmd = app.add_subcommand("demo", "Simulator demo: example deployments and a random-policy task chain");
  demo_cmd->add_option("--examples", demo.examples_dir, "Folder of example scenario JSON files");
  demo_cmd->add_option("--seed", demo.seed, "Run seed")->check(scfl::cli::UnsignedInteger());
  demo_cmd->add_option("--users", demo.num_users, "Users per phase (M)")->check(CLI::Range(1, 100000));
  demo_cmd->add_option("--episodes", demo.episodes_per_phase, "Episodes per phase")->check(CLI::Range(1, 100000));

  scfl::cli::EvalOptions eval;
  auto* eval_cmd = app.add_subcommand(
      "eval-run",
      "Evaluate the policy a training run saved (a run folder of scfl run), frozen, no learning "
      "(SPEC 9); CSV on stdout or --out. Old name: eval (still accepted)");
  eval_cmd->alias("eval");
  eval_cmd->add_option("--run", eval.run_dir, "Run folder (written by scfl run)")->required();
  eval_cmd->add_option("--checkpoint", eval.checkpoint,
                       "Task whose end-of-task checkpoint to evaluate (default: the chain's last)");
  eval_cmd->add_option("--phase", eval.phase, "Evaluate on this phase only (default: every phase)");
  eval_cmd->add_option("--episodes", eval.episodes, "Evaluation episodes per phase")
      ->check(CLI::Range(0, 10000));
  eval_cmd->add_flag("--sampled", eval.sampled, "Sample actions from the policy (default: greedy argmax)");
  eval_cmd->add_flag("--untrained", eval.untrained, "Evaluate the run's initial (untrained) policy");
  eval_cmd->add_option("--out", eval.out_path, "Write the CSV to this file instead of stdout");

  scfl::services::PlatformOptions run;
  std::string mode = "embedded";
  uint64_t seed = 0;
  std::string method;
  bool no_progress = false;
  auto* run_cmd = app.add_subcommand("run", "Train one method on a task chain (configs/*.yaml) and write a run folder");
  run_cmd->add_option("--config", run.config_path,
                      "Run config (YAML), e.g. configs/quick.yaml (required unless --resume)");
  run_cmd->add_option("--out", run.out_dir,
                      "Run folder (default runs/<method>-seed<seed>); refused if it holds a run, "
                      "unless --overwrite or --resume");
  run_cmd->add_flag("--overwrite", run.overwrite, "Replace the run the --out folder holds");
  run_cmd->add_option("--resume", run.resume_dir,
                      "Continue the run in this folder from its last resume state (any --mode; "
                      "checkpoint.every_episodes sets the cadence)");
  run_cmd->add_option("--mode", mode,
                      "embedded (one process), distributed (the services as local processes over gRPC) or "
                      "remote (services already running at --*-address)");
  run_cmd->add_option("--env-address", run.env_address, "remote mode: host:port of scfl-env");
  run_cmd->add_option("--federation-address", run.federation_address, "remote mode: host:port of scfl-federation");
  run_cmd->add_option("--learner-address", run.learner_addresses,
                      "remote mode: host:port of the scfl-learner of each UAV, in UAV order (repeatable)");
  run_cmd->add_option("--metrics-port", run.metrics_port, "Expose Prometheus metrics on this port (0: a free one)")
      ->check(CLI::Range(0, 65535));
  run_cmd->add_option("--metrics-host", run.metrics_host,
                      "Address the metrics endpoint binds (default 127.0.0.1; 0.0.0.0 in a container)");
  auto* seed_opt = run_cmd->add_option("--seed", seed, "Run seed, an unsigned integer (same as --set run.seed=S)")
                       ->check(scfl::cli::UnsignedInteger());
  const std::vector<std::string> methods = scfl::experiment::MethodNames();
  auto* method_opt = run_cmd->add_option(
      "--method", method,
      "Method: " + absl::StrJoin(methods, ", ") + " (same as --set run.method=NAME)");
  run_cmd->add_option("--set", run.overrides, "Override a config key: key=value (repeatable), e.g. training.epochs=5");
  run_cmd->add_flag("--no-progress", no_progress, "No progress line");
  // Security and bounds (services/common/security.h, channel_options.h).
  scfl::services::AddSecurityOptions(*run_cmd, &run.tls, &run.insecure);
  run_cmd->add_option("--token-file", run.token_file,
                      "remote mode: file holding the driver's bearer token");
  run_cmd->add_option("--max-message-bytes", run.max_message_bytes,
                      "Largest gRPC message (default: the largest legal message of the config)")
      ->check(CLI::Range(int64_t{1024}, int64_t{INT32_MAX}));
  double final_scrape_wait_s = 0;
  run_cmd->add_option("--final-scrape-wait", final_scrape_wait_s,
                      "With --metrics-port: at the end, wait up to this many seconds for one more "
                      "Prometheus scrape, so the last episodes reach it (0: none)")
      ->check(CLI::Range(0.0, 600.0));

  // Experiments (docs/experiments.md): their options live in cli/sweep.cc and cli/report.cc.
  scfl::cli::SweepOptions sweep;
  auto* sweep_cmd = scfl::cli::AddSweepCommand(app, &sweep);
  scfl::cli::ReportOptions report;
  auto* report_cmd = scfl::cli::AddReportCommand(app, &report);

  scfl::cli::HealthOptions health;
  auto* health_cmd = app.add_subcommand(
      "health", "Check a service's gRPC health (grpc.health.v1): exit 0 when SERVING, else 1");
  health_cmd->add_option("address", health.address, "host:port (or unix:PATH) of the service")
      ->required();
  health_cmd->add_option("--service", health.service,
                         "Service name, e.g. scfl.v1.EnvService (default: the whole server)");
  health_cmd->add_option("--timeout", health.timeout_s, "Seconds to wait for the answer")
      ->check(CLI::Range(0.001, 3600.0));
  bool health_insecure = false;  // the default without TLS files; accepted for symmetry
  scfl::services::AddSecurityOptions(*health_cmd, &health.tls, &health_insecure);

  if (const int code = scfl::cli::CheckUsage(app, argc, argv, std::cerr); code >= 0) return code;
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return scfl::cli::ExitOnParseError(app, e, std::cout, std::cerr);
  }

  if (*evaluate) {
    if (scenario == "-") return scfl::cli::RunEvaluate(std::cin, std::cout, std::cerr);
    std::ifstream in(scenario);
    if (!in) {
      std::cerr << "scfl eval-scenario: cannot open scenario file \"" << scenario << "\"\n";
      return 2;
    }
    return scfl::cli::RunEvaluate(in, std::cout, std::cerr);
  }
  if (*health_cmd) return scfl::cli::RunHealth(health, std::cout, std::cerr);
  if (*run_cmd) {
    if (const std::string problem =
            scfl::cli::CheckChoice("--mode", mode, {"embedded", "distributed", "remote"});
        !problem.empty()) {
      std::cerr << "scfl run: " << problem << "\n";
      return 2;
    }
    if (run.config_path.empty() && run.resume_dir.empty()) {
      std::cerr << "scfl run: --config is required (or --resume DIR to continue a run)\n";
      return 2;
    }
    scfl::services::MetricsEndpoint::SetFinalScrapeWait(
        std::chrono::milliseconds(static_cast<int64_t>(final_scrape_wait_s * 1000)));
    if (*method_opt) {
      if (const std::string problem = scfl::cli::CheckChoice("--method", method, methods);
          !problem.empty()) {
        std::cerr << "scfl run: " << problem << "\n";
        return 2;
      }
    }
    if (*seed_opt) run.seed = seed;
    if (*method_opt) run.method = method;
    // The config, checked here first so that an error names its source once: the file, or the
    // override (--set, --seed, --method) that brought the bad value in.
    const std::string config_path =
        run.config_path.empty() ? run.resume_dir + "/config.yaml" : run.config_path;
    std::string run_dir = run.resume_dir.empty() ? run.out_dir : run.resume_dir;
    if (!run.config_path.empty() || std::ifstream(config_path)) {
      std::vector<scfl::cli::Override> overrides = scfl::cli::SetOverrides(run.overrides);
      if (*seed_opt) overrides.push_back({absl::StrCat("--seed ", seed), absl::StrCat("run.seed=", seed)});
      if (*method_opt) overrides.push_back({"--method " + method, "run.method=" + method});
      absl::StatusOr<scfl::experiment::RunConfig> config =
          scfl::cli::LoadConfigNamingTheSource(config_path, overrides);
      if (!config.ok()) {
        std::cerr << "scfl run: " << config.status().message() << "\n";
        return 2;
      }
      // RunPlatform's default folder (services/platform/run.cc).
      if (run_dir.empty()) run_dir = absl::StrCat("runs/", config->method, "-seed", config->seed);
    }
    if (!run_dir.empty()) {
      scfl::cli::InstallInterruptHint(scfl::cli::ResumeCommand(argc, argv, run_dir), run_dir);
    }
    run.mode = mode == "distributed" ? scfl::services::RunMode::kDistributed
               : mode == "remote"    ? scfl::services::RunMode::kRemote
                                     : scfl::services::RunMode::kEmbedded;
    run.progress = !no_progress;
    return scfl::services::RunPlatform(run, std::cout, std::cerr);
  }
  if (*sweep_cmd) return scfl::cli::RunSweep(sweep, std::cout, std::cerr);
  if (*report_cmd) return scfl::cli::RunReport(report, std::cout, std::cerr);
  if (*eval_cmd) return scfl::cli::RunEval(eval, std::cout, std::cerr);
  if (*demo_cmd) return scfl::cli::RunDemo(demo, std::cout, std::cerr);
  return 0;
}
