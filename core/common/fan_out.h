// A fixed pool of threads that runs fn(0..n-1) concurrently and waits for all of them: the
// fan-out to the N learners of one round (each call touches one learner only).
#ifndef SCFL_CORE_COMMON_FAN_OUT_H_
#define SCFL_CORE_COMMON_FAN_OUT_H_

#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

#include "absl/status/status.h"

namespace scfl {

class FanOut {
 public:
  // threads == 0 runs every call on the caller's thread.
  explicit FanOut(int threads);
  ~FanOut();
  FanOut(const FanOut&) = delete;
  FanOut& operator=(const FanOut&) = delete;

  // Runs fn(i) for i in [0, n) and returns the first error in index order (all calls complete).
  absl::Status Run(int n, const std::function<absl::Status(int)>& fn);

 private:
  void Worker();

  std::mutex mu_;
  std::condition_variable work_cv_, done_cv_;
  const std::function<absl::Status(int)>* fn_ = nullptr;
  int n_ = 0, next_ = 0, pending_ = 0;
  uint64_t generation_ = 0;
  bool stop_ = false;
  std::vector<absl::Status> results_;
  std::vector<std::thread> threads_;
};

}  // namespace scfl

#endif  // SCFL_CORE_COMMON_FAN_OUT_H_
