// The memory and threads of running processes, from /proc/PID/status, for the hostile-input and
// load tools (scfl-hostile, scfl-rpc-mutate, scfl-load; docs/reliability.md "Bounds"): a sampler
// thread reads VmRSS and Threads of every process given every `period` and keeps the largest seen;
// VmHWM (the kernel's own peak RSS) is read when asked.
#ifndef SCFL_BENCH_PROC_SAMPLER_H_
#define SCFL_BENCH_PROC_SAMPLER_H_

#include <sys/types.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <fstream>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace scfl::bench {

// The value of `key` ("VmRSS", "VmHWM", "Threads") in /proc/PID/status (kB for the Vm* keys), or
// -1 when the process or the key is gone.
inline long ProcStatus(pid_t pid, const std::string& key) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key + ":", 0) == 0) return std::stol(line.substr(key.size() + 1));
  }
  return -1;
}

class ProcSampler {
 public:
  struct Peak {
    long rss_kb = 0;    // largest VmRSS sampled
    long hwm_kb = 0;    // VmHWM when asked (the peak, including between samples)
    long threads = 0;   // largest Threads sampled
  };

  explicit ProcSampler(std::vector<pid_t> pids,
                       std::chrono::milliseconds period = std::chrono::milliseconds(10))
      : pids_(std::move(pids)) {
    Sample();
    thread_ = std::thread([this, period] {
      while (!stop_.load()) {
        std::this_thread::sleep_for(period);
        Sample();
      }
    });
  }
  ~ProcSampler() {
    stop_ = true;
    thread_.join();
  }
  ProcSampler(const ProcSampler&) = delete;
  ProcSampler& operator=(const ProcSampler&) = delete;

  Peak Get(pid_t pid) {
    Sample();
    std::lock_guard<std::mutex> lock(mu_);
    Peak p = peaks_[pid];
    p.hwm_kb = std::max(ProcStatus(pid, "VmHWM"), p.rss_kb);
    return p;
  }

 private:
  void Sample() {
    for (pid_t pid : pids_) {
      const long rss = ProcStatus(pid, "VmRSS"), threads = ProcStatus(pid, "Threads");
      std::lock_guard<std::mutex> lock(mu_);
      Peak& p = peaks_[pid];
      p.rss_kb = std::max(p.rss_kb, rss);
      p.threads = std::max(p.threads, threads);
    }
  }

  const std::vector<pid_t> pids_;
  std::mutex mu_;
  std::map<pid_t, Peak> peaks_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace scfl::bench

#endif  // SCFL_BENCH_PROC_SAMPLER_H_
