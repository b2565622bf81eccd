#include "core/common/fan_out.h"

namespace scfl {

FanOut::FanOut(int threads) {
  for (int i = 0; i < threads; ++i) threads_.emplace_back([this] { Worker(); });
}

FanOut::~FanOut() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  work_cv_.notify_all();
  for (std::thread& t : threads_) t.join();
}

absl::Status FanOut::Run(int n, const std::function<absl::Status(int)>& fn) {
  if (threads_.empty() || n <= 1) {
    absl::Status first;
    for (int i = 0; i < n; ++i) {
      absl::Status s = fn(i);
      if (first.ok() && !s.ok()) first = s;
    }
    return first;
  }
  std::unique_lock<std::mutex> lock(mu_);
  fn_ = &fn;
  n_ = n;
  next_ = 0;
  pending_ = n;
  results_.assign(n, absl::OkStatus());
  ++generation_;
  work_cv_.notify_all();
  // The caller works too.
  while (next_ < n_) {
    const int i = next_++;
    lock.unlock();
    absl::Status s = fn(i);
    lock.lock();
    results_[i] = std::move(s);
    --pending_;
  }
  done_cv_.wait(lock, [this] { return pending_ == 0; });
  fn_ = nullptr;
  for (const absl::Status& s : results_) {
    if (!s.ok()) return s;
  }
  return absl::OkStatus();
}

void FanOut::Worker() {
  std::unique_lock<std::mutex> lock(mu_);
  uint64_t seen = 0;
  while (true) {
    work_cv_.wait(lock, [&] { return stop_ || (generation_ != seen && next_ < n_); });
    if (stop_) return;
    seen = generation_;
    while (fn_ != nullptr && next_ < n_) {
      const int i = next_++;
      const std::function<absl::Status(int)>* fn = fn_;
      lock.unlock();
      absl::Status s = (*fn)(i);
      lock.lock();
      results_[i] = std::move(s);
      if (--pending_ == 0) done_cv_.notify_all();
    }
  }
}

}  // namespace scfl
