// `scfl sweep --emit-k8s DIR`: the sweep as a Kubernetes Indexed Job (docs/experiments.md).
//
// DIR/pvc.yaml   the PersistentVolumeClaim (ReadWriteMany) that holds the sweep folder
// DIR/job.yaml   a ConfigMap (the run config; run.sh, which maps $JOB_COMPLETION_INDEX to one run's
//                `scfl run` arguments; the sweep's manifest sweep.json, copied beside the run
//                folders) and the Indexed Job: one completion index per run
//
// Every pod works in /scfl and mounts the config and the claim at the paths the local sweep uses
// (relative paths below /scfl, absolute ones as they are), so its command line is the local one,
// word for word, and the claim ends up in the layout `scfl report` reads.
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>
#include <yaml-cpp/yaml.h>

#include "absl/strings/str_cat.h"
#include "cli/sweep.h"
#include "core/common/atomic_file.h"

namespace scfl::cli {
namespace {
namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

YAML::Node ToNode(const json& j) {
  YAML::Node n;
  if (j.is_object()) {
    n = YAML::Node(YAML::NodeType::Map);
    for (const auto& [k, v] : j.items()) n[k] = ToNode(v);
  } else if (j.is_array()) {
    n = YAML::Node(YAML::NodeType::Sequence);
    for (const auto& v : j) n.push_back(ToNode(v));
  } else if (j.is_string()) {
    n = j.get<std::string>();
  } else if (j.is_boolean()) {
    n = j.get<bool>();
  } else if (j.is_number_integer()) {
    n = j.get<int64_t>();
  } else if (j.is_number()) {
    n = j.get<double>();
  }
  return n;
}

std::string Yaml(const json& j) {
  YAML::Emitter e;
  e << ToNode(j);
  return e.c_str();
}

std::string Quote(const std::string& s) {
  std::string r = "'";
  for (char c : s) r += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return r + "'";
}

// A DNS-1123 label from the sweep folder's name.
std::string DnsName(const std::string& s) {
  std::string r;
  for (char c : s) {
    const char l = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    r += std::isalnum(static_cast<unsigned char>(l)) ? l : '-';
  }
  while (!r.empty() && r.front() == '-') r.erase(r.begin());
  if (r.size() > 40) r.resize(40);
  while (!r.empty() && r.back() == '-') r.pop_back();
  return r.empty() ? "sweep" : r;
}

// Where a path of the local command line lives in the pod.
absl::StatusOr<std::string> PodPath(const std::string& p, const std::string& what) {
  fs::path path(p);
  if (path.is_absolute()) return path.lexically_normal().string();
  fs::path n = path.lexically_normal();
  if (n.empty() || *n.begin() == "..") {
    return absl::InvalidArgumentError(
        absl::StrCat("--emit-k8s: ", what, " \"", p, "\" leaves the working directory; give it as an absolute path"));
  }
  return (fs::path("/scfl") / n).string();
}

}  // namespace

absl::Status EmitK8s(const SweepPlan& plan, const SweepOptions& o) {
  if (plan.runs.empty()) return absl::InvalidArgumentError("--emit-k8s: the grid has no runs");
  absl::StatusOr<std::string> config_mount = PodPath(plan.config_path, "--config");
  if (!config_mount.ok()) return config_mount.status();
  absl::StatusOr<std::string> out_mount = PodPath(plan.out_dir, "--out");
  if (!out_mount.ok()) return out_mount.status();
  std::ifstream cf(plan.config_path, std::ios::binary);
  std::ostringstream config_text;
  config_text << cf.rdbuf();
  if (!cf) return absl::InvalidArgumentError(absl::StrCat("--config: cannot read ", plan.config_path));

  const std::string name = DnsName(fs::path(plan.out_dir).filename().string());
  // run.sh: index -> the run's id and its `scfl run` arguments, then the sweep's marker on success.
  std::ostringstream script;
  script <<
      "#!/bin/bash\n"
      "# One run of the sweep per completion index, the same command line as `scfl sweep` runs locally.\n"
      "set -u\n"
      "case \"${JOB_COMPLETION_INDEX:?not an Indexed Job pod}\" in\n";
  for (size_t i = 0; i < plan.runs.size(); ++i) {
    const SweepRun& r = plan.runs[i];
    script << "  " << i << ") id=" << Quote(r.id) << "; set --";
    for (const std::string& a : r.args) script << " " << Quote(a);
    script << " ;;\n";
  }
  script <<
      "  *) echo \"run.sh: no run with index $JOB_COMPLETION_INDEX\" >&2; exit 2 ;;\n"
      "esac\n"
      "out=" << Quote(plan.out_dir) << "\n"
      "dir=\"$out/$id\"\n"
      "mkdir -p \"$out/logs\"\n"
      "[ -f \"$out/sweep.json\" ] || cp /etc/scfl-sweep/sweep.json \"$out/sweep.json\"  # what scfl report reads\n"
      "if [ -f \"$dir/sweep-done.json\" ]; then echo \"run.sh: $id already finished\"; exit 0; fi\n"
      "rm -rf \"$dir\"\n"
      "start=$(date +%s)\n"
      "scfl \"$@\" > \"$out/logs/$id.log\" 2>&1\n"
      "rc=$?\n"
      "cat \"$out/logs/$id.log\"\n"
      "if [ $rc -eq 0 ]; then\n"
      "  printf '{\"id\":\"%s\",\"seconds\":%s,\"where\":\"kubernetes\"}\\n' \"$id\" $(( $(date +%s) - start ))"
      " > \"$dir/sweep-done.json\"\n"
      "fi\n"
      "exit $rc\n";

  const int parallelism = o.k8s_parallelism > 0 ? o.k8s_parallelism
                                                : static_cast<int>(std::min<size_t>(plan.runs.size(), 20));
  json labels = {{"app.kubernetes.io/name", "scfl"}, {"app.kubernetes.io/component", "sweep"},
                 {"scfl/sweep", name}};
  json config_map = {
      {"apiVersion", "v1"},
      {"kind", "ConfigMap"},
      {"metadata", {{"name", name + "-runs"}, {"labels", labels}}},
      {"data", {{"config.yaml", config_text.str()}, {"run.sh", script.str()}, {"sweep.json", ManifestJson(plan, "")}}}};
  json container = {
      {"name", "scfl-run"},
      {"image", o.image},
      {"imagePullPolicy", "IfNotPresent"},
      {"workingDir", "/scfl"},
      {"command", {"bash", "/etc/scfl-sweep/run.sh"}},
      {"resources", {{"requests", {{"cpu", "1500m"}, {"memory", "1Gi"}}}, {"limits", {{"memory", "2Gi"}}}}},
      {"volumeMounts",
       {{{"name", "runs"}, {"mountPath", "/etc/scfl-sweep"}, {"readOnly", true}},
        {{"name", "runs"}, {"mountPath", *config_mount}, {"subPath", "config.yaml"}, {"readOnly", true}},
        {{"name", "results"}, {"mountPath", *out_mount}}}}};
  json job = {
      {"apiVersion", "batch/v1"},
      {"kind", "Job"},
      {"metadata", {{"name", name}, {"labels", labels}}},
      {"spec",
       {{"completionMode", "Indexed"},
        {"completions", static_cast<int64_t>(plan.runs.size())},
        {"parallelism", parallelism},
        {"backoffLimit", static_cast<int64_t>(std::max<size_t>(6, plan.runs.size() / 10))},
        {"template",
         {{"metadata", {{"labels", labels}}},
          {"spec",
           {{"restartPolicy", "Never"},
            {"containers", {container}},
            {"volumes",
             {{{"name", "runs"}, {"configMap", {{"name", name + "-runs"}}}},
              {{"name", "results"}, {"persistentVolumeClaim", {{"claimName", o.pvc}}}}}}}}}}}}};
  json pvc = {{"apiVersion", "v1"},
              {"kind", "PersistentVolumeClaim"},
              {"metadata", {{"name", o.pvc}, {"labels", labels}}},
              {"spec",
               {{"accessModes", {"ReadWriteMany"}},
                {"resources", {{"requests", {{"storage", absl::StrCat(std::max<size_t>(1, plan.runs.size() * 20 / 1000 + 1), "Gi")}}}}}}}};

  std::error_code ec;
  fs::create_directories(o.emit_k8s_dir, ec);
  if (ec) return absl::InvalidArgumentError(absl::StrCat("--emit-k8s ", o.emit_k8s_dir, ": ", ec.message()));
  const std::string header = absl::StrCat(
      "# Written by `scfl sweep --emit-k8s` for the sweep folder ", plan.out_dir, " (", plan.runs.size(),
      " runs).\n# kubectl apply -f pvc.yaml -f job.yaml; then scfl report on the claim's folder.\n");
  const std::string job_yaml = absl::StrCat(header, "---\n", Yaml(config_map), "\n---\n", Yaml(job), "\n");
  if (absl::Status s = WriteFileAtomically(o.emit_k8s_dir + "/job.yaml", job_yaml); !s.ok()) return s;
  return WriteFileAtomically(o.emit_k8s_dir + "/pvc.yaml", absl::StrCat(header, "---\n", Yaml(pvc), "\n"));
}

}  // namespace scfl::cli
