// Durable writes off the caller's thread: the resume state of a run (core/experiment/resume.h) is
// written after every episode, and its fsyncs (the logs, the temporary file, the folder: ~25-35 ms
// on this machine's disk for 2.6 MB) used to stall the training loop for a third of a paper run's
// wall time. A BackgroundWriter does the same work, in the same order, on one thread of its own
// while the loop goes on: each job fsyncs the files it names (the logs whose lengths the state
// records) and then replaces its target with WriteFileAtomically. So a kill at any instant still
// leaves the last complete state readable, and a state never records log bytes that are not on
// disk. At most one job is queued behind the one being written (Submit waits otherwise), so memory
// stays bounded and no state is skipped.
#ifndef SCFL_CORE_COMMON_BACKGROUND_WRITER_H_
#define SCFL_CORE_COMMON_BACKGROUND_WRITER_H_

#include <condition_variable>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"

namespace scfl {

class BackgroundWriter {
 public:
  BackgroundWriter();
  // Finishes every submitted job (Flush), then stops the thread.
  ~BackgroundWriter();
  BackgroundWriter(const BackgroundWriter&) = delete;
  BackgroundWriter& operator=(const BackgroundWriter&) = delete;

  // Queues: SyncFile(p) for every p of `sync_first`, then WriteFileAtomically(path, bytes), then
  // the removal of every file of `remove_after` (files the new content makes obsolete, such as an
  // older replay log; one that is already gone is no error). Waits while another job is queued.
  // Returns the error of an earlier job if one failed (the first error is kept and returned again
  // by every later call; nothing more is written after it).
  absl::Status Submit(std::vector<std::string> sync_first, std::string path, std::string bytes,
                      std::vector<std::string> remove_after = {});

  // Waits until every submitted job is on disk; returns the first error of any job, or OK.
  absl::Status Flush();

 private:
  struct Job {
    std::vector<std::string> sync_first;
    std::string path;
    std::string bytes;
    std::vector<std::string> remove_after;
  };
  void Work();

  std::mutex mu_;
  std::condition_variable cv_;
  std::optional<Job> queued_;  // the job waiting for the thread
  bool busy_ = false;          // the thread is writing a job
  bool stop_ = false;
  absl::Status error_;         // the first failure
  std::thread thread_;         // last: started once the members above exist
};

}  // namespace scfl

#endif  // SCFL_CORE_COMMON_BACKGROUND_WRITER_H_
