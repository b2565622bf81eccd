#include "cli/sweep.h"
#include "core/common/atomic_file.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <ostream>
#include <set>
#include <sstream>
#include <thread>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <yaml-cpp/yaml.h>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "cli/config_check.h"
#include "cli/sweep_schedule.h"
#include "cli/usage.h"
#include "core/experiment/config.h"
#include "core/experiment/method.h"
#include "core/experiment/resume.h"

namespace scfl::cli {
namespace fs = std::filesystem;
namespace {

constexpr char kMarker[] = "sweep-done.json";

absl::Status Bad(const std::string& why) { return absl::InvalidArgumentError(why); }

std::string Trim(std::string s) {
  const auto b = s.find_first_not_of(" \t");
  const auto e = s.find_last_not_of(" \t");
  return b == std::string::npos ? "" : s.substr(b, e - b + 1);
}

// Splits on commas that are not inside [] or {}.
std::vector<std::string> SplitTopLevel(const std::string& s) {
  std::vector<std::string> parts;
  std::string cur;
  int depth = 0;
  for (char c : s) {
    if (c == '[' || c == '{') ++depth;
    if (c == ']' || c == '}') --depth;
    if (c == ',' && depth == 0) {
      parts.push_back(Trim(cur));
      cur.clear();
    } else {
      cur += c;
    }
  }
  parts.push_back(Trim(cur));
  return parts;
}

// A file-name-safe form of a grid value: [A-Za-z0-9._+-] kept, anything else '_'.
std::string Safe(const std::string& s) {
  std::string r;
  for (char c : s) r += (std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '+' || c == '-') ? c : '_';
  return r;
}

std::string LastSegment(const std::string& key) {
  const auto p = key.rfind('.');
  return p == std::string::npos ? key : key.substr(p + 1);
}

std::string ReadFile(const std::string& path, bool* ok) {
  std::ifstream in(path, std::ios::binary);
  *ok = static_cast<bool>(in);
  std::ostringstream s;
  if (in) s << in.rdbuf();
  return s.str();
}

int CountDataLines(const std::string& path) {
  std::ifstream in(path);
  if (!in) return -1;
  std::string line;
  int n = -1;  // the header
  while (std::getline(in, line)) {
    if (!line.empty()) ++n;
  }
  return n;
}

std::string Duration(double s) {
  if (s < 0 || !std::isfinite(s)) return "?";
  const long t = static_cast<long>(s + 0.5);
  if (t < 60) return absl::StrCat(t, "s");
  if (t < 3600) return absl::StrCat(t / 60, "m", absl::Dec(t % 60, absl::kZeroPad2), "s");
  return absl::StrCat(t / 3600, "h", absl::Dec((t % 3600) / 60, absl::kZeroPad2), "m");
}

std::string SelfExe() {
  std::error_code ec;
  fs::path p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("scfl") : p.string();
}

volatile std::sig_atomic_t g_interrupted = 0;
void OnSignal(int) { g_interrupted = 1; }

// The last non-empty line of a log, for the failure report.
std::string LastLine(const std::string& path) {
  std::ifstream in(path);
  std::string line, last;
  while (std::getline(in, line)) {
    if (!Trim(line).empty()) last = line;
  }
  return last;
}

}  // namespace

absl::StatusOr<std::vector<uint64_t>> ParseSeeds(const std::string& text) {
  std::vector<uint64_t> seeds;
  if (Trim(text).empty()) return Bad("--seeds: empty");
  for (const std::string& part : SplitTopLevel(text)) {
    std::vector<std::string> ends = absl::StrSplit(part, '-');
    uint64_t a = 0, b = 0;
    if (ends.size() == 1 && absl::SimpleAtoi(ends[0], &a)) {
      b = a;
    } else if (ends.size() != 2 || !absl::SimpleAtoi(ends[0], &a) || !absl::SimpleAtoi(ends[1], &b) || a > b) {
      return Bad(absl::StrCat("--seeds: \"", part, "\" is not a seed or an ascending range A-B (in \"", text, "\")"));
    }
    if (b - a > 100000) return Bad(absl::StrCat("--seeds: range \"", part, "\" is too long"));
    for (uint64_t s = a; s <= b; ++s) {
      if (std::find(seeds.begin(), seeds.end(), s) != seeds.end()) {
        return Bad(absl::StrCat("--seeds: seed ", s, " given twice (in \"", text, "\")"));
      }
      seeds.push_back(s);
    }
  }
  return seeds;
}

absl::StatusOr<std::pair<std::string, std::vector<std::string>>> ParseGridAxis(const std::string& text) {
  const auto eq = text.find('=');
  if (eq == std::string::npos || Trim(text.substr(0, eq)).empty()) {
    return Bad(absl::StrCat("--grid: \"", text, "\" is not KEY=V1,V2,..."));
  }
  std::pair<std::string, std::vector<std::string>> axis{Trim(text.substr(0, eq)), SplitTopLevel(text.substr(eq + 1))};
  for (const std::string& v : axis.second) {
    if (v.empty()) return Bad(absl::StrCat("--grid ", axis.first, ": an empty value (in \"", text, "\")"));
  }
  std::set<std::string> uniq(axis.second.begin(), axis.second.end());
  if (uniq.size() != axis.second.size()) return Bad(absl::StrCat("--grid ", axis.first, ": a value given twice"));
  return axis;
}

absl::StatusOr<SweepPlan> PlanSweep(const SweepOptions& o) {
  SweepPlan plan;
  std::string seeds_text = o.seeds;
  std::vector<std::string> methods_text = o.methods, grid_text = o.grid, sets = o.sets;
  plan.config_path = o.config_path;
  if (!o.spec_path.empty()) {
    YAML::Node spec;
    try {
      spec = YAML::LoadFile(o.spec_path);
    } catch (const YAML::Exception& e) {
      return Bad(absl::StrCat("--spec ", o.spec_path, ": ", e.what()));
    }
    if (!spec.IsMap()) return Bad(absl::StrCat("--spec ", o.spec_path, ": not a YAML map"));
    try {
      for (const auto& kv : spec) {
        const std::string key = kv.first.as<std::string>();
        const YAML::Node& v = kv.second;
        auto list = [&](std::vector<std::string>* dst) {
          if (!dst->empty()) return;  // the flag wins
          if (v.IsSequence()) {
            for (const auto& e : v) dst->push_back(e.as<std::string>());
          } else {
            dst->push_back(v.as<std::string>());
          }
        };
        if (key == "config") {
          if (plan.config_path.empty()) plan.config_path = v.as<std::string>();
        } else if (key == "methods") {
          list(&methods_text);
        } else if (key == "seeds") {
          if (seeds_text.empty()) {
            if (v.IsSequence()) {
              std::vector<std::string> s;
              for (const auto& e : v) s.push_back(e.as<std::string>());
              seeds_text = absl::StrJoin(s, ",");
            } else {
              seeds_text = v.as<std::string>();
            }
          }
        } else if (key == "set") {
          list(&sets);
        } else if (key == "grid") {
          if (!grid_text.empty()) continue;
          if (!v.IsMap()) return Bad(absl::StrCat("--spec ", o.spec_path, ": grid: a map KEY: [values]"));
          for (const auto& g : v) {
            std::vector<std::string> vals;
            if (g.second.IsSequence()) {
              for (const auto& e : g.second) {
                if (e.IsScalar()) {
                  vals.push_back(e.as<std::string>());
                } else {
                  YAML::Emitter em;
                  em << YAML::Flow << e;
                  vals.push_back(em.c_str());
                }
              }
            } else {
              vals.push_back(g.second.as<std::string>());
            }
            grid_text.push_back(absl::StrCat(g.first.as<std::string>(), "=", absl::StrJoin(vals, ",")));
          }
        } else {
          return Bad(absl::StrCat("--spec ", o.spec_path, ": ", key,
                                  ": unknown key (config, methods, seeds, grid, set)"));
        }
      }
    } catch (const YAML::Exception& e) {
      return Bad(absl::StrCat("--spec ", o.spec_path, ": ", e.what()));
    }
  }
  if (plan.config_path.empty()) return Bad("--config: required (or config: in --spec)");
  if (o.out_dir.empty()) return Bad("--out: required (the sweep folder)");
  plan.out_dir = o.out_dir;
  while (plan.out_dir.size() > 1 && plan.out_dir.back() == '/') plan.out_dir.pop_back();
  if (seeds_text.empty()) seeds_text = "1";
  auto seeds = ParseSeeds(seeds_text);
  if (!seeds.ok()) return seeds.status();
  plan.seeds = *seeds;
  for (const std::string& m : methods_text) {
    for (const std::string& name : SplitTopLevel(m)) {
      if (name.empty()) return Bad(absl::StrCat("--methods: an empty name in \"", m, "\""));
      if (!experiment::FindMethod(name).ok()) {
        const std::string nearest = Nearest(name, experiment::MethodNames());
        return Bad(absl::StrCat("--methods: unknown method \"", name, "\"",
                                nearest.empty() ? "" : absl::StrCat(" (did you mean ", nearest, "?)"),
                                "; known: ", absl::StrJoin(experiment::MethodNames(), ", ")));
      }
      if (std::find(plan.methods.begin(), plan.methods.end(), name) != plan.methods.end()) {
        return Bad(absl::StrCat("--methods: \"", name, "\" given twice"));
      }
      plan.methods.push_back(name);
    }
  }
  plan.sets = sets;

  // The base config (with the sweep's --set): the chain length for `chain.*` and a first check.
  // An error names its source once: the file (--config FILE: ...) or the --set that brought it in.
  absl::StatusOr<experiment::RunConfig> base = LoadConfigNamingTheSource(plan.config_path, SetOverrides(sets));
  if (!base.ok()) {
    const std::string m(base.status().message());
    return Bad(m.rfind(plan.config_path, 0) == 0 ? absl::StrCat("--config ", m) : m);
  }
  if (plan.methods.empty()) plan.methods.push_back(base->method);
  const int num_phases = static_cast<int>(base->run.chain.phases.size());

  std::set<std::string> grid_keys;
  for (const std::string& g : grid_text) {
    auto axis = ParseGridAxis(g);
    if (!axis.ok()) return axis.status();
    if (!grid_keys.insert(axis->first).second) return Bad(absl::StrCat("--grid: key ", axis->first, " given twice"));
    if (axis->first == "run.seed" || axis->first == "run.method") {
      return Bad(absl::StrCat("--grid: ", axis->first, ": use --seeds / --methods"));
    }
    const auto star = axis->first.find('*');
    if (star != std::string::npos && axis->first.rfind("chain.*.", 0) != 0) {
      return Bad(absl::StrCat("--grid: ", axis->first, ": '*' is only supported as chain.*.KEY"));
    }
    plan.grid.push_back(*axis);
  }
  // Short names for run ids: the last segment unless two keys share it.
  std::map<std::string, int> last_count;
  for (const auto& [k, v] : plan.grid) ++last_count[LastSegment(k)];
  auto short_name = [&](const std::string& k) {
    if (last_count[LastSegment(k)] == 1) return LastSegment(k);
    std::string s = k;
    std::replace(s.begin(), s.end(), '*', 'x');
    return s;
  };

  // Grid points: the cartesian product, first key slowest.
  std::vector<std::vector<std::pair<std::string, std::string>>> points{{}};
  for (const auto& [key, values] : plan.grid) {
    std::vector<std::vector<std::pair<std::string, std::string>>> next;
    for (const auto& p : points) {
      for (const std::string& v : values) {
        auto q = p;
        q.emplace_back(key, v);
        next.push_back(q);
      }
    }
    points = std::move(next);
  }
  std::set<std::string> ids;
  for (const auto& point : points) {
    std::vector<std::string> point_sets;
    std::vector<Override> point_overrides;  // the same, labelled as the user wrote them
    std::string suffix;
    for (const auto& [key, value] : point) {
      const std::string label = absl::StrCat("--grid ", key, "=", value);
      if (key.rfind("chain.*.", 0) == 0) {
        for (int j = 0; j < num_phases; ++j) {
          point_sets.push_back(absl::StrCat("chain.", j, ".", key.substr(8), "=", value));
          point_overrides.push_back({label, point_sets.back()});
        }
      } else {
        point_sets.push_back(absl::StrCat(key, "=", value));
        point_overrides.push_back({label, point_sets.back()});
      }
      suffix += absl::StrCat("-", short_name(key), "=", Safe(value));
    }
    for (uint64_t seed : plan.seeds) {
      for (const std::string& method : plan.methods) {
        SweepRun run;
        run.method = method;
        run.seed = seed;
        run.point = point;
        run.id = absl::StrCat(method, "-seed", seed, suffix);
        if (!ids.insert(run.id).second) {
          return Bad(absl::StrCat("--grid: two runs get the id ", run.id, " (values that differ only in characters "
                                  "a file name cannot hold)"));
        }
        run.dir = absl::StrCat(plan.out_dir, "/", run.id);
        run.sets = sets;
        run.sets.insert(run.sets.end(), point_sets.begin(), point_sets.end());
        std::vector<Override> overrides = SetOverrides(sets);
        overrides.insert(overrides.end(), point_overrides.begin(), point_overrides.end());
        overrides.push_back({absl::StrCat("--seeds ", seed), absl::StrCat("run.seed=", seed)});
        overrides.push_back({absl::StrCat("--methods ", method), absl::StrCat("run.method=", method)});
        absl::StatusOr<experiment::RunConfig> cfg = LoadConfigNamingTheSource(plan.config_path, overrides);
        if (!cfg.ok()) return Bad(absl::StrCat("run ", run.id, ": ", cfg.status().message()));
        run.resolved_yaml = experiment::ToYaml(*cfg);
        run.expected_episodes = cfg->run.chain.total_episodes();
        run.model_seconds = ModelSeconds(*cfg, *experiment::FindMethod(method));
        run.args = {"run", "--config", plan.config_path, "--method", method, "--seed", absl::StrCat(seed)};
        for (const std::string& s : run.sets) {
          run.args.push_back("--set");
          run.args.push_back(s);
        }
        // An unfinished run's folder is redone from its start (scfl run refuses a folder that
        // holds a run without --overwrite).
        run.args.insert(run.args.end(), {"--out", run.dir, "--overwrite", "--no-progress"});
        plan.runs.push_back(std::move(run));
      }
    }
  }
  return plan;
}

bool RunFinished(const SweepRun& run, std::string* why) {
  auto no = [&](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (!fs::exists(run.dir)) return no("not started");
  if (!fs::exists(run.dir + "/" + kMarker)) return no("half-written (no " + std::string(kMarker) + ")");
  bool ok = false;
  const std::string yaml = ReadFile(run.dir + "/config.yaml", &ok);
  if (!ok) return no("no config.yaml");
  if (yaml != run.resolved_yaml) return no("its config.yaml differs from this sweep's config");
  const int rows = CountDataLines(run.dir + "/episodes.csv");
  if (rows != run.expected_episodes) {
    return no(absl::StrCat("episodes.csv has ", rows, " rows, the chain ", run.expected_episodes));
  }
  if (!fs::exists(run.dir + "/evaluations.csv")) return no("no evaluations.csv");
  return true;
}

bool Resumable(const SweepRun& run, int* episodes_done) {
  bool ok = false;
  if (ReadFile(run.dir + "/config.yaml", &ok) != run.resolved_yaml || !ok) return false;
  const std::string state = ReadFile(run.dir + "/" + experiment::kResumeStateFile, &ok);
  if (!ok) return false;
  absl::StatusOr<experiment::ResumeState> s = experiment::ParseResumeState(state);
  if (!s.ok() || s->next_episode >= run.expected_episodes) return false;
  // `scfl run --resume` refuses a state written with another config than the folder's.
  absl::StatusOr<experiment::RunConfig> state_config = experiment::ParseRunConfig(s->config_yaml);
  if (!state_config.ok() || experiment::ToYaml(*state_config) != run.resolved_yaml) return false;
  if (episodes_done) *episodes_done = s->next_episode;
  return true;
}

std::vector<std::string> ResumeArgs(const SweepRun& run) {
  return {"run", "--resume", run.dir, "--no-progress"};
}

std::string ManifestJson(const SweepPlan& plan, const std::string& status_json) {
  nlohmann::ordered_json j;
  j["format"] = "scfl-sweep/1";
  j["config"] = plan.config_path;
  j["methods"] = plan.methods;
  j["seeds"] = plan.seeds;
  nlohmann::ordered_json grid = nlohmann::ordered_json::array();
  for (const auto& [k, v] : plan.grid) grid.push_back({{"key", k}, {"values", v}});
  j["grid"] = grid;
  j["set"] = plan.sets;
  nlohmann::ordered_json runs = nlohmann::ordered_json::array();
  for (const SweepRun& r : plan.runs) {
    nlohmann::ordered_json point = nlohmann::ordered_json::object();
    for (const auto& [k, v] : r.point) point[k] = v;
    runs.push_back({{"id", r.id}, {"method", r.method}, {"seed", r.seed}, {"point", point}, {"args", r.args}});
  }
  j["runs"] = runs;
  if (!status_json.empty()) j["last_sweep"] = nlohmann::ordered_json::parse(status_json);
  return j.dump(1) + "\n";
}

absl::Status WriteManifest(const SweepPlan& plan, const std::string& status_json) {
  return WriteFileAtomically(plan.out_dir + "/sweep.json", ManifestJson(plan, status_json));
}

namespace {

struct Child {
  size_t run = 0;
  std::chrono::steady_clock::time_point start;
};

// Starts `binary args...` with stdout and stderr going to `log`; the child dies with the sweep.
pid_t Spawn(const std::string& binary, const std::vector<std::string>& args, const std::string& log,
            bool append) {
  std::vector<std::string> argv_s = {binary};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid != 0) return pid;  // parent (or -1)
  prctl(PR_SET_PDEATHSIG, SIGTERM);
  if (getppid() != parent) _exit(127);
  signal(SIGINT, SIG_DFL);
  signal(SIGTERM, SIG_DFL);
  const int fd = open(log.c_str(), O_WRONLY | O_CREAT | (append ? O_APPEND : O_TRUNC), 0644);
  if (fd >= 0) {
    dup2(fd, 1);
    dup2(fd, 2);
    close(fd);
  }
  execv(binary.c_str(), argv.data());
  const char msg[] = "scfl sweep: cannot execute the scfl binary\n";
  (void)!write(2, msg, sizeof msg - 1);
  _exit(127);
}

}  // namespace

int RunSweep(const SweepOptions& o, std::ostream& out, std::ostream& err) {
  auto fail = [&](int code, const std::string& why) {
    err << "scfl sweep: " << why << "\n";
    return code;
  };
  absl::StatusOr<SweepPlan> plan = PlanSweep(o);
  if (!plan.ok()) return fail(2, std::string(plan.status().message()));
  if (o.jobs < 0) return fail(2, absl::StrCat("--jobs: must be >= 1 (got ", o.jobs, ")"));
  const int jobs = o.jobs > 0 ? o.jobs : std::max(1u, std::thread::hardware_concurrency());

  if (!o.emit_k8s_dir.empty()) {
    absl::Status s = EmitK8s(*plan, o);
    if (!s.ok()) return fail(2, std::string(s.message()));
    out << "sweep: wrote the Kubernetes manifests of " << plan->runs.size() << " runs to " << o.emit_k8s_dir
        << " (kubectl apply -f " << o.emit_k8s_dir << ")\n";
    return 0;
  }
  // Expected seconds of every run: the cost model, scaled by the times recorded in the folder.
  CostCalibration calibration = ReadRecordedTimes(plan->out_dir);
  auto expected = [&](const SweepRun& r) { return calibration.Factor(r.method) * r.model_seconds; };
  if (o.dry_run) {
    // In the order the sweep would start them: the unfinished runs longest first, then the rest.
    std::vector<size_t> left, finished;
    std::vector<double> left_s;
    for (size_t i = 0; i < plan->runs.size(); ++i) {
      if (RunFinished(plan->runs[i], nullptr)) {
        finished.push_back(i);
      } else {
        left.push_back(i);
        left_s.push_back(expected(plan->runs[i]));
      }
    }
    std::vector<double> queued;
    for (size_t k : LongestFirst(left_s)) {
      const SweepRun& r = plan->runs[left[k]];
      std::string why;
      RunFinished(r, &why);
      int from = 0;
      const bool resume = Resumable(r, &from);
      if (resume) why += absl::StrCat("; resumes at episode ", from, " of ", r.expected_episodes);
      queued.push_back(left_s[k]);
      out << r.id << "\t" << why << "\texpected " << Duration(left_s[k]) << "\tscfl "
          << absl::StrJoin(resume ? ResumeArgs(r) : r.args, " ") << "\n";
    }
    for (size_t i : finished) {
      const SweepRun& r = plan->runs[i];
      out << r.id << "\tfinished\t-\tscfl " << absl::StrJoin(r.args, " ") << "\n";
    }
    out << "sweep (dry run): " << left.size() << " to run, " << jobs << " at a time, ETA "
        << Duration(ListScheduleMakespan({}, queued, jobs)) << " (cost model"
        << (calibration.records() > 0 ? absl::StrCat(" scaled by ", calibration.records(), " recorded run times")
                                      : std::string(", no recorded run times"))
        << "; docs/experiments.md)\n";
    return 0;
  }

  std::error_code ec;
  fs::create_directories(plan->out_dir + "/logs", ec);
  if (ec) return fail(2, absl::StrCat("--out ", plan->out_dir, ": cannot create it: ", ec.message()));
  const std::string lock_path = plan->out_dir + "/.lock";
  const int lock_fd = open(lock_path.c_str(), O_RDWR | O_CREAT, 0644);
  if (lock_fd < 0 || flock(lock_fd, LOCK_EX | LOCK_NB) != 0) {
    return fail(2, absl::StrCat("--out ", plan->out_dir, ": another scfl sweep is running in it"));
  }
  if (absl::Status s = WriteManifest(*plan, ""); !s.ok()) return fail(2, std::string(s.message()));
  const std::string binary = o.scfl_binary.empty() ? SelfExe() : o.scfl_binary;

  // Which runs are left, and whether each is resumed or run from its start; longest first.
  std::vector<size_t> left;
  std::vector<double> left_s;
  int skipped = 0;
  for (size_t i = 0; i < plan->runs.size(); ++i) {
    if (RunFinished(plan->runs[i], nullptr)) {
      ++skipped;
    } else {
      left.push_back(i);
      left_s.push_back(expected(plan->runs[i]));
    }
  }
  std::vector<size_t> todo;
  std::vector<bool> resumed(plan->runs.size(), false);
  std::vector<int> resumed_from(plan->runs.size(), 0);
  for (size_t k : LongestFirst(left_s)) todo.push_back(left[k]);
  for (size_t i : todo) {
    const SweepRun& r = plan->runs[i];
    if (!fs::exists(r.dir)) continue;
    std::string why;
    RunFinished(r, &why);
    int from = 0;
    if (Resumable(r, &from)) {
      resumed[i] = true;
      resumed_from[i] = from;
      out << "sweep: " << r.id << ": " << why << "; resuming it at episode " << from << " of "
          << r.expected_episodes << "\n";
    } else {
      out << "sweep: " << r.id << ": " << why << "; running it again from its start\n";
    }
  }
  const size_t total = plan->runs.size();
  {
    std::vector<double> queued;
    for (size_t i : todo) queued.push_back(expected(plan->runs[i]));
    out << "sweep: " << total << " runs (" << plan->methods.size() << " methods x " << plan->seeds.size()
        << " seeds x " << (total / std::max<size_t>(1, plan->methods.size() * plan->seeds.size()))
        << " grid point(s)), " << skipped << " already finished, " << todo.size() << " to run, " << jobs
        << " at a time, longest first, ETA " << Duration(ListScheduleMakespan({}, queued, jobs))
        << "; logs in " << plan->out_dir << "/logs/\n";
  }
  out.flush();

  struct sigaction sa {};
  sa.sa_handler = OnSignal;
  sigemptyset(&sa.sa_mask);
  struct sigaction old_int {}, old_term {};
  sigaction(SIGINT, &sa, &old_int);
  sigaction(SIGTERM, &sa, &old_term);
  g_interrupted = 0;

  const bool tty = isatty(STDOUT_FILENO) && &out == &std::cout;
  const auto t0 = std::chrono::steady_clock::now();
  std::map<pid_t, Child> running;
  size_t next = 0;
  int done = 0, failed = 0;
  std::vector<std::string> failures;
  auto progress = [&] {
    if (o.no_progress) return;
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    // The ETA: the list schedule of the runs left (the same model that ordered them).
    const auto now = std::chrono::steady_clock::now();
    std::vector<double> running_left, queued;
    for (const auto& [pid, child] : running) {
      running_left.push_back(expected(plan->runs[child.run]) -
                             std::chrono::duration<double>(now - child.start).count());
    }
    for (size_t k = next; k < todo.size(); ++k) queued.push_back(expected(plan->runs[todo[k]]));
    const double eta = ListScheduleMakespan(running_left, queued, jobs);
    std::string line = absl::StrCat("sweep: ", skipped + done, "/", total, " done, ", failed, " failed, ",
                                    running.size(), " running, elapsed ", Duration(elapsed), ", ETA ",
                                    Duration(eta));
    if (tty) {
      out << "\r" << line << "\x1b[K" << std::flush;
    } else {
      out << line << "\n" << std::flush;
    }
  };
  while ((next < todo.size() || !running.empty()) && !g_interrupted) {
    while (next < todo.size() && static_cast<int>(running.size()) < jobs && !g_interrupted) {
      const SweepRun& r = plan->runs[todo[next]];
      const bool resume = resumed[todo[next]];
      // A folder that cannot be resumed: `scfl run` starts from nothing.
      if (!resume) fs::remove_all(r.dir, ec);
      const std::string log = absl::StrCat(plan->out_dir, "/logs/", r.id, ".log");
      const pid_t pid = Spawn(binary, resume ? ResumeArgs(r) : r.args, log, /*append=*/resume);
      if (pid < 0) return fail(1, absl::StrCat("cannot start a process: ", std::strerror(errno)));
      running[pid] = Child{todo[next], std::chrono::steady_clock::now()};
      ++next;
      progress();
    }
    int status = 0;
    const pid_t pid = waitpid(-1, &status, 0);
    if (pid < 0) {
      if (errno == EINTR) continue;
      break;
    }
    auto it = running.find(pid);
    if (it == running.end()) continue;
    const size_t it_run = it->second.run;
    const SweepRun& r = plan->runs[it_run];
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - it->second.start).count();
    running.erase(it);
    const std::string log = absl::StrCat(plan->out_dir, "/logs/", r.id, ".log");
    std::string why;
    bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
    const size_t index = it_run;
    if (ok) {
      nlohmann::ordered_json m = {{"id", r.id}, {"seconds", secs}, {"args", r.args}};
      // A resumed run's seconds are those of its last part: no record for the cost model.
      if (resumed[index]) m["resumed_from_episode"] = resumed_from[index];
      (void)WriteFileAtomically(r.dir + "/" + kMarker, m.dump() + "\n");  // checked below
      ok = RunFinished(r, &why);
    } else {
      why = WIFEXITED(status) ? absl::StrCat("exit status ", WEXITSTATUS(status))
                              : absl::StrCat("killed by signal ", WTERMSIG(status));
    }
    if (ok) {
      ++done;
      if (!resumed[index]) calibration.Add(r.method, r.model_seconds, secs);
    } else {
      ++failed;
      const std::string msg = absl::StrCat(r.id, ": ", why, "; log ", log, ": ", LastLine(log));
      failures.push_back(msg);
      if (tty && !o.no_progress) out << "\n";
      out << "sweep: FAILED " << msg << "\n";
    }
    if (next >= todo.size()) progress();  // else the next start prints it
  }
  if (g_interrupted) {
    for (const auto& [pid, child] : running) kill(pid, SIGTERM);
    for (const auto& [pid, child] : running) waitpid(pid, nullptr, 0);
  }
  sigaction(SIGINT, &old_int, nullptr);
  sigaction(SIGTERM, &old_term, nullptr);
  if (tty && !o.no_progress) out << "\n";
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  nlohmann::ordered_json status = {{"runs", total},   {"finished_before", skipped}, {"done", done},
                                   {"failed", failed}, {"wall_seconds", wall},      {"jobs", jobs},
                                   {"failures", failures}, {"interrupted", g_interrupted != 0}};
  (void)WriteManifest(*plan, status.dump());
  close(lock_fd);
  if (g_interrupted) {
    err << "scfl sweep: interrupted; " << (todo.size() - done - failed)
        << " runs left (run the same command again to finish them)\n";
    return 130;
  }
  out << "sweep: " << total << " runs: " << skipped + done << " finished (" << skipped << " before this sweep), "
      << failed << " failed; wall time " << Duration(wall) << "; manifest " << plan->out_dir << "/sweep.json\n";
  for (const std::string& f : failures) err << "scfl sweep: failed: " << f << "\n";
  return failed > 0 ? 1 : 0;
}

CLI::App* AddSweepCommand(CLI::App& app, SweepOptions* o) {
  auto* cmd = app.add_subcommand(
      "sweep", "Run a grid of `scfl run`s (methods x seeds x config keys) as parallel processes, resumable");
  cmd->add_option("--config", o->config_path, "Run config (YAML) of every run, e.g. configs/paper.yaml");
  cmd->add_option("--spec", o->spec_path, "Sweep YAML (config, methods, seeds, grid, set); flags win");
  cmd->add_option("--methods", o->methods,
                  "Methods, comma-separated (default: the config's run.method): " +
                      absl::StrJoin(experiment::MethodNames(), ", "));
  cmd->add_option("--seeds", o->seeds, "Seeds: 1-10, 1,3,5 or 1-3,7 (default 1)");
  cmd->add_option("--grid", o->grid,
                  "Grid axis KEY=V1,V2,... (repeatable; chain.*.KEY sets every phase), e.g. "
                  "chain.*.users.num_users=40,60,80,100,120,140");
  cmd->add_option("--set", o->sets, "Override a config key in every run: key=value (repeatable)");
  cmd->add_option("--out", o->out_dir, "Sweep folder: one run folder per run, logs/, sweep.json");
  cmd->add_option("--jobs", o->jobs,
                  "Runs at a time (default: the number of cores). The runs left start longest "
                  "expected time first; the ETA is their list schedule on these slots. Expected "
                  "time: a cost model of each run's config (learner kind, N, M, episodes, horizon, "
                  "evaluation) scaled by the run times recorded in this sweep folder "
                  "(docs/experiments.md, \"Order and ETA\")")
      ->check(CLI::Range(1, 1024));
  cmd->add_option("--emit-k8s", o->emit_k8s_dir,
                  "Write a Kubernetes Indexed Job of the grid into this folder instead of running it");
  cmd->add_option("--image", o->image, "--emit-k8s: the image built from deploy/Dockerfile");
  cmd->add_option("--parallelism", o->k8s_parallelism, "--emit-k8s: pods at once (default min(runs, 20))")
      ->check(CLI::Range(1, 100000));
  cmd->add_option("--pvc", o->pvc, "--emit-k8s: name of the PersistentVolumeClaim holding the sweep folder");
  cmd->add_flag("--dry-run", o->dry_run, "List the runs, their state and their command; run nothing");
  cmd->add_flag("--no-progress", o->no_progress, "No progress line");
  cmd->add_option("--scfl", o->scfl_binary, "The scfl binary each run executes (default: this one)");
  return cmd;
}

}  // namespace scfl::cli
