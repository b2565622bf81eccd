#include "cli/report.h"

#include "core/common/atomic_file.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <ostream>
#include <set>
#include <sstream>
#include <tuple>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/experiment/config.h"
#include "core/experiment/method.h"
#include "core/experiment/results.h"

namespace scfl::cli {
namespace fs = std::filesystem;
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The six KPIs of the paper's figures, in Fig. 4's order, and their names in the report.
const std::vector<std::string> kKpis = {"throughput_mbps", "jfi_rate", "coverage",
                                        "min_qos_mbps",    "jfi_load", "total_reward"};
const std::vector<std::string> kKpiNames = {"throughput (Mbit/s)", "J_rate", "reliability P_cov",
                                            "min QoS (Mbit/s)",    "J_load", "total reward"};
constexpr int kNumKpis = 6;

struct EpRow {
  std::string phase;
  int episode = 0;
  int num_users = 0;
  double k[kNumKpis + 2] = {};  // the six KPIs, energy_j, violations
};
struct EvRow {
  std::string after_task, phase, policy;
  double k[kNumKpis] = {};
};

struct RunData {
  std::string id, point, method, status = "ok", detail;
  std::string dir;  // the run folder; "" = SWEEP_DIR/<id>
  uint64_t seed = 0;
  std::vector<std::string> phases;
  std::vector<int> phase_users;
  std::vector<EpRow> episodes;
  std::vector<EvRow> evals;
  // R[i][j][k]: trained policy after task i on phase j, mean over evaluation episodes.
  std::vector<std::vector<std::vector<double>>> r;
};

// RFC 4180 fields of one line.
std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> f;
  std::string cur;
  bool q = false;
  for (size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (q) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        cur += '"';
        ++i;
      } else if (c == '"') {
        q = false;
      } else {
        cur += c;
      }
    } else if (c == '"') {
      q = true;
    } else if (c == ',') {
      f.push_back(cur);
      cur.clear();
    } else if (c != '\r') {
      cur += c;
    }
  }
  f.push_back(cur);
  return f;
}

// Reads a CSV whose header must be `header`; calls row(fields) per line. Returns "" or the problem.
template <typename F>
std::string ReadCsv(const std::string& path, const std::string& header, F row) {
  std::ifstream in(path);
  if (!in) return absl::StrCat("no ", fs::path(path).filename().string());
  std::string line;
  if (!std::getline(in, line) || line != header) {
    return absl::StrCat(fs::path(path).filename().string(), ": not the expected header");
  }
  const size_t cols = SplitCsv(header).size();
  int n = 1;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty()) continue;
    std::vector<std::string> f = SplitCsv(line);
    if (f.size() != cols) return absl::StrCat(fs::path(path).filename().string(), " line ", n, ": ", f.size(), " fields, not ", cols);
    const std::string e = row(f);
    if (!e.empty()) return absl::StrCat(fs::path(path).filename().string(), " line ", n, ": ", e);
  }
  return "";
}

bool ToD(const std::string& s, double* d) { return absl::SimpleAtod(s, d) && std::isfinite(*d); }

std::string Fmt(double v, int digits = 3) {
  if (!std::isfinite(v)) return "-";
  return absl::StrFormat("%.*f", digits, v);
}
std::string FmtI(const Interval& i, int digits = 3) {
  if (i.n == 0) return "-";
  if (!std::isfinite(i.half)) return Fmt(i.mean, digits);
  return absl::StrCat(Fmt(i.mean, digits), " ± ", Fmt(i.half, digits));
}
int Digits(int k) { return (k == 0 || k == 3 || k == 5) ? 2 : 3; }
std::string Csv(double v) { return std::isfinite(v) ? absl::StrFormat("%.10g", v) : ""; }

// Reads one run folder into `run`; sets status/detail on a problem.
void LoadRun(const std::string& dir, bool need_marker, RunData* run) {
  auto bad = [&](const std::string& status, const std::string& why) {
    run->status = status;
    run->detail = why;
  };
  if (!fs::is_directory(dir)) return bad("missing", "no run folder");
  if (need_marker && !fs::exists(dir + "/sweep-done.json")) {
    return bad("unfinished", "no sweep-done.json (the run did not finish; scfl sweep redoes it)");
  }
  absl::StatusOr<experiment::RunConfig> cfg = experiment::LoadRunConfig(dir + "/config.yaml");
  if (!cfg.ok()) return bad("corrupt", absl::StrCat("config.yaml: ", cfg.status().message()));
  if (run->method.empty()) run->method = cfg->method;
  if (run->seed == 0) run->seed = cfg->seed;
  if (cfg->method != run->method || cfg->seed != run->seed) {
    return bad("corrupt", absl::StrCat("config.yaml is of ", cfg->method, " seed ", cfg->seed,
                                       ", the manifest says ", run->method, " seed ", run->seed));
  }
  for (const auto& p : cfg->run.chain.phases) {
    run->phases.push_back(p.name);
    run->phase_users.push_back(p.users.num_users);
  }
  const int total = cfg->run.chain.total_episodes();
  std::string e = ReadCsv(dir + "/episodes.csv", experiment::EpisodesCsvHeader(), [&](const std::vector<std::string>& f) {
    EpRow r;
    r.phase = f[2];
    double d = 0;
    if (!absl::SimpleAtoi(f[3], &r.episode) || !absl::SimpleAtoi(f[5], &r.num_users)) return std::string("not a number");
    for (int k = 0; k < kNumKpis + 2; ++k) {
      if (!ToD(f[6 + k], &d)) return absl::StrCat("column ", 7 + k, " is not a finite number");
      r.k[k] = d;
    }
    if (r.episode != static_cast<int>(run->episodes.size())) return std::string("episodes out of order");
    run->episodes.push_back(r);
    return std::string();
  });
  if (!e.empty()) return bad("corrupt", e);
  if (static_cast<int>(run->episodes.size()) != total) {
    return bad("corrupt", absl::StrCat("episodes.csv has ", run->episodes.size(), " episodes, the chain ", total));
  }
  e = ReadCsv(dir + "/evaluations.csv", experiment::EvaluationsCsvHeader(), [&](const std::vector<std::string>& f) {
    EvRow r;
    r.after_task = f[2];
    r.phase = f[3];
    r.policy = f[4];
    double d = 0;
    for (int k = 0; k < kNumKpis; ++k) {
      if (!ToD(f[7 + k], &d)) return absl::StrCat("column ", 8 + k, " is not a finite number");
      r.k[k] = d;
    }
    run->evals.push_back(r);
    return std::string();
  });
  if (!e.empty()) return bad("corrupt", e);
  const int t = static_cast<int>(run->phases.size());
  run->r.assign(t, std::vector<std::vector<double>>(t, std::vector<double>(kNumKpis, kNaN)));
  if (run->evals.empty()) return;  // evaluation.episodes: 0 -- no matrix
  for (int i = 0; i < t; ++i) {
    for (int j = 0; j < t; ++j) {
      std::vector<double> sum(kNumKpis, 0);
      int n = 0;
      for (const EvRow& r : run->evals) {
        if (r.after_task == run->phases[i] && r.phase == run->phases[j] && r.policy == "trained") {
          for (int k = 0; k < kNumKpis; ++k) sum[k] += r.k[k];
          ++n;
        }
      }
      if (n == 0) {
        return bad("corrupt", absl::StrCat("evaluations.csv has no trained rows after ", run->phases[i], " on ",
                                           run->phases[j]));
      }
      for (int k = 0; k < kNumKpis; ++k) run->r[i][j][k] = sum[k] / n;
    }
  }
}

std::vector<std::vector<double>> Slice(const RunData& r, int k) {
  std::vector<std::vector<double>> m(r.r.size());
  for (size_t i = 0; i < r.r.size(); ++i) {
    for (size_t j = 0; j < r.r.size(); ++j) m[i].push_back(r.r[i][j][k]);
  }
  return m;
}

double Terminal(const RunData& r, int k, int last_n) {
  const std::string& last = r.phases.back();
  std::vector<double> v;
  for (const EpRow& e : r.episodes) {
    if (e.phase == last) v.push_back(e.k[k]);
  }
  if (v.empty()) return kNaN;
  const size_t n = std::min<size_t>(v.size(), last_n);
  double s = 0;
  for (size_t i = v.size() - n; i < v.size(); ++i) s += v[i];
  return s / n;
}

double SelfDegradation(const RunData& r, int k) {
  if (r.r.empty() || r.evals.empty()) return kNaN;
  return r.r.back()[0][k] - r.r[0][0][k];
}

}  // namespace

double T975(int df) {
  static const std::map<int, double> t = {{1, 12.706}, {2, 4.303},  {3, 3.182},  {4, 2.776},  {5, 2.571},
                                          {6, 2.447},  {7, 2.365},  {8, 2.306},  {9, 2.262},  {10, 2.228},
                                          {11, 2.201}, {12, 2.179}, {13, 2.160}, {14, 2.145}, {15, 2.131},
                                          {16, 2.120}, {17, 2.110}, {18, 2.101}, {19, 2.093}, {20, 2.086},
                                          {25, 2.060}, {30, 2.042}};
  if (df < 1) return kNaN;
  auto it = t.upper_bound(df);
  return std::prev(it)->second;  // the largest tabulated df <= df (conservative)
}

Interval TInterval(const std::vector<double>& v) {
  Interval r;
  r.n = static_cast<int>(v.size());
  if (r.n == 0) return {0, kNaN, kNaN};
  double s = 0;
  for (double x : v) s += x;
  r.mean = s / r.n;
  if (r.n < 2) {
    r.half = kNaN;
    return r;
  }
  double ss = 0;
  for (double x : v) ss += (x - r.mean) * (x - r.mean);
  r.half = T975(r.n - 1) * std::sqrt(ss / (r.n - 1)) / std::sqrt(static_cast<double>(r.n));
  return r;
}

double BackwardTransfer(const std::vector<std::vector<double>>& r) {
  const int t = static_cast<int>(r.size());
  if (t < 2) return kNaN;
  double s = 0;
  for (int j = 0; j < t - 1; ++j) s += r[t - 1][j] - r[j][j];
  return s / (t - 1);
}

double Forgetting(const std::vector<std::vector<double>>& r) {
  const int t = static_cast<int>(r.size());
  if (t < 2) return kNaN;
  double s = 0;
  for (int j = 0; j < t - 1; ++j) {
    double best = r[j][j];
    for (int l = j; l < t - 1; ++l) best = std::max(best, r[l][j]);
    s += best - r[t - 1][j];
  }
  return s / (t - 1);
}

int RunReport(const ReportOptions& o, std::ostream& out, std::ostream& err) {
  auto fail = [&](int code, const std::string& why) {
    err << "scfl report: " << why << "\n";
    return code;
  };
  const std::string dir = o.sweep_dir;
  if (!fs::is_directory(dir)) return fail(2, absl::StrCat(dir, ": not a folder"));
  // One run folder (written by scfl run) is reported as a sweep of that one run.
  const bool one_run = !fs::exists(dir + "/sweep.json") && fs::exists(dir + "/config.yaml");
  if (o.terminal_episodes < 1) return fail(2, "--terminal-episodes: must be >= 1");

  // The runs: from the manifest, else every subfolder with a config.yaml.
  std::vector<RunData> runs;
  nlohmann::json manifest;
  const bool has_manifest = fs::exists(dir + "/sweep.json");
  if (has_manifest) {
    std::ifstream f(dir + "/sweep.json");
    try {
      manifest = nlohmann::json::parse(f);
      for (const auto& r : manifest.at("runs")) {
        RunData d;
        d.id = r.at("id").get<std::string>();
        d.method = r.at("method").get<std::string>();
        d.seed = r.at("seed").get<uint64_t>();
        std::vector<std::string> parts;
        for (const auto& [k, v] : r.at("point").items()) parts.push_back(absl::StrCat(k, "=", v.get<std::string>()));
        d.point = absl::StrJoin(parts, " ");
        std::replace(d.point.begin(), d.point.end(), ',', ';');  // a CSV field
        runs.push_back(d);
      }
    } catch (const nlohmann::json::exception& e) {
      return fail(2, absl::StrCat(dir, "/sweep.json: not a sweep manifest (", e.what(), ")"));
    }
  } else if (one_run) {
    RunData d;
    d.id = fs::path(dir).lexically_normal().filename().string();
    if (d.id.empty() || d.id == ".") d.id = fs::absolute(dir).lexically_normal().parent_path().filename().string();
    d.dir = dir;
    runs.push_back(d);
  } else {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) {
      if (e.is_directory() && fs::exists(e.path() / "config.yaml")) names.push_back(e.path().filename().string());
    }
    std::sort(names.begin(), names.end());
    for (const std::string& n : names) {
      RunData d;
      d.id = n;
      runs.push_back(d);
    }
  }
  // Finished runs of earlier sweeps into the same folder (no grid): reported too.
  int extra = 0;
  if (has_manifest && (!manifest.contains("grid") || manifest["grid"].empty())) {
    std::set<std::string> listed;
    for (const RunData& r : runs) listed.insert(r.id);
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) {
      const std::string n = e.path().filename().string();
      if (e.is_directory() && !listed.count(n) && fs::exists(e.path() / "config.yaml") &&
          fs::exists(e.path() / "sweep-done.json")) {
        names.push_back(n);
      }
    }
    std::sort(names.begin(), names.end());
    for (const std::string& n : names) {
      RunData d;
      d.id = n;
      runs.push_back(d);
      ++extra;
    }
  }
  if (runs.empty()) return fail(2, absl::StrCat(dir, ": no sweep.json and no run folders"));

  int problems = 0;
  for (RunData& r : runs) {
    LoadRun(r.dir.empty() ? dir + "/" + r.id : r.dir, has_manifest, &r);
    if (r.status != "ok") {
      ++problems;
      err << "scfl report: " << r.status << " run " << (r.dir.empty() ? dir + "/" + r.id : r.dir) << ": "
          << r.detail << "\n";
    }
  }
  std::vector<const RunData*> ok;
  for (const RunData& r : runs) {
    if (r.status == "ok") ok.push_back(&r);
  }
  if (ok.empty()) return fail(1, "no run could be read");
  // Runs of one (point, method) must share a chain to be averaged.
  std::vector<std::string> points, methods;
  for (const RunData* r : ok) {
    if (std::find(points.begin(), points.end(), r->point) == points.end()) points.push_back(r->point);
    if (std::find(methods.begin(), methods.end(), r->method) == methods.end()) methods.push_back(r->method);
  }
  auto runs_of = [&](const std::string& point, const std::string& method) {
    std::vector<const RunData*> v;
    for (const RunData* r : ok) {
      if (r->point == point && r->method == method) v.push_back(r);
    }
    return v;
  };
  auto find_run = [&](const std::string& point, const std::string& method, uint64_t seed) -> const RunData* {
    for (const RunData* r : ok) {
      if (r->point == point && r->method == method && r->seed == seed) return r;
    }
    return nullptr;
  };
  const std::vector<std::string>& phases = ok.front()->phases;
  for (const RunData* r : ok) {
    if (r->phases != phases) return fail(2, absl::StrCat("run ", r->id, " has another chain (phases ",
                                                           absl::StrJoin(r->phases, ", "), ") than ", ok.front()->id));
  }
  const int t = static_cast<int>(phases.size());
  auto point_m = [&](const std::string& point, bool last) {
    for (const RunData* r : ok) {
      if (r->point == point) return last ? r->phase_users.back() : r->phase_users.front();
    }
    return 0;
  };
  // The point label without its user-count keys: Fig. 5/6 series differ in it, their x axis is M.
  auto variant = [](const std::string& point) {
    std::vector<std::string> keep;
    std::istringstream s(point);
    std::string w;
    while (s >> w) {
      if (w.find("num_users=") == std::string::npos) keep.push_back(w);
    }
    return absl::StrJoin(keep, " ");
  };

  const std::string tidy = dir + "/tidy";
  fs::create_directories(tidy);
  // runs.csv
  {
    AtomicFileStream f(tidy + "/runs.csv");
    f << "run_id,point,method,seed,status,detail\n";
    for (const RunData& r : runs) {
      std::string d = r.detail;
      std::replace(d.begin(), d.end(), ',', ';');
      std::replace(d.begin(), d.end(), '"', '\'');
      f << r.id << "," << r.point << "," << r.method << "," << r.seed << "," << r.status << "," << d << "\n";
    }
  }
  // episodes.csv and convergence.csv
  {
    AtomicFileStream f(tidy + "/episodes.csv");
    f << "point,method,seed,phase,episode,num_users";
    for (const auto& k : kKpis) f << "," << k;
    f << ",energy_j,violations\n";
    for (const RunData* r : ok) {
      for (const EpRow& e : r->episodes) {
        f << r->point << "," << r->method << "," << r->seed << "," << e.phase << "," << e.episode << "," << e.num_users;
        for (double v : e.k) f << "," << Csv(v);
        f << "\n";
      }
    }
    AtomicFileStream c(tidy + "/convergence.csv");
    c << "point,method,phase,episode,num_users,n";
    for (const auto& k : kKpis) c << "," << k << "_mean," << k << "_ci95";
    c << "\n";
    for (const auto& p : points) {
      for (const auto& m : methods) {
        auto rs = runs_of(p, m);
        if (rs.empty()) continue;
        for (size_t e = 0; e < rs.front()->episodes.size(); ++e) {
          c << p << "," << m << "," << rs.front()->episodes[e].phase << "," << e << ","
            << rs.front()->episodes[e].num_users << "," << rs.size();
          for (int k = 0; k < kNumKpis; ++k) {
            std::vector<double> v;
            for (const RunData* r : rs) v.push_back(r->episodes[e].k[k]);
            const Interval i = TInterval(v);
            c << "," << Csv(i.mean) << "," << Csv(i.half);
          }
          c << "\n";
        }
      }
    }
  }
  // evaluations.csv: per run, after_task, phase, policy.
  {
    AtomicFileStream f(tidy + "/evaluations.csv");
    f << "point,method,seed,after_task,phase,policy,episodes";
    for (const auto& k : kKpis) f << "," << k;
    f << "\n";
    for (const RunData* r : ok) {
      std::vector<std::tuple<std::string, std::string, std::string>> keys;
      for (const EvRow& e : r->evals) {
        auto key = std::make_tuple(e.after_task, e.phase, e.policy);
        if (std::find(keys.begin(), keys.end(), key) == keys.end()) keys.push_back(key);
      }
      for (const auto& key : keys) {
        std::vector<double> sum(kNumKpis, 0);
        int n = 0;
        for (const EvRow& e : r->evals) {
          if (std::make_tuple(e.after_task, e.phase, e.policy) != key) continue;
          for (int k = 0; k < kNumKpis; ++k) sum[k] += e.k[k];
          ++n;
        }
        f << r->point << "," << r->method << "," << r->seed << "," << std::get<0>(key) << "," << std::get<1>(key)
          << "," << std::get<2>(key) << "," << n;
        for (int k = 0; k < kNumKpis; ++k) f << "," << Csv(sum[k] / n);
        f << "\n";
      }
    }
  }
  const bool have_matrix = std::all_of(ok.begin(), ok.end(), [](const RunData* r) { return !r->evals.empty(); });
  // cl_matrix.csv, cl_summary.csv, self_degradation.csv, terminal.csv
  std::map<std::tuple<std::string, std::string, int, int, int>, Interval> cl;  // point, method, k, i, j
  std::map<std::tuple<std::string, std::string, int>, std::pair<Interval, Interval>> bwt;
  std::map<std::tuple<std::string, std::string, int>, Interval> term, selfdeg;
  for (const auto& p : points) {
    for (const auto& m : methods) {
      auto rs = runs_of(p, m);
      if (rs.empty()) continue;
      for (int k = 0; k < kNumKpis; ++k) {
        std::vector<double> tv, sv, bv, fv;
        for (const RunData* r : rs) {
          tv.push_back(Terminal(*r, k, o.terminal_episodes));
          if (have_matrix) {
            sv.push_back(SelfDegradation(*r, k));
            bv.push_back(BackwardTransfer(Slice(*r, k)));
            fv.push_back(Forgetting(Slice(*r, k)));
          }
        }
        term[{p, m, k}] = TInterval(tv);
        if (!have_matrix) continue;
        selfdeg[{p, m, k}] = TInterval(sv);
        bwt[{p, m, k}] = {TInterval(bv), TInterval(fv)};
        for (int i = 0; i < t; ++i) {
          for (int j = 0; j < t; ++j) {
            std::vector<double> v;
            for (const RunData* r : rs) v.push_back(r->r[i][j][k]);
            cl[{p, m, k, i, j}] = TInterval(v);
          }
        }
      }
    }
  }
  {
    AtomicFileStream f(tidy + "/cl_matrix.csv");
    f << "point,method,kpi,after_task,phase,n,mean,ci95\n";
    for (const auto& [key, i] : cl) {
      const auto& [p, m, k, a, b] = key;
      f << p << "," << m << "," << kKpis[k] << "," << phases[a] << "," << phases[b] << "," << i.n << ","
        << Csv(i.mean) << "," << Csv(i.half) << "\n";
    }
    AtomicFileStream s(tidy + "/cl_summary.csv");
    s << "point,method,kpi,n,bwt_mean,bwt_ci95,forgetting_mean,forgetting_ci95\n";
    for (const auto& [key, bf] : bwt) {
      const auto& [p, m, k] = key;
      s << p << "," << m << "," << kKpis[k] << "," << bf.first.n << "," << Csv(bf.first.mean) << ","
        << Csv(bf.first.half) << "," << Csv(bf.second.mean) << "," << Csv(bf.second.half) << "\n";
    }
    AtomicFileStream d(tidy + "/self_degradation.csv");
    d << "point,variant,M,method,kpi,n,mean,ci95\n";
    for (const auto& [key, i] : selfdeg) {
      const auto& [p, m, k] = key;
      d << p << "," << variant(p) << "," << point_m(p, false) << "," << m << "," << kKpis[k] << "," << i.n << ","
        << Csv(i.mean) << "," << Csv(i.half) << "\n";
    }
    AtomicFileStream te(tidy + "/terminal.csv");
    te << "point,variant,M,method,kpi,n,mean,ci95\n";
    for (const auto& [key, i] : term) {
      const auto& [p, m, k] = key;
      te << p << "," << variant(p) << "," << point_m(p, true) << "," << m << "," << kKpis[k] << "," << i.n << ","
         << Csv(i.mean) << "," << Csv(i.half) << "\n";
    }
  }
  // paired.csv: method minus the reference, per seed, for each measure.
  struct Measure {
    std::string name;
    std::function<double(const RunData&, int)> value;
  };
  std::vector<Measure> measures;
  if (have_matrix) {
    for (int i = 0; i < t; ++i) {
      measures.push_back({absl::StrCat("frozen_", phases[i]), [i](const RunData& r, int k) { return r.r[i][i][k]; }});
    }
  }
  measures.push_back({"terminal", [&](const RunData& r, int k) { return Terminal(r, k, o.terminal_episodes); }});
  if (have_matrix) {
    measures.push_back({"self_degradation", [](const RunData& r, int k) { return SelfDegradation(r, k); }});
    measures.push_back({"bwt", [](const RunData& r, int k) { return BackwardTransfer(Slice(r, k)); }});
  }
  std::map<std::tuple<std::string, std::string, std::string, int>, Interval> paired;  // point, measure, method, k
  const bool have_ref = std::find(methods.begin(), methods.end(), o.reference) != methods.end();
  {
    AtomicFileStream f(tidy + "/paired.csv");
    f << "point,measure,method,reference,kpi,n,mean,ci95\n";
    if (have_ref) {
      for (const auto& p : points) {
        for (const Measure& ms : measures) {
          for (const auto& m : methods) {
            if (m == o.reference) continue;
            for (int k = 0; k < kNumKpis; ++k) {
              std::vector<double> d;
              for (const RunData* r : runs_of(p, m)) {
                const RunData* ref = find_run(p, o.reference, r->seed);
                if (ref) d.push_back(ms.value(*r, k) - ms.value(*ref, k));
              }
              if (d.empty()) continue;
              const Interval i = TInterval(d);
              paired[{p, ms.name, m, k}] = i;
              f << p << "," << ms.name << "," << m << "," << o.reference << "," << kKpis[k] << "," << i.n << ","
                << Csv(i.mean) << "," << Csv(i.half) << "\n";
            }
          }
        }
      }
    }
  }

  // Figures.
  std::string figures_note;
  if (o.no_figures) {
    figures_note = "Figures: not drawn (--no-figures).";
  } else {
    std::string script = o.figures_script;
    if (script.empty()) {
      std::error_code ec;
      const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
      for (const fs::path& c : {exe.parent_path() / "../../scripts/figures.py", fs::path(SCFL_SOURCE_DIR "/scripts/figures.py")}) {
        if (!ec && fs::exists(c)) {
          script = fs::weakly_canonical(c).string();
          break;
        }
      }
    }
    std::string python = o.python;
    if (python.empty()) {
      for (const char* c : {"/usr/bin/python3", "python3"}) {
        const std::string cmd = absl::StrCat(c, " -c 'import matplotlib' >/dev/null 2>&1");
        if (std::system(cmd.c_str()) == 0) {
          python = c;
          break;
        }
      }
    } else if (std::system(absl::StrCat("'", python, "' -c 'import matplotlib' >/dev/null 2>&1").c_str()) != 0) {
      python.clear();
    }
    if (script.empty() || !fs::exists(script)) {
      figures_note = "Figures: not drawn (scripts/figures.py not found; give --figures-script).";
    } else if (python.empty()) {
      figures_note = "Figures: not drawn — no python3 with matplotlib was found (Debian: apt-get install "
                     "python3-matplotlib); this report is the markdown and the tidy CSVs alone.";
    } else {
      const std::string cmd = absl::StrCat("'", python, "' '", script, "' '", tidy, "' '", dir, "/figures' --reference '",
                                           o.reference, "' >'", dir, "/figures.log' 2>&1");
      if (std::system(cmd.c_str()) == 0) {
        figures_note = "";
      } else {
        figures_note = absl::StrCat("Figures: scripts/figures.py failed (see ", dir, "/figures.log).");
        err << "scfl report: " << figures_note << "\n";
      }
    }
  }

  // report.md
  std::ostringstream md;
  md << (one_run ? "# Run report: " : "# Sweep report: ") << dir << "\n\n";
  if (has_manifest) {
    md << "Config `" << manifest.value("config", std::string("?")) << "`, methods "
       << absl::StrJoin(methods, ", ") << "; " << ok.size() << " of " << runs.size() << " runs read";
    if (extra > 0) md << " (" << extra << " of them finished runs of earlier sweeps into this folder, not in sweep.json)";
    if (manifest.contains("grid") && !manifest["grid"].empty()) {
      std::vector<std::string> g;
      for (const auto& a : manifest["grid"]) g.push_back(absl::StrCat("`", a["key"].get<std::string>(), "` = ", a["values"].dump()));
      md << "; grid " << absl::StrJoin(g, ", ");
    }
    // (No wall time here: a resumed sweep's report is byte-identical to an uninterrupted one's;
    // sweep.json's last_sweep has the timing.)
    md << ".\n";
  } else if (one_run) {
    md << "One run folder (" << (ok.empty() ? std::string("?") : ok.front()->method + " seed " +
                                 std::to_string(ok.front()->seed))
       << "); with one seed there is no interval (n = 1).\n";
  } else {
    md << ok.size() << " of " << runs.size() << " run folders read (no sweep.json).\n";
  }
  md << "Every ± is the 95 % Student-t half-width over seeds (per seed first: the mean over its evaluation "
        "episodes or training episodes). Tidy CSVs: `tidy/`.\n\n";
  if (problems > 0) {
    md << "**Runs not reported** (" << problems << "):\n\n";
    for (const RunData& r : runs) {
      if (r.status != "ok") md << "- `" << r.id << "`: " << r.status << " — " << r.detail << "\n";
    }
    md << "\n";
  }
  if (!figures_note.empty()) md << figures_note << "\n\n";
  std::ostringstream summary;  // also printed on stdout
  for (const auto& p : points) {
    const std::string ptitle = p.empty() ? "" : absl::StrCat(" (", p, ")");
    if (have_matrix) {
      summary << "\n## Per phase" << ptitle << ": frozen evaluation right after training the phase, on that phase\n\n"
              << "| phase | method | seeds | reliability P_cov | J_load | throughput (Mbit/s) |\n|---|---|---|---|---|---|\n";
      for (int i = 0; i < t; ++i) {
        for (const auto& m : methods) {
          auto it = cl.find({p, m, 2, i, i});
          if (it == cl.end()) continue;
          summary << "| " << phases[i] << " | " << m << " | " << it->second.n << " | " << FmtI(it->second) << " | "
                  << FmtI(cl[{p, m, 4, i, i}]) << " | " << FmtI(cl[{p, m, 0, i, i}], 1) << " |\n";
        }
      }
    }
  }
  md << summary.str();
  for (const auto& p : points) {
    const std::string ptitle = p.empty() ? "" : absl::StrCat(" (", p, ")");
    md << "\n## Fig. 4" << ptitle << ": training curves\n\n";
    if (figures_note.empty()) md << "![Fig. 4](figures/fig4_convergence" << (points.size() > 1 ? "_" + std::to_string(&p - &points[0]) : "") << ".png)\n\n";
    md << "Mean over the last " << o.terminal_episodes << " training episodes of each phase:\n\n| method | phase |";
    for (const auto& n : kKpiNames) md << " " << n << " |";
    md << "\n|---|---|";
    for (int k = 0; k < kNumKpis; ++k) md << "---|";
    md << "\n";
    for (const auto& m : methods) {
      auto rs = runs_of(p, m);
      if (rs.empty()) continue;
      for (int i = 0; i < t; ++i) {
        md << "| " << m << " | " << phases[i] << " |";
        for (int k = 0; k < kNumKpis; ++k) {
          std::vector<double> v;
          for (const RunData* r : rs) {
            std::vector<double> e;
            for (const EpRow& row : r->episodes) {
              if (row.phase == phases[i]) e.push_back(row.k[k]);
            }
            const size_t n = std::min<size_t>(e.size(), o.terminal_episodes);
            double s = 0;
            for (size_t x = e.size() - n; x < e.size(); ++x) s += e[x];
            v.push_back(n ? s / n : kNaN);
          }
          md << " " << FmtI(TInterval(v), Digits(k)) << " |";
        }
        md << "\n";
      }
    }
  }
  // Fig. 5 / Fig. 6 tables: one row per point and method.
  auto table = [&](const std::string& title, const std::string& img, auto& store, bool last) {
    md << "\n## " << title << "\n\n";
    if (figures_note.empty()) md << "![" << title << "](figures/" << img << ".png)\n\n";
    md << "| M | point | method |";
    for (const auto& n : kKpiNames) md << " " << n << " |";
    md << "\n|---|---|---|";
    for (int k = 0; k < kNumKpis; ++k) md << "---|";
    md << "\n";
    for (const auto& p : points) {
      for (const auto& m : methods) {
        if (store.find({p, m, 0}) == store.end()) continue;
        md << "| " << point_m(p, last) << " | " << (p.empty() ? "-" : p) << " | " << m << " |";
        for (int k = 0; k < kNumKpis; ++k) md << " " << FmtI(store[{p, m, k}], Digits(k)) << " |";
        md << "\n";
      }
    }
  };
  table(absl::StrCat("Fig. 5: terminal stabilisation of the ", phases.back(), " phase (mean of its last ",
                     o.terminal_episodes, " training episodes)"),
        "fig5_scalability", term, true);
  if (have_matrix) {
    table(absl::StrCat("Fig. 6: self-degradation, R[", phases.back(), "][", phases[0], "] - R[", phases[0], "][",
                       phases[0], "] (frozen evaluations)"),
          "fig6_self_degradation", selfdeg, false);
    md << "\n## Continual-learning matrix R[i][j] (trained policy after task i, on phase j)\n\n";
    if (figures_note.empty()) md << "![CL matrix](figures/cl_matrix.png)\n\n";
    for (const auto& p : points) {
      for (const auto& m : methods) {
        if (cl.find({p, m, 2, 0, 0}) == cl.end()) continue;
        for (int k : {2, 4}) {
          md << "**" << m << (p.empty() ? "" : ", " + p) << "**, " << kKpiNames[k] << "\n\n| after \\ on |";
          for (const auto& ph : phases) md << " " << ph << " |";
          md << "\n|---|";
          for (int j = 0; j < t; ++j) md << "---|";
          md << "\n";
          for (int i = 0; i < t; ++i) {
            md << "| " << phases[i] << " |";
            for (int j = 0; j < t; ++j) md << " " << FmtI(cl[{p, m, k, i, j}]) << " |";
            md << "\n";
          }
          md << "\n";
        }
      }
    }
    md << "BWT = mean_{j<T} (R[T][j] - R[j][j]); forgetting = mean_{j<T} (max_{l<T} R[l][j] - R[T][j]) "
          "(per seed, then over seeds):\n\n| point | method | BWT P_cov | forgetting P_cov | BWT J_load | "
          "forgetting J_load | BWT throughput | forgetting throughput |\n|---|---|---|---|---|---|---|---|\n";
    for (const auto& [key, bf] : bwt) {
      const auto& [p, m, k] = key;
      if (k != 2) continue;
      md << "| " << (p.empty() ? "-" : p) << " | " << m << " | " << FmtI(bf.first) << " | " << FmtI(bf.second) << " | "
         << FmtI(bwt[{p, m, 4}].first) << " | " << FmtI(bwt[{p, m, 4}].second) << " | "
         << FmtI(bwt[{p, m, 0}].first, 2) << " | " << FmtI(bwt[{p, m, 0}].second, 2) << " |\n";
    }
  }
  if (have_ref) {
    md << "\n## Paired differences: method − " << o.reference
       << " (same seed, same evaluation episodes; mean ± 95 % t over seeds; **bold**: the interval excludes 0)\n\n"
       << "| point | measure | method | n |";
    for (const auto& n : kKpiNames) md << " " << n << " |";
    md << "\n|---|---|---|---|";
    for (int k = 0; k < kNumKpis; ++k) md << "---|";
    md << "\n";
    for (const auto& p : points) {
      for (const Measure& ms : measures) {
        for (const auto& m : methods) {
          if (paired.find({p, ms.name, m, 0}) == paired.end()) continue;
          md << "| " << (p.empty() ? "-" : p) << " | " << ms.name << " | " << m << " | " << paired[{p, ms.name, m, 0}].n << " |";
          for (int k = 0; k < kNumKpis; ++k) {
            const Interval& i = paired[{p, ms.name, m, k}];
            const bool sig = std::isfinite(i.half) && (i.mean - i.half > 0 || i.mean + i.half < 0);
            md << " " << (sig ? "**" : "") << FmtI(i, Digits(k)) << (sig ? "**" : "") << " |";
          }
          md << "\n";
        }
      }
    }
  } else {
    md << "\nNo paired table: the reference method " << o.reference << " is not in the sweep.\n";
  }
  {
    AtomicFileStream f(dir + "/report.md");
    f << md.str();
    if (!f || !f.Commit().ok()) return fail(1, absl::StrCat("cannot write ", dir, "/report.md"));
  }
  if (!o.quiet) {
    out << summary.str();
    if (!figures_note.empty()) out << "\n" << figures_note << "\n";
  }
  out << "\nreport: " << dir << "/report.md" << (figures_note.empty() ? absl::StrCat(" (figures: ", dir, "/figures/)") : "")
      << "\n";
  return problems > 0 ? 1 : 0;
}

CLI::App* AddReportCommand(CLI::App& app, ReportOptions* o) {
  auto* cmd = app.add_subcommand(
      "report", "Tidy CSVs, report.md and the paper's figures from a sweep folder or one run folder");
  cmd->add_option("SWEEP_DIR", o->sweep_dir,
                  "Sweep folder (written by scfl sweep), or one run folder (written by scfl run); "
                  "tidy/, report.md and figures/ are written into it")
      ->required();
  cmd->add_option("--reference", o->reference, "Paired differences: each method minus this one (default scfl)");
  cmd->add_option("--terminal-episodes", o->terminal_episodes,
                  "Fig. 5: the last phase's last N training episodes (SPEC 9: 10)")
      ->check(CLI::Range(1, 100000));
  cmd->add_option("--python", o->python, "python3 with matplotlib for the figures (default: the first found)");
  cmd->add_option("--figures-script", o->figures_script, "The figure script (default scripts/figures.py)");
  cmd->add_flag("--no-figures", o->no_figures, "Markdown and CSVs only");
  cmd->add_flag("--quiet", o->quiet, "Do not print the per-phase summary table");
  return cmd;
}

}  // namespace scfl::cli
