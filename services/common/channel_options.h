// The bounds of every gRPC server and channel of the platform (issue 11): the largest message, the
// keepalive that detects a dead or stopped peer, the cap on concurrent streams and the idle timeout
// of a stream that stops sending.
//
// Message size. A server refuses (RESOURCE_EXHAUSTED, before parsing) any message larger than
// max_message_bytes, and so does a client for a response. MaxMessageBytes(config) derives the bound
// from a run config: the largest legal message of that run (a federation checkpoint, a round's
// gradients, an interval's states and rewards, ...) with a margin of 25 % + 64 KiB, and no more.
// Without a config (a service started bare, configured later by its driver) the default is
// kDefaultMaxMessageBytes, which covers configs/paper.yaml; `--max-message-bytes` overrides both.
//
// Keepalive. Clients ping every kKeepaliveTime while a call is open and drop the connection when a
// ping is not answered within kKeepaliveTimeout; servers ping their clients the same way. A
// SIGSTOPped or vanished peer therefore fails the calls on it with UNAVAILABLE within ~10 s.
//
// Streams. A server accepts at most max_streams_per_connection concurrent streams on one
// connection and runs at most max_threads handlers at once (further calls get RESOURCE_EXHAUSTED
// rather than queueing forever); a bidirectional stream with no message for stream_idle_timeout is
// cancelled (StreamWatchdog), so a client that opens a stream and never finishes it holds a
// handler for at most that long. At most max_open_streams bidirectional streams are served at once
// per process (one more is refused at once, RESOURCE_EXHAUSTED): an open stream holds its
// handler's thread, so without this cap idle streams could take every thread and starve the unary
// calls until their idle timeout; with it, max_threads - max_open_streams threads stay for them.
//
// Buffered bytes. gRPC 1.51 checks max_message_bytes only once a message has fully arrived (the
// transport buffers it first, grpc/grpc#43012): a 400 MB request to a 4 MB bound costs 400 MB. A
// server's gRPC memory (its connections' read buffers, the messages being received) is therefore
// capped by a memory quota, ServerMemoryQuotaBytes(limits): when it is full the transport cancels
// a stream (RESOURCE_EXHAUSTED, "RST_STREAM with error code 11") instead of buffering further.
#ifndef SCFL_SERVICES_COMMON_CHANNEL_OPTIONS_H_
#define SCFL_SERVICES_COMMON_CHANNEL_OPTIONS_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <algorithm>
#include <list>
#include <map>
#include <string>
#include <memory>
#include <thread>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "core/experiment/config.h"
#include "grpcpp/grpcpp.h"

namespace scfl::services {

inline constexpr int64_t kDefaultMaxMessageBytes = 64ll << 20;  // 64 MiB
inline constexpr std::chrono::milliseconds kKeepaliveTime{5'000};
inline constexpr std::chrono::milliseconds kKeepaliveTimeout{5'000};

struct ChannelLimits {
  int64_t max_message_bytes = kDefaultMaxMessageBytes;  // per message, both directions
  int max_streams_per_connection = 64;                  // HTTP/2 SETTINGS_MAX_CONCURRENT_STREAMS
  int max_threads = 256;                                // handlers running at once (ResourceQuota)
  int max_open_streams = 128;                           // bidi streams served at once, per process
  std::chrono::milliseconds stream_idle_timeout{120'000};  // a stream with no message is cancelled
  int64_t max_buffered_bytes = 0;                       // gRPC's memory quota; 0: derived (below)
};

// The memory quota of a server with `limits`: max_buffered_bytes when set, else room for two of
// the largest messages being received at once plus 64 MiB for everything else gRPC holds (read
// buffers, responses), and at least 256 MiB.
int64_t ServerMemoryQuotaBytes(const ChannelLimits& limits);

// The largest legal message of a run with `config`, plus the margin above. Every message the
// platform sends is bounded by the config's sizes: N UAVs, P = |theta| actor parameters, the
// critic's parameters, K objectives, T = training.interval steps, obs/state dims, the chain's
// tasks (anchors, EWC Fishers) and, for Fed-MADDPG, its replay capacity. The dominant term is the
// federation checkpoint (Checkpoint / Restore), measured on a federation freshly configured with
// `config` plus what the chain can add to it (an anchor per task, EWC's Fisher and anchor per
// task). Errors: the config's own (a config the services would refuse).
absl::StatusOr<int64_t> MaxMessageBytes(const experiment::RunConfig& config);

// Client channel arguments: message sizes, keepalive.
void ApplyClientLimits(const ChannelLimits& limits, grpc::ChannelArguments* args);

// Server builder settings: message sizes, keepalive (and the pings clients may send), streams per
// connection, max threads, the memory quota.
void ApplyServerLimits(const ChannelLimits& limits, grpc::ServerBuilder* builder);

// Cancels bidirectional streams that have received or sent no message for idle_timeout() (checked
// every 250 ms), and caps how many are served at once (max_streams()). Thread-safe. One per
// process (Global()); StartServer sets its timeout and cap, and ServeStream registers every stream
// for the stream's lifetime.
class StreamWatchdog {
 public:
  static StreamWatchdog& Global();  // never destroyed
  void SetIdleTimeout(std::chrono::milliseconds idle) { idle_ms_ = idle.count(); }
  std::chrono::milliseconds idle_timeout() const { return std::chrono::milliseconds(idle_ms_.load()); }
  void SetMaxStreams(int max) { max_streams_ = max; }
  int max_streams() const { return max_streams_.load(); }

  // A registered stream; Touch() on every message read. Unregisters on destruction.
  class Registration {
   public:
    ~Registration();
    void Touch();

   private:
    friend class StreamWatchdog;
    struct Entry {
      grpc::ServerContext* context;
      std::atomic<int64_t> last_ms;
      bool cancelled = false;
      std::string principal;  // "learner-I", or "" for the driver / a plaintext server's caller
    };
    StreamWatchdog* owner_ = nullptr;
    std::list<Entry>::iterator it_;
  };
  // nullptr when the stream is to be refused, with the reason in *why: max_streams() streams are
  // registered already, or the caller is a learner (CallerOf) and the learners together hold
  // LearnersMax() streams or this learner PerLearnerMax() (issue 24: streams are counted per
  // principal, so the learners can never take the slots the driver needs; the driver, and every
  // caller of a plaintext server, is bounded by max_streams() alone).
  std::unique_ptr<Registration> Watch(grpc::ServerContext* context, std::string* why = nullptr);
  static int LearnersMax(int max_streams) { return std::max(1, max_streams / 2); }
  static int PerLearnerMax(int max_streams) { return std::max(1, max_streams / 8); }

  int64_t cancelled() const { return cancelled_.load(); }  // streams cancelled so far
  int64_t refused() const { return refused_.load(); }      // streams refused by the cap so far
  int open();                                               // streams registered now

 private:
  StreamWatchdog();
  void Loop();
  static int64_t NowMs();

  std::atomic<int64_t> idle_ms_{ChannelLimits{}.stream_idle_timeout.count()};
  std::atomic<int> max_streams_{ChannelLimits{}.max_open_streams};
  absl::Mutex mu_;
  std::list<Registration::Entry> entries_ ABSL_GUARDED_BY(mu_);
  int learner_streams_ ABSL_GUARDED_BY(mu_) = 0;
  std::map<std::string, int> per_principal_ ABSL_GUARDED_BY(mu_);
  std::atomic<int64_t> cancelled_{0};
  std::atomic<int64_t> refused_{0};
  std::thread thread_;
};

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_CHANNEL_OPTIONS_H_
