#include "services/platform/launcher.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <regex>

#include "absl/strings/str_cat.h"

namespace scfl::services {
namespace {

std::string Describe(int status) {
  if (WIFEXITED(status)) return absl::StrCat("exited with code ", WEXITSTATUS(status));
  if (WIFSIGNALED(status)) {
    return absl::StrCat("was killed by signal ", WTERMSIG(status), " (", strsignal(WTERMSIG(status)),
                        ")");
  }
  return "ended";
}

}  // namespace

std::string ExecutableDir() {
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::string(".") : self.parent_path().string();
}

absl::StatusOr<std::unique_ptr<ServiceProcess>> ServiceProcess::Start(
    const std::string& name, const std::string& binary, const std::vector<std::string>& args,
    std::chrono::milliseconds startup_timeout) {
  if (access(binary.c_str(), X_OK) != 0) {
    return absl::NotFoundError(absl::StrCat(name, ": cannot execute ", binary, ": ",
                                            std::strerror(errno), " (is the platform built?)"));
  }
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0) {
    return absl::InternalError(absl::StrCat(name, ": pipe: ", std::strerror(errno)));
  }
  std::vector<std::string> argv_s = {binary};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) {
    close(fds[0]);
    close(fds[1]);
    return absl::InternalError(absl::StrCat(name, ": fork: ", std::strerror(errno)));
  }
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() != parent) _exit(1);
    dup2(fds[1], STDOUT_FILENO);
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  close(fds[1]);
  std::unique_ptr<ServiceProcess> p(new ServiceProcess());
  p->name_ = name;
  p->pid_ = pid;
  p->out_fd_ = fds[0];
  // Read the listening line.
  std::string line;
  const auto deadline = std::chrono::steady_clock::now() + startup_timeout;
  while (line.find('\n') == std::string::npos) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) {
      p->Terminate();
      return absl::DeadlineExceededError(absl::StrCat(
          name, ": ", binary, " printed no listening line within ", startup_timeout.count(), " ms"));
    }
    pollfd pfd{p->out_fd_, POLLIN, 0};
    const int r = poll(&pfd, 1, static_cast<int>(left.count()));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) continue;
    char buf[512];
    const ssize_t got = read(p->out_fd_, buf, sizeof(buf));
    if (got <= 0) {
      const std::string how = p->ExitDescription();
      p->Terminate();
      return absl::UnavailableError(absl::StrCat(name, ": ", binary, " ",
                                                 how.empty() ? "closed its stdout" : how,
                                                 " before listening (see its stderr above)"));
    }
    line.append(buf, static_cast<size_t>(got));
  }
  static const std::regex kLine(R"(listening on (\S+) metrics on (-?\d+))");
  std::smatch m;
  const std::string first = line.substr(0, line.find('\n'));
  if (!std::regex_search(first, m, kLine)) {
    p->Terminate();
    return absl::InternalError(
        absl::StrCat(name, ": unexpected first line from ", binary, ": \"", first, "\""));
  }
  p->address_ = m[1].str();
  p->metrics_port_ = std::stoi(m[2].str());
  // Forward anything else it prints to our stderr, so its pipe never fills.
  const std::string rest = line.substr(line.find('\n') + 1);
  if (!rest.empty()) fputs(rest.c_str(), stderr);
  const int fd = p->out_fd_;
  p->drain_ = std::thread([fd] {
    char buf[4096];
    ssize_t got;
    while ((got = read(fd, buf, sizeof(buf))) > 0) fwrite(buf, 1, static_cast<size_t>(got), stderr);
  });
  return p;
}

std::string ServiceProcess::ExitDescription() {
  if (reaped_) return Describe(wait_status_);
  if (pid_ <= 0) return "was not started";
  int status = 0;
  const pid_t r = waitpid(pid_, &status, WNOHANG);
  if (r == pid_) {
    reaped_ = true;
    wait_status_ = status;
    return Describe(status);
  }
  return "";
}

void ServiceProcess::Terminate(std::chrono::milliseconds grace) {
  if (pid_ > 0 && ExitDescription().empty()) {
    kill(pid_, SIGTERM);
    const auto deadline = std::chrono::steady_clock::now() + grace;
    while (ExitDescription().empty() && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    if (ExitDescription().empty()) {
      kill(pid_, SIGKILL);
      int status = 0;
      if (waitpid(pid_, &status, 0) == pid_) {
        reaped_ = true;
        wait_status_ = status;
      }
    }
  }
  if (drain_.joinable()) drain_.join();  // the pipe closes when the child is gone
  if (out_fd_ >= 0) {
    close(out_fd_);
    out_fd_ = -1;
  }
}

ServiceProcess::~ServiceProcess() { Terminate(); }

}  // namespace scfl::services
