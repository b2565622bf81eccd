#include "core/common/background_writer.h"

#include <filesystem>
#include <system_error>
#include <utility>

#include "core/common/atomic_file.h"

namespace scfl {

BackgroundWriter::BackgroundWriter() : thread_([this] { Work(); }) {}

BackgroundWriter::~BackgroundWriter() {
  (void)Flush();
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

absl::Status BackgroundWriter::Submit(std::vector<std::string> sync_first, std::string path,
                                      std::string bytes, std::vector<std::string> remove_after) {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [this] { return !queued_.has_value() || !error_.ok(); });
  if (!error_.ok()) return error_;
  queued_ = Job{std::move(sync_first), std::move(path), std::move(bytes), std::move(remove_after)};
  cv_.notify_all();
  return absl::OkStatus();
}

absl::Status BackgroundWriter::Flush() {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [this] { return (!queued_.has_value() && !busy_) || !error_.ok(); });
  return error_;
}

void BackgroundWriter::Work() {
  std::unique_lock<std::mutex> lock(mu_);
  while (true) {
    cv_.wait(lock, [this] { return queued_.has_value() || stop_; });
    if (!queued_.has_value()) return;  // stop_ with nothing left
    Job job = *std::move(queued_);
    queued_.reset();
    busy_ = true;
    cv_.notify_all();  // a waiting Submit may queue the next job now
    lock.unlock();
    absl::Status s;
    for (const std::string& p : job.sync_first) {
      s = SyncFile(p);
      if (!s.ok()) break;
    }
    if (s.ok()) s = WriteFileAtomically(job.path, job.bytes);
    if (s.ok()) {
      for (const std::string& p : job.remove_after) {
        std::error_code ec;
        std::filesystem::remove(p, ec);  // a leftover is harmless: the state no longer names it
      }
    }
    lock.lock();
    busy_ = false;
    if (!s.ok() && error_.ok()) {
      error_ = s;
      queued_.reset();  // nothing is written after a failure
    }
    cv_.notify_all();
  }
}

}  // namespace scfl
