#include "core/common/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "absl/strings/str_cat.h"

namespace scfl {
namespace {

absl::Status Error(const std::string& path, std::string_view what, int err) {
  return absl::InvalidArgumentError(
      absl::StrCat(path, ": cannot ", std::string(what), " (", std::strerror(err), ")"));
}

std::string Folder(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  if (slash == 0) return "/";
  return path.substr(0, slash);
}

// Writes all of `bytes` to fd; false with errno set on failure.
bool WriteAll(int fd, std::string_view bytes) {
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    done += static_cast<size_t>(n);
  }
  return true;
}

}  // namespace

absl::Status WriteFileAtomically(const std::string& path, std::string_view bytes) {
  if (path.empty()) return absl::InvalidArgumentError("write: the path is empty");
  const std::string tmp = absl::StrCat(path, ".tmp.", ::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return Error(path, "write", errno);
  if (!WriteAll(fd, bytes) || ::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    return Error(path, "write", err);
  }
  if (::close(fd) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    return Error(path, "write", err);
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    return Error(path, "replace", err);
  }
  // The rename is durable once the folder's entry is.
  const int dir = ::open(Folder(path).c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir >= 0) {
    ::fsync(dir);
    ::close(dir);
  }
  return absl::OkStatus();
}

absl::Status TruncateFile(const std::string& path, int64_t size) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd < 0) return Error(path, "open", errno);
  struct stat st;
  if (::fstat(fd, &st) != 0) {
    const int err = errno;
    ::close(fd);
    return Error(path, "stat", err);
  }
  if (st.st_size < size) {
    ::close(fd);
    return absl::InvalidArgumentError(absl::StrCat(path, ": has ", st.st_size,
                                                   " bytes, fewer than the ", size,
                                                   " the resume state recorded"));
  }
  if (::ftruncate(fd, size) != 0 || ::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    return Error(path, "truncate", err);
  }
  ::close(fd);
  return absl::OkStatus();
}

absl::Status SyncFile(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return Error(path, "open", errno);
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    return Error(path, "sync", err);
  }
  ::close(fd);
  return absl::OkStatus();
}

}  // namespace scfl
