// Writing a file so that a kill at any instant leaves either its previous content or the new one,
// never a mix or a truncated file: the bytes go to a temporary file in the same folder
// (PATH.tmp.<pid>), which is fsync'ed and renamed over PATH, then the folder is fsync'ed so the
// rename itself survives a crash. Every checkpoint and result file the platform writes whole
// (config.yaml, run.json, checkpoints, the resume state, report outputs) goes through this one
// helper; append-only logs (episodes.csv, rounds.jsonl, evaluations.csv) are made safe by the
// resume state, which records their lengths (core/experiment/resume.h).
#ifndef SCFL_CORE_COMMON_ATOMIC_FILE_H_
#define SCFL_CORE_COMMON_ATOMIC_FILE_H_

#include <cstdint>
#include <sstream>
#include <string>
#include <string_view>

#include "absl/status/status.h"

namespace scfl {

// Replaces the file at `path` by `bytes` atomically (above). Errors: InvalidArgument naming the
// path and the reason (the folder does not exist or is not writable, the disk is full, ...); the
// file at `path` is then unchanged and no temporary file is left behind.
absl::Status WriteFileAtomically(const std::string& path, std::string_view bytes);

// Truncates the file at `path` to `size` bytes and fsyncs it. Errors: InvalidArgument naming the
// path when it cannot be opened, is shorter than `size`, or the truncation fails.
absl::Status TruncateFile(const std::string& path, int64_t size);

// fsyncs the file at `path` (a log whose lengths are about to be recorded). Errors as above.
absl::Status SyncFile(const std::string& path);

// A stream for a file written whole in several pieces (reports, manifests): what is streamed into
// it replaces `path` with WriteFileAtomically at Commit(), or at destruction when Commit() was not
// called. `!stream` after Commit() (or ok() false) means the write failed; the file is then unchanged.
class AtomicFileStream : public std::ostringstream {
 public:
  explicit AtomicFileStream(std::string path) : path_(std::move(path)) {}
  ~AtomicFileStream() override {
    if (!committed_) Commit();
  }
  absl::Status Commit() {
    committed_ = true;
    status_ = WriteFileAtomically(path_, str());
    if (!status_.ok()) setstate(std::ios::badbit);
    return status_;
  }
  bool ok() const { return status_.ok(); }

 private:
  std::string path_;
  bool committed_ = false;
  absl::Status status_;
};

}  // namespace scfl

#endif  // SCFL_CORE_COMMON_ATOMIC_FILE_H_
