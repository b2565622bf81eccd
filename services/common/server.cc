#include "services/common/server.h"

#include "absl/synchronization/mutex.h"

#include <malloc.h>

#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <netdb.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <cstdio>
#include <algorithm>
#include <atomic>
#include <map>
#include <set>
#include <exception>
#include <iostream>
#include <thread>
#include <utility>

#include "absl/base/thread_annotations.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"
#include "grpcpp/impl/server_builder_option.h"
#include "grpcpp/impl/server_builder_plugin.h"
#include "grpcpp/impl/server_initializer.h"
#include "grpcpp/support/server_interceptor.h"
#include "google/protobuf/descriptor.h"
#include "prometheus/collectable.h"
#include "prometheus/counter.h"
#include "prometheus/family.h"
#include "prometheus/exposer.h"

namespace scfl::services {
namespace {

// absl::StatusCode and grpc::StatusCode share the canonical numbering 0..16.
static_assert(static_cast<int>(absl::StatusCode::kUnauthenticated) ==
              static_cast<int>(grpc::StatusCode::UNAUTHENTICATED));
static_assert(static_cast<int>(absl::StatusCode::kDeadlineExceeded) ==
              static_cast<int>(grpc::StatusCode::DEADLINE_EXCEEDED));

// Splits "host:port" at the last ':' ("[::1]:0" -> "[::1]", 0).
absl::Status SplitHostPort(const std::string& listen, std::string* host, int* port) {
  const size_t colon = listen.rfind(':');
  int p = -1;
  if (colon == std::string::npos || colon == 0 ||
      !absl::SimpleAtoi(absl::string_view(listen).substr(colon + 1), &p) || p < 0 || p > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("listen: expected HOST:PORT with PORT in [0, 65535], got \"", listen, "\""));
  }
  *host = listen.substr(0, colon);
  *port = p;
  return absl::OkStatus();
}

}  // namespace

absl::Status ValidateAddress(const std::string& address, std::string_view field) {
  const std::string prefix = field.empty() ? "" : absl::StrCat(std::string(field), ": ");
  if (address.rfind("unix:", 0) == 0) {
    if (address.size() > 5) return absl::OkStatus();
    return absl::InvalidArgumentError(absl::StrCat(prefix, "expected unix:PATH, got \"unix:\""));
  }
  const size_t colon = address.rfind(':');
  int port = -1;
  if (colon == std::string::npos || colon == 0 ||
      !absl::SimpleAtoi(absl::string_view(address).substr(colon + 1), &port) || port < 1 ||
      port > 65535 || address.find_first_of(" \t\n/") != std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat(prefix, "expected HOST:PORT with PORT in [1, 65535], or unix:PATH, got \"",
                     BoundedMessage(address), "\""));
  }
  return absl::OkStatus();
}

namespace {

// The self-pipe that SIGTERM / SIGINT write to; ServeUntilSignal blocks reading it.
int g_signal_pipe[2] = {-1, -1};

extern "C" void OnSignal(int signo) {
  const int saved = errno;
  const char byte = static_cast<char>(signo);
  [[maybe_unused]] ssize_t n = write(g_signal_pipe[1], &byte, 1);
  errno = saved;
}

// Opens and closes a TCP connection to host:port (a wildcard host means this machine).
void Poke(std::string host, int port) {
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  if (host == "0.0.0.0" || host.empty()) host = "127.0.0.1";
  if (host == "::") host = "::1";
  addrinfo hints = {};
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  if (getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &res) != 0) return;
  for (addrinfo* a = res; a != nullptr; a = a->ai_next) {
    const int fd = socket(a->ai_family, a->ai_socktype, a->ai_protocol);
    if (fd < 0) continue;
    const bool connected = connect(fd, a->ai_addr, a->ai_addrlen) == 0;
    close(fd);
    if (connected) break;
  }
  freeaddrinfo(res);
}

// --- ConnectionGate ----------------------------------------------------------------------------

// Raises this process's soft limit of open files to its hard limit (issue 24), so that the
// connection cap, not the fd limit, is what a flood of connections meets. Returns the soft limit.
int64_t RaiseFdLimit() {
  rlimit lim{};
  if (getrlimit(RLIMIT_NOFILE, &lim) != 0) return 1024;
  rlim_t want = lim.rlim_max == RLIM_INFINITY ? rlim_t{1} << 20 : lim.rlim_max;
  if (lim.rlim_cur != RLIM_INFINITY && lim.rlim_cur < want) {
    rlimit raised = lim;
    raised.rlim_cur = want;
    if (setrlimit(RLIMIT_NOFILE, &raised) == 0) lim = raised;
  }
  return lim.rlim_cur == RLIM_INFINITY ? int64_t{1} << 20 : static_cast<int64_t>(lim.rlim_cur);
}

int64_t FdLimit() {
  rlimit lim{};
  if (getrlimit(RLIMIT_NOFILE, &lim) != 0) return 1024;
  return lim.rlim_cur == RLIM_INFINITY ? int64_t{1} << 20 : static_cast<int64_t>(lim.rlim_cur);
}

}  // namespace

int ConnectionCap(int max_connections) {
  const int64_t by_fds = std::max<int64_t>(16, FdLimit() - kFdReserve);
  return static_cast<int>(std::min<int64_t>(max_connections, by_fds));
}

// Accepts a TCP server's connections itself and hands each to gRPC (ExternalConnectionAcceptor),
// at most `cap` at once: gRPC 1.51 has no connection limit, and once accept4 fails with EMFILE
// its listener never accepts again (grpc/grpc#20418), so a flood of raw connections stopped a
// service for good (issue 24). Here, with `cap` connections open, the gate stops accepting (new
// ones wait in the kernel's backlog) until gRPC closes some: a connection is counted from accept
// until its socket is closed (its fd no longer refers to the socket accepted, checked by inode).
class ConnectionGate {
 public:
  static absl::StatusOr<std::unique_ptr<ConnectionGate>> Listen(const std::string& host, int port,
                                                                int cap) {
    std::string h = host;
    if (h.size() >= 2 && h.front() == '[' && h.back() == ']') h = h.substr(1, h.size() - 2);
    std::unique_ptr<ConnectionGate> gate(new ConnectionGate());
    gate->cap_ = cap;
    const bool wildcard = h.empty() || h == "0.0.0.0" || h == "::" || h == "*";
    int fd = -1;
    if (wildcard) {  // both families, as gRPC binds a wildcard
      fd = socket(AF_INET6, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
      if (fd >= 0) {
        const int off = 0, on = 1;
        setsockopt(fd, IPPROTO_IPV6, IPV6_V6ONLY, &off, sizeof(off));
        setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &on, sizeof(on));
        sockaddr_in6 a{};
        a.sin6_family = AF_INET6;
        a.sin6_addr = in6addr_any;
        a.sin6_port = htons(static_cast<uint16_t>(port));
        if (bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
          close(fd);
          fd = -1;
        }
      }
      if (fd < 0 && h != "::") h = "0.0.0.0";
    }
    if (fd < 0) {
      addrinfo hints{};
      hints.ai_socktype = SOCK_STREAM;
      hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
      addrinfo* res = nullptr;
      if (getaddrinfo(h.c_str(), std::to_string(port).c_str(), &hints, &res) != 0 || res == nullptr) {
        return absl::UnavailableError(absl::StrCat("cannot resolve ", host));
      }
      for (addrinfo* a = res; a != nullptr && fd < 0; a = a->ai_next) {
        fd = socket(a->ai_family, a->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, a->ai_protocol);
        if (fd < 0) continue;
        const int on = 1;
        setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &on, sizeof(on));
        if (bind(fd, a->ai_addr, a->ai_addrlen) != 0) {
          close(fd);
          fd = -1;
        }
      }
      freeaddrinfo(res);
    }
    if (fd < 0 || listen(fd, SOMAXCONN) != 0) {
      if (fd >= 0) close(fd);
      return absl::UnavailableError(
          absl::StrCat("cannot listen on ", host, ":", port, ": ", std::strerror(errno)));
    }
    sockaddr_storage bound{};
    socklen_t len = sizeof(bound);
    getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &len);
    gate->port_ = ntohs(bound.ss_family == AF_INET6
                            ? reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port
                            : reinterpret_cast<sockaddr_in*>(&bound)->sin_port);
    gate->listen_fd_ = fd;
    if (pipe2(gate->stop_, O_CLOEXEC | O_NONBLOCK) != 0) {
      return absl::InternalError(absl::StrCat("pipe: ", std::strerror(errno)));
    }
    return gate;
  }

  ~ConnectionGate() {
    Stop();
    if (listen_fd_ >= 0) close(listen_fd_);
    for (int fd : stop_) {
      if (fd >= 0) close(fd);
    }
  }

  int port() const { return port_; }
  int cap() const { return cap_; }
  int64_t accepted() const { return accepted_.load(); }
  int64_t deferred() const { return deferred_.load(); }  // times the cap held accepting back
  int open() {
    absl::MutexLock lock(&mu_);
    Prune();
    return static_cast<int>(live_.size());
  }

  void Start(std::unique_ptr<grpc::experimental::ExternalConnectionAcceptor> acceptor) {
    acceptor_ = std::move(acceptor);
    thread_ = std::thread([this] { Loop(); });
  }

  void Stop() {
    if (!thread_.joinable()) return;
    const char byte = 1;
    [[maybe_unused]] ssize_t n = write(stop_[1], &byte, 1);
    thread_.join();
  }

 private:
  ConnectionGate() = default;

  // Forgets the connections gRPC has closed.
  void Prune() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    for (auto it = live_.begin(); it != live_.end();) {
      struct stat st;
      if (fstat(it->first, &st) != 0 || st.st_ino != it->second) {
        it = live_.erase(it);
      } else {
        ++it;
      }
    }
  }

  void Loop() {
    auto last_prune = std::chrono::steady_clock::now();
    while (true) {
      bool full = false;
      {
        absl::MutexLock lock(&mu_);
        const auto now = std::chrono::steady_clock::now();
        if (static_cast<int>(live_.size()) >= cap_ || now - last_prune > std::chrono::seconds(1)) {
          Prune();
          last_prune = now;
        }
        full = static_cast<int>(live_.size()) >= cap_;
      }
      pollfd fds[2] = {{stop_[0], POLLIN, 0}, {listen_fd_, POLLIN, 0}};
      // At the cap only the stop pipe is watched, for 20 ms, then the count is checked again.
      const int r = poll(fds, full ? 1 : 2, full ? 20 : 1000);
      if (r < 0 && errno != EINTR) break;
      if (fds[0].revents != 0) break;
      if (full) {
        deferred_.fetch_add(1);
        continue;
      }
      if (r <= 0 || (fds[1].revents & POLLIN) == 0) continue;
      const int fd = accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) {
        if (errno == EMFILE || errno == ENFILE || errno == ENOBUFS || errno == ENOMEM) {
          deferred_.fetch_add(1);
          std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        continue;
      }
      struct stat st;
      if (fstat(fd, &st) != 0) {
        close(fd);
        continue;
      }
      const int on = 1;
      setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &on, sizeof(on));
      {
        absl::MutexLock lock(&mu_);
        live_[fd] = st.st_ino;
      }
      accepted_.fetch_add(1);
      grpc::experimental::ExternalConnectionAcceptor::NewConnectionParameters p;
      p.listener_fd = listen_fd_;
      p.fd = fd;
      acceptor_->HandleNewConnection(&p);  // gRPC owns the fd from here
    }
  }

  int listen_fd_ = -1;
  int stop_[2] = {-1, -1};
  int port_ = 0;
  int cap_ = 0;
  std::unique_ptr<grpc::experimental::ExternalConnectionAcceptor> acceptor_;
  std::thread thread_;
  absl::Mutex mu_;
  std::map<int, ino_t> live_ ABSL_GUARDED_BY(mu_);  // fd -> the inode of the socket accepted
  std::atomic<int64_t> accepted_{0};
  std::atomic<int64_t> deferred_{0};
};

namespace {

// Records the full names of the services a server was built with ("scfl.v1.EnvService", ...), which
// only a builder plugin can read (grpc::Service does not expose its name), so that health checking
// can answer for each of them.
class ServiceNamesPlugin : public grpc::ServerBuilderPlugin {
 public:
  explicit ServiceNamesPlugin(std::shared_ptr<std::vector<std::string>> names)
      : names_(std::move(names)) {}
  std::string name() override { return "scfl_service_names"; }
  void InitServer(grpc::ServerInitializer*) override {}
  void Finish(grpc::ServerInitializer* si) override {
    if (const std::vector<std::string>* list = si->GetServiceList()) *names_ = *list;
  }
  void ChangeArguments(const std::string&, void*) override {}

 private:
  std::shared_ptr<std::vector<std::string>> names_;
};

class ServiceNamesOption : public grpc::ServerBuilderOption {
 public:
  explicit ServiceNamesOption(std::shared_ptr<std::vector<std::string>> names)
      : names_(std::move(names)) {}
  void UpdateArguments(grpc::ChannelArguments*) override {}
  void UpdatePlugins(std::vector<std::unique_ptr<grpc::ServerBuilderPlugin>>* plugins) override {
    plugins->push_back(std::make_unique<ServiceNamesPlugin>(names_));
  }

 private:
  std::shared_ptr<std::vector<std::string>> names_;
};

// Adds server reflection to one builder (InitProtoReflectionServerBuilderPlugin would add it to
// every server of the process).
class ReflectionOption : public grpc::ServerBuilderOption {
 public:
  void UpdateArguments(grpc::ChannelArguments*) override {}
  void UpdatePlugins(std::vector<std::unique_ptr<grpc::ServerBuilderPlugin>>* plugins) override {
    plugins->push_back(std::make_unique<grpc::reflection::ProtoServerReflectionPlugin>());
  }
};

// Removes server reflection from one builder. Linking gRPC's reflection library registers its
// plugin for every server of the process (a static initialiser in Debian's libgrpc++_reflection),
// so a service started without --reflection served it anyway (issue 24); this option drops it.
class NoReflectionOption : public grpc::ServerBuilderOption {
 public:
  void UpdateArguments(grpc::ChannelArguments*) override {}
  void UpdatePlugins(std::vector<std::unique_ptr<grpc::ServerBuilderPlugin>>* plugins) override {
    plugins->erase(std::remove_if(plugins->begin(), plugins->end(),
                                  [](const std::unique_ptr<grpc::ServerBuilderPlugin>& p) {
                                    return p->name() == "proto_server_reflection";
                                  }),
                   plugins->end());
  }
};

// Serves a registry and counts the collections (= /metrics requests: the exposer collects once per
// request), so that an endpoint can wait for one more scrape before it goes.
class ScrapeCounter : public prometheus::Collectable {
 public:
  explicit ScrapeCounter(std::shared_ptr<prometheus::Registry> registry)
      : registry_(std::move(registry)) {}
  std::vector<prometheus::MetricFamily> Collect() const override {
    started_.fetch_add(1);
    std::vector<prometheus::MetricFamily> out =
        registry_ ? registry_->Collect() : std::vector<prometheus::MetricFamily>{};
    served_.fetch_add(1);
    return out;
  }
  int64_t started() const { return started_.load(); }
  int64_t served() const { return served_.load(); }

 private:
  std::shared_ptr<prometheus::Registry> registry_;
  mutable std::atomic<int64_t> started_{0}, served_{0};
};

std::atomic<int64_t> g_final_scrape_wait_ms{0};

// "/scfl.v1.EnvService/Reset" -> the request type's full name ("scfl.v1.ResetRequest"), or "" for
// a method the generated descriptor pool does not know.
std::string RequestTypeOf(std::string_view method) {
  if (!method.empty() && method.front() == '/') method.remove_prefix(1);
  const size_t slash = method.find('/');
  if (slash == std::string_view::npos) return "";
  const google::protobuf::ServiceDescriptor* service =
      google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(
          std::string(method.substr(0, slash)));
  const google::protobuf::MethodDescriptor* m =
      service == nullptr ? nullptr : service->FindMethodByName(std::string(method.substr(slash + 1)));
  return m == nullptr ? "" : m->input_type()->full_name();
}

// On a call whose request gRPC parses before the handler (unary, server streaming): when the parse
// failed (no message after POST_RECV_MESSAGE) and the call is about to end with gRPC's INTERNAL,
// the status becomes UnparseableRequest and the call is recorded as the RPC's INVALID_ARGUMENT.
// Every other status (RESOURCE_EXHAUSTED at the thread cap, UNIMPLEMENTED, ...) passes unchanged.
class UnparseableRequestInterceptor final : public grpc::experimental::Interceptor {
 public:
  UnparseableRequestInterceptor(std::string method, Metrics* metrics)
      : method_(std::move(method)), metrics_(metrics) {}

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    using grpc::experimental::InterceptionHookPoints;
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_RECV_MESSAGE) &&
        methods->GetRecvMessage() == nullptr) {
      unparsed_ = true;
    }
    if (unparsed_ && methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS) &&
        methods->GetSendStatus().error_code() == grpc::StatusCode::INTERNAL) {
      methods->ModifySendStatus(UnparseableRequest(method_, RequestTypeOf(method_)));
      if (metrics_ != nullptr) {
        const std::string_view name = std::string_view(method_).substr(1);  // "scfl.v1.X/Rpc"
        const size_t slash = name.find('/');
        metrics_->RecordRpc(name.substr(0, slash), name.substr(slash + 1), 0.0,
                            absl::StatusCode::kInvalidArgument);
      }
    }
    methods->Proceed();
  }

 private:
  const std::string method_;  // "/scfl.v1.EnvService/Reset"
  Metrics* const metrics_;
  bool unparsed_ = false;
};

class UnparseableRequestInterceptorFactory final
    : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  explicit UnparseableRequestInterceptorFactory(Metrics* metrics) : metrics_(metrics) {}
  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override {
    using Type = grpc::experimental::ServerRpcInfo::Type;
    const std::string_view method = info->method() == nullptr ? "" : info->method();
    if ((info->type() != Type::UNARY && info->type() != Type::SERVER_STREAMING) ||
        method.size() < 2 || method.front() != '/' || method.find('/', 1) == std::string_view::npos) {
      return nullptr;  // streams parse their own messages (ServeStream)
    }
    return new UnparseableRequestInterceptor(std::string(method), metrics_);
  }

 private:
  Metrics* const metrics_;
};

}  // namespace

grpc::Status UnparseableRequest(std::string_view method, std::string_view type,
                                std::string_view detail) {
  if (!method.empty() && method.front() == '/') method.remove_prefix(1);
  std::string message = absl::StrCat(std::string(method), ": request is not a valid ",
                                     type.empty() ? "request message" : std::string(type));
  if (!detail.empty()) absl::StrAppend(&message, " (", std::string(detail), ")");
  return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, message);
}

grpc::Status ToGrpc(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()),
                      BoundedMessage(status.message()));
}

std::string BoundedMessage(absl::string_view message) {
  if (message.size() <= kMaxErrorMessageBytes) return std::string(message);
  // Cut on a UTF-8 character boundary, naming the whole length.
  size_t keep = kMaxErrorMessageBytes - 128;  // the note below takes at most about 95 bytes
  while (keep > 0 && (static_cast<unsigned char>(message[keep]) & 0xC0) == 0x80) --keep;
  return absl::StrCat(message.substr(0, keep), "... (", message.size(),
                      " bytes in all, cut: an error echoes at most ", kMaxErrorMessageBytes,
                      " bytes of a request)");
}

absl::Status FromGrpc(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

void SetDeadline(grpc::ClientContext* context, std::chrono::milliseconds timeout) {
  context->set_deadline(std::chrono::system_clock::now() + timeout);
}

RunningServer::~RunningServer() { Shutdown(); }

int RunningServer::connection_cap() const { return gate_ ? gate_->cap() : 0; }
int RunningServer::open_connections() { return gate_ ? gate_->open() : 0; }

std::string RunningServer::address() const {
  return unix_.empty() ? absl::StrCat(host_, ":", port_) : unix_;
}

void RunningServer::Shutdown(std::chrono::milliseconds grace) {
  if (shut_down_) return;
  shut_down_ = true;
  if (health_metrics_ != nullptr) {  // first: no call finishing below may flip a name back
    health_metrics_->RemoveHealthSink(health_sink_);
    health_metrics_ = nullptr;
  }
  if (gate_) gate_->Stop();  // no new connections from here
  if (server_) {
    if (grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService()) {
      health->SetServingStatus(false);
    }
    server_->Shutdown(std::chrono::system_clock::now() + grace);
    server_->Wait();
  }
  metrics_.reset();
}

absl::StatusOr<std::unique_ptr<MetricsEndpoint>> MetricsEndpoint::Start(const std::string& host,
                                                                       int port, Metrics* metrics) {
  const std::string bind = absl::StrCat(host, ":", port);
  std::unique_ptr<MetricsEndpoint> endpoint(new MetricsEndpoint());
  endpoint->host_ = host;
  try {
    auto exposer = std::make_shared<prometheus::Exposer>(bind, /*num_threads=*/2);
    auto counter =
        std::make_shared<ScrapeCounter>(metrics != nullptr ? metrics->registry() : nullptr);
    exposer->RegisterCollectable(counter);
    endpoint->counter_ = counter;
    const std::vector<int> ports = exposer->GetListeningPorts();
    if (ports.empty()) {
      return absl::UnavailableError(absl::StrCat("metrics: no port bound on ", bind));
    }
    endpoint->port_ = ports.front();
    endpoint->exposer_ = std::move(exposer);
  } catch (const std::exception& e) {
    return absl::UnavailableError(absl::StrCat("metrics: cannot listen on ", bind, ": ", e.what()));
  }
  return endpoint;
}

int64_t MetricsEndpoint::scrapes() const {
  return counter_ ? static_cast<const ScrapeCounter*>(counter_.get())->served() : 0;
}

void MetricsEndpoint::SetFinalScrapeWait(std::chrono::milliseconds wait) {
  g_final_scrape_wait_ms = wait.count();
}

MetricsEndpoint::~MetricsEndpoint() {
  if (!exposer_) return;
  const auto* counter = static_cast<const ScrapeCounter*>(counter_.get());
  const int64_t wait_ms = g_final_scrape_wait_ms.load();
  if (wait_ms > 0 && counter != nullptr && counter->served() > 0) {
    // One scrape that starts from now on sees everything recorded so far.
    const int64_t started = counter->started();
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(wait_ms);
    while (counter->served() <= started && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  // civetweb's listener polls with a 2 s timeout before it sees the stop request; a connection
  // wakes it, so the exposer stops in milliseconds rather than seconds.
  std::atomic<bool> stopped = false;
  std::thread stopper([&] {
    exposer_.reset();
    stopped = true;
  });
  for (int i = 0; i < 400 && !stopped; ++i) {
    Poke(host_, port_);
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  stopper.join();
}

absl::StatusOr<std::unique_ptr<RunningServer>> StartServer(
    const ServeOptions& options, const std::vector<grpc::Service*>& services, Metrics* metrics) {
  std::unique_ptr<RunningServer> running(new RunningServer());
  int requested_port = 0;
  if (options.listen.rfind("unix:", 0) == 0) {
    // A Unix domain socket (lower latency than loopback TCP); metrics stay on 127.0.0.1.
    if (options.listen.size() <= 5) {
      return absl::InvalidArgumentError("listen: expected unix:PATH, got \"unix:\"");
    }
    running->unix_ = options.listen;
    running->host_ = "127.0.0.1";
  } else if (absl::Status s = SplitHostPort(options.listen, &running->host_, &requested_port);
             !s.ok()) {
    return s;
  }
  if (options.metrics_port < -1 || options.metrics_port > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("metrics_port: must be -1 (none), 0 (a free port) or a port, got ",
                     options.metrics_port));
  }

  ServerSecurity security = options.security;
  if (metrics != nullptr && !security.insecure) {
    // Refused authentications, by reason (issue 24: token guessing went uncounted).
    prometheus::Family<prometheus::Counter>& family =
        prometheus::BuildCounter()
            .Name("scfl_auth_failures_total")
            .Help("Calls refused by the token check, by reason (missing_token, unknown_token, "
                  "rate_limited: too many failures from one client certificate)")
            .Register(*metrics->registry());
    std::map<std::string, prometheus::Counter*> counters;
    for (const char* reason : {"missing_token", "unknown_token", "rate_limited"}) {
      counters[reason] = &family.Add({{"reason", reason}});
    }
    AuthFailureSink previous = security.on_auth_failure;
    security.on_auth_failure = [counters, previous](std::string_view reason) {
      const auto it = counters.find(std::string(reason));
      if (it != counters.end()) it->second->Increment();
      if (previous) previous(reason);
    };
  }
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials =
      MakeServerCredentials(security);
  if (!credentials.ok()) return credentials.status();
  RaiseFdLimit();
  std::unique_ptr<grpc::experimental::ExternalConnectionAcceptor> acceptor;
  if (running->unix_.empty()) {
    absl::StatusOr<std::unique_ptr<ConnectionGate>> gate =
        ConnectionGate::Listen(running->host_, requested_port, ConnectionCap(options.max_connections));
    if (!gate.ok()) return gate.status();
    running->gate_ = *std::move(gate);
  }

  if (options.metrics_port >= 0) {
    absl::StatusOr<std::unique_ptr<MetricsEndpoint>> endpoint =
        MetricsEndpoint::Start(options.metrics_host, options.metrics_port, metrics);
    if (!endpoint.ok()) return endpoint.status();
    running->metrics_port_ = (*endpoint)->port();
    running->metrics_ = *std::move(endpoint);
  }

  grpc::EnableDefaultHealthCheckService(true);
  grpc::ServerBuilder builder;
  if (options.reflection) {
    // The plugin is process-wide once initialised; added to this builder only.
    builder.SetOption(std::make_unique<ReflectionOption>());
  } else {
    builder.SetOption(std::make_unique<NoReflectionOption>());
  }
  auto service_names = std::make_shared<std::vector<std::string>>();
  builder.SetOption(std::make_unique<ServiceNamesOption>(service_names));
  if (running->gate_) {
    acceptor = builder.experimental().AddExternalConnectionAcceptor(
        grpc::ServerBuilder::experimental_type::ExternalConnectionType::FROM_FD, *credentials);
  } else {
    builder.AddListeningPort(options.listen, *credentials, &running->port_);
  }
  builder.AddChannelArgument(GRPC_ARG_SERVER_HANDSHAKE_TIMEOUT_MS,
                             static_cast<int>(kHandshakeTimeout.count()));
  for (grpc::Service* service : services) builder.RegisterService(service);
  ApplyServerLimits(options.limits, &builder);
  // One listening socket, the one announced (issue 24): with SO_REUSEPORT gRPC 1.51 clones the
  // listener once per poller from the address it was given, so with port 0 the clone bound a
  // second, free port nobody was told about.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  {
    std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> creators;
    creators.push_back(std::make_unique<UnparseableRequestInterceptorFactory>(metrics));
    builder.experimental().SetInterceptorCreators(std::move(creators));
  }
  StreamWatchdog::Global().SetIdleTimeout(options.limits.stream_idle_timeout);
  StreamWatchdog::Global().SetMaxStreams(options.limits.max_open_streams);
  running->server_ = builder.BuildAndStart();
  if (running->server_ != nullptr && running->gate_) {
    running->port_ = running->gate_->port();
    running->gate_->Start(std::move(acceptor));
  }
  if (running->server_ == nullptr || (running->unix_.empty() && running->port_ == 0)) {
    running->gate_.reset();
    running->server_.reset();
    running->metrics_.reset();
    running->shut_down_ = true;
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.listen));
  }
  if (grpc::HealthCheckServiceInterface* health = running->server_->GetHealthCheckService()) {
    // Every name must be registered one by one: the default health service answers NOT_FOUND for
    // a name it was never given. (SetServingStatus(bool) then flips all of them at shutdown.)
    for (const std::string& name : *service_names) {
      if (name.rfind("grpc.", 0) != 0) health->SetServingStatus(name, true);
    }
    health->SetServingStatus(true);
    if (metrics != nullptr) {
      // Server-side faults make the service NOT_SERVING until its next OK call (Metrics).
      auto faulted = std::make_shared<std::set<std::string>>();
      running->health_sink_ = metrics->AddHealthSink(
          [health, service_names, faulted](const std::string& name, bool serving) {
            if (std::find(service_names->begin(), service_names->end(), name) ==
                service_names->end()) {
              return;  // another server's service (one registry, several servers)
            }
            if (serving) {
              faulted->erase(name);
            } else {
              faulted->insert(name);
            }
            health->SetServingStatus(name, serving);
            health->SetServingStatus("", faulted->empty());
          });
      running->health_metrics_ = metrics;
    }
  }
  return running;
}

int ServeUntilSignal(const ServeOptions& options, const std::vector<grpc::Service*>& services,
                     Metrics* metrics) {
  TuneProcess();
  if (g_signal_pipe[0] < 0) {
    if (pipe(g_signal_pipe) != 0) {
      std::cerr << options.name << ": pipe: " << std::strerror(errno) << "\n";
      return 1;
    }
    fcntl(g_signal_pipe[1], F_SETFL, fcntl(g_signal_pipe[1], F_GETFL) | O_NONBLOCK);
  }
  struct sigaction action = {};
  action.sa_handler = OnSignal;
  sigemptyset(&action.sa_mask);
  sigaction(SIGTERM, &action, nullptr);
  sigaction(SIGINT, &action, nullptr);
  signal(SIGPIPE, SIG_IGN);

  absl::StatusOr<std::unique_ptr<RunningServer>> running =
      StartServer(options, services, metrics);
  if (!running.ok()) {
    std::cerr << options.name << ": " << running.status().message() << "\n";
    return 1;
  }
  std::cout << options.name << " listening on " << (*running)->address() << " metrics on "
            << (*running)->metrics_port() << std::endl;

  char byte = 0;
  while (true) {
    const ssize_t n = read(g_signal_pipe[0], &byte, 1);
    if (n == 1) break;
    if (n < 0 && errno == EINTR) continue;
    std::cerr << options.name << ": signal pipe closed\n";
    break;
  }
  std::cerr << options.name << ": signal " << static_cast<int>(byte) << ", shutting down\n";
  (*running)->Shutdown(std::chrono::seconds(5));
  return 0;
}

absl::StatusOr<std::string> CheckHealth(const std::string& address, const std::string& service,
                                        std::chrono::milliseconds timeout,
                                        std::shared_ptr<grpc::ChannelCredentials> credentials) {
  std::shared_ptr<grpc::Channel> channel = grpc::CreateChannel(
      address, credentials ? credentials : grpc::InsecureChannelCredentials());
  std::unique_ptr<grpc::health::v1::Health::Stub> stub = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext context;
  SetDeadline(&context, timeout);
  context.set_wait_for_ready(true);  // a server still starting gets the whole timeout
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(service);
  grpc::health::v1::HealthCheckResponse response;
  const grpc::Status status = stub->Check(&context, request, &response);
  if (!status.ok()) {
    const std::string what = service.empty() ? address : absl::StrCat(service, " at ", address);
    return absl::Status(FromGrpc(status).code(),
                        absl::StrCat(what, ": ", status.error_message().empty()
                                                     ? "health check failed"
                                                     : status.error_message()));
  }
  return grpc::health::v1::HealthCheckResponse::ServingStatus_Name(response.status());
}

void TuneProcess() {
  // Messages of an actor's size (~176 kB) are above glibc's initial mmap threshold: without this
  // every message is a fresh mmap, page-faulted in and unmapped again (measured: 30% of a
  // distributed run's wall time).
  mallopt(M_MMAP_THRESHOLD, 64 << 20);
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
  // Debian's Abseil checks every Mutex acquisition for lock cycles; the services' locks are flat.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
}

}  // namespace scfl::services
